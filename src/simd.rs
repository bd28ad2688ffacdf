//! Runtime choice of the vector width for hot loops (post-processing, match refinement,
//! RANSAC scoring).
//!
//! [`multiversion!`] compiles one plain Rust function three times: for AVX-512, for
//! AVX2 and for the x86-64 baseline, and calls the widest the CPU has. Rust never fuses
//! or reorders float operations on its own, so the versions differ only in how many
//! lanes run at once and give bit-identical results.

/// Defines `$name` as a dispatcher over vector-width builds of `$imp` (a function with
/// the same signature, marked `#[inline(always)]` so each build gets its own copy; a
/// path, so a generic one can be named with its parameters).
macro_rules! multiversion {
    ($(#[$meta:meta])* $vis:vis fn $name:ident($($arg:ident: $ty:ty),* $(,)?) -> $ret:ty = $imp:path;) => {
        $(#[$meta])*
        $vis fn $name($($arg: $ty),*) -> $ret {
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx512f,avx512bw,avx512vl,avx2")]
                fn avx512($($arg: $ty),*) -> $ret {
                    $imp($($arg),*)
                }
                #[target_feature(enable = "avx2")]
                fn avx2($($arg: $ty),*) -> $ret {
                    $imp($($arg),*)
                }
                if std::is_x86_feature_detected!("avx512f")
                    && std::is_x86_feature_detected!("avx512bw")
                    && std::is_x86_feature_detected!("avx512vl")
                {
                    // SAFETY: the CPU has the features this build is compiled for.
                    return unsafe { avx512($($arg),*) };
                }
                if std::is_x86_feature_detected!("avx2") {
                    // SAFETY: as above.
                    return unsafe { avx2($($arg),*) };
                }
            }
            $imp($($arg),*)
        }
    };
}

pub(crate) use multiversion;

/// `permutex2var` index tables over two registers of 16 32-bit lanes, a (indices 0..16)
/// and b (16..32), for the AVX-512 kernels.
#[cfg(target_arch = "x86_64")]
pub(crate) mod lanes32 {
    /// a0 b0 a1 b1 … a7 b7: the low halves of a and b interleaved.
    pub const INTERLEAVE_LOW: [u32; 16] = [0, 16, 1, 17, 2, 18, 3, 19, 4, 20, 5, 21, 6, 22, 7, 23];
    /// a8 b8 … a15 b15: the high halves interleaved.
    pub const INTERLEAVE_HIGH: [u32; 16] = [8, 24, 9, 25, 10, 26, 11, 27, 12, 28, 13, 29, 14, 30, 15, 31];
    /// The even lanes of a then of b (undoes the interleaving).
    pub const EVENS: [u32; 16] = [0, 2, 4, 6, 8, 10, 12, 14, 16, 18, 20, 22, 24, 26, 28, 30];
    /// The odd lanes of a then of b.
    pub const ODDS: [u32; 16] = [1, 3, 5, 7, 9, 11, 13, 15, 17, 19, 21, 23, 25, 27, 29, 31];
}
