//! Helpers shared by the integration tests.

use std::path::PathBuf;

/// The shared real recordings: `$EVENTPOINT_REAL_DATA`, else `../shared/data/real` next to
/// the checkout. Missing data fails the test: these files are the conformance reference.
#[allow(dead_code)] // not every test binary uses it
pub fn real_data() -> PathBuf {
    let dir = std::env::var_os("EVENTPOINT_REAL_DATA")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/data/real"));
    assert!(
        dir.join("README.md").is_file(),
        "real recordings not found at {} (set EVENTPOINT_REAL_DATA)",
        dir.display()
    );
    dir
}

/// Writes the hand-built probe model (its detector fires at isolated bright pixels) into
/// `dir` and returns its path.
#[allow(dead_code)] // not every test binary uses it
pub fn probe_model(dir: &std::path::Path) -> PathBuf {
    let path = dir.join("probe.onnx");
    std::fs::write(&path, eventpoint::infer::probe::corner_probe(16, 10_000)).unwrap();
    path
}
