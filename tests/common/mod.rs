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

/// The results of `eventpoint::stage::chain::replay` over `events` with `model` (one
/// thread), frames every `period_us` of 10 ms windows with at least 50 events (and the
/// daemon's defaults of edge events and stretching for the file's sensor).
#[allow(dead_code)] // not every test binary uses it
pub fn replay_results(
    events: &std::path::Path,
    model: &std::path::Path,
    period_us: i64,
) -> Vec<eventpoint::stage::chain::FrameResult> {
    let model = eventpoint::infer::Model::load(
        model,
        eventpoint::infer::SessionOptions { intra_threads: 1, ..Default::default() },
    )
    .unwrap();
    let sensor = eventpoint::formats::EventReader::open(events, &Default::default()).unwrap().sensor().unwrap();
    let slicer = eventpoint::stage::slicer::SlicerSection {
        period_ms: period_us as f64 / 1e3,
        window_ms: 10.0,
        min_events: 50,
        ..Default::default()
    };
    let config = eventpoint::stage::chain::ReplayConfig { slicer: slicer.config(sensor), ..Default::default() };
    let mut frames = Vec::new();
    let stats = eventpoint::stage::chain::replay(events, &Default::default(), model, &config, |f, _| {
        frames.push(f);
        Ok(())
    })
    .unwrap();
    assert_eq!(stats.slicer.frames as usize, frames.len());
    frames
}

/// A ROS 2 `event_camera_msgs/EventPacket` in CDR (little-endian) with the events of
/// `range` as `mono` words (64 bits: offset ns, x, y, polarity), under `encoding`.
#[allow(dead_code)]
pub fn event_packet(
    sensor: eventpoint::SensorSize,
    seq: u64,
    encoding: &str,
    events: &eventpoint::EventBatch,
    range: std::ops::Range<usize>,
) -> Vec<u8> {
    let time_base_ns = events.t_us[range.start] as u64 * 1000;
    let mut b = vec![0u8, 1, 0, 0]; // CDR_LE header; alignment counts from after it
    let align = |b: &mut Vec<u8>, n: usize| {
        while !(b.len() - 4).is_multiple_of(n) {
            b.push(0);
        }
    };
    let string = |b: &mut Vec<u8>, s: &str| {
        b.extend_from_slice(&(s.len() as u32 + 1).to_le_bytes());
        b.extend_from_slice(s.as_bytes());
        b.push(0);
    };
    b.extend_from_slice(&0u32.to_le_bytes()); // stamp.sec
    b.extend_from_slice(&0u32.to_le_bytes()); // stamp.nanosec
    string(&mut b, "camera");
    align(&mut b, 4);
    b.extend_from_slice(&(sensor.height as u32).to_le_bytes());
    b.extend_from_slice(&(sensor.width as u32).to_le_bytes());
    align(&mut b, 8);
    b.extend_from_slice(&seq.to_le_bytes());
    b.extend_from_slice(&time_base_ns.to_le_bytes());
    string(&mut b, encoding);
    b.push(0); // is_bigendian
    align(&mut b, 4);
    b.extend_from_slice(&(range.len() as u32 * 8).to_le_bytes());
    for i in range {
        let offset_ns = events.t_us[i] as u64 * 1000 - time_base_ns;
        let word = offset_ns | (events.x[i] as u64) << 32 | (events.y[i] as u64) << 48 | (events.p[i] as u64) << 63;
        b.extend_from_slice(&word.to_le_bytes());
    }
    b
}

/// `eventpoint eval <protocol> <input> --baselines orb,sift --out <out>`, which must
/// succeed; the entry of each method in its `<protocol>.json`, by method name.
#[allow(dead_code)]
pub fn eval_with_orb_and_sift(
    protocol: &str,
    input: &std::path::Path,
    out: &std::path::Path,
) -> impl Fn(&str) -> serde_json::Value + use<> {
    let run = std::process::Command::new(env!("CARGO_BIN_EXE_eventpoint"))
        .args(["eval", protocol])
        .arg(input)
        .args(["--baselines", "orb,sift", "--out"])
        .arg(out)
        .output()
        .expect("eventpoint runs");
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let text = std::fs::read_to_string(out.join(format!("{protocol}.json"))).unwrap();
    let results: Vec<serde_json::Value> = serde_json::from_str(&text).unwrap();
    move |method| results.iter().find(|r| r["method"] == method).unwrap_or_else(|| panic!("{method}")).clone()
}
