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
fn simulate_takes_jpeg_and_png_textures_alike() {
    let dir = tempfile::tempdir().unwrap();
    // A photo-like texture: smooth gradients with a few edges, saved both ways.
    let picture = image::RgbImage::from_fn(160, 120, |x, y| {
        let v = ((x * 3 + y * 2) % 256) as u8 ^ if (x / 20 + y / 20) % 2 == 0 { 0 } else { 0x80 };
        image::Rgb([v, v / 2, 255 - v])
    });
    let mut counts = Vec::new();
    for name in ["texture.jpg", "texture.png"] {
        let texture = dir.path().join(name);
        picture.save(&texture).unwrap();
        let out = dir.path().join(format!("{name}.raw"));
        let args = ["simulate", "--texture", texture.to_str().unwrap(), "--sensor", "96x64", "--duration-ms", "60"];
        ok(&[&args[..], &["--out", out.to_str().unwrap()]].concat());
        let info: serde_json::Value = serde_json::from_str(&ok(&["info", "--json", out.to_str().unwrap()])).unwrap();
        counts.push(info["count"].as_u64().unwrap());
    }
    assert!(counts.iter().all(|&n| n > 1000), "{counts:?}");
    // JPEG's losses move the events a little, not the scene.
    let ratio = counts[0] as f64 / counts[1] as f64;
    assert!((0.8..1.25).contains(&ratio), "{counts:?}");
}

#[test]
fn a_replay_of_pure_noise_warns_that_no_frame_came() {
    let dir = tempfile::tempdir().unwrap();
    let noise = dir.path().join("noise.raw");
    let args = ["simulate", "--speed-px-s", "0", "--noise-hz", "0.05", "--sensor", "320x240", "--duration-ms", "500"];
    ok(&[&args[..], &["--out", noise.to_str().unwrap()]].concat());
    let (success, stdout, stderr) = eventpoint(&["replay", noise.to_str().unwrap()]);
    assert!(success, "{stderr}");
    let warning = stderr.lines().find(|l| l.starts_with("warning:")).unwrap_or_else(|| panic!("{stderr}"));
    assert!(warning.contains("no frame") && warning.contains("too sparse") && warning.contains("noise"), "{warning}");
    assert!(stdout.is_empty(), "no frame: nothing on stdout ({stdout})");
    let summary: serde_json::Value = serde_json::from_str(stderr.lines().last().unwrap()).unwrap();
    assert_eq!(summary["slicer"]["frames"], 0, "the statistics still come: {summary}");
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
    ok(&[
        "encode",
        npy.to_str().unwrap(),
        "--sensor",
        "1280x720",
        "--t",
        "11.72",
        "--window-ms",
        "5",
        "--out",
        png.to_str().unwrap(),
    ]);
    let img = image::open(&png).unwrap();
    assert_eq!((img.width(), img.height()), (1280, 720));
    let trip = dir.path().join("t.png");
    ok(&["encode", src.to_str().unwrap(), "--t", "11.722", "--triplet-ms", "8,6,4", "--out", trip.to_str().unwrap()]);
    for tag in ["h", "m", "l"] {
        assert!(dir.path().join(format!("t_{tag}.png")).is_file());
    }
    let (success, _, stderr) =
        eventpoint(&["encode", src.to_str().unwrap(), "--triplet-ms", "4,6,8", "--out", "x.png"]);
    assert!(!success && stderr.contains("high > mid > low"), "{stderr}");
}

#[test]
fn demo_runs_end_to_end() {
    let dir = tempfile::tempdir().unwrap();
    let out = ok(&["demo", "--out", dir.path().to_str().unwrap(), "--duration-ms", "500"]);
    assert!(out.contains("EventPoint demo"), "{out}");
    let summary: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("summary.json")).unwrap()).unwrap();
    assert!(summary["events"].as_u64().unwrap() > 10_000);
    for f in summary["frames"].as_array().unwrap() {
        assert!(f["events"].as_u64().unwrap() > 0 && f["corners_visible"].as_u64().unwrap() > 0);
    }
    // The shipped model tracks the scene: frame-to-frame homographies close to the truth.
    let p = &summary["pipeline"];
    assert!(p["frames"].as_u64().unwrap() >= 8, "{p}");
    assert!(p["success_rate"].as_f64().unwrap() >= 0.75, "{p}");
    assert!(p["median_corner_error_px"].as_f64().unwrap() < 5.0, "{p}");
    let results: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("pipeline.json")).unwrap()).unwrap();
    assert_eq!(results.as_array().unwrap().len() as u64, p["frames"].as_u64().unwrap());
    assert!(dir.path().join("pipeline.mcap").is_file());
}

