//! ROS 2 event-camera recordings as ROS 2 users make them: rosbag2 bags (sqlite3, the
//! Humble default, and mcap storage) written by an independent peer — PyPI `rosbags`
//! from the event_camera_msgs definition, payloads encoded from event_camera_codecs'
//! layouts (tests/peers/ros2_bag.py) — read back event for event, per topic, in every
//! encoding.

mod common;

use std::path::{Path, PathBuf};

use eventpoint::EventBatch;
use eventpoint::formats::{EventReader, ReadOptions};

/// Writes the peer's bag with `storage` under `dir`; returns the bag directory.
fn peer_bag(dir: &Path, storage: &str) -> PathBuf {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/peers/ros2_bag.py");
    let out = std::process::Command::new("python3")
        .arg(script)
        .arg(dir)
        .arg(storage)
        .output()
        .expect("python3 (scripts/setup installs rosbags)");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    dir.join("bag")
}

fn read(bag: &Path, topic: Option<&str>) -> (EventBatch, EventReader) {
    let options = ReadOptions { topic: topic.map(String::from), ..ReadOptions::default() };
    let mut reader = EventReader::open(bag, &options).unwrap();
    let events = reader.read_all().unwrap();
    (events, reader)
}

#[test]
fn every_encoding_of_a_rosbag2_bag_reads_back_event_for_event() {
    for storage in ["sqlite3", "mcap"] {
        let dir = tempfile::tempdir().unwrap();
        let bag = peer_bag(dir.path(), storage);
        for camera in ["davis", "davis_cmp", "prophesee"] {
            let (got, reader) = read(&bag, Some(&format!("/{camera}/events")));
            let (expected, _) = eventpoint::formats::read_file(dir.path().join(format!("{camera}.csv"))).unwrap();
            assert!(expected.len() >= 600, "{camera}: {} events", expected.len());
            assert_eq!(got, expected, "{storage} {camera}");
            assert_eq!(reader.sensor(), Some(eventpoint::SensorSize::new(346, 260)));
            assert_eq!(reader.format(), eventpoint::formats::Format::Rosbag2);
            let report = reader.report();
            assert_eq!(report.skipped["messages std_msgs/msg/String on /notes"], 3, "{report:?}");
            assert_eq!(report.skipped["event packets on /sync/events"], 1, "{report:?}");
        }
        // Without --topic: the first topic recorded.
        let (first, _) = read(&bag, None);
        let (davis, _) = eventpoint::formats::read_file(dir.path().join("davis.csv")).unwrap();
        assert_eq!(first, davis);
        // Trigger packets are kept as triggers, not dropped.
        let (events, mut reader) = read(&bag, Some("/sync/events"));
        assert!(events.is_empty());
        let triggers: Vec<(i64, u16, bool)> = reader.take_triggers().iter().map(|t| (t.t_us, t.id, t.rising)).collect();
        let expected: Vec<(i64, u16, bool)> = std::fs::read_to_string(dir.path().join("triggers.csv"))
            .unwrap()
            .lines()
            .skip(1)
            .map(|l| {
                let f: Vec<&str> = l.split(',').collect();
                (f[0].parse().unwrap(), f[1].parse().unwrap(), f[2] == "1")
            })
            .collect();
        assert_eq!(triggers, expected, "{storage}");
        assert_eq!(reader.report().trigger_events, 6);
    }
}

#[test]
fn a_topic_that_is_not_there_and_a_broken_bag_are_named() {
    let dir = tempfile::tempdir().unwrap();
    let bag = peer_bag(dir.path(), "sqlite3");
    let options = ReadOptions { topic: Some("/cam9/events".into()), ..ReadOptions::default() };
    let e = EventReader::open(&bag, &options).err().unwrap().to_string();
    assert!(e.contains("no event packets on topic /cam9/events") && e.contains("/davis/events"), "{e}");
    // A bag whose metadata lists a file that is not there.
    let metadata = std::fs::read_to_string(bag.join("metadata.yaml")).unwrap();
    std::fs::rename(bag.join("bag.db3"), dir.path().join("moved.db3")).unwrap();
    let e = EventReader::open(&bag, &ReadOptions::default()).err().unwrap().to_string();
    assert!(e.contains("bag.db3") && e.contains("listed in metadata.yaml"), "{e}");
    // A .db3 on its own reads without its metadata; an SQLite file that is no bag is named.
    let (alone, _) = read(&dir.path().join("moved.db3"), Some("/prophesee/events"));
    assert_eq!(alone.len(), eventpoint::formats::read_file(dir.path().join("prophesee.csv")).unwrap().0.len());
    let not_a_bag = dir.path().join("other.db3");
    std::fs::write(&not_a_bag, b"SQLite format 3\0").unwrap();
    let e = EventReader::open(&not_a_bag, &ReadOptions::default()).err().unwrap().to_string();
    assert!(e.contains("other.db3") && e.contains("SQLite"), "{e}");
    // Metadata that is not a rosbag2 bag's.
    std::fs::write(bag.join("metadata.yaml"), metadata.replace("rosbag2_bagfile_information", "something_else"))
        .unwrap();
    let e = EventReader::open(&bag, &ReadOptions::default()).err().unwrap().to_string();
    assert!(e.contains("metadata.yaml") && e.contains("rosbag2_bagfile_information"), "{e}");
}

