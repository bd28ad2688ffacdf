//! The streaming daemon: with back-pressure it reproduces the replay exactly; under
//! overload it drops frames and says how many; SIGTERM leaves a valid MCAP; bad
//! configurations name their key.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use eventpoint::SensorSize;
use eventpoint::daemon::{self, DaemonConfig, Overload, config::Speed};
use eventpoint::sim::{Procedural, Scene, SceneConfig};

fn recording(dir: &Path, duration_us: i64) -> PathBuf {
    let sensor = SensorSize::new(160, 120);
    let scene = Scene::new(SceneConfig::procedural(sensor, Procedural::Shapes, 8)).unwrap();
    let (events, _) = scene.simulate(duration_us);
    let path = dir.join("scene.raw");
    eventpoint::formats::write_file(&path, eventpoint::formats::Format::Evt3, Some(sensor), &events).unwrap();
    path
}

fn config(source: &Path, model: &Path) -> DaemonConfig {
    let mut c = DaemonConfig::default();
    c.source.path = source.to_path_buf();
    c.source.speed = Speed::Named("max".into());
    c.inference.model = Some(model.to_path_buf());
    c.inference.threads = 1;
    c.slicer.period_ms = 20.0;
    c.slicer.min_events = 50;
    c
}

#[test]
fn with_back_pressure_the_daemon_gives_exactly_the_replay() {
    let dir = tempfile::tempdir().unwrap();
    let (source, model) = (recording(dir.path(), 400_000), common::probe_model(dir.path()));
    let offline = common::replay_results(&source, &model, 20_000);
    assert!(offline.len() >= 15, "{} frames", offline.len());
    // One worker, and three whose results finish out of order but are tracked in order.
    for workers in [1, 3] {
        let mut c = config(&source, &model);
        c.inference.overload = Overload::Block;
        c.inference.workers = workers;
        let mut online = Vec::new();
        let stats = daemon::run(&c, &daemon::Shutdown::new(), |r| online.push(r.clone())).unwrap();
        assert_eq!(stats.dropped_overload, 0);
        assert_eq!(stats.frames as usize, online.len());
        assert_eq!(online, offline, "{workers} workers");
    }
}

#[test]
fn the_wall_clock_slicer_keeps_its_frame_rate_whatever_the_replay_speed() {
    let dir = tempfile::tempdir().unwrap();
    let (source, model) = (recording(dir.path(), 3_000_000), common::probe_model(dir.path()));
    let mut c = config(&source, &model);
    c.slicer.clock = eventpoint::daemon::config::SlicerClock::Wall;
    c.slicer.period_ms = 100.0;
    // Three seconds of events in one second of wall time: 10 frames, not 30.
    c.source.speed = Speed::Factor(3.0);
    let mut windows = Vec::new();
    let stats = daemon::run(&c, &daemon::Shutdown::new(), |r| windows.push((r.window, r.window_stretched))).unwrap();
    // (The run's wall time also holds start-up: count on the replay's one second.)
    assert!(
        (7..=13).contains(&windows.len()),
        "{} frames for one second of replay at 10 frames/s ({:.2} s in all)",
        windows.len(),
        stats.wall_s
    );
    // Each frame shows the newest 10 ms of events (longer only where the slicer says it
    // stretched a window too sparse to track): ends ~300 ms of event time apart (the
    // median; one late tick on a loaded machine stretches a single step, not the rate).
    assert!(windows.iter().all(|(w, stretched)| w.len_us() == 10_000 || *stretched));
    let windows: Vec<_> = windows.into_iter().map(|(w, _)| w).collect();
    let mut steps_us: Vec<i64> = windows.windows(2).map(|w| w[1].t1_us - w[0].t1_us).collect();
    steps_us.sort_unstable();
    let median_us = steps_us[steps_us.len() / 2];
    assert!((200_000..=400_000).contains(&median_us), "frame ends {steps_us:?} µs apart");
    assert!(steps_us[0] > 100_000, "no tick gave two frames: {steps_us:?}");
}