#[test]
fn shipped_scene_files_simulate_and_document_the_defaults() {
    let dir = tempfile::tempdir().unwrap();
    let configs = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("config/sim");
    let mut seen = 0;
    for entry in std::fs::read_dir(&configs).unwrap() {
        let path = entry.unwrap().path();
        let out = dir.path().join("s.raw");
        let text = ok(&[
            "simulate",
            "--config",
            path.to_str().unwrap(),
            "--duration-ms",
            "20",
            "--out",
            out.to_str().unwrap(),
        ]);
        assert!(text.contains("events over 0.020 s"), "{}: {text}", path.display());
        seen += 1;
    }
    assert!(seen >= 2);
    let defaults = eventpoint::sim::SceneConfig::from_toml_file(&configs.join("shapes_320x240.toml")).unwrap();
    assert_eq!(defaults, eventpoint::sim::SceneConfig::default(), "the commented defaults are the real ones");
}

/// Isolated dots in window 1 and the same dots moved by (16, 8) px in window 2, as CSV.
fn dots_file(dir: &Path) -> std::path::PathBuf {
    // Distinct cells, and distinct places within their cells so descriptors differ.
    let dots = [
        (38, 83),
        (77, 24),
        (55, 85),
        (68, 88),
        (85, 9),
        (124, 68),
        (99, 68),
        (77, 78),
        (68, 58),
        (89, 27),
        (57, 9),
        (107, 11),
    ];
    let mut csv = String::from("# sensor 160x120\nt_us,x,y,p\n");
    for (k, (x, y)) in dots.iter().enumerate() {
        csv += &format!("{},{x},{y},1\n", 1000 + k as i64 * 100);
    }
    for (k, (x, y)) in dots.iter().enumerate() {
        csv += &format!("{},{},{},1\n", 51_000 + k as i64 * 100, x + 16, y + 8);
    }
    let p = dir.join("dots.csv");
    std::fs::write(&p, csv).unwrap();
    p
}

