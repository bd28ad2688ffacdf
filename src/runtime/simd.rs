//! Which vector instructions the hot loops use: the level in force, chosen at run time
//! from what the CPU has, or forced by `EVENTPOINT_SIMD` for debugging and measurement.
//!
//! Levels, narrowest first: [`Level::Scalar`] (the x86-64 baseline or any other CPU:
//! the reference every fast path is tested against), [`Level::Avx2`] (AVX2 + FMA +
//! BMI2: AMD since Zen, Intel since Haswell) and [`Level::Avx512`] (F, BW, VL; its
//! kernels use VNNI, AMX or BITALG where the CPU has those too). Every kernel gives the
//! scalar path's results at every level.
//!
//! `EVENTPOINT_SIMD` = `auto` (or unset: the widest the CPU has), `scalar`, `avx2` or
//! `avx512`. A level the CPU lacks, or an unknown word, is a [`SimdError`]: the command
//! line refuses to start with it ([`selection`]); library code that never asked runs at
//! the scalar level after one warning. [`with_level`] runs a closure at another level on
//! the calling thread, which is how tests compare each fast path with the scalar one.
//!
//! `multiversion!` compiles one plain Rust function three times: for AVX-512, for AVX2
//! and for the x86-64 baseline, and calls the build of the level in force. Rust never
//! fuses or reorders float operations on its own, so the builds differ only in how many
//! lanes run at once and give bit-identical results.

use std::cell::Cell;
use std::fmt;
use std::sync::OnceLock;

/// The environment variable that forces a level.
pub const ENV: &str = "EVENTPOINT_SIMD";

/// A set of vector instructions the kernels may use.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Level {
    /// No vector instructions beyond the target's baseline (SSE2 on x86-64, NEON on
    /// aarch64, as the compiler uses them on its own).
    Scalar,
    /// AVX2, FMA and BMI2.
    Avx2,
    /// AVX-512 F, BW and VL, besides AVX2.
    Avx512,
}

impl Level {
    /// Every level, narrowest first.
    pub const ALL: [Level; 3] = [Level::Scalar, Level::Avx2, Level::Avx512];

    /// The name `EVENTPOINT_SIMD` takes.
    pub fn name(self) -> &'static str {
        match self {
            Level::Scalar => "scalar",
            Level::Avx2 => "avx2",
            Level::Avx512 => "avx512",
        }
    }

    /// Whether this CPU can run the level.
    pub fn supported(self) -> bool {
        self <= detected()
    }

    /// The levels this CPU can run, narrowest first.
    pub fn all_supported() -> impl Iterator<Item = Level> {
        Self::ALL.into_iter().filter(|l| l.supported())
    }
}

impl fmt::Display for Level {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// A level that cannot be used.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum SimdError {
    /// `EVENTPOINT_SIMD` names no level.
    #[error("{ENV}={value}: unknown level (expected auto, scalar, avx2 or avx512)")]
    Unknown {
        /// What it said.
        value: String,
    },
    /// The level asked for needs instructions this CPU lacks.
    #[error("{origin}: this CPU cannot run {level} (it has {detected})")]
    Unsupported {
        /// What asked for it (`EVENTPOINT_SIMD=…` or the caller).
        origin: String,
        /// The level asked for.
        level: Level,
        /// The widest level the CPU has.
        detected: Level,
    },
}

/// The widest level this CPU has (checked once).
pub fn detected() -> Level {
    static DETECTED: OnceLock<Level> = OnceLock::new();
    *DETECTED.get_or_init(|| {
        #[cfg(target_arch = "x86_64")]
        {
            let avx2 = std::is_x86_feature_detected!("avx2")
                && std::is_x86_feature_detected!("fma")
                && std::is_x86_feature_detected!("bmi2");
            let avx512 = std::is_x86_feature_detected!("avx512f")
                && std::is_x86_feature_detected!("avx512bw")
                && std::is_x86_feature_detected!("avx512vl");
            match (avx2, avx512) {
                (true, true) => return Level::Avx512,
                (true, false) => return Level::Avx2,
                _ => {}
            }
        }
        Level::Scalar
    })
}

/// The level `value` (an `EVENTPOINT_SIMD` setting) asks for on this CPU.
pub fn parse(value: &str) -> Result<Level, SimdError> {
    let level = match value.trim().to_ascii_lowercase().as_str() {
        "" | "auto" | "native" => return Ok(detected()),
        "scalar" | "none" => Level::Scalar,
        "avx2" => Level::Avx2,
        "avx512" | "avx-512" => Level::Avx512,
        _ => return Err(SimdError::Unknown { value: value.to_string() }),
    };
    if !level.supported() {
        return Err(SimdError::Unsupported { origin: format!("{ENV}={value}"), level, detected: detected() });
    }
    Ok(level)
}

