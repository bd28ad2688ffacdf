//! The Foxglove live view: the daemon's WebSocket server as the Foxglove app sees it,
//! through an independent client (PyPI websockets and protobuf, tests/peers).

mod common;

use std::path::Path;

use eventpoint::daemon::{self, DaemonConfig, Overload};

#[test]
fn the_foxglove_app_receives_frames_overlays_and_features() {
    let dir = tempfile::tempdir().unwrap();
    let sensor = eventpoint::SensorSize::new(160, 120);
    let scene = eventpoint::sim::SceneConfig::procedural(sensor, eventpoint::sim::Procedural::Shapes, 4);
    let (events, _) = eventpoint::sim::Scene::new(scene).unwrap().simulate(4_000_000);
    let source = dir.path().join("cam.raw");
    eventpoint::formats::write_file(&source, eventpoint::formats::Format::Evt3, Some(sensor), &events).unwrap();
    let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let client = std::process::Command::new("python3")
        .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/peers/foxglove_client.py"))
        .args(["--url", &format!("ws://127.0.0.1:{port}"), "--camera", "fox", "--frames", "5"])
        .stdout(std::process::Stdio::piped())
        .spawn()
        .expect("python3 (scripts/setup installs websockets and protobuf)");
    let mut c = DaemonConfig::default();
    c.camera.name = "fox".into();
    c.source.path = source;
    c.inference.model = Some(common::probe_model(dir.path()));
    c.inference.threads = 1;
    c.inference.overload = Overload::Block;
    c.slicer.min_events = 50;
    c.foxglove.listen = Some(format!("127.0.0.1:{port}"));
    let mut results = std::collections::BTreeMap::new();
    let stats = daemon::run(&c, &daemon::Shutdown::new(), |r| {
        results.insert(r.window.t1_us * 1000, r.clone());
    })
    .unwrap();
    let out = client.wait_with_output().unwrap();
    assert!(out.status.success());
    let seen: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(seen["schemas"]["frame"], serde_json::json!(["protobuf", "foxglove.RawImage"]));
    assert_eq!(seen["schemas"]["annotations"], serde_json::json!(["protobuf", "foxglove.ImageAnnotations"]));
    assert_eq!(seen["schemas"]["features"], serde_json::json!(["json", "eventpoint.Features"]));
    let frames = seen["frames"].as_array().unwrap();
    assert_eq!(frames.len(), 5, "{seen}");
    for f in frames {
        let r = &results[&f["log_time"].as_i64().unwrap()];
        assert_eq!(f["image"], serde_json::json!([160, 120, "rgb8", 160 * 120 * 3]));
        let keypoints = f["keypoints"].as_array().unwrap();
        assert_eq!(keypoints.len(), r.keypoints.len());
        // The overlay draws each keypoint at its pixel's centre: +0.5 in Foxglove.
        for ((p, k), kp) in f["points"].as_array().unwrap().iter().zip(keypoints).zip(&r.keypoints) {
            assert_eq!(p[0].as_f64().unwrap(), kp.x as f64 + 0.5);
            assert_eq!(p[1].as_f64().unwrap(), kp.y as f64 + 0.5);
            assert_eq!(k[0].as_f64().unwrap() as f32, kp.x);
        }
    }
    assert!(stats.frames >= 20);
}