#[test]
fn info_takes_a_bag_directory_and_a_topic() {
    let dir = tempfile::tempdir().unwrap();
    let bag = peer_bag(dir.path(), "mcap");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_eventpoint"))
        .args(["info", "--json", "--topic", "/prophesee/events"])
        .arg(&bag)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["format"], "rosbag2");
    assert_eq!(v["count"], 750);
}

/// A ROS 2 camera node heard live over rmw_zenoh (the peer plays one by rmw_zenoh's
/// rules: liveliness tokens, data key with its type hash, CDR, attachments): every event
/// of every packet it sent arrives, and the packet it left out is counted as lost.
#[cfg(feature = "zenoh")]
#[test]
fn a_ros2_camera_over_rmw_zenoh_is_a_source() {
    use eventpoint::daemon::{self, DaemonConfig, Overload};
    let dir = tempfile::tempdir().unwrap();
    let sensor = eventpoint::SensorSize::new(160, 120);
    let scene = eventpoint::sim::SceneConfig::procedural(sensor, eventpoint::sim::Procedural::Shapes, 5);
    let (events, _) = eventpoint::sim::Scene::new(scene).unwrap().simulate(1_000_000);
    let csv = dir.path().join("camera.csv");
    eventpoint::formats::write_file(&csv, eventpoint::formats::Format::Csv, Some(sensor), &events).unwrap();
    let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let camera = std::process::Command::new("python3")
        .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/peers/ros2_camera.py"))
        .args(["--listen", &endpoint, "--topic", "/dvs/events", "--skip", "7", "--wait-s", "2"])
        .arg("--events")
        .arg(&csv)
        .stdout(std::process::Stdio::piped())
        .spawn()
        .expect("python3 (scripts/setup installs eclipse-zenoh and rosbags)");
    let started = std::time::Instant::now();
    while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
        assert!(started.elapsed() < std::time::Duration::from_secs(30), "the camera peer did not start");
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    let mut c = DaemonConfig::default();
    c.source.kind = eventpoint::daemon::config::SourceKind::Ros2;
    c.source.topic = Some("/dvs/events".into());
    c.source.idle_timeout_s = 4.0;
    c.inference.model = Some(common::probe_model(dir.path()));
    c.inference.threads = 1;
    c.inference.overload = Overload::Block;
    c.slicer.min_events = 50;
    // Frames on the event clock: as many whatever the load on the machine.
    c.slicer.clock = eventpoint::daemon::config::SlicerClock::Event;
    c.zenoh.connect = vec![endpoint];
    c.zenoh.multicast_scouting = false;
    let mut frames = 0;
    let stats = daemon::run(&c, &daemon::Shutdown::new(), |_| frames += 1).unwrap();
    let sent: serde_json::Value = serde_json::from_slice(&camera.wait_with_output().unwrap().stdout).unwrap();
    let key = "0/dvs/events/event_camera_msgs::msg::dds_::EventPacket_/*";
    let packets = &stats.packets[key];
    assert_eq!(packets.received, sent["packets"].as_u64().unwrap(), "{packets:?}");
    assert_eq!((packets.lost, packets.malformed, packets.bad_attachments), (1, 0, 0), "{packets:?}");
    assert_eq!(
        (packets.out_of_order, packets.type_hash_mismatches),
        (0, 0),
        "the peer's rosbags hash is ours: {packets:?}"
    );
    assert_eq!(stats.events, sent["events"].as_u64().unwrap());
    assert!(frames >= 15, "{frames} frames from 1 s of events at 20 frames/s");
}

