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

/// The bytes of a Prophesee `.raw` recording after its `%` header lines.
#[allow(dead_code)] // not every test binary uses it
pub fn raw_body(path: &std::path::Path) -> Vec<u8> {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut at = 0;
    while bytes.get(at) == Some(&b'%') {
        at += bytes[at..].iter().position(|&b| b == b'\n').expect("header line") + 1;
    }
    bytes[at..].to_vec()
}

/// Writes the hand-built probe model (its detector fires at isolated bright pixels) into
/// `dir` and returns its path.
#[allow(dead_code)] // not every test binary uses it
pub fn probe_model(dir: &std::path::Path) -> PathBuf {
    let path = dir.join("probe.onnx");
    std::fs::write(&path, eventpoint::infer::probe::corner_probe(16, 10_000)).unwrap();
    path
}

/// The results of `eventpoint::pipeline::replay` over `events` with `model` (one
/// thread), frames every `period_us` of 10 ms windows with at least 50 events.
#[allow(dead_code)] // not every test binary uses it
pub fn replay_results(
    events: &std::path::Path,
    model: &std::path::Path,
    period_us: i64,
) -> Vec<eventpoint::pipeline::FrameResult> {
    let mut model = eventpoint::infer::Model::load(
        model,
        eventpoint::infer::SessionOptions { intra_threads: 1, ..Default::default() },
    )
    .unwrap();
    let config = eventpoint::pipeline::ReplayConfig {
        slicer: eventpoint::slicer::SlicerConfig { period_us, window_us: 10_000, min_events: 50 },
        ..Default::default()
    };
    let mut frames = Vec::new();
    let stats = eventpoint::pipeline::replay(events, &Default::default(), &mut model, &config, |f, _| {
        frames.push(f);
        Ok(())
    })
    .unwrap();
    assert_eq!(stats.slicer.frames as usize, frames.len());
    frames
}