#[test]
fn match_json_follows_the_contract_on_a_model_with_known_response() {
    let dir = tempfile::tempdir().unwrap();
    let model = common::probe_model(dir.path());
    let events = dots_file(dir.path());
    let png = dir.path().join("pair.png");
    let run = |t1: &str, t2: &str, model: &str, extra: &[&str]| {
        let mut args =
            vec!["match", events.to_str().unwrap(), "--t1", t1, "--t2", t2, "--window", "0.01", "--model", model];
        args.extend_from_slice(extra);
        eventpoint(&args)
    };
    let model = model.to_str().unwrap();
    let (success, out, stderr) = run("0", "0.05", model, &["--json", "--png", png.to_str().unwrap()]);
    assert!(success, "{stderr}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(v["keypoints1"].as_array().unwrap().len(), 12, "{v}");
    assert_eq!(v["keypoints2"].as_array().unwrap().len(), 12, "{v}");
    assert_eq!(v["matches"].as_array().unwrap().len(), 12, "{v}");
    for m in v["matches"].as_array().unwrap() {
        let m: Vec<f64> = m.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
        // The refinement's parabola may move an exact match by a hair.
        assert!((m[2] - m[0] - 16.0).abs() < 1e-3 && (m[3] - m[1] - 8.0).abs() < 1e-3, "{m:?}");
    }
    assert_eq!(v["inliers"], 12);
    let h: Vec<Vec<f64>> = serde_json::from_value(v["homography"].clone()).unwrap();
    assert!((h[0][2] - 16.0).abs() < 1e-3 && (h[1][2] - 8.0).abs() < 1e-3 && (h[0][0] - 1.0).abs() < 1e-5, "{h:?}");
    for key in ["read", "encode", "infer", "postprocess", "match", "homography", "total"] {
        assert!(v["timing_ms"][key].is_number(), "timing_ms.{key}");
    }
    let img = image::open(&png).unwrap();
    assert_eq!((img.width(), img.height()), (320, 120));
    // An empty window: an empty result that says why, not an error.
    let (success, out, _) = run("0.02", "0.05", model, &["--json"]);
    assert!(success);
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert!(v["homography"].is_null() && v["homography_reason"].as_str().unwrap().contains("too few matches"), "{v}");
    assert!(v["warnings"][0].as_str().unwrap().contains("no events"));
    // Times outside the file and a missing model are errors that say so.
    let (success, _, stderr) = run("5", "0.05", model, &[]);
    assert!(!success && stderr.contains("outside the file's events"), "{stderr}");
    let (success, _, stderr) = run("0", "0.05", "/nope.onnx", &[]);
    assert!(!success && stderr.contains("/nope.onnx"), "{stderr}");
    let (success, _, stderr) = eventpoint(&["info", "/nope.raw"]);
    assert!(!success && stderr.starts_with("error: /nope.raw: "), "{stderr}");
    assert_eq!(stderr.matches("(os error 2)").count(), 1, "the cause once: {stderr}");
    // Without `--model`: the shipped model, built into the binary.
    let (success, out, stderr) =
        eventpoint(&["match", events.to_str().unwrap(), "--t1", "0", "--t2", "0.05", "--window", "0.01", "--json"]);
    assert!(success, "{stderr}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert!(v["keypoints1"].is_array() && v["matches"].is_array() && v["timing_ms"]["infer"].is_number(), "{v}");
}

#[test]
fn eval_planar_tabulates_every_gap() {
    let dir = tempfile::tempdir().unwrap();
    let model = common::probe_model(dir.path());
    let out = dir.path().join("eval");
    let table = ok(&[
        "eval",
        "planar",
        "--model",
        model.to_str().unwrap(),
        "--baselines",
        "orb,sift",
        "--sequences",
        "1",
        "--texture",
        "shapes",
        "checkerboard",
        "--sensor",
        "160x120",
        "--out",
        out.to_str().unwrap(),
    ]);
    // One sequence on each of two textures: 3 pairs each per gap.
    for method in ["probe", "orb", "sift"] {
        assert!(
            table.contains(&format!("| {method} | 25 | 6 |")) && table.contains(&format!("| {method} | 100 | 6 |")),
            "{table}"
        );
    }
    let json: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("planar.json")).unwrap()).unwrap();
    assert_eq!(json.as_array().unwrap().len(), 3);
    let orb = json[1]["gaps"][0]["matches"].as_f64().unwrap();
    assert!(orb > 5.0, "ORB finds and matches corners of the shapes: {orb}");
    let gaps = json[0]["gaps"].as_array().unwrap();
    assert_eq!(gaps.len(), 3);
    for g in gaps {
        let s = g["success_rate"].as_f64().unwrap();
        assert!((0.0..=1.0).contains(&s));
        if let Some(p) = g["match_precision"].as_f64() {
            assert!((0.0..=1.0).contains(&p));
        }
    }
    // Every pair is listed, and the summaries are their means.
    let pairs = json[0]["pairs"].as_array().unwrap();
    assert_eq!(pairs.len(), 18, "2 textures x 3 first frames x 3 gaps");
    for (g, gap) in gaps.iter().enumerate() {
        let of_gap: Vec<_> = pairs.iter().filter(|p| p["gap_ms"] == gap["gap_ms"]).collect();
        assert_eq!(of_gap.len(), 6);
        let succeeded = of_gap.iter().filter(|p| p["success"].as_bool().unwrap()).count();
        assert_eq!(succeeded as f64 / 6.0, gap["success_rate"].as_f64().unwrap(), "gap {g}");
        for p in of_gap {
            let below = p["corner_error_px"].as_f64().is_some_and(|e| e < 5.0);
            assert_eq!(p["success"].as_bool().unwrap(), below, "{p}");
        }
    }
    assert_eq!(pairs[0]["texture"], serde_json::json!({"procedural": "shapes"}), "{}", pairs[0]);
    assert_eq!(pairs.iter().filter(|p| p["texture"]["procedural"] == "checkerboard").count(), 9);
    // Each texture's sequence its own seed, so its own motion.
    let seeds: std::collections::BTreeSet<_> = pairs.iter().map(|p| p["seed"].as_u64().unwrap()).collect();
    assert_eq!(seeds.into_iter().collect::<Vec<_>>(), vec![0, 1]);
    assert!(std::fs::read_to_string(out.join("planar.md")).unwrap().starts_with("| method |"));
    let svg = std::fs::read_to_string(out.join("planar.svg")).unwrap();
    for method in ["probe", "orb", "sift"] {
        assert_eq!(svg.matches(&format!("\n{method}\n")).count(), 2, "{method} in the legend of both panels");
    }
    assert!(svg.contains("gap between the frames, ms") && svg.contains("match precision at 3 px"), "axis and titles");
    let well_formed =
        svg.match_indices('<').all(|(i, _)| svg[i + 1..].starts_with(|c: char| c.is_ascii_alphabetic() || c == '/'));
    assert!(well_formed, "every `<` opens a tag: {svg}");
}

