//! The processing chain over a recording: deterministic run after run, and frame by
//! frame the same features as `eventpoint match` gives offline for the same windows.

mod common;

use std::path::Path;
use std::process::Command;

use eventpoint::SensorSize;
use eventpoint::encode::Window;
use eventpoint::sim::{Procedural, Scene, SceneConfig};

fn recording(dir: &Path) -> std::path::PathBuf {
    let scene = Scene::new(SceneConfig::procedural(SensorSize::new(160, 120), Procedural::Shapes, 21)).unwrap();
    let (events, _) = scene.simulate(300_000);
    let path = dir.join("scene.raw");
    eventpoint::formats::write_file(&path, eventpoint::formats::Format::Evt3, Some(SensorSize::new(160, 120)), &events)
        .unwrap();
    path
}

#[test]
fn replay_is_deterministic_and_equals_match_offline() {
    let dir = tempfile::tempdir().unwrap();
    let path = recording(dir.path());
    let model_path = common::probe_model(dir.path());
    let a = common::replay_results(&path, &model_path, 40_000);
    let b = common::replay_results(&path, &model_path, 40_000);
    assert!(a.len() >= 6, "{} frames", a.len());
    assert_eq!(a, b, "the same file and config give identical outputs");
    assert!(a.iter().all(|f| !f.keypoints.is_empty() && f.track_ids.len() == f.keypoints.len() && f.events >= 50));
    // Frame k and frame k+1 through `eventpoint match`: the same keypoints.
    let Window { t0_us: t1, .. } = a[2].window;
    let Window { t0_us: t2, .. } = a[3].window;
    let out = Command::new(env!("CARGO_BIN_EXE_eventpoint"))
        .args(["match", path.to_str().unwrap(), "--model", model_path.to_str().unwrap(), "--json", "--window", "0.01"])
        .args(["--t1", &format!("{}", t1 as f64 * 1e-6), "--t2", &format!("{}", t2 as f64 * 1e-6)])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    for (frame, key) in [(&a[2], "keypoints1"), (&a[3], "keypoints2")] {
        let offline: Vec<(f32, f32)> = v[key]
            .as_array()
            .unwrap()
            .iter()
            .map(|k| (k[0].as_f64().unwrap() as f32, k[1].as_f64().unwrap() as f32))
            .collect();
        let online: Vec<(f32, f32)> = frame.keypoints.iter().map(|k| (k.x, k.y)).collect();
        assert_eq!(online, offline, "{key}");
    }
}

/// Tracks in every result, as the shipped model makes them: each track, on a keypoint or
/// carried where no keypoint showed it, says the frame it began in, and its age grows by
/// one a frame; a track is in every frame from its first to its last, an ended one never
/// comes back, and no id is given twice.
#[test]
fn tracks_carry_their_first_frame_and_age_and_no_id_comes_back() {
    use std::collections::HashMap;
    let dir = tempfile::tempdir().unwrap();
    let path = recording(dir.path());
    let model = Path::new(env!("CARGO_MANIFEST_DIR")).join("models/eventpoint.onnx");
    let frames = common::replay_results(&path, &model, 40_000);
    assert!(frames.len() >= 6, "{} frames", frames.len());
    // Per track: its first frame, and the last frame that showed it.
    let (mut born, mut last_seen) = (HashMap::new(), HashMap::<u64, u64>::new());
    let (mut continued, mut taken_up_again) = (0, 0);
    let mut carried_before = std::collections::HashSet::new();
    for f in &frames {
        assert_eq!(f.track_born.len(), f.track_ids.len());
        let messages = eventpoint::sink::messages::FrameMessages::of("cam0", f);
        let features = &messages.features;
        // Each keypoint's track is a live track that this keypoint shows, with its first frame.
        for (j, k) in features.keypoints.iter().enumerate() {
            let t = features.tracks.iter().find(|t| t.track_id == k.track_id).expect("a keypoint's track is live");
            assert_eq!((t.keypoint, t.born_seq, t.age_frames), (j as i32, k.born_seq, k.age_frames));
        }
        let mut here = std::collections::HashSet::new();
        for t in &features.tracks {
            let (id, born_seq, born_t_us, age_frames) = (t.track_id, t.born_seq, t.born_t_us, t.age_frames);
            assert!(here.insert(id), "frame {}: track {id} twice", f.seq);
            match born.get(&id) {
                Some(&(seq, t_us)) => {
                    assert_eq!((born_seq, born_t_us), (seq, t_us), "track {id} keeps its first frame");
                    assert_eq!(
                        age_frames,
                        f.seq - seq,
                        "frame {}: track {id}'s age counts frames since its first",
                        f.seq
                    );
                    let gap = f.seq - last_seen[&id];
                    assert_eq!(gap, 1, "frame {}: track {id} came back after {gap} frames", f.seq);
                    continued += 1;
                }
                None => {
                    assert_eq!((born_seq, born_t_us, age_frames), (f.seq, f.window.t1_us, 0), "a new track");
                    born.insert(id, (f.seq, f.window.t1_us));
                }
            }
            last_seen.insert(id, f.seq);
        }
        taken_up_again += features.keypoints.iter().filter(|k| carried_before.contains(&k.track_id)).count();
        carried_before = features.tracks.iter().filter(|t| t.keypoint < 0).map(|t| t.track_id).collect();
    }
    assert!(continued > 100, "tracks continue: {continued}");
    assert!(taken_up_again > 0, "a keypoint shows a track again after frames without one");
}

