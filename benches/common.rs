//! Inputs shared by the benchmarks.

use std::path::PathBuf;

/// The shared real recordings (see `tests/common`).
pub fn real_data() -> PathBuf {
    std::env::var_os("EVENTPOINT_REAL_DATA")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/data/real"))
}

/// The bytes of `file` after its `%` header lines.
pub fn raw_body(file: &str) -> Vec<u8> {
    let bytes = std::fs::read(real_data().join(file)).unwrap_or_else(|e| panic!("{file}: {e}"));
    let mut at = 0;
    while bytes.get(at) == Some(&b'%') {
        at += bytes[at..].iter().position(|&b| b == b'\n').expect("header line") + 1;
    }
    bytes[at..].to_vec()
}

/// A memory figure of this process from `/proc/self/status` (`VmHWM`: peak, `VmRSS`:
/// now), MiB.
pub fn status_mib(key: &str) -> f64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    status
        .lines()
        .find_map(|l| l.strip_prefix(key))
        .and_then(|v| v.trim_start_matches(':').trim().trim_end_matches("kB").trim().parse::<f64>().ok())
        .map_or(f64::NAN, |kb| kb / 1024.0)
}