/// What ROS 2 tools over rmw_zenoh would see of the daemon's ROS 2 sink, checked by a
/// peer that types the messages from the repository's .msg files with rosbags: the type
/// hash in every key is the RIHS01 of those definitions, every payload decodes, the
/// attachments count up, the node and publishers are announced, and the features are
/// the daemon's own.
#[cfg(feature = "zenoh")]
#[test]
fn ros2_tools_see_what_the_daemon_publishes() {
    use eventpoint::daemon::{self, DaemonConfig, Overload};
    let dir = tempfile::tempdir().unwrap();
    let sensor = eventpoint::SensorSize::new(160, 120);
    let scene = eventpoint::sim::SceneConfig::procedural(sensor, eventpoint::sim::Procedural::Shapes, 9);
    let (events, _) = eventpoint::sim::Scene::new(scene).unwrap().simulate(3_000_000);
    let source = dir.path().join("cam.raw");
    eventpoint::formats::write_file(&source, eventpoint::formats::Format::Evt3, Some(sensor), &events).unwrap();
    let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let listener = std::process::Command::new("python3")
        .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/peers/ros2_listener.py"))
        .args(["--listen", &endpoint, "--camera", "rosy", "--frames", "12", "--health", "2"])
        .stdout(std::process::Stdio::piped())
        .spawn()
        .expect("python3 (scripts/setup installs eclipse-zenoh and rosbags)");
    let started = std::time::Instant::now();
    while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
        assert!(started.elapsed() < std::time::Duration::from_secs(30), "the ROS 2 peer did not start");
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    let mut c = DaemonConfig::default();
    c.camera.name = "rosy".into();
    c.source.path = source;
    c.source.speed = eventpoint::daemon::config::Speed::Factor(2.0);
    c.inference.model = Some(common::probe_model(dir.path()));
    c.inference.threads = 1;
    c.inference.overload = Overload::Block;
    c.slicer.min_events = 50;
    c.ros2.enabled = true;
    c.stats.period_s = 0.25;
    c.zenoh.connect = vec![endpoint];
    c.zenoh.multicast_scouting = false;
    let mut results = std::collections::BTreeMap::new();
    daemon::run(&c, &daemon::Shutdown::new(), |r| {
        results.insert(r.seq, r.clone());
    })
    .unwrap();
    let out = listener.wait_with_output().unwrap();
    let seen: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(seen["problems"], serde_json::json!([]), "{seen}");
    let features = seen["features"].as_array().unwrap();
    assert!(features.len() >= 12, "{seen}");
    for f in features {
        let r = &results[&f["seq"].as_u64().unwrap()];
        assert_eq!(f["t_us"].as_i64().unwrap(), r.window.t1_us);
        assert_eq!(f["keypoints"].as_u64().unwrap() as usize, r.keypoints.len());
        assert_eq!(f["frame_id"], "rosy");
        let stamp_us = f["stamp"][0].as_i64().unwrap() * 1_000_000 + f["stamp"][1].as_i64().unwrap() / 1000;
        assert_eq!(stamp_us, r.window.t1_us, "header.stamp is the frame's sensor time");
        if let Some(k) = r.keypoints.first() {
            assert_eq!(f["first"][0].as_f64().unwrap() as f32, k.x);
            assert_eq!(f["first"][2].as_u64().unwrap(), r.track_ids[0]);
        }
    }
    for topic in ["features", "matches", "homography"] {
        assert!(seen["received"][format!("/eventpoint/rosy/{topic}")].as_u64().unwrap() >= 11, "{seen}");
    }
    // Every heartbeat's health, on its own topic.
    let health = seen["health"].as_array().unwrap();
    assert!(health.len() >= 2, "{seen}");
    for h in health {
        assert!(["ok", "degraded", "overloaded"].contains(&h["state"].as_str().unwrap()), "{h}");
        assert_eq!(h["frame_id"], "rosy");
        assert_eq!(h["reasons"].as_array().unwrap().is_empty(), h["state"] == "ok", "{h}");
    }
    let tokens: Vec<&str> = seen["tokens"].as_array().unwrap().iter().map(|t| t.as_str().unwrap()).collect();
    assert!(tokens.iter().any(|t| t.contains("/NN/") && t.ends_with("/eventpoint_rosy")), "{tokens:?}");
    for topic in ["features", "matches", "homography", "health"] {
        assert!(
            tokens.iter().any(|t| t.contains("/MP/") && t.contains(&format!("%eventpoint%rosy%{topic}/"))),
            "{tokens:?}"
        );
    }
}

