//! `eventpoint run`: the streaming daemon. Its stages run on their own threads joined by
//! bounded queues:
//!
//! ```text
//! source (file replay, paced) → ring buffer → slicer ─[frame queue]→ inference workers
//!     ─[features]→ reorder by frame → tracker → zenoh, callback ─[record queue]→ MCAP
//!     + periodic stats
//! ```
//!
//! Latency is measured from a frame's emission to its results published (zenoh and the
//! callback); the MCAP recorder draws and writes frames after that, on its own thread.
//!
//! The frame queue is where overload shows: with `overload = "drop-oldest"` the oldest
//! waiting frame is dropped and counted ([`crate::queue`]); with `"block"` the source
//! waits, and a replay gives exactly [`crate::pipeline::replay`]'s results. Stopping (the
//! `stop` flag, set by SIGINT/SIGTERM in the CLI) ends the source; every stage then
//! drains and the MCAP file is closed valid.

pub mod config;
#[cfg(feature = "zenoh")]
mod zenoh_source;

use std::ops::ControlFlow;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use serde::Serialize;

pub use config::{DaemonConfig, Overload};

use crate::buffer::{CLOCK_JUMP_AHEAD_US, CLOCK_RESET_BACK_US, EventRing, RingStats};
use crate::encode::{GrayFrame, Window, tencode};
use crate::events::{EventBatch, SensorSize};
use crate::features::pair::{Features, PairParams, extract};
use crate::formats::{EventReader, ReadOptions};
use crate::infer::{Model, SessionOptions};
use crate::pipeline::FrameResult;
use crate::publish::mcap_recorder::{McapRecorder, RecordError};
use crate::queue::drop_oldest;
use crate::slicer::{Slicer, SlicerConfig, SlicerStats};
use crate::track::{Tracker, TrackerParams, TrackerStats};

/// A frame on its way to inference.
struct Frame {
    /// Position in the slicer's output: the tracker takes results in this order.
    seq: u64,
    window: Window,
    events: EventBatch,
    /// When the slicer emitted it (its window had ended).
    emitted: Instant,
    /// Which event clock it is of: counts up at each reset or jump of the clock, where
    /// the tracker starts again (a count rather than a flag on the next frame, which an
    /// overload may drop).
    clock: u64,
}

/// A worker's result for one frame.
struct Inferred {
    frame: Frame,
    features: Features,
    timing: StageTiming,
}

/// Where one frame's time went, ms.
#[derive(Clone, Copy, Debug, Default)]
struct StageTiming {
    queue_wait_ms: f64,
    encode_ms: f64,
    infer_ms: f64,
    postprocess_ms: f64,
    track_ms: f64,
}

/// Median and 99th percentile of each stage's time over the recent frames, ms: what the
/// end-to-end latency is made of.
#[derive(Clone, Debug, Default, Serialize)]
pub struct StageLatencies {
    /// Waiting in the frame queue for a worker, [p50, p99].
    pub queue_wait_ms: [f64; 2],
    /// Tencode frame from the window's events.
    pub encode_ms: [f64; 2],
    /// ONNX Runtime.
    pub infer_ms: [f64; 2],
    /// Keypoints and descriptors from the network outputs.
    pub postprocess_ms: [f64; 2],
    /// Matching, homographies and publishing (zenoh, callback).
    pub track_ms: [f64; 2],
}

/// The most recent frames' latencies (a bounded window, so percentiles follow the
/// present and memory stays flat).
#[derive(Default)]
struct RecentLatencies {
    total_ms: std::collections::VecDeque<f64>,
    stages: std::collections::VecDeque<StageTiming>,
}

impl RecentLatencies {
    fn push(&mut self, total_ms: f64, stages: StageTiming) {
        if self.total_ms.len() == LATENCY_SAMPLES {
            self.total_ms.pop_front();
            self.stages.pop_front();
        }
        self.total_ms.push_back(total_ms);
        self.stages.push_back(stages);
    }