/// The level of the process: `EVENTPOINT_SIMD`'s, or the widest the CPU has (read once).
pub fn selection() -> Result<Level, SimdError> {
    static SELECTION: OnceLock<Result<Level, SimdError>> = OnceLock::new();
    SELECTION
        .get_or_init(|| match std::env::var(ENV) {
            Ok(value) => parse(&value),
            Err(_) => Ok(detected()),
        })
        .clone()
}

thread_local! {
    /// A level [`with_level`] put in force on this thread.
    static OVERRIDE: Cell<Option<Level>> = const { Cell::new(None) };
}

/// The level in force on this thread: [`with_level`]'s, else the process's
/// ([`selection`]; the scalar level, after one warning, where that is an error).
#[inline]
pub fn level() -> Level {
    if let Some(level) = OVERRIDE.with(Cell::get) {
        return level;
    }
    static PROCESS: OnceLock<Level> = OnceLock::new();
    *PROCESS.get_or_init(|| {
        selection().unwrap_or_else(|e| {
            tracing::warn!("{e}; using the scalar kernels");
            Level::Scalar
        })
    })
}

/// Runs `f` with `level` in force on this thread (threads `f` starts keep the
/// process's level). An error, and `f` not run, where the CPU cannot run `level`.
pub fn with_level<R>(level: Level, f: impl FnOnce() -> R) -> Result<R, SimdError> {
    if !level.supported() {
        return Err(SimdError::Unsupported { origin: "with_level".into(), level, detected: detected() });
    }
    struct Restore(Option<Level>);
    impl Drop for Restore {
        fn drop(&mut self) {
            OVERRIDE.with(|o| o.set(self.0));
        }
    }
    let _restore = Restore(OVERRIDE.with(|o| o.replace(Some(level))));
    Ok(f())
}

/// The CPU's model name (from `/proc/cpuinfo` on Linux; the architecture elsewhere), for
/// reports beside measurements.
pub fn cpu_name() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|info| {
            info.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split_once(':'))
                .map(|(_, name)| name.trim().to_string())
        })
        .unwrap_or_else(|| std::env::consts::ARCH.to_string())
}

/// The x86 extensions the kernels care about that this CPU has, for reports.
pub fn cpu_features() -> Vec<&'static str> {
    #[allow(unused_mut)]
    let mut found = Vec::new();
    #[cfg(target_arch = "x86_64")]
    {
        macro_rules! check {
            ($($f:tt),*) => { $( if std::is_x86_feature_detected!($f) { found.push($f); } )* };
        }
        check!("avx2", "fma", "bmi2", "avx512f", "avx512bw", "avx512vl", "avx512vnni", "avx512bitalg");
    }
    found
}

/// Defines `$name` as a dispatcher over vector-width builds of `$imp` (a function with
/// the same signature, marked `#[inline(always)]` so each build gets its own copy; a
/// path, so a generic one can be named with its parameters), calling the build of the
/// [`level`] in force.
macro_rules! multiversion {
    ($(#[$meta:meta])* $vis:vis fn $name:ident($($arg:ident: $ty:ty),* $(,)?) -> $ret:ty = $imp:path;) => {
        $(#[$meta])*
        $vis fn $name($($arg: $ty),*) -> $ret {
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx512f,avx512bw,avx512vl,avx2,fma,bmi2")]
                fn avx512($($arg: $ty),*) -> $ret {
                    $imp($($arg),*)
                }
                #[target_feature(enable = "avx2,fma,bmi2")]
                fn avx2($($arg: $ty),*) -> $ret {
                    $imp($($arg),*)
                }
                match $crate::runtime::simd::level() {
                    // SAFETY: a level in force is one the CPU has (`Level::supported`).
                    $crate::runtime::simd::Level::Avx512 => return unsafe { avx512($($arg),*) },
                    // SAFETY: as above.
                    $crate::runtime::simd::Level::Avx2 => return unsafe { avx2($($arg),*) },
                    $crate::runtime::simd::Level::Scalar => {}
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn levels_parse_and_unsupported_ones_are_errors() {
        assert_eq!(parse("scalar"), Ok(Level::Scalar));
        assert_eq!(parse("auto"), Ok(detected()));
        assert!(matches!(parse("sse9"), Err(SimdError::Unknown { .. })));
        for level in Level::ALL {
            match parse(level.name()) {
                Ok(l) => assert!(l == level && level.supported()),
                Err(SimdError::Unsupported { level: l, .. }) => assert!(l == level && !level.supported()),
                Err(e) => panic!("{e}"),
            }
        }
        assert!(Level::Scalar.supported());
    }

    #[test]
    fn with_level_applies_on_this_thread_and_is_restored() {
        let before = level();
        let inner = with_level(Level::Scalar, || {
            let seen_by_other_thread = std::thread::spawn(level).join().unwrap();
            (level(), seen_by_other_thread)
        })
        .unwrap();
        assert_eq!(inner, (Level::Scalar, before));
        assert_eq!(level(), before);
        if !Level::Avx512.supported() {
            assert!(with_level(Level::Avx512, || ()).is_err());
        }
    }
}