/// The paper's event-corner baselines run in the planar protocol on the events of the
/// same windows: each finds the moving shapes' corners, ORB describes them on the time
/// surface, and their homographies are scored beside the paper's reprojection error.
#[test]
fn eval_planar_runs_the_event_corner_baselines() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("eval");
    let detectors = ["evharris", "evfast", "arcstar", "luvharris"];
    let table = ok(&[
        "eval",
        "planar",
        "--no-model",
        "--baselines",
        &detectors.join(","),
        "--sequences",
        "1",
        "--sensor",
        "320x240",
        "--out",
        out.to_str().unwrap(),
    ]);
    let json: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("planar.json")).unwrap()).unwrap();
    let methods: Vec<&str> = json.as_array().unwrap().iter().map(|m| m["method"].as_str().unwrap()).collect();
    assert_eq!(methods, detectors);
    for m in json.as_array().unwrap() {
        let at_25_ms = &m["gaps"][0];
        assert_eq!(at_25_ms["gap_ms"], 25.0, "{m}");
        assert!(at_25_ms["matches"].as_f64().unwrap() >= 10.0, "{table}");
        assert!(at_25_ms["match_precision"].as_f64().unwrap() > 0.5, "{table}");
        assert!(at_25_ms["success_rate"].as_f64().unwrap() > 0.5, "{table}");
        assert!(at_25_ms["reprojection_error_px"].as_f64().is_some(), "{table}");
    }
}

#[test]
fn eval_planar_takes_the_refinement_settings() {
    let dir = tempfile::tempdir().unwrap();
    let run = |extra: &[&str]| -> serde_json::Value {
        let out = dir.path().join("eval");
        let mut args =
            vec!["eval", "planar", "--baselines", "orb", "--sequences", "1", "--sensor", "160x120", "--no-model"];
        args.extend_from_slice(&["--out", out.to_str().unwrap()]);
        args.extend_from_slice(extra);
        ok(&args);
        serde_json::from_slice(&std::fs::read(out.join("planar.json")).unwrap()).unwrap()
    };
    let precision = |v: &serde_json::Value| v[0]["gaps"][0]["match_precision"].as_f64().unwrap();
    let default = run(&[]);
    // Small patches searched ±1 px find less than the defaults, and no refinement less still.
    let small = run(&["--refine-patch-radius", "4", "--refine-search-radius", "1"]);
    let none = run(&["--no-refine"]);
    assert_ne!(default, small, "the settings reach the evaluation");
    assert!(precision(&default) > precision(&none), "{} vs {}", precision(&default), precision(&none));
    // Without --model (and without --no-model) the shipped model is evaluated first.
    let out = dir.path().join("eval-default");
    ok(&[
        "eval",
        "planar",
        "--baselines",
        "orb",
        "--sequences",
        "1",
        "--sensor",
        "160x120",
        "--out",
        out.to_str().unwrap(),
    ]);
    let json: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("planar.json")).unwrap()).unwrap();
    let methods: Vec<&str> = json.as_array().unwrap().iter().map(|m| m["method"].as_str().unwrap()).collect();
    assert_eq!(methods, ["eventpoint", "orb"]);
    let (success, _, stderr) = eventpoint(&["eval", "planar", "--no-model"]);
    assert!(!success && stderr.contains("--no-model needs --baselines"), "{stderr}");
    let (success, _, stderr) = eventpoint(&["eval", "planar", "--baselines", "orb", "--refine-search-radius", "7"]);
    assert!(!success && stderr.contains("--refine-search-radius") && stderr.contains("0..=6"), "{stderr}");
}

