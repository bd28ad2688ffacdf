//! Runtime choice of the vector width for float loops (post-processing, RANSAC scoring).
//!
//! [`multiversion!`] compiles one plain Rust function three times: for AVX-512, for
//! AVX2 and for the x86-64 baseline, and calls the widest the CPU has. Rust never fuses
//! or reorders float operations on its own, so the versions differ only in how many
//! lanes run at once and give bit-identical results.

/// Defines `$name` as a dispatcher over vector-width builds of `$imp` (a function with
/// the same signature, marked `#[inline(always)]` so each build gets its own copy).
macro_rules! multiversion {
    ($(#[$meta:meta])* $vis:vis fn $name:ident($($arg:ident: $ty:ty),* $(,)?) -> $ret:ty = $imp:ident;) => {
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
