//! Builds the daemon from its config — sources → stages → sinks — and runs it to the end.
//! Components never see the topology: each gets its channels, the [`StatsBoard`] and the
//! [`Shutdown`], and a new source or sink is a module plus a few lines here.

use std::ops::ControlFlow;
use std::sync::Arc;
use std::time::{Duration, Instant};

use tokio::sync::mpsc;

use super::config::SourceKind;
use super::{DaemonConfig, DaemonError, Shutdown};
use crate::encode::binning::Binning;
use crate::encode::tencode;
use crate::events::SensorSize;
use crate::formats::ReadError;
use crate::sink::health::HealthMonitor;
use crate::sink::mcap::{McapRecorder, RecordError};
use crate::sink::stats::{DaemonStats, QueueDepths, StatsBoard};
use crate::source::Ingest;
use crate::source::SourceCounters;
use crate::source::file::FileSource;
use crate::stage::chain::{FeatureExtractor, Frame, FrameMaker, FrameResult, TrackStep};
use crate::stage::infer::{InOrder, Inferred, run_worker};
use crate::stage::queue::{Overload, frame_queue};
use crate::stage::track::Pace;

/// Event batches waiting for the slicer before the source waits.
const INGEST_QUEUE_BATCHES: usize = 16;
/// Inferred frames waiting for the tracker before the workers wait.
const INFERRED_QUEUE_FRAMES: usize = 4;
/// Frames waiting for the MCAP recorder before the tracker waits for it: a slow disk
/// slows tracking rather than lose recorded frames.
const RECORD_QUEUE_FRAMES: usize = 8;
/// How often the tracker, waiting for frames, looks again at frames the queue dropped.
const TRACKER_POLL: Duration = Duration::from_millis(100);

/// The source chosen by `[source] kind`, its sensor known.
enum Source {
    File(FileSource),
    #[cfg(feature = "zenoh")]
    Zenoh(Box<crate::source::zenoh::ZenohSource>),
    #[cfg(feature = "zenoh")]
    Ros2(Box<crate::source::ros2::Ros2Source>),
}

/// What the I/O side holds for the run: the zenoh session and sink.
#[derive(Clone, Default)]
struct Network {
    #[cfg(feature = "zenoh")]
    sink: Option<Arc<crate::sink::zenoh::ZenohSink>>,
    /// The ROS 2 sink (`[ros2] enabled`).
    #[cfg(feature = "zenoh")]
    ros2: Option<Arc<crate::sink::ros2::Ros2Sink>>,
    /// Kept open for the source and the sink.
    #[cfg(feature = "zenoh")]
    _session: Option<zenoh::Session>,
}

impl Network {
    /// Publishes the heartbeat's stats and health on zenoh, and its health on ROS 2,
    /// where those sinks are on (failures logged).
    async fn publish_stats(&self, message: &crate::sink::messages::StatsMessage) {
        #[cfg(feature = "zenoh")]
        {
            if let Some(sink) = &self.sink
                && let Err(e) = sink.stats(message).await
            {
                tracing::warn!(error = %e, "zenoh stats publish failed");
            }
            if let Some(sink) = &self.ros2
                && let Err(e) = sink.health(&crate::sink::messages::HealthMessage::of(message)).await
            {
                tracing::warn!(error = %e, "ROS 2 health publish failed");
            }
        }
        let _ = message;
    }
}

/// Why the daemon returns before its stages start.
enum Early {
    /// Stopped while waiting for the router or the first packet.
    #[cfg_attr(not(feature = "zenoh"), allow(dead_code))]
    Stopped,
    Failed(DaemonError),
}

impl<E: Into<DaemonError>> From<E> for Early {
    fn from(e: E) -> Self {
        Early::Failed(e.into())
    }
}