    /// End-to-end [p50, p99] and the per-stage figures.
    fn summary(&self) -> ([f64; 2], StageLatencies) {
        let quantiles = |values: Vec<f64>| {
            let mut v = values;
            v.sort_by(f64::total_cmp);
            [percentile(&v, 0.5), percentile(&v, 0.99)]
        };
        let stage = |f: fn(&StageTiming) -> f64| quantiles(self.stages.iter().map(f).collect());
        let stages = StageLatencies {
            queue_wait_ms: stage(|s| s.queue_wait_ms),
            encode_ms: stage(|s| s.encode_ms),
            infer_ms: stage(|s| s.infer_ms),
            postprocess_ms: stage(|s| s.postprocess_ms),
            track_ms: stage(|s| s.track_ms),
        };
        (quantiles(self.total_ms.iter().copied().collect()), stages)
    }
}

/// Counters and latencies of a run, as the periodic stats line and the final summary.
#[derive(Clone, Debug, Default, Serialize)]
pub struct DaemonStats {
    /// Events read from the source.
    pub events: u64,
    /// Frames that reached the tracker.
    pub frames: u64,
    /// Frames dropped at the inference queue (overload).
    pub dropped_overload: u64,
    /// The ring buffer's counters (overwritten events, clamped times).
    pub ring: RingStats,
    /// The slicer's counters (sparse windows skipped).
    pub slicer: SlicerStats,
    /// The tracker's counters.
    pub tracker: TrackerStats,
    /// Latency from a window's end to its tracked result, median, ms.
    pub latency_p50_ms: f64,
    /// The same, 99th percentile, ms.
    pub latency_p99_ms: f64,
    /// What the latency is made of, stage by stage.
    pub stages: StageLatencies,
    /// Wall time of the run, seconds.
    pub wall_s: f64,
    /// The MCAP file recorded (`[record] mcap`, or the first free numbered file beside it).
    pub recording: Option<std::path::PathBuf>,
    /// What a file source's reader repaired or skipped (its last pass, when looped).
    pub decode: crate::formats::DecodeReport,
}

/// The run of a daemon stopped before anything came (waiting for its router or its first
/// packet): the recording (if configured) is created and closed valid, with nothing in it.
#[cfg(feature = "zenoh")]
fn stopped_before_starting(config: &DaemonConfig, started: Instant) -> Result<DaemonStats, DaemonError> {
    let recording = match &config.record.mcap {
        Some(path) => {
            let recorder = McapRecorder::create_new(path, &config.camera.name)?;
            let path = recorder.path().to_path_buf();
            recorder.finish()?;
            Some(path)
        }
        None => None,
    };
    tracing::info!("stopped before the first event");
    Ok(DaemonStats { recording, wall_s: started.elapsed().as_secs_f64(), ..DaemonStats::default() })
}

/// Why the daemon could not run.
#[derive(Debug, thiserror::Error)]
pub enum DaemonError {
    /// A file source decoded no event at all.
    #[error("{}: no events decoded{}", path.display(), report.losses_note())]
    NoEvents {
        /// The file.
        path: std::path::PathBuf,
        /// What was skipped instead.
        report: crate::formats::DecodeReport,
    },
    /// A zenoh source heard no event packet before its idle timeout.
    #[error(
        "no event packet on `{key}` within {waited_s} s (source.idle_timeout_s): is the publisher running, and on the same zenoh network?"
    )]
    NoPackets {
        /// The key subscribed to.
        key: String,
        /// How long it waited, seconds.
        waited_s: f64,
    },
    /// A bad configuration.
    #[error("configuration: {0}")]
    Config(String),
    /// The source failed.
    #[error(transparent)]
    Read(#[from] crate::formats::ReadError),
    /// The model failed.
    #[error(transparent)]
    Model(#[from] crate::infer::ModelError),
    /// A sink failed.
    #[error(transparent)]
    Record(#[from] RecordError),
}

/// Latencies kept for percentiles (the most recent ones).
const LATENCY_SAMPLES: usize = 4096;

fn percentile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return 0.0;
    }
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
}