/// The daemon's ros2 source fed the shared ROS 2 recording by `eventpoint publish --ros2`
/// at `speed` (0: as fast as it reads) under a rate budget of `max_rate_mev_s`: its
/// summary, each frame's ROS time, and what the publisher printed.
#[cfg(feature = "zenoh")]
fn ros2_daemon_fed_the_shared_recording(
    max_rate_mev_s: f64,
    speed: &str,
) -> (eventpoint::daemon::DaemonStats, Vec<Option<i64>>, String) {
    use eventpoint::daemon::{self, DaemonConfig, Overload};
    let dir = tempfile::tempdir().unwrap();
    let recording = common::real_data().join("mcap/ros2_eventpacket_evt3.mcap");
    let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let mut c = DaemonConfig::default();
    c.source.kind = eventpoint::daemon::config::SourceKind::Ros2;
    c.source.topic = Some("/event_camera/events".into());
    c.source.idle_timeout_s = 3.0;
    c.filter.max_rate_mev_s = max_rate_mev_s;
    c.inference.model = Some(common::probe_model(dir.path()));
    c.inference.threads = 1;
    c.inference.overload = Overload::Block;
    c.slicer.clock = eventpoint::daemon::config::SlicerClock::Event;
    // The recording is codec test data: 0.07 events a pixel a second over 1280×720, its
    // ~600 events a window almost all isolated noise, which the default edge check
    // skips; here the frames are needed for their ROS time.
    c.slicer.min_edge_events = 0;
    c.zenoh.listen = vec![endpoint.clone()];
    c.zenoh.multicast_scouting = false;
    let daemon = std::thread::spawn(move || {
        let mut ros_times = Vec::new();
        daemon::run(&c, &daemon::Shutdown::new(), |r| ros_times.push(r.ros_time_ns)).map(|s| (s, ros_times))
    });
    std::thread::sleep(std::time::Duration::from_millis(1000));
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_eventpoint"))
        .args(["publish", "--ros2", "/event_camera/events", "--connect", &endpoint, "--speed", speed])
        .arg(&recording)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let (stats, ros_times) = daemon.join().unwrap().unwrap();
    (stats, ros_times, String::from_utf8_lossy(&out.stdout).into_owned())
}

/// The shared ROS 2 recording replayed as a ROS 2 camera (`eventpoint publish --ros2`)
/// into the daemon's ros2 source: every event of its 105 EVT3 packets arrives (the
/// reference count of ../shared/data/real/README.md), none lost, the type hash ours.
#[cfg(feature = "zenoh")]
#[test]
fn the_shared_ros2_recording_replays_through_the_ros2_path() {
    let (stats, ros_times, published) = ros2_daemon_fed_the_shared_recording(20.0, "0");
    assert!(published.contains("105 EventPackets of /event_camera/events"), "{published}");
    // Frames carry ROS time from the packets' header stamps (2023, ns since the epoch).
    assert!(ros_times.len() >= 10, "{} frames", ros_times.len());
    assert!(ros_times.iter().all(|t| t.is_some_and(|t| t > 1_600_000_000_000_000_000)), "{ros_times:?}");
    assert!(ros_times.windows(2).all(|w| w[0] < w[1]), "{ros_times:?}");
    let packets = &stats.packets["0/event_camera/events/event_camera_msgs::msg::dds_::EventPacket_/*"];
    assert_eq!(
        (packets.received, packets.lost, packets.malformed, packets.type_hash_mismatches),
        (105, 0, 0, 0),
        "{packets:?}"
    );
    assert_eq!(stats.events, 82_469);
    assert_eq!(stats.skipped_to_keep_up, 0);
    assert_eq!(stats.decode.trigger_events, 2);
}

/// A ROS 2 camera faster than the rate budget (here 0.07 Mev/s against 0.02) is decoded
/// only in part, as a paced file is: the EVT3 blocks the budget would thin anyway are
/// skipped undecoded, and every event is decoded or counted skipped.
#[cfg(feature = "zenoh")]
#[test]
fn a_ros2_camera_over_the_budget_is_skipped_undecoded_and_counted() {
    let (stats, ros_times, _) = ros2_daemon_fed_the_shared_recording(0.02, "1");
    assert_eq!(stats.events + stats.skipped_to_keep_up, 82_469, "every event decoded or counted");
    let skipped = stats.skipped_to_keep_up as f64 / 82_469.0;
    assert!((0.3..0.9).contains(&skipped), "{:.1} % skipped undecoded", 100.0 * skipped);
    assert!(!ros_times.is_empty(), "frames still come");
    assert!(stats.notes.iter().any(|n| n.contains("skipped undecoded")), "{:?}", stats.notes);
}

/// `ros/eventpoint_msgs` builds with ROS 2's own interface tools (Debian's rosidl, the
/// Humble release, which scripts/setup installs): every `.msg` to IDL, to C, compiled
/// and run (tests/peers/rosidl_build.py), as a ROS 2 workspace builds a message package.
#[test]
fn the_message_package_builds_with_ros2s_interface_generators() {
    let dir = tempfile::tempdir().unwrap();
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let out = std::process::Command::new("/usr/bin/python3")
        .arg(root.join("tests/peers/rosidl_build.py"))
        .arg(root.join("ros/eventpoint_msgs"))
        .arg(dir.path())
        .output()
        .expect("Debian's python3 (scripts/setup installs rosidl-generator-c-cpp)");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}\n{}", String::from_utf8_lossy(&out.stderr));
    let messages = std::fs::read_dir(root.join("ros/eventpoint_msgs/msg")).unwrap().count();
    let built = stdout.lines().filter(|l| l.starts_with("built eventpoint_msgs/msg/")).count();
    assert_eq!(built, messages, "every message built and exercised: {stdout}");
}