pub(super) fn run(
    config: &DaemonConfig,
    shutdown: &Shutdown,
    signals: bool,
    mut on_result: impl FnMut(&FrameResult),
) -> Result<DaemonStats, DaemonError> {
    config.validate().map_err(DaemonError::Config)?;
    let started = Instant::now();
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .thread_name("eventpoint-io")
        .enable_all()
        .build()?;
    let _in_runtime = runtime.enter();
    if signals {
        shutdown.on_signals()?;
    }
    let (source, sensor, network) = match runtime.block_on(connect(config, shutdown)) {
        Ok(connected) => connected,
        Err(Early::Stopped) => return stopped_before_starting(config, started),
        Err(Early::Failed(e)) => return Err(e),
    };
    let models = config.inference.load_models()?;
    let tracker_params = config.tracker.params(models[0].info());
    let given = config.tracker.given_points().map_err(|e| DaemonError::Config(e.to_string()))?;
    // A new file per run: a restarted service keeps what it recorded before.
    let recorder = config.record.mcap.as_ref().map(|p| McapRecorder::create_new(p, &config.camera.name)).transpose()?;
    let recording = recorder.as_ref().map(|r| r.path().to_path_buf());
    if let Some(path) = &recording {
        tracing::info!(path = %path.display(), "recording");
    }
    let live_view = match config.foxglove.host_port().map_err(DaemonError::Config)? {
        Some((host, port)) => Some(
            runtime
                .block_on(crate::sink::foxglove::FoxgloveSink::start(&host, port, &config.camera.name, sensor))
                .map_err(DaemonError::Config)?,
        ),
        None => None,
    };
    let board = Arc::new(StatsBoard::default());
    let wall_clock = config.slicer.wall_clock(config.source.kind != SourceKind::File);

    // Sources → slicer.
    let (ingest_tx, mut ingest_rx) = mpsc::channel::<Ingest>(INGEST_QUEUE_BATCHES);
    let source_task = spawn_source(&runtime, source, ingest_tx.clone(), board.source_counters(), shutdown.clone());
    let tick_us = config.slicer.config(sensor).tick_us();
    if wall_clock {
        runtime.spawn(wall_clock_timer(tick_us as f64 / 1e3, ingest_tx, shutdown.clone()));
    } else {
        drop(ingest_tx);
    }
    let queue_frames = config.inference.queue_capacity(tick_us);
    let (frames_tx, frames_rx, dropped) = frame_queue(queue_frames, config.inference.overload);
    let (inferred_tx, inferred_rx) = crossbeam_channel::bounded::<Inferred>(INFERRED_QUEUE_FRAMES);

    // Sinks.
    let congestion_blocks = sink_blocks(config);
    let (network_txs, network_tasks) = spawn_network_sinks(&runtime, &network, board.clone());
    let heartbeat = runtime.spawn(heartbeat(
        Duration::from_secs_f64(config.stats.period_s),
        config.slicer.period_ms,
        config.camera.name.clone(),
        board.clone(),
        network.clone(),
    ));

    let result = std::thread::scope(|scope| -> Result<DaemonStats, DaemonError> {
        // The slicer: batches into the ring, frames out on the event clock or the timer.
        let slicer = {
            let board = board.clone();
            let filters = config.filter_for_pace().build(sensor).map_err(DaemonError::Config)?;
            let mut maker = FrameMaker::new(filters, config.ring.capacity_events, config.slicer.config(sensor));
            scope.spawn(move || {
                while let Some(ingest) = ingest_rx.blocking_recv() {
                    let flow = match ingest {
                        Ingest::Events(arrival) => {
                            maker.set_ros_offset_ns(arrival.ros_offset_ns);
                            maker.set_events_made_at(arrival.made_at);
                            maker.push(&arrival.batch, !wall_clock, |frame| match frames_tx.send(frame) {
                                true => ControlFlow::Continue(()),
                                false => ControlFlow::Break(()),
                            })
                        }
                        Ingest::Tick => match maker.frame_now().is_none_or(|frame| frames_tx.send(frame)) {
                            true => ControlFlow::Continue(()),
                            false => ControlFlow::Break(()),
                        },
                        Ingest::End => ControlFlow::Break(()),
                    };
                    let (filter, ring, slicer) = (maker.filter_stats(), maker.ring_stats(), maker.slicer_stats());
                    let waiting = ingest_rx.len();
                    board.update(|s| {
                        (s.filter, s.ring, s.slicer) = (filter, ring, slicer);
                        s.queues.source_batches = waiting;
                        s.queues.frames = frames_tx.len();
                    });
                    if flow.is_break() {
                        break;
                    }
                }
                // A recording shorter than one window still gives its frame.
                if let Some(frame) = maker.finish() {
                    frames_tx.send(frame);
                    let slicer = maker.slicer_stats();
                    board.update(|s| s.slicer = slicer);
                }
                // Dropping the frame queue's sender ends the workers' stream.
            })
        };

        // Inference workers, each with its own session.
        let workers: Vec<_> = models
            .into_iter()
            .map(|model| {
                let binning = Binning::for_sensor(sensor, config.inference.max_input_megapixels);
                let extractor = FeatureExtractor::new(model, sensor, tracker_params.pair, binning);
                let (frames, out) = (frames_rx.clone(), inferred_tx.clone());
                scope.spawn(move || run_worker(extractor, frames, out, shutdown))
            })
            .collect();
        // The tracker's stream ends when every worker has gone; it keeps an eye on the
        // frames still waiting for the model.
        drop(inferred_tx);
        let waiting_for_model = frames_rx;
        let sheds_work = config.inference.overload == Overload::DropOldest;

        // The MCAP recorder on its own thread: drawing and writing a frame stays off the
        // latency path.
        let (record_tx, recorder_thread) = match recorder {
            None => (None, None),
            Some(mut recorder) => {
                let (tx, rx) = crossbeam_channel::bounded::<(Frame, Arc<FrameResult>)>(RECORD_QUEUE_FRAMES);
                let thread = scope.spawn(move || -> Result<(), RecordError> {
                    for (frame, result) in rx {
                        let rgb = tencode::rgb(&frame.events, 0..frame.events.len(), frame.window, sensor);
                        recorder.record(&rgb, &result).inspect_err(|_| shutdown.trigger())?;
                    }
                    recorder.finish()
                });
                (Some(tx), Some(thread))
            }
        };

        // The Foxglove live view on its own thread; a slow viewer loses frames, counted.
        let (live_tx, live_thread) = match live_view {
            None => (None, None),
            Some(mut sink) => {
                let (tx, rx) =
                    crossbeam_channel::bounded::<(Frame, Arc<FrameResult>)>(crate::sink::foxglove::QUEUE_FRAMES);
                let thread = scope.spawn(move || {
                    for (frame, result) in rx {
                        sink.frame(&frame, &result);
                    }
                    sink
                });
                (Some(tx), Some(thread))
            }
        };

        // The tracker, on this thread (the callback need not be Send), handing each
        // result to the sinks in frame order.
        let mut tracking = TrackStep::new(tracker_params, descriptors_published(config));
        if let Some(given) = given.clone() {
            tracking.follow_given(given);
        }
        let mut track = |inferred: Inferred| {
            let Inferred { frame, features, mut timing } = inferred;
            let started = Instant::now();
            // Behind when frames wait (for the model or for the tracker): under drop-oldest
            // the tracker sheds work (its keyframe pair; further behind, its refinement)
            // rather than let the queue drop frames.
            let waiting = waiting_for_model.len() + inferred_rx.len();
            let pace = match (sheds_work, waiting) {
                (false, _) | (true, 0) => Pace::OnTime,
                (true, 1) => Pace::Behind,
                (true, _) => Pace::FarBehind,
            };
            let Some(mut result) = tracking.track(&frame, features, pace) else {
                // A step: followed, nothing to publish; its time is the tracker's.
                return;
            };
            timing.lag_ms = frame.events_made_at.map(|at| at.elapsed().as_secs_f64() * 1e3);
            result.lag_ms = timing.lag_ms;
            on_result(&result);
            let result = Arc::new(result);
            for tx in &network_txs {
                let queued = match congestion_blocks {
                    true => tx.blocking_send(result.clone()).is_ok(),
                    false => tx.try_send(result.clone()).is_ok(),
                };
                if !queued {
                    board.update(|s| s.unpublished += 1);
                }
            }
            timing.track_ms = started.elapsed().as_secs_f64() * 1e3;
            [timing.match_ms, timing.refine_ms, timing.homography_ms] = tracking.last_pair_ms();
            board.frame_done(frame.made_at.elapsed().as_secs_f64() * 1e3, timing);
            let depths = (
                inferred_rx.len(),
                network_txs.iter().map(|tx| tx.max_capacity() - tx.capacity()).max().unwrap_or(0),
                record_tx.as_ref().map_or(0, |tx| tx.len()),
            );
            board.update(|s| (s.queues.inferred, s.queues.zenoh, s.queues.mcap) = depths);
            if let Some(tx) = &live_tx
                && tx.try_send((frame.clone(), result.clone())).is_err()
            {
                board.update(|s| s.live_view_dropped += 1);
            }
            if let Some(tx) = &record_tx {
                // Fails only once the recorder has stopped on an error, which its join reports.
                let _ = tx.send((frame, result));
            }
        };
        let mut in_order = InOrder::new(dropped.clone());
        loop {
            match inferred_rx.recv_timeout(TRACKER_POLL) {
                Ok(inferred) => in_order.push(inferred, &mut track),
                Err(crossbeam_channel::RecvTimeoutError::Timeout) => in_order.hand_on(&mut track),
                Err(crossbeam_channel::RecvTimeoutError::Disconnected) => break,
            }
        }
        in_order.rest().for_each(&mut track);
        drop(waiting_for_model);

        let slicer_done = slicer.join();
        let worker_results: Vec<_> = workers.into_iter().map(|w| w.join().expect("worker thread")).collect();
        // Closing its queue lets the recorder write what is left and close the file.
        drop(record_tx);
        let record_result = recorder_thread.map_or(Ok(()), |t| t.join().expect("recorder thread"));
        drop(live_tx);
        if let Some(sink) = live_thread.map(|t| t.join().expect("live view thread")) {
            runtime.block_on(sink.stop());
        }
        let source_result = runtime.block_on(source_task).expect("source task");
        slicer_done.expect("slicer thread");
        source_result?;
        worker_results.into_iter().collect::<Result<(), _>>()?;
        record_result?;
        let mut s = board.snapshot();
        s.tracker = tracking.stats();
        Ok(s)
    });
    // Whatever the network sinks still hold is published before the session closes.
    drop(network_txs);
    for task in network_tasks {
        let _ = runtime.block_on(task);
    }
    heartbeat.abort();
    let mut s = result?;
    (s.dropped_overload, s.dropped_steps) = (dropped.count(), dropped.steps());
    s.queues = QueueDepths::default();
    s.wall_s = started.elapsed().as_secs_f64();
    s.recording = recording;
    s.notes = s.slicer.notes(&config.slicer.config(sensor));
    s.notes.extend(s.filter.notes());
    if s.skipped_to_keep_up + s.unread_to_keep_up > 0 {
        let offered = s.events + s.skipped_to_keep_up + s.unread_to_keep_up;
        let share = |n: u64| 100.0 * n as f64 / offered as f64;
        s.notes.push(format!(
            "{} of ~{offered} events ({:.1} %) skipped undecoded and ~{} ({:.1} %) jumped over unread to keep up with the sensor's clock (a stream faster than this host decodes, or than the rate budget)",
            s.skipped_to_keep_up,
            share(s.skipped_to_keep_up),
            s.unread_to_keep_up,
            share(s.unread_to_keep_up),
        ));
    }
    // The zenoh session closes here, after its sinks; a build without zenoh holds nothing.
    #[cfg_attr(not(feature = "zenoh"), allow(clippy::drop_non_drop))]
    drop(network);
    for loss in s.decode.losses() {
        tracing::warn!(source = %config.source.path.display(), "{loss}");
    }
    if config.source.kind == SourceKind::File && s.events == 0 {
        return Err(DaemonError::NoEvents { path: config.source.path.clone(), report: s.decode });
    }
    Ok(s)
}