#[test]
fn a_looped_file_continues_its_clock_without_gaps() {
    let dir = tempfile::tempdir().unwrap();
    let (source, model) = (recording(dir.path(), 200_000), common::probe_model(dir.path()));
    let mut c = config(&source, &model);
    c.source.looped = true;
    c.inference.overload = Overload::Block;
    let stop = daemon::Shutdown::new();
    let mut ends = Vec::new();
    let stopper = stop.clone();
    daemon::run(&c, &stop, |r| {
        ends.push(r.window.t1_us);
        if ends.len() == 40 {
            stopper.trigger();
        }
    })
    .unwrap();
    assert!(*ends.last().unwrap() > 700_000, "four passes of the 200 ms file: {ends:?}");
    // Frames every 20 ms of event time, pass after pass (a window may be skipped as sparse).
    assert!(ends.windows(2).all(|w| w[1] - w[0] <= 60_000), "a gap between passes: {ends:?}");
}

/// A log that starts again (its event clock goes back, as a restarted replay or a camera
/// reset does) is sliced and tracked again from there: the reset is counted, the first
/// frame of the new clock has no earlier frame to match, and the replay agrees.
#[test]
fn a_clock_that_goes_back_restarts_slicing_and_tracking() {
    let dir = tempfile::tempdir().unwrap();
    let sensor = SensorSize::new(160, 120);
    let scene = Scene::new(SceneConfig::procedural(sensor, Procedural::Shapes, 8)).unwrap();
    let (once, _) = scene.simulate(300_000);
    let mut twice = once.clone();
    twice.extend_from(&once);
    // A text log stores each event's own time, so the second copy's clock really starts
    // again (EVT3 would read a smaller time as a rollover of its 24-bit clock).
    let source = dir.path().join("restarted.csv");
    eventpoint::formats::write_file(&source, eventpoint::formats::Format::Csv, Some(sensor), &twice).unwrap();
    // The shipped model, which tracks these scenes (the probe model matches nothing).
    let model = Path::new(env!("CARGO_MANIFEST_DIR")).join("models/eventpoint.onnx");
    let mut c = config(&source, &model);
    c.inference.overload = Overload::Block;
    let mut online = Vec::new();
    let stats = daemon::run(&c, &daemon::Shutdown::new(), |r| online.push(r.clone())).unwrap();
    assert_eq!(stats.ring.clock_resets, 1, "{:?}", stats.ring);
    let reset =
        online.windows(2).position(|w| w[1].window.t1_us < w[0].window.t1_us).expect("a frame of the new clock");
    let (before, after) = (&online[..=reset], &online[reset + 1..]);
    assert!(before.len() >= 12 && after.len() + 1 >= before.len(), "{} then {} frames", before.len(), after.len());
    let first = &after[0];
    assert!(first.homography_to_previous.is_none() && first.keyframe_t_us == first.window.t1_us, "{first:?}");
    assert!(after[1].homography_to_previous.is_some(), "tracking resumes on the new clock");
    // The replay restarts alike (its own defaults: compared by windows, not features).
    let offline = common::replay_results(&source, &model, 20_000);
    let windows = |r: &[eventpoint::stage::chain::FrameResult]| r.iter().map(|f| f.window).collect::<Vec<_>>();
    assert_eq!(windows(&offline), windows(&online));
    assert!(offline[reset + 1].homography_to_previous.is_none());
}

#[test]
fn overload_drops_frames_and_counts_every_one() {
    let dir = tempfile::tempdir().unwrap();
    let source = recording(dir.path(), 600_000);
    // A network much slower than the probe makes inference the bottleneck.
    let slow = dir.path().join("slow.onnx");
    let arch = eventpoint::infer::architecture::Architecture::table1(0.5, 64);
    std::fs::write(&slow, arch.random_onnx(3, 10_000)).unwrap();
    for workers in [1, 2] {
        let mut c = config(&source, &slow);
        c.slicer.period_ms = 5.0;
        c.inference.queue_ms = 0.0;
        c.inference.workers = workers;
        let mut ends = Vec::new();
        let stats = daemon::run(&c, &daemon::Shutdown::new(), |r| ends.push(r.window.t1_us)).unwrap();
        assert!(stats.dropped_overload > 0, "{workers} workers: {stats:?}");
        assert_eq!(stats.frames, ends.len() as u64);
        assert_eq!(
            stats.slicer.frames,
            stats.frames + stats.dropped_overload,
            "{workers} workers: every sliced frame is processed or counted"
        );
        assert!(ends.windows(2).all(|w| w[0] < w[1]), "{workers} workers: frames tracked out of order");
        assert!(stats.stages.infer_ms[0] > 0.0 && stats.latency_p99_ms >= stats.latency_p50_ms, "{stats:?}");
    }
}

