//! A real zenoh session on loopback: the daemon publishes each frame's features and
//! homographies; a subscriber receives them equal to the daemon's own (and so to
//! `replay`'s, see tests/daemon.rs) results.
#![cfg(feature = "zenoh")]

mod common;

use std::collections::BTreeMap;
use std::time::Duration;

use eventpoint::SensorSize;
use eventpoint::daemon::config::{SourceKind, Speed};
use eventpoint::daemon::{self, DaemonConfig, Overload};
use eventpoint::runtime::zenoh_session::ZenohSection;
use eventpoint::sim::{Procedural, Scene, SceneConfig};
use eventpoint::sink::messages;
use eventpoint::stage::chain::FrameMatch;
use zenoh::Wait;

/// The test that times the daemon's health against the wall clock runs alone (it takes
/// this lock to write, the others to read): beside the other tests' daemons a debug
/// build on 2 cores falls behind the sensor, which its health rightly reports.
static WALL_CLOCK: std::sync::RwLock<()> = std::sync::RwLock::new(());

#[test]
fn a_subscriber_receives_what_the_daemon_computed() {
    let _shared = WALL_CLOCK.read().unwrap_or_else(|p| p.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let sensor = SensorSize::new(160, 120);
    let (events, _) = Scene::new(SceneConfig::procedural(sensor, Procedural::Shapes, 5)).unwrap().simulate(1_500_000);
    let source = dir.path().join("scene.raw");
    eventpoint::formats::write_file(&source, eventpoint::formats::Format::Evt3, Some(sensor), &events).unwrap();
    let (endpoint, _) = free_endpoint();
    // The subscriber listens; the daemon connects to it (peer mode, no multicast).
    let session = zenoh::open(listening_on(&endpoint).zenoh_config().unwrap()).wait().unwrap();
    let subscriber = session.declare_subscriber("eventpoint/left/**").wait().unwrap();
    let mut c = DaemonConfig::default();
    c.camera.name = "left".into();
    c.source.path = source;
    c.source.speed = Speed::Factor(2.0);
    c.inference.model = Some(common::probe_model(dir.path()));
    c.inference.threads = 1;
    c.inference.overload = Overload::Block;
    c.slicer.min_events = 50;
    c.zenoh =
        ZenohSection { enabled: true, connect: vec![endpoint], multicast_scouting: false, ..ZenohSection::default() };
    let mut computed = BTreeMap::new();
    daemon::run(&c, &daemon::Shutdown::new(), |r| {
        computed.insert(r.window.t1_us, r.clone());
    })
    .unwrap();
    // What a downstream Rust consumer does: the typed messages, by key, with their encoding.
    let (mut features, mut matches, mut homographies) = (0, 0, 0);
    while let Some(sample) = subscriber.recv_timeout(Duration::from_millis(500)).unwrap() {
        let key = sample.key_expr().as_str().rsplit('/').next().unwrap().to_string();
        assert_eq!(
            sample.encoding().to_string(),
            format!("application/json;{}", messages::encoding_schema(&key)),
            "{key}"
        );
        let bytes = sample.payload().to_bytes();
        match key.as_str() {
            "features" => {
                let m: messages::FeaturesMessage = serde_json::from_slice(&bytes).unwrap();
                assert_eq!((m.header.version, m.header.camera.as_str()), (messages::MESSAGES_VERSION, "left"));
                let r = &computed[&m.t_us];
                assert_eq!(m.header.seq, r.seq);
                let kps: Vec<_> = m.keypoints.iter().map(|k| (k.x, k.y, k.score, k.track_id)).collect();
                let expected: Vec<_> =
                    r.keypoints.iter().zip(&r.track_ids).map(|(k, &id)| (k.x, k.y, k.score, id)).collect();
                assert_eq!(kps, expected);
                assert!(m.descriptors.is_none(), "descriptors are off by default");
                features += 1;
            }
            "matches" => {
                let m: messages::MatchesMessage = serde_json::from_slice(&bytes).unwrap();
                let r = &computed[&m.t_us];
                let pairs = |set: &Option<messages::MatchSet>| {
                    set.as_ref().map(|s| s.matches.iter().map(|m| (m.i, m.j, m.inlier)).collect::<Vec<_>>())
                };
                let expected = |f: &Option<eventpoint::stage::chain::FrameRef>, v: &[FrameMatch]| {
                    f.map(|_| v.iter().map(|m| (m.i, m.j, m.inlier)).collect::<Vec<_>>())
                };
                assert_eq!(pairs(&m.to_previous), expected(&r.previous, &r.matches_to_previous));
                assert_eq!(pairs(&m.to_keyframe), expected(&r.keyframe, &r.matches_to_keyframe));
                assert_eq!(m.to_previous.map(|s| s.earlier.seq), r.previous.map(|p| p.seq));
                matches += 1;
            }
            "homography" => {
                let m: messages::HomographyMessage = serde_json::from_slice(&bytes).unwrap();
                let r = &computed[&m.t_us];
                assert_eq!(m.to_previous.as_ref().and_then(|e| e.h), r.homography_to_previous);
                assert_eq!(m.to_previous.map_or(0, |e| e.inliers), r.inliers_to_previous as u64);
                homographies += 1;
            }
            "stats" => {
                let m: messages::StatsMessage = serde_json::from_slice(&bytes).unwrap();
                assert!(m.stats.events > 0 || m.stats.frames == 0);
            }
            // A heartbeat's health beside its stats (a slow machine may see one).
            "health" => {
                let m: messages::HealthMessage = serde_json::from_slice(&bytes).unwrap();
                assert_eq!(m.header.camera, "left");
            }
            other => panic!("unexpected key {other}"),
        }
    }
    assert!(computed.len() >= 20, "{} frames", computed.len());
    assert!(features * 10 >= computed.len() * 9, "received {features} of {} frames", computed.len());
    assert_eq!((features, matches), (homographies, homographies));
}

#[test]
fn events_published_over_zenoh_give_the_same_results_as_the_file() {
    let _shared = WALL_CLOCK.read().unwrap_or_else(|p| p.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let (file, events) = camera_file(dir.path(), 6, 800_000);
    let model = common::probe_model(dir.path());
    let (endpoint, _) = free_endpoint();
    // The daemon listens for event packets; `eventpoint publish` connects and sends the file.
    let c = listening_for_events(dir.path(), "z", &endpoint);
    let daemon = std::thread::spawn(move || {
        let mut results = Vec::new();
        let stats = daemon::run(&c, &daemon::Shutdown::new(), |r| results.push(r.clone())).unwrap();
        (results, stats)
    });
    std::thread::sleep(Duration::from_millis(800));
    // Three samples that are not event packets first: dropped, counted by key, and the
    // stream goes on.
    let camera = zenoh::open(
        ZenohSection { connect: vec![endpoint.clone()], multicast_scouting: false, ..ZenohSection::default() }
            .zenoh_config()
            .unwrap(),
    )
    .wait()
    .unwrap();
    std::thread::sleep(Duration::from_millis(300));
    for garbage in [&b"not a packet"[..], b"EPEV\x09", b""] {
        camera.put("eventpoint/z/events", garbage).wait().unwrap();
    }
    std::thread::sleep(Duration::from_millis(300));
    camera.close().wait().unwrap();
    publish(&file, "z", &endpoint);
    let (mut online, stats) = daemon.join().unwrap();
    assert_eq!(stats.events as usize, events.len(), "every published event arrived");
    // A live source has real time: every frame says how far behind the camera it was
    // published (wall time, which a replay does not have, so left out of the comparison).
    assert!(online.iter().all(|r| r.lag_ms.is_some_and(|l| l >= 0.0)), "every frame's lag");
    assert!(stats.lag_ms.is_some());
    online.iter_mut().for_each(|r| r.lag_ms = None);
    let packets = &stats.packets["eventpoint/z/events"];
    assert_eq!(packets.malformed, 3, "{packets:?}");
    let offline = common::replay_results(&file, &model, 50_000);
    assert!(offline.len() >= 10);
    assert_eq!(online, offline, "the daemon fed over zenoh computes what the file replay computes");
}

/// With `[zenoh] listen`, a zenoh source and publishing on, the source and the publisher
/// share the process's one session (two sessions fought over the port: "Address already
/// in use", 0 frames): the camera's events come in and the features go out on it.
#[test]
fn the_source_and_the_publisher_share_one_listening_session() {
    let _shared = WALL_CLOCK.read().unwrap_or_else(|p| p.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let (file, events) = camera_file(dir.path(), 6, 1_000_000);
    let (endpoint, _) = free_endpoint();
    let mut c = listening_for_events(dir.path(), "shared", &endpoint);
    c.zenoh.enabled = true;
    let daemon = std::thread::spawn(move || daemon::run(&c, &daemon::Shutdown::new(), |_| {}));
    std::thread::sleep(Duration::from_millis(800));
    // A subscriber and the camera both connect to the daemon's one endpoint.
    let subscriber_session = zenoh::open(
        ZenohSection { connect: vec![endpoint.clone()], multicast_scouting: false, ..ZenohSection::default() }
            .zenoh_config()
            .unwrap(),
    )
    .wait()
    .unwrap();
    let subscriber = subscriber_session.declare_subscriber("eventpoint/shared/features").wait().unwrap();
    std::thread::sleep(Duration::from_millis(500));
    publish(&file, "shared", &endpoint);
    let stats = daemon.join().unwrap().unwrap();
    assert_eq!(stats.events as usize, events.len(), "every published event arrived");
    let mut received = 0;
    while subscriber.recv_timeout(Duration::from_millis(300)).unwrap().is_some() {
        received += 1;
    }
    assert!(stats.frames >= 10 && received as u64 * 10 >= stats.frames * 9, "{received} of {} frames", stats.frames);
}

/// The stats heartbeat comes every period while no frame does (a camera that sends
/// nothing yet), with every counter at zero, and stops with the daemon.
#[test]
fn the_stats_heartbeat_beats_without_frames() {
    let _shared = WALL_CLOCK.read().unwrap_or_else(|p| p.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let (endpoint, _) = free_endpoint();
    let config = dir.path().join("daemon.toml");
    let model = common::probe_model(dir.path());
    std::fs::write(
        &config,
        format!(
            "[source]\nkind = \"zenoh\"\nkey = \"eventpoint/quiet/events\"\nsensor = \"160x120\"\n[inference]\nmodel = {model:?}\n[stats]\nperiod_s = 0.5\n[zenoh]\nlisten = [{endpoint:?}]\nmulticast_scouting = false\n"
        ),
    )
    .unwrap();
    let child = std::process::Command::new(env!("CARGO_BIN_EXE_eventpoint"))
        .args(["run", "--config", config.to_str().unwrap()])
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(3000));
    std::process::Command::new("kill").args(["-TERM", &child.id().to_string()]).status().unwrap();
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let log = String::from_utf8_lossy(&out.stderr);
    let beats: Vec<&str> = log.lines().filter(|l| l.contains(" stats ") || l.ends_with(" stats")).collect();
    assert!(beats.len() >= 3, "{log}");
    assert!(beats.iter().all(|l| l.contains("frames=0") && l.contains("events=0")), "{log}");
}

/// A burst past the event-rate budget, seen by a subscriber of the health topic: the
/// heartbeats during it say `degraded` (events thinned or skipped, named), none says `overloaded`,
/// and the quiet after it is `ok` again within a second.
#[test]
fn a_burst_degrades_health_and_the_quiet_after_it_is_ok_again() {
    let _alone = WALL_CLOCK.write().unwrap_or_else(|p| p.into_inner());
    use eventpoint::sim::noise::NoiseConfig;
    let dir = tempfile::tempdir().unwrap();
    let sensor = SensorSize::new(160, 120);
    let (scene, _) = Scene::new(SceneConfig::procedural(sensor, Procedural::Shapes, 3)).unwrap().simulate(4_000_000);
    // 1.0–1.6 s: 0.5 Mev/s of uniform activity (26 Hz a pixel) over the scene (0.18 Mev/s,
    // at most 0.37 in a 5 ms bucket) against a 0.5 Mev/s budget: a rate the tests' debug
    // build still reads in real time beside the other tests.
    let burst = NoiseConfig { background_hz: 26.0, hot_pixels: 0, hot_rate_hz: 0.0, seed: 8 };
    let events = burst.add_to(&scene, sensor, (1_000_000, 1_600_000)).events;
    let source = dir.path().join("burst.raw");
    eventpoint::formats::write_file(&source, eventpoint::formats::Format::Evt3, Some(sensor), &events).unwrap();
    let (endpoint, _) = free_endpoint();
    let session = zenoh::open(listening_on(&endpoint).zenoh_config().unwrap()).wait().unwrap();
    let health = session.declare_subscriber("eventpoint/burst/health").wait().unwrap();
    let mut c = DaemonConfig::default();
    c.camera.name = "burst".into();
    c.source.path = source;
    c.source.speed = Speed::Factor(1.0);
    c.filter.max_rate_mev_s = 0.5;
    c.inference.model = Some(common::probe_model(dir.path()));
    c.inference.threads = 1;
    // A frame every 100 ms: half the debug build's tracking work, so that its reader
    // keeps up with real time after the burst on 2 cores.
    c.slicer.period_ms = 100.0;
    c.stats.period_s = 0.25;
    c.zenoh =
        ZenohSection { enabled: true, connect: vec![endpoint], multicast_scouting: false, ..ZenohSection::default() };
    let stats = daemon::run(&c, &daemon::Shutdown::new(), |_| {}).unwrap();
    // Thinned by the budget, most of it already by the reader, which skips undecoded the
    // blocks the budget would thin.
    let shed = stats.filter.thinned + stats.skipped_to_keep_up;
    assert!(shed > 50_000 && stats.skipped_to_keep_up > 0, "the burst was thinned: {stats:?}");
    let mut states = Vec::new();
    while let Ok(Some(sample)) = health.recv_timeout(Duration::from_millis(300)) {
        let m: messages::HealthMessage = serde_json::from_slice(&sample.payload().to_bytes()).unwrap();
        states.push(m.health);
    }
    let named: Vec<String> = states.iter().map(|h| format!("{:?} {:?}", h.state, h.reasons)).collect();
    use eventpoint::sink::health::HealthState;
    assert!(states.len() >= 12, "a heartbeat every 0.25 s of a 4 s run: {named:#?}");
    assert!(states.iter().all(|h| h.state != HealthState::Overloaded), "{named:#?}");
    let degraded: Vec<usize> = (0..states.len()).filter(|&i| states[i].state == HealthState::Degraded).collect();
    let (first, last) = (degraded[0], *degraded.last().expect("the burst degrades"));
    let shedding = |r: &String| r.contains("thinned to the rate budget") || r.contains("skipped undecoded");
    assert!(states[first].reasons.iter().any(shedding), "{named:#?}");
    // One run of degraded heartbeats: the 0.6 s burst and at most a second after it.
    assert_eq!(degraded.len(), last - first + 1, "{named:#?}");
    assert!(degraded.len() <= 8, "{named:#?}");
    assert!(states[last + 1..].len() >= 2, "quiet heartbeats after the burst: {named:#?}");
    assert!(states[last + 1..].iter().all(|h| h.state == HealthState::Ok && h.reasons.is_empty()), "{named:#?}");
    assert!(states[..first].iter().all(|h| h.state == HealthState::Ok), "{named:#?}");
}

/// The camera's publisher restarts mid-stream (a new process, its clock from zero
/// again): the daemon keeps its session, hears the new peer, counts the clock reset and
/// slices and tracks the second stream too.
#[test]
fn a_camera_that_restarts_mid_stream_is_heard_again() {
    let _shared = WALL_CLOCK.read().unwrap_or_else(|p| p.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let (file, events) = camera_file(dir.path(), 7, 600_000);
    let (endpoint, _) = free_endpoint();
    let c = listening_for_events(dir.path(), "restarted", &endpoint);
    let daemon = std::thread::spawn(move || {
        let mut windows = Vec::new();
        let stats = daemon::run(&c, &daemon::Shutdown::new(), |r| windows.push(r.window)).unwrap();
        (windows, stats)
    });
    std::thread::sleep(Duration::from_millis(800));
    publish(&file, "restarted", &endpoint);
    std::thread::sleep(Duration::from_millis(1000));
    publish(&file, "restarted", &endpoint);
    let (windows, stats) = daemon.join().unwrap();
    assert_eq!(stats.events as usize, 2 * events.len(), "both streams arrived");
    assert_eq!(stats.ring.clock_resets, 1, "{:?}", stats.ring);
    let restart = windows.windows(2).position(|w| w[1].t1_us < w[0].t1_us).expect("frames of the second stream");
    let (first, second) = (restart + 1, windows.len() - restart - 1);
    assert!(second * 2 >= first, "{first} frames of the first stream, {second} of the second");
}

/// A zenoh source that has heard nothing yet: a stop (SIGTERM sets the same flag) ends
/// the daemon within a second, leaving a valid empty recording; with an idle timeout and
/// no publisher the daemon says that no packet came, naming the key.
#[test]
fn a_stop_before_the_first_packet_ends_the_daemon_at_once() {
    let _shared = WALL_CLOCK.read().unwrap_or_else(|p| p.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let (endpoint, _) = free_endpoint();
    let mut c = DaemonConfig::default();
    c.source.kind = SourceKind::Zenoh;
    c.source.key = "eventpoint/silent/events".into();
    c.source.idle_timeout_s = 0.0;
    c.inference.model = Some(common::probe_model(dir.path()));
    c.record.mcap = Some(dir.path().join("run.mcap"));
    c.zenoh = ZenohSection { listen: vec![endpoint], multicast_scouting: false, ..ZenohSection::default() };
    let stop = daemon::Shutdown::new();
    let daemon = {
        let (c, stop) = (c.clone(), stop.clone());
        std::thread::spawn(move || {
            let stats = daemon::run(&c, &stop, |_| {});
            (stats, std::time::Instant::now())
        })
    };
    std::thread::sleep(Duration::from_millis(1500));
    assert!(!daemon.is_finished(), "it waits for packets");
    stop.trigger();
    let stopped = std::time::Instant::now();
    let (stats, ended) = daemon.join().unwrap();
    let stats = stats.unwrap();
    assert!(ended - stopped < Duration::from_secs(1), "ended {:?} after the stop", ended - stopped);
    assert_eq!((stats.events, stats.frames), (0, 0));
    let bytes = std::fs::read(stats.recording.as_ref().unwrap()).unwrap();
    assert_eq!(mcap::MessageStream::new(&bytes).unwrap().count(), 0, "a valid MCAP, empty");
    // No publisher and a one-second idle timeout: a clear error, not "no sensor size".
    c.source.idle_timeout_s = 1.0;
    let err = daemon::run(&c, &daemon::Shutdown::new(), |_| {}).unwrap_err().to_string();
    assert!(err.contains("no event packet on `eventpoint/silent/events` within 1 s"), "{err}");
}

/// A daemon of camera `name` replaying a simulated file (seed `seed`) at twice real time,
/// publishing through `zenoh`.
fn camera_daemon(
    dir: &std::path::Path,
    name: &str,
    seed: u64,
    duration_us: i64,
    zenoh: ZenohSection,
) -> std::thread::JoinHandle<usize> {
    let sensor = SensorSize::new(160, 120);
    let (events, _) =
        Scene::new(SceneConfig::procedural(sensor, Procedural::Shapes, seed)).unwrap().simulate(duration_us);
    let source = dir.join(format!("{name}.raw"));
    eventpoint::formats::write_file(&source, eventpoint::formats::Format::Evt3, Some(sensor), &events).unwrap();
    let mut c = DaemonConfig::default();
    c.camera.name = name.into();
    c.source.path = source;
    c.source.speed = Speed::Factor(2.0);
    c.inference.model = Some(common::probe_model(dir));
    c.inference.threads = 1;
    c.inference.overload = Overload::Block;
    c.slicer.min_events = 50;
    c.zenoh = zenoh;
    std::thread::spawn(move || {
        let mut frames = 0;
        daemon::run(&c, &daemon::Shutdown::new(), |_| frames += 1).unwrap();
        frames
    })
}

/// A simulated 160×120 camera recording (shapes, `seed`) as EVT3 under `dir`, with its
/// events.
fn camera_file(dir: &std::path::Path, seed: u64, duration_us: i64) -> (std::path::PathBuf, eventpoint::EventBatch) {
    let sensor = SensorSize::new(160, 120);
    let (events, _) =
        Scene::new(SceneConfig::procedural(sensor, Procedural::Shapes, seed)).unwrap().simulate(duration_us);
    let file = dir.join(format!("camera-{seed}.raw"));
    eventpoint::formats::write_file(&file, eventpoint::formats::Format::Evt3, Some(sensor), &events).unwrap();
    (file, events)
}

/// A daemon of camera `camera` listening on `endpoint` for its event packets (key
/// `eventpoint/<camera>/events`, 3 s idle timeout), slicing on the event clock (the live
/// default, the wall clock, would make frames depend on timing) with every frame kept.
fn listening_for_events(dir: &std::path::Path, camera: &str, endpoint: &str) -> DaemonConfig {
    let mut c = DaemonConfig::default();
    c.camera.name = camera.into();
    c.source.kind = SourceKind::Zenoh;
    c.source.key = format!("eventpoint/{camera}/events");
    c.source.idle_timeout_s = 3.0;
    c.slicer.clock = eventpoint::daemon::config::SlicerClock::Event;
    c.slicer.min_events = 50;
    c.inference.model = Some(common::probe_model(dir));
    c.inference.threads = 1;
    c.inference.overload = Overload::Block;
    c.zenoh = ZenohSection { listen: vec![endpoint.to_string()], multicast_scouting: false, ..ZenohSection::default() };
    c
}

/// `eventpoint publish` of `file` to camera `camera`'s events key through `endpoint`, as
/// fast as it reads; it must succeed.
fn publish(file: &std::path::Path, camera: &str, endpoint: &str) {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_eventpoint"))
        .args([
            "publish",
            file.to_str().unwrap(),
            "--key",
            &format!("eventpoint/{camera}/events"),
            "--connect",
            endpoint,
        ])
        .args(["--speed", "0"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
}

fn free_endpoint() -> (String, u16) {
    let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    (format!("tcp/127.0.0.1:{port}"), port)
}

/// A peer that listens on `endpoint` and does not scout (the subscriber side).
fn listening_on(endpoint: &str) -> ZenohSection {
    ZenohSection {
        enabled: true,
        listen: vec![endpoint.to_string()],
        multicast_scouting: false,
        ..ZenohSection::default()
    }
}

#[test]
fn a_router_carries_two_cameras_to_one_subscriber() {
    let _shared = WALL_CLOCK.read().unwrap_or_else(|p| p.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let (endpoint, port) = free_endpoint();
    let config = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("deploy/zenoh-router.json5");
    let mut router = std::process::Command::new(env!("CARGO_BIN_EXE_eventpoint"))
        .args(["router", "--config", config.to_str().unwrap(), "--listen", &endpoint])
        .spawn()
        .unwrap();
    let started = std::time::Instant::now();
    while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
        assert!(started.elapsed() < Duration::from_secs(20), "the router did not start");
        std::thread::sleep(Duration::from_millis(50));
    }
    let client = ZenohSection {
        enabled: true,
        mode: "client".into(),
        connect: vec![endpoint],
        multicast_scouting: false,
        ..ZenohSection::default()
    };
    let session = zenoh::open(client.zenoh_config().unwrap()).wait().unwrap();
    let subscriber = session.declare_subscriber("eventpoint/*/features").wait().unwrap();
    let left = camera_daemon(dir.path(), "left", 11, 1_200_000, client.clone());
    let right = camera_daemon(dir.path(), "right", 12, 1_200_000, client.clone());
    let frames = [left.join().unwrap(), right.join().unwrap()];
    let mut received = BTreeMap::<String, usize>::new();
    while let Some(sample) = subscriber.recv_timeout(Duration::from_millis(500)).unwrap() {
        let m: messages::FeaturesMessage = serde_json::from_slice(&sample.payload().to_bytes()).unwrap();
        let camera = m.header.camera;
        assert_eq!(sample.key_expr().as_str(), format!("eventpoint/{camera}/features"));
        *received.entry(camera).or_default() += 1;
    }
    for (name, n) in ["left", "right"].iter().zip(frames) {
        let got = received.get(*name).copied().unwrap_or(0);
        assert!(n >= 15 && got * 10 >= n * 9, "{name}: received {got} of {n} frames through the router");
    }
    std::process::Command::new("kill").arg(router.id().to_string()).status().unwrap();
    assert!(router.wait().unwrap().success(), "SIGTERM stops the router cleanly");
}

/// A client daemon started before its router tries again until the router is up (it
/// gave up at once before), then publishes through it.
#[test]
fn a_client_waits_for_its_router() {
    let _shared = WALL_CLOCK.read().unwrap_or_else(|p| p.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let (endpoint, port) = free_endpoint();
    let client = ZenohSection {
        enabled: true,
        mode: "client".into(),
        connect: vec![endpoint.clone()],
        multicast_scouting: false,
        ..ZenohSection::default()
    };
    let daemon = camera_daemon(dir.path(), "late", 13, 1_200_000, client.clone());
    std::thread::sleep(Duration::from_millis(2500));
    assert!(!daemon.is_finished(), "the daemon waits for its router");
    let config = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("deploy/zenoh-router.json5");
    let mut router = std::process::Command::new(env!("CARGO_BIN_EXE_eventpoint"))
        .args(["router", "--config", config.to_str().unwrap(), "--listen", &endpoint])
        .spawn()
        .unwrap();
    while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
        std::thread::sleep(Duration::from_millis(20));
    }
    // The subscriber joins at once; the daemon within its next try (at most 8 s later).
    let session = zenoh::open(client.zenoh_config().unwrap()).wait().unwrap();
    let subscriber = session.declare_subscriber("eventpoint/late/features").wait().unwrap();
    let frames = daemon.join().unwrap();
    let mut received = 0;
    while subscriber.recv_timeout(Duration::from_millis(500)).unwrap().is_some() {
        received += 1;
    }
    assert!(frames >= 15 && received > 0, "received {received} of {frames} frames once the router was up");
    std::process::Command::new("kill").arg(router.id().to_string()).status().unwrap();
    router.wait().unwrap();
}

#[test]
fn a_subscriber_that_leaves_and_comes_back_is_reconnected() {
    let _shared = WALL_CLOCK.read().unwrap_or_else(|p| p.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let (endpoint, _) = free_endpoint();
    let listen = listening_on(&endpoint);
    let first = zenoh::open(listen.zenoh_config().unwrap()).wait().unwrap();
    let subscriber = first.declare_subscriber("eventpoint/cam/features").wait().unwrap();
    // The daemon (peer) connects to the subscriber; 6 s of events at twice real time.
    let daemon = camera_daemon(
        dir.path(),
        "cam",
        13,
        6_000_000,
        ZenohSection { enabled: true, connect: vec![endpoint], multicast_scouting: false, ..ZenohSection::default() },
    );
    let t1 = |s: zenoh::sample::Sample| {
        let m: messages::FeaturesMessage = serde_json::from_slice(&s.payload().to_bytes()).unwrap();
        m.t_us
    };
    let mut before = Vec::new();
    while before.len() < 5 {
        before.push(t1(subscriber.recv_timeout(Duration::from_secs(10)).unwrap().expect("features before leaving")));
    }
    drop(subscriber);
    first.close().wait().unwrap();
    std::thread::sleep(Duration::from_millis(300));
    let second = zenoh::open(listen.zenoh_config().unwrap()).wait().unwrap();
    let subscriber = second.declare_subscriber("eventpoint/cam/features").wait().unwrap();
    let mut after = Vec::new();
    while let Some(s) = subscriber.recv_timeout(Duration::from_secs(3)).unwrap() {
        after.push(t1(s));
    }
    let frames = daemon.join().expect("the daemon survives the peer leaving");
    assert!(after.len() >= 5, "received {} frames after rejoining ({} in all)", after.len(), frames);
    assert!(after[0] > *before.last().unwrap(), "new frames, not a replay of old ones");
}

/// The Python subscriber example (PyPI `eclipse-zenoh`, `jsonschema`) against the real
/// daemon: every message it receives matches the shipped JSON Schemas and its zenoh
/// encoding, sequence numbers grow, and matches point at keypoints that exist.
#[test]
fn the_python_subscriber_validates_what_the_daemon_publishes() {
    let _shared = WALL_CLOCK.read().unwrap_or_else(|p| p.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let (endpoint, port) = free_endpoint();
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let subscriber = std::process::Command::new("python3")
        .arg(root.join("docs/examples/subscriber.py"))
        .args(["--listen", &endpoint, "--camera", "py", "--frames", "10", "--timeout-s", "60"])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("python3 (scripts/setup installs eclipse-zenoh and jsonschema)");
    let started = std::time::Instant::now();
    while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
        assert!(started.elapsed() < Duration::from_secs(30), "the Python subscriber did not start listening");
        std::thread::sleep(Duration::from_millis(50));
    }
    let published = camera_daemon(
        dir.path(),
        "py",
        21,
        3_000_000,
        ZenohSection { enabled: true, connect: vec![endpoint], multicast_scouting: false, ..ZenohSection::default() },
    )
    .join()
    .unwrap();
    let out = subscriber.wait_with_output().unwrap();
    let (stdout, stderr) = (String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "{stderr}");
    let summary: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap();
    assert_eq!(summary["complete_frames"], 10, "{summary}");
    assert!(published >= 10, "{published} frames published");
}