/// Opens what the config names on the network and the source, and learns the sensor size.
async fn connect(config: &DaemonConfig, shutdown: &Shutdown) -> Result<(Source, SensorSize, Network), Early> {
    #[cfg(not(feature = "zenoh"))]
    let _ = shutdown;
    #[allow(unused_mut)]
    let mut network = Network::default();
    #[cfg(feature = "zenoh")]
    let session = match config.zenoh.enabled || config.ros2.enabled || config.source.kind != SourceKind::File {
        true => Some(config.zenoh.open(shutdown).await.map_err(DaemonError::Config)?.ok_or(Early::Stopped)?),
        false => None,
    };
    #[cfg(feature = "zenoh")]
    if let (Some(session), true) = (&session, config.zenoh.enabled) {
        let sink = crate::sink::zenoh::ZenohSink::on(session, &config.camera.name, &config.zenoh).await;
        network.sink = Some(Arc::new(sink.map_err(DaemonError::Config)?));
    }
    #[cfg(feature = "zenoh")]
    if let (Some(session), true) = (&session, config.ros2.enabled) {
        let sink = crate::sink::ros2::Ros2Sink::on(
            session,
            &config.camera.name,
            &config.ros2,
            config.zenoh.congestion_control,
        )
        .await;
        network.ros2 = Some(Arc::new(sink.map_err(DaemonError::Config)?));
    }
    // The budget holds per second of wall time, the pace the reader keeps; readers skip
    // EVT3 blocks for the budget only where it thins at random, as skipping does.
    let budget_mev_s = match config.filter.thinning {
        crate::filter::Thinning::Random => config.filter.max_rate_mev_s,
        _ => 0.0,
    };
    // A live source whose pipeline blocks it on purpose (every frame wanted) is not late
    // by the camera's clock: only the budget lowers its share then.
    #[cfg(feature = "zenoh")]
    let live_keep_up = || {
        let follows_lateness = config.inference.overload != crate::stage::queue::Overload::Block;
        crate::source::keep_up::LiveKeepUp::new(budget_mev_s, follows_lateness)
    };
    let (source, sensor) = match config.source.kind {
        SourceKind::File => {
            let file = FileSource::new(&config.source, budget_mev_s).map_err(DaemonError::Config)?;
            let sensor = file.sensor()?;
            (Source::File(file), sensor)
        }
        #[cfg(feature = "zenoh")]
        SourceKind::Zenoh => {
            use crate::source::zenoh::{FirstPacket, ZenohSource};
            let session = session.as_ref().expect("a zenoh source opens the session");
            let mut zenoh =
                ZenohSource::on(session, &config.source, live_keep_up()).await.map_err(DaemonError::Config)?;
            // Without `source.sensor`, the first packet says it.
            let sensor = match config.source.sensor_size().map_err(DaemonError::Config)? {
                Some(s) => Some(s),
                None => match zenoh.sensor(shutdown).await {
                    Ok(s) => Some(s),
                    Err(FirstPacket::Stopped) => return Err(Early::Stopped),
                    Err(FirstPacket::IdleTimeout(waited_s)) => {
                        return Err(DaemonError::NoPackets { key: config.source.key.clone(), waited_s }.into());
                    }
                    Err(FirstPacket::Closed) => None,
                },
            };
            (Source::Zenoh(Box::new(zenoh)), sensor)
        }
        #[cfg(feature = "zenoh")]
        SourceKind::Ros2 => {
            let session = session.as_ref().expect("a ros2 source opens the session");
            let mut ros2 = crate::source::ros2::Ros2Source::on(session, &config.source, live_keep_up())
                .await
                .map_err(DaemonError::Config)?;
            let sensor = match config.source.sensor_size().map_err(DaemonError::Config)? {
                Some(s) => Some(s),
                None => match ros2.sensor(shutdown).await {
                    Some(s) => Some(s),
                    None if shutdown.is_triggered() => return Err(Early::Stopped),
                    None => {
                        return Err(DaemonError::NoPackets {
                            key: crate::source::ros2::data_key(
                                config.source.ros_domain_id,
                                config.source.topic.as_deref().unwrap_or_default(),
                            ),
                            waited_s: config.source.idle_timeout_s,
                        }
                        .into());
                    }
                },
            };
            (Source::Ros2(Box::new(ros2)), sensor)
        }
        #[cfg(not(feature = "zenoh"))]
        SourceKind::Zenoh | SourceKind::Ros2 => {
            unreachable!("validated: zenoh and ros2 sources need the zenoh feature")
        }
    };
    #[cfg(feature = "zenoh")]
    {
        network._session = session;
    }
    let sensor =
        sensor.ok_or_else(|| DaemonError::Config("the source gives no sensor size: set source.sensor".into()))?;
    Ok((source, sensor, network))
}