#[test]
fn sigterm_mid_stream_drains_and_leaves_a_valid_mcap() {
    let dir = tempfile::tempdir().unwrap();
    let (source, model) = (recording(dir.path(), 3_000_000), common::probe_model(dir.path()));
    let mcap_path = dir.path().join("run.mcap");
    let toml = format!(
        "[source]\npath = {:?}\nspeed = \"realtime\"\n[inference]\nmodel = {:?}\nthreads = 1\n[slicer]\nmin_events = 50\n[record]\nmcap = {:?}\n",
        source, model, mcap_path
    );
    let config_path = dir.path().join("daemon.toml");
    std::fs::write(&config_path, toml).unwrap();
    let mut child = Command::new(env!("CARGO_BIN_EXE_eventpoint"))
        .args(["run", "--config", config_path.to_str().unwrap()])
        .spawn()
        .unwrap();
    std::thread::sleep(std::time::Duration::from_millis(1500));
    let status = Command::new("kill").args(["-TERM", &child.id().to_string()]).status().unwrap();
    assert!(status.success());
    let exit = child.wait().unwrap();
    assert!(exit.success(), "the daemon exits cleanly on SIGTERM: {exit:?}");
    let file = std::fs::File::open(&mcap_path).unwrap();
    let frames = mcap::io::MessageReader::new(std::io::BufReader::new(file))
        .map(|m| m.unwrap())
        .filter(|m| m.channel.topic == "/eventpoint/cam0/features")
        .count();
    assert!((5..55).contains(&frames), "stopped mid-stream after some frames: {frames}");
}

/// A restarted service records into a new file beside the old one, never over it.
#[test]
fn a_restart_never_overwrites_a_recording() {
    let dir = tempfile::tempdir().unwrap();
    let (source, model) = (recording(dir.path(), 200_000), common::probe_model(dir.path()));
    let mut c = config(&source, &model);
    c.record.mcap = Some(dir.path().join("run.mcap"));
    // Every frame recorded, so that the runs' recordings are alike.
    c.inference.overload = Overload::Block;
    let run = || daemon::run(&c, &daemon::Shutdown::new(), |_| {}).unwrap();
    let first = run();
    assert_eq!(first.recording, Some(dir.path().join("run.mcap")));
    let recorded = std::fs::read(dir.path().join("run.mcap")).unwrap();
    let (second, third) = (run(), run());
    assert_eq!(second.recording, Some(dir.path().join("run.1.mcap")));
    assert_eq!(third.recording, Some(dir.path().join("run.2.mcap")));
    assert_eq!(std::fs::read(dir.path().join("run.mcap")).unwrap(), recorded, "the first recording is untouched");
    for path in [second.recording.unwrap(), third.recording.unwrap()] {
        let bytes = std::fs::read(&path).unwrap();
        let frames = mcap::MessageStream::new(&bytes)
            .unwrap()
            .filter(|m| m.as_ref().is_ok_and(|m| m.channel.topic.ends_with("/features")))
            .count();
        assert_eq!(frames as u64, first.frames, "{}", path.display());
    }
}