#[test]
fn eval_rpg_draws_every_real_slice() {
    let dir = tempfile::tempdir().unwrap();
    let data = common::real_data().join("rpg_ecd");
    let out = dir.path().join("rpg");
    let model = common::probe_model(dir.path());
    let table = ok(&[
        "eval",
        "rpg",
        "--model",
        model.to_str().unwrap(),
        "--baselines",
        "orb",
        "--data",
        data.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    for scene in ["boxes_rotation", "shapes_translation"] {
        assert!(table.contains(&format!("| orb | {scene} |")), "{table}");
        let img = image::open(out.join(format!("{scene}_orb.png"))).unwrap();
        assert_eq!((img.width(), img.height()), (480, 180));
        assert!(out.join(format!("{scene}_probe.png")).is_file());
    }
    let json: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("rpg.json")).unwrap()).unwrap();
    let orb = json.as_array().unwrap().iter().find(|m| m["method"] == "orb").unwrap();
    assert_eq!(orb["slices"].as_array().unwrap().len(), 6);
    assert!(orb["slices"].as_array().unwrap().iter().all(|s| s["matches"].as_u64().unwrap() > 10), "{orb}");
}

/// `EVENTPOINT_SIMD`: a misspelt level or one this CPU cannot run stops the command with
/// a message naming it; the scalar level runs everywhere and gives the same events.
#[test]
fn a_forced_simd_level_is_checked_before_the_command_runs() {
    let file = common::real_data().join("prophesee/gen3_blob_evt2.raw");
    let run = |level: &str| {
        let out = Command::new(env!("CARGO_BIN_EXE_eventpoint"))
            .env("EVENTPOINT_SIMD", level)
            .args(["info", "--json", file.to_str().unwrap()])
            .output()
            .unwrap();
        (
            out.status.code(),
            String::from_utf8_lossy(&out.stdout).to_string(),
            String::from_utf8_lossy(&out.stderr).to_string(),
        )
    };
    let (code, _, stderr) = run("sse9");
    assert_eq!(code, Some(2));
    assert!(stderr.contains("EVENTPOINT_SIMD=sse9: unknown level"), "{stderr}");
    let (code, scalar, stderr) = run("scalar");
    assert_eq!(code, Some(0), "{stderr}");
    assert_eq!(scalar, run("auto").1);
    for level in eventpoint::runtime::simd::Level::ALL.into_iter().filter(|l| !l.supported()) {
        let (code, _, stderr) = run(level.name());
        assert_eq!(code, Some(2));
        assert!(stderr.contains(&format!("this CPU cannot run {level}")), "{stderr}");
    }
}

/// The daemon's defaults for `eval track` and `eval tracks`, except that the source
/// waits for the model rather than dropping frames and is read as fast as it goes: a
/// debug build is slower than real time, and every frame must be scored here.
fn eval_config(dir: &std::path::Path) -> std::path::PathBuf {
    let config = dir.join("daemon.toml");
    std::fs::write(
        &config,
        "[source]\npath = \"replaced\"\nspeed = \"max\"\n[inference]\nmodel = \"models/eventpoint.onnx\"\noverload = \"block\"\n",
    )
    .unwrap();
    config
}

/// `eval tracks`: the feature-age table of the same runs, per sequence and over all.
#[test]
fn eval_tracks_tables_the_feature_age() {
    let dir = tempfile::tempdir().unwrap();
    let config = eval_config(dir.path());
    let out = dir.path().join("tracks");
    let (config, out_arg) = (config.to_str().unwrap(), out.to_str().unwrap());
    let flags = "--texture shapes --motion translation --speed 250 --sensor 240x180 --duration-ms 300";
    let mut run = vec!["eval", "tracks", "--config", config, "--out", out_arg];
    run.extend(flags.split(' '));
    let table = ok(&[run.as_slice(), &["--baselines", "klt"]].concat());
    assert!(table.contains("| shapes translation 250 px/s |") && table.contains("| **all** |"), "{table}");
    // The KLT baseline's table follows, from the same seeds: as many seeds, its own ages.
    let (ours, klt) = table.split_once("## KLT").unwrap_or_else(|| panic!("no KLT table: {table}"));
    let all = |t: &str| t.lines().find(|l| l.starts_with("| **all** | ")).map(String::from).unwrap();
    let seeds = |row: String| row.split('|').nth(2).unwrap().trim().to_string();
    assert_eq!(seeds(all(ours)), seeds(all(klt)), "{table}");
    let json: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("tracks.json")).unwrap()).unwrap();
    assert_eq!(json.as_array().unwrap().len(), 1, "{json}");
    assert!(json[0][4]["at"][0]["seeds"].as_u64().unwrap() > 0, "{json}");
    let chart = std::fs::read_to_string(out.join("tracks.svg")).unwrap();
    assert!(chart.starts_with("<svg") && chart.contains("KLT") && chart.contains("median error"), "{chart:.200}");
    assert!(!table.contains("given points"), "no given points asked for: {table}");
    let (refused, _, stderr) = eventpoint(&["eval", "track", "--baselines", "klt", "--config", config]);
    assert!(!refused && stderr.contains("baseline of `eval tracks`"), "{stderr}");
    // With a grid of given points: they are scored too, and followed ones are in view.
    run.extend(["--given-grid-px", "40"]);
    let table = ok(&run);
    let row = table
        .lines()
        .find(|l| l.starts_with("| **all** | ") && l.ends_with("%) |"))
        .unwrap_or_else(|| panic!("{table}"));
    let cells: Vec<&str> = row.split('|').map(str::trim).collect();
    let in_view: usize = cells[2].parse().unwrap();
    let followed: usize = cells[3].split(' ').next().unwrap().parse().unwrap();
    assert!(in_view > 0 && followed <= in_view && followed > 0, "{row}");
}