/// Starts the source; it sends [`Ingest::End`] when it ends, however it ends.
fn spawn_source(
    runtime: &tokio::runtime::Runtime,
    source: Source,
    out: mpsc::Sender<Ingest>,
    counters: Arc<SourceCounters>,
    shutdown: Shutdown,
) -> tokio::task::JoinHandle<Result<(), ReadError>> {
    match source {
        Source::File(file) => runtime.spawn_blocking(move || {
            let result = file.run(&out, &counters, &shutdown);
            let _ = out.blocking_send(Ingest::End);
            result
        }),
        #[cfg(feature = "zenoh")]
        Source::Zenoh(zenoh) => runtime.spawn(async move {
            let result = zenoh.run(out.clone(), &counters, &shutdown).await;
            let _ = out.send(Ingest::End).await;
            result
        }),
        #[cfg(feature = "zenoh")]
        Source::Ros2(ros2) => runtime.spawn(async move {
            let result = ros2.run(out.clone(), &counters, &shutdown).await;
            let _ = out.send(Ingest::End).await;
            result
        }),
    }
}

/// The slicer's wall-clock timer: a tick every period (every step, where periods are cut
/// into steps); ticks missed while the slicer was busy are not made up. Ends with the
/// slicer or the shutdown.
async fn wall_clock_timer(period_ms: f64, out: mpsc::Sender<Ingest>, shutdown: Shutdown) {
    let period = Duration::from_secs_f64(period_ms * 1e-3);
    let mut ticks = tokio::time::interval_at(tokio::time::Instant::now() + period, period);
    ticks.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    loop {
        tokio::select! {
            _ = ticks.tick() => if out.send(Ingest::Tick).await.is_err() { return },
            _ = shutdown.triggered() => return,
        }
    }
}

