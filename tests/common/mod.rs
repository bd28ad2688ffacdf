//! Helpers shared by the integration tests.

use std::path::PathBuf;

/// The shared real recordings: `$EVENTPOINT_REAL_DATA`, else `../shared/data/real` next to
/// the checkout. Missing data fails the test: these files are the conformance reference.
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