/// Events per read batch when the source is paced (real time or a factor).
const PACED_BATCH_EVENTS: usize = 8192;
/// Frames waiting for the MCAP recorder before the tracker waits for it.
const RECORD_QUEUE_FRAMES: usize = 8;

/// Runs the daemon until the source ends or `stop` is set, handing every tracked frame
/// to `on_result`.
pub fn run(
    config: &DaemonConfig,
    stop: Arc<AtomicBool>,
    mut on_result: impl FnMut(&FrameResult),
) -> Result<DaemonStats, DaemonError> {
    config.validate().map_err(DaemonError::Config)?;
    let started = Instant::now();
    let sensor_override = config.source.sensor.as_ref().map(|s| s.parse::<SensorSize>().expect("validated"));
    // Paced replays read in small batches, so events arrive smoothly rather than in bursts.
    let paced = config.source.speed.wall_per_event_s().is_ok_and(|w| w > 0.0);
    let read = ReadOptions {
        format: config.source.format,
        sensor: sensor_override,
        batch_events: if paced { PACED_BATCH_EVENTS } else { ReadOptions::default().batch_events },
        ..ReadOptions::default()
    };
    // One zenoh session for the process, shared by the source and the publisher: two
    // would both listen on `[zenoh] listen` and the second would fail.
    #[cfg(feature = "zenoh")]
    let session = match config.zenoh.enabled || config.source.kind == config::SourceKind::Zenoh {
        true => match config.zenoh.open(&stop).map_err(DaemonError::Config)? {
            Some(session) => Some(session),
            // Stopped while a client waited for its router.
            None => return stopped_before_starting(config, started),
        },
        false => None,
    };
    #[cfg(feature = "zenoh")]
    let mut subscribed = match (&session, config.source.kind) {
        (Some(session), config::SourceKind::Zenoh) => Some(zenoh_source::ZenohSource::on(session, config)?),
        _ => None,
    };
    let sensor = match config.source.kind {
        config::SourceKind::File => EventReader::open(&config.source.path, &read)?.sensor().or(sensor_override),
        #[cfg(feature = "zenoh")]
        config::SourceKind::Zenoh => match (sensor_override, subscribed.as_mut()) {
            (Some(s), _) => Some(s),
            (None, Some(z)) => match z.sensor(&stop) {
                Ok(s) => Some(s),
                // Stopped before anything came: nothing to run, a valid empty recording.
                Err(zenoh_source::FirstPacket::Stopped) => return stopped_before_starting(config, started),
                Err(zenoh_source::FirstPacket::IdleTimeout(waited_s)) => {
                    return Err(DaemonError::NoPackets { key: config.source.key.clone(), waited_s });
                }
                Err(zenoh_source::FirstPacket::Closed) => None,
            },
            (None, None) => None,
        },
        #[cfg(not(feature = "zenoh"))]
        config::SourceKind::Zenoh => None,
    };
    let sensor =
        sensor.ok_or_else(|| DaemonError::Config("the source gives no sensor size: set source.sensor".into()))?;
    let models = (0..config.inference.workers)
        .map(|_| {
            Model::load_or_shipped(
                config.inference.model.as_deref(),
                SessionOptions { intra_threads: config.inference.threads, spinning: config.inference.spinning },
            )
            .map(|(model, _)| model)
        })
        .collect::<Result<Vec<Model>, _>>()?;
    // A new file per run: a restarted service keeps what it recorded before.
    let mut recorder =
        config.record.mcap.as_ref().map(|p| McapRecorder::create_new(p, &config.camera.name)).transpose()?;
    let recording = recorder.as_ref().map(|r| r.path().to_path_buf());
    if let Some(path) = &recording {
        tracing::info!(path = %path.display(), "recording");
    }
    #[cfg(feature = "zenoh")]
    let publisher = match (&session, config.zenoh.enabled) {
        (Some(session), true) => Some(
            crate::publish::zenoh_publisher::ZenohPublisher::on(session, &config.camera.name)
                .map_err(DaemonError::Config)?,
        ),
        _ => None,
    };
    let slicer_config = SlicerConfig {
        period_us: (config.slicer.period_ms * 1e3).round() as i64,
        window_us: (config.slicer.window_ms * 1e3).round() as i64,
        min_events: config.slicer.min_events,
    };
    let mut pair = PairParams::for_model(models[0].info());
    pair.detector.top_k = (config.tracker.max_keypoints > 0).then_some(config.tracker.max_keypoints);
    pair.refine = config.tracker.refine_params();
    let tracker_params = TrackerParams {
        pair,
        min_keyframe_inliers: config.tracker.min_keyframe_inliers,
        guided_radius_px: config.tracker.guided_radius_px as f32,
        min_keyframe_inlier_share: config.tracker.min_keyframe_inlier_percent as f32 / 100.0,
    };
    let wall_per_event_s = config.source.speed.wall_per_event_s().map_err(DaemonError::Config)?;
    let wall_clock = config.slicer.wall_clock(config.source.kind);
    let tick_period = Duration::from_secs_f64(config.slicer.period_ms * 1e-3);
    let shared = Arc::new(Mutex::new(DaemonStats::default()));

    // Frame queue: drop-oldest, or a plain bounded channel whose sender blocks.
    let (drop_tx, drop_rx) = drop_oldest::<Frame>(config.inference.queue_frames);
    let overload_counter = drop_rx.clone();
    let (block_tx, block_rx) = crossbeam_channel::bounded::<Frame>(config.inference.queue_frames);
    let overload = config.inference.overload;
    let (feat_tx, feat_rx) = crossbeam_channel::bounded::<Inferred>(4);
    // Frames the drop-oldest queue dropped, so that the tracker does not wait for them.
    let dropped_frames = Mutex::new(std::collections::BTreeSet::<u64>::new());

    std::thread::scope(|scope| -> Result<DaemonStats, DaemonError> {
        // Source, ring and slicer.
        let source = {
            let (stats, stop) = (shared.clone(), stop.clone());
            let read = read.clone();
            let path = config.source.path.clone();
            let looped = config.source.looped;
            let ring_capacity = config.ring.capacity_events;
            let dropped_frames = &dropped_frames;
            scope.spawn(move || -> Result<(), DaemonError> {
                let ring = EventRing::new(ring_capacity);
                let mut slicer = Slicer::new(slicer_config);
                let (mut batch, mut window_events) = (EventBatch::default(), EventBatch::default());
                let mut t0 = None::<i64>;
                let mut paced_from = None::<(Instant, i64)>;
                let mut shift_us = 0i64;
                // Shared by `feed` and the zenoh loop's wait (a Cell: both hold it).
                let next_tick = std::cell::Cell::new(Instant::now() + tick_period);
                let mut newest_seen = None::<i64>;
                let mut next_seq = 0u64;
                let mut clock = 0u64;
                // Appends a batch (if any), slices due windows and queues their frames;
                // false once the consumer is gone.
                // Slices the windows due by `newest` and queues their frames; false once
                // the consumer is gone.
                let mut slice =
                    |slicer: &mut Slicer, clock: u64, newest: i64, window_events: &mut EventBatch| -> bool {
                        let mut queue = |window: Window, events: EventBatch| {
                            let frame = Frame { seq: next_seq, window, events, emitted: Instant::now(), clock };
                            next_seq += 1;
                            match overload {
                                Overload::DropOldest => {
                                    drop_tx.push_with(frame, |f| {
                                        dropped_frames.lock().expect("dropped frames lock").insert(f.seq);
                                    });
                                    true
                                }
                                Overload::Block => block_tx.send(frame).is_ok(),
                            }
                        };
                        if wall_clock {
                            let now = Instant::now();
                            if now >= next_tick.get() {
                                // Ticks missed while busy are not made up: one frame, then on.
                                next_tick.set((next_tick.get() + tick_period).max(now));
                                if let Some(window) = slicer.frame_ending_at(&ring, newest, window_events) {
                                    return queue(window, window_events.clone());
                                }
                            }
                            return true;
                        }
                        while let Some(window) = slicer.next_frame(&ring, newest, window_events) {
                            if !queue(window, window_events.clone()) {
                                return false;
                            }
                        }
                        true
                    };
                // Appends a batch (if any) one event clock at a time, slicing after each
                // part, so that a clock reset discards only windows already sliced.
                let mut feed = |batch: Option<&EventBatch>, window_events: &mut EventBatch| -> bool {
                    let Some(batch) = batch else {
                        return newest_seen.is_none_or(|newest| slice(&mut slicer, clock, newest, window_events));
                    };
                    stats.lock().expect("stats lock").events += batch.len() as u64;
                    let flow = ring.append_each_clock(batch, |change| {
                        if let Some(t_us) = change.restart_at_us() {
                            tracing::warn!(
                                t_us,
                                "the event clock went back or jumped ahead; slicing and tracking start again"
                            );
                            slicer.restart_at(t_us);
                            clock += 1;
                        }
                        newest_seen = ring.newest_t_us();
                        {
                            // Live counters for the heartbeat.
                            let mut live = stats.lock().expect("stats lock");
                            (live.ring, live.slicer) = (ring.stats(), slicer.stats());
                        }
                        match newest_seen {
                            Some(newest) if !slice(&mut slicer, clock, newest, window_events) => ControlFlow::Break(()),
                            _ => ControlFlow::Continue(()),
                        }
                    });
                    flow.is_continue()
                };
                #[cfg(feature = "zenoh")]
                if let Some(mut z) = subscribed.take() {
                    while !stop.load(Ordering::SeqCst) {
                        let max_wait = if wall_clock {
                            next_tick.get().saturating_duration_since(Instant::now()).max(Duration::from_millis(1))
                        } else {
                            Duration::from_millis(200)
                        };
                        let fed = match z.next_batch(&mut batch, max_wait)? {
                            Some(true) => feed(Some(&batch), &mut window_events),
                            Some(false) => feed(None, &mut window_events),
                            None => break,
                        };
                        if !fed {
                            break;
                        }
                    }
                    let mut s = stats.lock().expect("stats lock");
                    s.ring = ring.stats();
                    s.slicer = slicer.stats();
                    return Ok(());
                }
                'files: loop {
                    let mut reader = EventReader::open(&path, &read)?;
                    let mut last = None;
                    while reader.next_batch(&mut batch)? {
                        if stop.load(Ordering::SeqCst) {
                            break 'files;
                        }
                        batch.shift_time(shift_us);
                        let newest = *batch.t_us.last().expect("non-empty batch");
                        t0.get_or_insert(batch.t_us[0]);
                        // Pacing starts at the first event, and again where the file's
                        // clock goes back or jumps (the ring restarts there too).
                        let new_clock = last.is_some_and(|l: i64| {
                            batch.t_us[0] < l - CLOCK_RESET_BACK_US || batch.t_us[0] > l + CLOCK_JUMP_AHEAD_US
                        });
                        if new_clock || paced_from.is_none() {
                            paced_from = Some((Instant::now(), batch.t_us[0]));
                        }
                        last = Some(newest);
                        if let Some((wall, first)) = paced_from.filter(|_| wall_per_event_s > 0.0) {
                            // Pace on the event clock: this batch is due when its last event is.
                            let due =
                                Duration::from_secs_f64(((newest - first) as f64 * 1e-6 * wall_per_event_s).max(0.0));
                            if let Some(wait) = due.checked_sub(wall.elapsed()) {
                                std::thread::sleep(wait);
                            }
                        }
                        if !feed(Some(&batch), &mut window_events) {
                            break 'files;
                        }
                    }
                    stats.lock().expect("stats lock").decode = reader.report();
                    match (looped, last, t0) {
                        // `end` is already shifted: the next pass starts right after it.
                        (true, Some(end), Some(start)) if !stop.load(Ordering::SeqCst) => shift_us = end - start + 1,
                        _ => break,
                    }
                }
                let mut s = stats.lock().expect("stats lock");
                s.ring = ring.stats();
                s.slicer = slicer.stats();
                // Dropping the senders (on return) ends the worker's stream.
                Ok(())
            })
        };

        // Inference workers, each with its own session.
        let workers: Vec<_> = models
            .into_iter()
            .map(|mut model| {
                let (drop_rx, block_rx, feat_tx, stop) =
                    (drop_rx.clone(), block_rx.clone(), feat_tx.clone(), stop.clone());
                scope.spawn(move || -> Result<(), DaemonError> {
                    let mut gray = GrayFrame::zeros(sensor);
                    let input = model.info().input;
                    loop {
                        let frame = match overload {
                            Overload::DropOldest => drop_rx.recv(),
                            Overload::Block => block_rx.recv().ok(),
                        };
                        let Some(frame) = frame else { break };
                        let started = Instant::now();
                        input.encode_into(&frame.events, 0..frame.events.len(), frame.window, &mut gray);
                        let encoded = Instant::now();
                        let (features, extract_timing) = match extract(&mut model, &gray, &pair) {
                            Ok(out) => out,
                            Err(e) => {
                                // One failing worker stops the daemon rather than leave a gap.
                                stop.store(true, Ordering::SeqCst);
                                return Err(e.into());
                            }
                        };
                        let timing = StageTiming {
                            queue_wait_ms: (started - frame.emitted).as_secs_f64() * 1e3,
                            encode_ms: (encoded - started).as_secs_f64() * 1e3,
                            infer_ms: extract_timing.infer_ms,
                            postprocess_ms: extract_timing.postprocess_ms,
                            track_ms: 0.0,
                        };
                        if feat_tx.send(Inferred { frame, features, timing }).is_err() {
                            break;
                        }
                    }
                    Ok(())
                })
            })
            .collect();
        // The tracker's end of the stream comes when every worker has gone.
        drop((feat_tx, drop_rx, block_rx));

        // The MCAP recorder on its own thread, after the results are published: drawing
        // and writing a frame stays off the latency path. Its queue blocks when full, so
        // a slow disk slows the tracker rather than lose recorded frames.
        let (record_tx, recorder_thread) = match recorder.take() {
            None => (None, None),
            Some(mut recorder) => {
                let (tx, rx) = crossbeam_channel::bounded::<(Frame, FrameResult)>(RECORD_QUEUE_FRAMES);
                let stop = stop.clone();
                let thread = scope.spawn(move || -> Result<(), RecordError> {
                    for (frame, result) in rx {
                        let rgb = tencode::rgb(&frame.events, 0..frame.events.len(), frame.window, sensor);
                        if let Err(e) = recorder.record(&rgb, &result) {
                            stop.store(true, Ordering::SeqCst);
                            return Err(e);
                        }
                    }
                    recorder.finish()
                });
                (Some(tx), Some(thread))
            }
        };

        // Tracker and publishing, on this thread; stats every period.
        let mut tracker = Tracker::new(tracker_params);
        let mut tracker_clock = 0u64;
        let mut recent = RecentLatencies::default();
        let mut last_stats = Instant::now();
        let stats_period = Duration::from_secs_f64(config.stats.period_s);
        let mut track = |inferred: Inferred, recent: &mut RecentLatencies| {
            let Inferred { frame, features, mut timing } = inferred;
            let started = Instant::now();
            if frame.clock != tracker_clock {
                tracker.restart();
                tracker_clock = frame.clock;
            }
            let result = FrameResult::track(&mut tracker, frame.window, frame.events.len(), features);
            #[cfg(feature = "zenoh")]
            if let Some(p) = &publisher
                && let Err(e) = p.frame(&result)
            {
                tracing::warn!(error = %e, "zenoh publish failed");
            }
            on_result(&result);
            timing.track_ms = started.elapsed().as_secs_f64() * 1e3;
            recent.push(frame.emitted.elapsed().as_secs_f64() * 1e3, timing);
            if let Some(tx) = &record_tx {
                // A send fails only once the recorder has stopped on an error, which
                // `stop` and its join report.
                let _ = tx.send((frame, result));
            }
            shared.lock().expect("stats lock").frames += 1;
        };
        // The heartbeat: every counter, every stats period, whether or not frames come.
        let heartbeat = |recent: &RecentLatencies| {
            let mut s = shared.lock().expect("stats lock").clone();
            ([s.latency_p50_ms, s.latency_p99_ms], s.stages) = recent.summary();
            s.dropped_overload = overload_counter.dropped();
            #[cfg(feature = "zenoh")]
            if let Some(p) = &publisher {
                let _ = p.stats(&s);
            }
            tracing::info!(
                events = s.events,
                frames = s.frames,
                dropped_overload = s.dropped_overload,
                ring_overwritten = s.ring.overwritten,
                clock_resets = s.ring.clock_resets,
                skipped_sparse = s.slicer.skipped_sparse,
                skipped_idle = s.slicer.skipped_idle,
                latency_p50_ms = s.latency_p50_ms,
                latency_p99_ms = s.latency_p99_ms,
                infer_p50_ms = s.stages.infer_ms[0],
                "stats"
            );
        };
        // Results in frame order: a finished frame waits for those before it, unless the
        // queue dropped them.
        let mut pending = std::collections::BTreeMap::<u64, Inferred>::new();
        let mut next_seq = 0u64;
        loop {
            let ended = match feat_rx.recv_timeout(Duration::from_millis(100)) {
                Ok(inferred) => {
                    pending.insert(inferred.frame.seq, inferred);
                    false
                }
                Err(crossbeam_channel::RecvTimeoutError::Timeout) => false,
                Err(crossbeam_channel::RecvTimeoutError::Disconnected) => true,
            };
            if last_stats.elapsed() >= stats_period {
                last_stats = Instant::now();
                heartbeat(&recent);
            }
            loop {
                if let Some(inferred) = pending.remove(&next_seq) {
                    track(inferred, &mut recent);
                } else if !dropped_frames.lock().expect("dropped frames lock").remove(&next_seq) {
                    break;
                }
                next_seq += 1;
            }
            if ended {
                // Whatever still waits (behind a frame a failed worker never finished).
                pending.into_values().for_each(|inferred| track(inferred, &mut recent));
                break;
            }
        }
        let source_result = source.join().expect("source thread");
        let worker_results: Vec<_> = workers.into_iter().map(|w| w.join().expect("worker thread")).collect();
        // Closing its queue lets the recorder write what is left and close the file.
        drop(record_tx);
        let record_result = recorder_thread.map_or(Ok(()), |t| t.join().expect("recorder thread"));
        source_result?;
        worker_results.into_iter().collect::<Result<(), _>>()?;
        record_result?;
        let mut s = shared.lock().expect("stats lock").clone();
        s.tracker = tracker.stats();
        s.dropped_overload = overload_counter.dropped();
        ([s.latency_p50_ms, s.latency_p99_ms], s.stages) = recent.summary();
        s.wall_s = started.elapsed().as_secs_f64();
        s.recording = recording;
        for loss in s.decode.losses() {
            tracing::warn!(source = %config.source.path.display(), "{loss}");
        }
        if config.source.kind == config::SourceKind::File && s.events == 0 {
            return Err(DaemonError::NoEvents { path: config.source.path.clone(), report: s.decode });
        }
        Ok(s)
    })
}