/// `eval track` runs the daemon on each sequence and scores what it publishes: the
/// shipped model tracks slow translation and rotation of the shapes scene, every pair
/// is in the summaries, and bad input names the file.
#[test]
fn eval_track_scores_every_published_homography() {
    let dir = tempfile::tempdir().unwrap();
    let config = eval_config(dir.path());
    let out = dir.path().join("track");
    let args = |extra: &[&str]| {
        let mut a = vec!["eval", "track", "--config", config.to_str().unwrap(), "--out", out.to_str().unwrap()];
        a.extend_from_slice(extra);
        a.into_iter().map(String::from).collect::<Vec<_>>()
    };
    let run = args(&[
        "--texture",
        "shapes",
        "--motion",
        "translation,rotation",
        "--speed",
        "250",
        "--sensor",
        "240x180",
        "--duration-ms",
        "400",
        "--baselines",
        "orb,ecc",
        "--match",
    ]);
    let table = ok(&run.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(table.contains("| eventpoint | previous frame | 50 ms |"), "{table}");
    assert!(table.contains("| match | previous frame | 50 ms |"), "{table}");
    let json: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("track.json")).unwrap()).unwrap();
    let sequences = json["sequences"].as_array().unwrap();
    assert_eq!(sequences.len(), 2);
    let pairs = json["pairs"].as_array().unwrap();
    for (k, s) in sequences.iter().enumerate() {
        assert_eq!(s["frames_due"], 8, "{s}");
        assert_eq!(s["daemon"]["dropped_overload"], 0, "the source waits: {s}");
        let frames = s["daemon"]["frames"].as_u64().unwrap();
        assert!(frames >= 7, "{s}");
        let to_previous = pairs
            .iter()
            .filter(|p| p["method"] == "eventpoint" && p["sequence"] == k && p["reference"] == "previous")
            .count();
        assert_eq!(to_previous as u64, frames - 1, "every frame after the first is scored");
    }
    // Each sequence's feature age at 5 and 3 px: the stricter threshold never ages more,
    // and slow shapes keep some tracks.
    for s in sequences {
        let age = |i: usize, key: &str| s["feature_age"]["at"][i][key].as_f64().unwrap();
        assert_eq!((age(0, "threshold_px"), age(1, "threshold_px")), (5.0, 3.0), "{s}");
        assert!(s["feature_age"]["at"][0]["seeds"].as_u64().unwrap() > 50, "{s}");
        assert!(age(1, "expected_feature_age") <= age(0, "expected_feature_age"), "{s}");
        assert!(age(0, "expected_feature_age") <= age(0, "feature_age") && age(0, "feature_age") <= 1.0, "{s}");
        assert!(age(0, "expected_feature_age") > 0.05, "{s}");
    }
    // The baselines see the same windows: one pair per published frame after the first.
    let daemon_pairs = pairs.iter().filter(|p| p["method"] == "eventpoint" && p["reference"] == "previous").count();
    for method in ["orb", "ecc", "match"] {
        let of: Vec<_> = pairs.iter().filter(|p| p["method"] == method).collect();
        assert_eq!(of.len(), daemon_pairs, "{method}");
        assert!(of.iter().all(|p| p["reference"] == "previous"));
        let succeeded = of.iter().filter(|p| p["success"].as_bool().unwrap()).count();
        assert!(succeeded * 2 > of.len(), "{method} aligns most slow shapes pairs: {succeeded} of {}", of.len());
    }
    assert!(pairs.iter().filter(|p| p["method"] == "ecc").all(|p| p["matches"] == 0 && p["match_precision"].is_null()));
    // Slow motion of the shapes: the daemon's defaults track it (the demo's scene).
    let motions: Vec<_> = json["by_motion"].as_array().unwrap().iter().filter(|m| m[0] == "eventpoint").collect();
    assert_eq!(motions.len(), 2);
    for m in motions {
        assert_eq!(m[0], "eventpoint");
        assert!(m[1]["success_rate"].as_f64().unwrap() >= 0.9, "{m}");
        assert!(m[1]["match_precision"].as_f64().unwrap() >= 0.8, "{m}");
    }
    // The per-gap summaries cover every pair once.
    let by_gap: u64 = json["by_gap"].as_array().unwrap().iter().map(|g| g[2]["pairs"].as_u64().unwrap()).sum();
    assert_eq!(by_gap as usize, pairs.len());
    for p in pairs {
        let below = p["corner_error_px"].as_f64().is_some_and(|e| e < 5.0);
        assert_eq!(p["success"].as_bool().unwrap(), below, "{p}");
    }
    let svg = std::fs::read_to_string(out.join("track.svg")).unwrap();
    assert!(svg.starts_with("<svg") && svg.contains("ecc") && svg.contains("peak speed"), "{svg}");
    assert!(!out.join("sequence.raw").exists(), "the scratch sequence is removed");

    // 100 ms between frames: the slicer cuts each period into two steps the tracker
    // follows, and the published pairs, 100 ms apart, still hold. Polygons fill the view:
    // the few separate shapes a 240×180 sensor sees leave its corners, where homographies
    // are scored, to extrapolation (3–10 px off where the view turns back).
    let run = args(&[
        "--texture",
        "polygons",
        "--motion",
        "translation",
        "--speed",
        "250",
        "--sensor",
        "240x180",
        "--duration-ms",
        "600",
        "--period-ms",
        "100",
        "--match",
    ]);
    let table = ok(&run.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(table.contains("| eventpoint | previous frame | 100 ms |"), "{table}");
    let json: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("track.json")).unwrap()).unwrap();
    let s = &json["sequences"][0];
    assert_eq!(s["frames_due"], 6, "{s}");
    let frames = s["daemon"]["frames"].as_u64().unwrap();
    assert!(frames >= 5 && s["daemon"]["tracker"]["steps"].as_u64().unwrap() >= frames - 1, "{s}");
    assert_eq!(s["daemon"]["dropped_steps"], 0, "{s}");
    for method in ["eventpoint", "match"] {
        let of: Vec<_> = json["pairs"].as_array().unwrap().iter().filter(|p| p["method"] == method).collect();
        let succeeded = of.iter().filter(|p| p["success"].as_bool().unwrap()).count();
        assert!(!of.is_empty() && succeeded * 10 >= of.len() * 9, "{method}: {succeeded} of {}", of.len());
    }

    // Bad input: a missing texture file, a configuration whose model is missing.
    let (success, _, stderr) =
        eventpoint(&args(&["--texture", "no/such.png"]).iter().map(String::as_str).collect::<Vec<_>>());
    assert!(!success && stderr.contains("no/such.png"), "{stderr}");
    let (success, _, stderr) =
        eventpoint(&args(&["--model", "no/such.onnx"]).iter().map(String::as_str).collect::<Vec<_>>());
    assert!(!success && stderr.contains("no/such.onnx") && stderr.contains("daemon.toml"), "{stderr}");
}