/// The heartbeat: every counter every `period`, whether or not frames come, logged and
/// published on zenoh `stats` when the sink is on.
async fn heartbeat(period: Duration, frame_period_ms: f64, camera: String, board: Arc<StatsBoard>, network: Network) {
    let mut ticks = tokio::time::interval_at(tokio::time::Instant::now() + period, period);
    let (mut monitor, mut lag_mark) = (HealthMonitor::new(frame_period_ms), 0);
    for seq in 0u64.. {
        ticks.tick().await;
        let mut stats = board.snapshot();
        stats.health = monitor.assess(&stats, board.lag_p99_since(&mut lag_mark));
        let health = stats.health.clone();
        board.update(|s| s.health = health);
        StatsBoard::log(&stats);
        network.publish_stats(&crate::sink::messages::StatsMessage::of(&camera, seq, &stats)).await;
    }
}

/// The queues and tasks of the network sinks that are on: zenoh (JSON) and ROS 2.
fn spawn_network_sinks(
    runtime: &tokio::runtime::Runtime,
    network: &Network,
    board: Arc<StatsBoard>,
) -> (Vec<mpsc::Sender<Arc<FrameResult>>>, Vec<tokio::task::JoinHandle<()>>) {
    #[allow(unused_mut)]
    let (mut txs, mut tasks) = (Vec::new(), Vec::new());
    #[cfg(feature = "zenoh")]
    {
        if let Some(sink) = network.sink.clone() {
            let (tx, rx) = mpsc::channel(crate::sink::zenoh::QUEUE_FRAMES);
            txs.push(tx);
            tasks.push(runtime.spawn(sink.run(rx, board.clone())));
        }
        if let Some(sink) = network.ros2.clone() {
            let (tx, rx) = mpsc::channel(crate::sink::zenoh::QUEUE_FRAMES);
            txs.push(tx);
            tasks.push(runtime.spawn(sink.run(rx, board)));
        }
    }
    #[cfg(not(feature = "zenoh"))]
    let _ = (runtime, network, board);
    (txs, tasks)
}

/// Whether the tracker waits for the zenoh sink when its queue is full.
fn sink_blocks(config: &DaemonConfig) -> bool {
    #[cfg(feature = "zenoh")]
    return config.zenoh.congestion_control == crate::runtime::zenoh_session::Congestion::Block;
    #[cfg(not(feature = "zenoh"))]
    {
        let _ = config;
        false
    }
}

/// Whether results carry descriptors (for the zenoh sink).
fn descriptors_published(config: &DaemonConfig) -> bool {
    #[cfg(feature = "zenoh")]
    return config.zenoh.enabled && config.zenoh.descriptors;
    #[cfg(not(feature = "zenoh"))]
    {
        let _ = config;
        false
    }
}

/// The run of a daemon stopped before anything came (waiting for its router or its first
/// packet): the recording (if configured) is created and closed valid, with nothing in it.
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