#[test]
fn bad_configurations_name_the_key() {
    let dir = tempfile::tempdir().unwrap();
    let write = |name: &str, text: &str| {
        let p = dir.path().join(name);
        std::fs::write(&p, text).unwrap();
        p
    };
    let e = DaemonConfig::from_file(&write("a.toml", "[source]\npath = \"x\"\nsped = 1.0\n")).unwrap_err();
    assert!(e.contains("sped") && e.contains("a.toml"), "{e}");
    let e = DaemonConfig::from_file(&write(
        "b.toml",
        "[source]\npath = \"x\"\n[inference]\nmodel = \"m\"\n[slicer]\nperiod_ms = -5\n",
    ))
    .unwrap_err();
    assert!(e.contains("slicer.period_ms"), "{e}");
    let e = DaemonConfig::from_file(&write(
        "c.toml",
        "[source]\npath = \"x\"\nspeed = \"fast\"\n[inference]\nmodel = \"m\"\n",
    ))
    .unwrap_err();
    assert!(e.contains("source.speed"), "{e}");
    let e = DaemonConfig::from_file(&write("d.toml", "[source]\nkind = \"rtsp\"\n")).unwrap_err();
    assert!(e.contains("d.toml") && e.contains("line 2") && e.contains("rtsp") && e.contains("ros2"), "{e}");
    let e =
        DaemonConfig::from_file(&write("e.toml", "[source]\npath = \"x\"\n[zenoh]\ncongestion_control = \"wait\"\n"))
            .unwrap_err();
    assert!(e.contains("e.toml") && e.contains("line 4") && e.contains("wait") && e.contains("block"), "{e}");
    // A model that does not load: an error naming the file, before any event is read.
    let broken = write("broken.onnx", "not an ONNX model");
    let mut c = DaemonConfig::default();
    c.source.path = recording(dir.path(), 100_000);
    c.inference.model = Some(broken.clone());
    let e = daemon::run(&c, &daemon::Shutdown::new(), |_| {}).unwrap_err().to_string();
    assert!(e.contains(broken.to_str().unwrap()), "{e}");
    let shipped =
        DaemonConfig::from_file(Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/config/default.toml"))).unwrap();
    let mut defaults = DaemonConfig::default();
    defaults.source.path = "out/demo/shapes.raw".into();
    assert_eq!(shipped, defaults, "config/default.toml documents the real defaults");
}

/// Real recordings too sparse for the model's 10 ms window (a ROS 2 HD camera at 66 kev/s)
/// or shorter than one frame period (an 8.8 ms Gen4.1 sample) give frames in the default
/// configuration: windows stretched and said so, in the frames and in words.
#[test]
fn sparse_and_short_real_recordings_give_frames() {
    let real = common::real_data();
    for (file, at_least) in [("mcap/ros2_eventpacket_evt3.mcap", 15), ("prophesee/gen41_street_evt3.raw", 1)] {
        let mut c = DaemonConfig::default();
        c.source.path = real.join(file);
        c.source.speed = Speed::Named("max".into());
        c.inference.overload = Overload::Block;
        let mut frames = Vec::new();
        let stats = daemon::run(&c, &daemon::Shutdown::new(), |r| frames.push(r.clone())).unwrap();
        assert!(frames.len() >= at_least, "{file}: {} frames", frames.len());
        assert!(frames.iter().all(|f| !f.keypoints.is_empty()), "{file}: a frame without keypoints");
        assert!(frames.iter().all(|f| f.lag_ms.is_none()), "{file}: as fast as it reads, no real time");
        let stretched = frames.iter().filter(|f| f.window_stretched).count() as u64;
        assert_eq!(stretched, stats.slicer.stretched, "{file}");
        if file.starts_with("mcap") {
            assert!(stretched as usize * 10 >= frames.len() * 9, "{file}: {stretched} of {} stretched", frames.len());
            assert!(stats.notes.iter().any(|n| n.contains("stretched")), "{file}: {:?}", stats.notes);
            // At a fixed window the same stream gives (almost) nothing.
            c.slicer.max_window_ms = c.slicer.window_ms;
            let fixed = daemon::run(&c, &daemon::Shutdown::new(), |_| {}).unwrap();
            assert!(fixed.frames * 4 < stats.frames, "fixed window: {} frames", fixed.frames);
        }
    }
}
