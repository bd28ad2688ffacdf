//! The `eventpoint` command line, run as users run it.

mod common;

use std::path::Path;
use std::process::Command;

fn eventpoint(args: &[&str]) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_eventpoint")).args(args).output().unwrap();
    (out.status.success(), String::from_utf8_lossy(&out.stdout).into(), String::from_utf8_lossy(&out.stderr).into())
}

fn ok(args: &[&str]) -> String {
    let (success, stdout, stderr) = eventpoint(args);
    assert!(success, "eventpoint {args:?} failed: {stderr}");
    stdout
}

#[test]
fn info_json_reports_the_reference_figures() {
    let file = common::real_data().join("prophesee/gen3_blob_evt2.raw");
    let v: serde_json::Value = serde_json::from_str(&ok(&["info", "--json", file.to_str().unwrap()])).unwrap();
    assert_eq!(v["format"], "evt2");
    assert_eq!(v["count"], 539_481);
    assert_eq!(v["on_count"], 367_855);
    assert_eq!(v["t_first_us"], 1_317_888);
    assert_eq!(v["sensor"]["width"], 640);
    assert_eq!(v["monotonic"], true);
    let text = ok(&["info", file.to_str().unwrap()]);
    assert!(text.contains("events     539481") && text.contains("x range    60..599"), "{text}");
}

#[test]
fn info_on_a_bad_file_fails_with_the_file_and_offset() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("cut.dat");
    std::fs::write(&p, b"% Version 2\n\x00\x08\x01\x02\x03").unwrap();
    let (success, _, stderr) = eventpoint(&["info", p.to_str().unwrap()]);
    assert!(!success);
    assert!(stderr.contains("cut.dat: truncated at byte 14"), "{stderr}");
}

#[test]
fn simulate_is_deterministic_and_writes_ground_truth() {
    let dir = tempfile::tempdir().unwrap();
    let run = |name: &str, seed: &str| {
        let out = dir.path().join(name);
        ok(&["simulate", "--out", out.to_str().unwrap(), "--sensor", "96x64", "--duration-ms", "60", "--seed", seed]);
        out
    };
    let (a, b, c) = (run("a.raw", "3"), run("b.raw", "3"), run("c.raw", "4"));
    let bytes = |p: &Path| std::fs::read(p).unwrap();
    assert_eq!(bytes(&a), bytes(&b), "same seed, same file");
    assert_ne!(bytes(&a), bytes(&c), "other seed, other file");
    let gt: serde_json::Value = serde_json::from_slice(&bytes(&dir.path().join("a.raw.gt.json"))).unwrap();
    assert_eq!(gt["samples"].as_array().unwrap().len(), 61, "one sample a millisecond, both ends included");
    assert!(!gt["corners_texture"].as_array().unwrap().is_empty(), "shapes have corners");
    let info: serde_json::Value = serde_json::from_str(&ok(&["info", "--json", a.to_str().unwrap()])).unwrap();
    assert_eq!(info["format"], "evt3");
    assert!(info["count"].as_u64().unwrap() > 1000);
    assert!(info["t_last_us"].as_i64().unwrap() < 60_000);
}

#[test]
fn convert_then_encode_gives_pictures_of_the_sensor_size() {
    let dir = tempfile::tempdir().unwrap();
    let src = common::real_data().join("prophesee/gen41_street_evt3.raw");
    let npy = dir.path().join("street.npy");
    let text = ok(&["convert", src.to_str().unwrap(), npy.to_str().unwrap()]);
    assert!(text.contains("219596 events"), "{text}");
    let png = dir.path().join("f.png");
    // The .npy has no sensor size; give it.
    ok(&["encode", npy.to_str().unwrap(), "--sensor", "1280x720", "--t", "11.72", "--window-ms", "5", "--out", png.to_str().unwrap()]);
    let img = image::open(&png).unwrap();
    assert_eq!((img.width(), img.height()), (1280, 720));
    let trip = dir.path().join("t.png");
    ok(&["encode", src.to_str().unwrap(), "--t", "11.722", "--triplet-ms", "8,6,4", "--out", trip.to_str().unwrap()]);
    for tag in ["h", "m", "l"] {
        assert!(dir.path().join(format!("t_{tag}.png")).is_file());
    }
    let (success, _, stderr) = eventpoint(&["encode", src.to_str().unwrap(), "--triplet-ms", "4,6,8", "--out", "x.png"]);
    assert!(!success && stderr.contains("high > mid > low"), "{stderr}");
}

#[test]
fn demo_runs_end_to_end() {
    let dir = tempfile::tempdir().unwrap();
    let out = ok(&["demo", "--out", dir.path().to_str().unwrap(), "--duration-ms", "200"]);
    assert!(out.contains("EventPoint demo"), "{out}");
    let summary: serde_json::Value = serde_json::from_slice(&std::fs::read(dir.path().join("summary.json")).unwrap()).unwrap();
    assert!(summary["events"].as_u64().unwrap() > 10_000);
    for f in summary["frames"].as_array().unwrap() {
        assert!(f["events"].as_u64().unwrap() > 0 && f["corners_visible"].as_u64().unwrap() > 0);
    }
}

#[test]
fn shipped_scene_files_simulate_and_document_the_defaults() {
    let dir = tempfile::tempdir().unwrap();
    let configs = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("config/sim");
    let mut seen = 0;
    for entry in std::fs::read_dir(&configs).unwrap() {
        let path = entry.unwrap().path();
        let out = dir.path().join("s.raw");
        let text = ok(&["simulate", "--config", path.to_str().unwrap(), "--duration-ms", "20", "--out", out.to_str().unwrap()]);
        assert!(text.contains("events over 0.020 s"), "{}: {text}", path.display());
        seen += 1;
    }
    assert!(seen >= 2);
    let defaults = eventpoint::sim::SceneConfig::from_toml_file(&configs.join("shapes_320x240.toml")).unwrap();
    assert_eq!(defaults, eventpoint::sim::SceneConfig::default(), "the commented defaults are the real ones");
}