#[test]
fn replay_records_an_mcap_that_reads_back_with_every_message() {
    let dir = tempfile::tempdir().unwrap();
    let path = recording(dir.path());
    let model_path = common::probe_model(dir.path());
    let mcap_path = dir.path().join("out.mcap");
    let out = Command::new(env!("CARGO_BIN_EXE_eventpoint"))
        .args(["replay", path.to_str().unwrap(), "--model", model_path.to_str().unwrap(), "--json"])
        .args(["--record", mcap_path.to_str().unwrap(), "--period-ms", "40", "--min-events", "50", "--camera", "left"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let frames = String::from_utf8_lossy(&out.stdout).lines().count();
    assert!(frames >= 6);
    let file = std::fs::File::open(&mcap_path).unwrap();
    let mut per_topic = std::collections::BTreeMap::<String, (usize, String)>::new();
    for m in mcap::io::MessageReader::new(std::io::BufReader::new(file)) {
        let m = m.unwrap();
        let schema = m.channel.schema.as_ref().unwrap().name.clone();
        let entry = per_topic.entry(m.channel.topic.clone()).or_insert((0, schema));
        entry.0 += 1;
        if entry.1 == "eventpoint.Features" {
            let f: eventpoint::sink::messages::FeaturesMessage = serde_json::from_slice(&m.data).unwrap();
            assert_eq!(
                (f.header.version, f.header.camera.as_str()),
                (eventpoint::sink::messages::MESSAGES_VERSION, "left")
            );
            assert_eq!(m.log_time, f.t_us as u64 * 1000, "logged at the frame's sensor time");
        }
        // Foxglove's well-known schemas in protobuf, ours in JSON with JSON Schemas.
        let schema = m.channel.schema.as_ref().unwrap();
        let encodings = (m.channel.message_encoding.as_str(), schema.encoding.as_str());
        if entry.1.starts_with("foxglove.") {
            assert_eq!(encodings, ("protobuf", "protobuf"), "{}", entry.1);
        } else {
            assert_eq!(encodings, ("json", "jsonschema"), "{}", entry.1);
            serde_json::from_slice::<serde_json::Value>(&m.data).unwrap();
        }
    }
    assert_eq!(
        per_topic,
        [
            ("/eventpoint/left/annotations".to_string(), (frames, "foxglove.ImageAnnotations".to_string())),
            ("/eventpoint/left/features".to_string(), (frames, "eventpoint.Features".to_string())),
            ("/eventpoint/left/frame".to_string(), (frames, "foxglove.RawImage".to_string())),
            ("/eventpoint/left/homography".to_string(), (frames, "eventpoint.Homography".to_string())),
            ("/eventpoint/left/matches".to_string(), (frames, "eventpoint.Matches".to_string())),
        ]
        .into_iter()
        .collect()
    );
}

/// A ROS 2 log whose packets use an encoding we do not decode (`evt2`, which
/// event_camera_codecs does not define either) replays to no
/// events: an error naming the file and what was skipped, not a silent success with 0
/// frames; and what a replay skips beside events it decodes is warned about.
#[test]
fn a_log_of_an_encoding_we_do_not_decode_is_an_error_that_says_so() {
    let dir = tempfile::tempdir().unwrap();
    let sensor = eventpoint::SensorSize::new(64, 48);
    let scene = eventpoint::sim::Scene::new(eventpoint::sim::SceneConfig::procedural(
        sensor,
        eventpoint::sim::Procedural::Shapes,
        3,
    ))
    .unwrap();
    let (events, _) = scene.simulate(200_000);
    let write = |name: &str, encodings: &[&str]| {
        let path = dir.path().join(name);
        let mut writer = mcap::Writer::new(std::io::BufWriter::new(std::fs::File::create(&path).unwrap())).unwrap();
        let schema = writer.add_schema(eventpoint::formats::mcap_events::EVENT_PACKET, "ros2msg", b"").unwrap();
        let channel = writer.add_channel(schema, "/dvs/events", "cdr", &Default::default()).unwrap();
        let chunk = events.len() / encodings.len();
        for (k, encoding) in encodings.iter().enumerate() {
            let range = k * chunk..(k + 1) * chunk;
            let t_ns = events.t_us[range.start] as u64 * 1000;
            let header = mcap::records::MessageHeader {
                channel_id: channel,
                sequence: k as u32,
                log_time: t_ns,
                publish_time: t_ns,
            };
            writer
                .write_to_known_channel(&header, &common::event_packet(sensor, k as u64, encoding, &events, range))
                .unwrap();
        }
        writer.finish().unwrap();
        path
    };
    let replay = |path: &std::path::Path| {
        let out =
            std::process::Command::new(env!("CARGO_BIN_EXE_eventpoint")).arg("replay").arg(path).output().unwrap();
        (out.status.success(), String::from_utf8_lossy(&out.stderr).to_string())
    };
    let unknown = write("evt2.mcap", &["evt2", "evt2", "evt2"]);
    let (success, stderr) = replay(&unknown);
    assert!(!success, "{stderr}");
    assert!(
        stderr.contains("evt2.mcap: no events decoded (skipped 3 packets encoded evt2 on /dvs/events)"),
        "{stderr}"
    );
    let mixed = write("mixed.mcap", &["mono", "evt2", "mono", "mono"]);
    let (success, stderr) = replay(&mixed);
    assert!(success, "{stderr}");
    assert!(
        stderr.contains("warning:") && stderr.contains("skipped 1 packets encoded evt2 on /dvs/events"),
        "{stderr}"
    );
}