/// `chart loss` draws a training run's loss log with axes, a legend and its stages; a
/// malformed line is an error naming the file and line.
#[test]
fn eval_denoise_matches_dv_processing_background_filter() {
    // Ours and dv-processing's background-activity filter on the same labelled streams:
    // the same test, so the same events kept (up to ties in the rare equal timestamps).
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("denoise");
    let args = [
        "eval",
        "denoise",
        "--motion",
        "translation",
        "--sensor",
        "160x120",
        "--duration-ms",
        "1000",
        "--noise-hz",
        "5",
        "--hot-pixels",
        "10",
        "--out",
        out.to_str().unwrap(),
    ];
    let table = ok(&args);
    assert!(table.contains("dv-processing background 2000 µs"), "{table}");
    let rows: Vec<serde_json::Value> =
        serde_json::from_str(&std::fs::read_to_string(out.join("denoise.json")).unwrap()).unwrap();
    let row =
        |method: &str| rows.iter().find(|r| r["method"] == method).unwrap_or_else(|| panic!("{method}: {rows:?}"));
    let (ours, theirs) = (row("background 2000 µs"), row("dv-processing background 2000 µs"));
    for key in ["noise_removed", "signal_kept"] {
        let (a, b) = (ours[key].as_f64().unwrap(), theirs[key].as_f64().unwrap());
        assert!((a - b).abs() < 0.005, "{key}: ours {a}, dv-processing {b}");
    }
    assert!(ours["noise_removed"].as_f64().unwrap() > 0.5, "{ours}");
    // Hot pixels are the hot-pixel filter's: all but what passes while they are learnt
    // (~150 ms of the 1 s) go, and nearly no signal.
    let hot = row("hot pixels (default)");
    assert!(hot["hot_pixel_removed"].as_f64().unwrap() > 0.8, "{hot}");
    assert!(hot["signal_kept"].as_f64().unwrap() > 0.99, "{hot}");
}

#[test]
fn chart_loss_draws_the_shipped_models_loss_log() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("loss.svg");
    ok(&["chart", "loss", "models/eventpoint.loss.csv", "--out", out.to_str().unwrap()]);
    let svg = std::fs::read_to_string(&out).unwrap();
    for text in ["training step", "loss (log scale)", "validation", "\nstem\n", "\noutputs-fine\n"] {
        assert!(svg.contains(text), "{text:?} missing");
    }
    let bad = dir.path().join("bad.csv");
    std::fs::write(&bad, "step,stage,split,loss\n1,a,train,0.5\n2,a,train,lots\n").unwrap();
    let (success, _, stderr) = eventpoint(&["chart", "loss", bad.to_str().unwrap()]);
    assert!(!success && stderr.contains("bad.csv:3") && stderr.contains("lots"), "{stderr}");
}

/// `eventpoint track --points` follows each given point through the frames of a
/// simulated scene: a row a frame while followed (on the sensor, in order of time), at
/// most one `lost` row and nothing after it; a points file that is not `x,y` is an error
/// naming its line.
#[test]
fn track_follows_given_points_frame_by_frame() {
    let dir = tempfile::tempdir().unwrap();
    let scene = dir.path().join("scene.raw");
    ok(&["simulate", "--out", scene.to_str().unwrap(), "--sensor", "240x180", "--duration-ms", "400"]);
    let points = dir.path().join("points.csv");
    std::fs::write(&points, "x,y\n120,90\n60.5,45\n180,135\n").unwrap();
    let out = dir.path().join("tracks.csv");
    let (success, _, stderr) = eventpoint(&[
        "track",
        scene.to_str().unwrap(),
        "--points",
        points.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(success, "{stderr}");
    assert!(stderr.contains("points followed to the end"), "{stderr}");
    let text = std::fs::read_to_string(&out).unwrap();
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("point,t_us,x,y,state"));
    let mut rows: Vec<Vec<(i64, String)>> = vec![Vec::new(); 3];
    for line in lines {
        let f: Vec<&str> = line.split(',').collect();
        let (point, t_us, state) = (f[0].parse::<usize>().unwrap(), f[1].parse::<i64>().unwrap(), f[4]);
        assert!(["given", "detected", "refined", "carried", "lost"].contains(&state), "{line}");
        if state != "lost" {
            let (x, y) = (f[2].parse::<f32>().unwrap(), f[3].parse::<f32>().unwrap());
            assert!((-0.5..239.5).contains(&x) && (-0.5..179.5).contains(&y), "on the sensor: {line}");
        }
        rows[point].push((t_us, state.to_string()));
    }
    for (i, r) in rows.iter().enumerate() {
        assert!(r.len() >= 5, "point {i} followed through the frames: {r:?}");
        assert!(r.windows(2).all(|w| w[0].0 < w[1].0 && w[0].1 != "lost"), "point {i}: in order, nothing after lost");
    }
    // The first point, at the centre, starts where it was given.
    let first = text.lines().nth(1).unwrap();
    assert!(first.starts_with("0,") && first.ends_with(",120.000,90.000,given"), "{first}");
    std::fs::write(&points, "1,2\n3;4\n").unwrap();
    let (success, _, stderr) = eventpoint(&["track", scene.to_str().unwrap(), "--points", points.to_str().unwrap()]);
    assert!(!success && stderr.contains("points.csv:2"), "{stderr}");
}
