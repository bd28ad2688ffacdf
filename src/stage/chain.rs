//! The one processing chain that `run`, `replay`, `demo` and `eval` share, as three
//! steps, each usable on its own thread:
//!
//! - [`FrameMaker`]: event batches → ring buffer → frames (the slicer's windows), one
//!   event clock at a time, numbered in order;
//! - [`FeatureExtractor`]: a frame → the model's input → ONNX Runtime → keypoints and
//!   descriptors;
//! - [`TrackStep`]: features → the tracker → a [`FrameResult`].
//!
//! [`replay`] runs the three one after another on one thread over a file, as fast as it
//! reads: the reference the streaming daemon (which runs them on its own threads joined
//! by queues) must reproduce.

use std::ops::ControlFlow;
use std::path::Path;
use std::time::Instant;

use ndarray::Array2;
use serde::{Deserialize, Serialize};

use crate::encode::binning::Binning;
use crate::encode::{GrayFrame, NetworkInput, Window};
use crate::events::{EventBatch, SensorSize};
use crate::features::Keypoint;
use crate::features::matching::Descriptors;
use crate::features::pair::{ExtractTiming, Features, PairParams, extract_binned};
use crate::filter::{EventFilters, FilterSection, FilterStats};
use crate::formats::{DecodeReport, EventReader, ReadError, ReadOptions};
use crate::infer::{Model, ModelError};
use crate::stage::carry::{GivenPoints, TrackPoint};
use crate::stage::ring::{EventRing, RingStats};
use crate::stage::slicer::{FrameKind, Slicer, SlicerConfig, SlicerStats};
use crate::stage::track::{Pace, Tracker, TrackerParams, TrackerStats};

/// Settings of a replay.
#[derive(Clone, Debug, PartialEq)]
pub struct ReplayConfig {
    /// What is dropped before the ring.
    pub filter: FilterSection,
    /// Which windows become frames.
    pub slicer: SlicerConfig,
    /// Matching, estimation and keyframes.
    pub tracker: TrackerParams,
    /// Ring-buffer capacity, events.
    pub ring_events: usize,
    /// Sensors with more pixels than this run the model on binned frames
    /// ([`Binning::for_sensor`]), megapixels.
    pub max_input_megapixels: f64,
    /// Points a user asks the tracker to follow.
    pub given: Option<GivenPoints>,
}

impl Default for ReplayConfig {
    fn default() -> Self {
        Self {
            filter: FilterSection::default(),
            slicer: SlicerConfig::default(),
            tracker: TrackerParams::default(),
            ring_events: 4 << 20,
            max_input_megapixels: crate::stage::infer::DEFAULT_MAX_INPUT_MEGAPIXELS,
            given: None,
        }
    }
}

/// A window of events on its way through the chain.
#[derive(Clone, Debug)]
pub struct Frame {
    /// Its number in the chain: one more per frame made, steps included, so the tracker
    /// takes results in this order and a gap is a frame dropped.
    pub seq: u64,
    /// Its number among the published frames (what messages carry as `seq`: a gap is a
    /// published frame dropped); `None` for a step between them ([`FrameKind::Step`]),
    /// which the tracker follows and nothing publishes.
    pub published_seq: Option<u64>,
    /// Which event clock it is of: one more at each reset or jump of the clock, where the
    /// tracker starts again (a count rather than a flag on the next frame, which an
    /// overload may drop).
    pub clock: u64,
    /// Its window.
    pub window: Window,
    /// Whether the window was stretched past the slicer's `window_us` (too few events
    /// to show the scene's structure in that time).
    pub stretched: bool,
    /// The window's events.
    pub events: EventBatch,
    /// When it was made (its window had ended): where latency is measured from.
    pub made_at: Instant,
    /// When its newest events were made (a live or paced source's `source::Arrival::made_at`):
    /// where its lag behind the sensor is measured from.
    pub events_made_at: Option<Instant>,
    /// ROS time minus sensor time, ns, when the source is ROS 2 (packet header stamps).
    pub ros_offset_ns: Option<i64>,
}

/// Makes frames from event batches: appends them to the ring one event clock at a time
/// and slices the windows due, so that a reset of the clock discards only windows
/// already sliced.
pub struct FrameMaker {
    filters: EventFilters,
    /// The batch being filtered (kept for its allocation).
    filtered: EventBatch,
    ring: EventRing,
    slicer: Slicer,
    next_seq: u64,
    next_published_seq: u64,
    clock: u64,
    window_events: EventBatch,
    ros_offset_ns: Option<i64>,
    events_made_at: Option<Instant>,
}

impl FrameMaker {
    /// `filters` before a ring of `ring_events` and a slicer with `slicer` settings.
    pub fn new(filters: EventFilters, ring_events: usize, slicer: SlicerConfig) -> Self {
        Self {
            filters,
            filtered: EventBatch::default(),
            ring: EventRing::new(ring_events),
            slicer: Slicer::new(slicer),
            next_seq: 0,
            next_published_seq: 0,
            clock: 0,
            window_events: EventBatch::default(),
            ros_offset_ns: None,
            events_made_at: None,
        }
    }

    /// When the events pushed next were made (`source::Arrival::made_at`).
    pub fn set_events_made_at(&mut self, at: Option<Instant>) {
        self.events_made_at = at;
    }

    /// The ROS clock against the sensor clock from now on, ns (ROS 2 sources).
    pub fn set_ros_offset_ns(&mut self, offset: Option<i64>) {
        self.ros_offset_ns = offset.or(self.ros_offset_ns);
    }

    /// Appends `batch`. On the event clock (`slice`), hands every window due to
    /// `on_frame`, stopping where it breaks; on the wall clock (`!slice`) only appends,
    /// and [`FrameMaker::frame_now`] makes frames when the timer says.
    pub fn push<B>(
        &mut self,
        batch: &EventBatch,
        slice: bool,
        mut on_frame: impl FnMut(Frame) -> ControlFlow<B>,
    ) -> ControlFlow<B> {
        let batch = match self.filters.any() {
            true => {
                self.filtered.clear();
                self.filtered.extend_from(batch);
                self.filters.apply(&mut self.filtered);
                &self.filtered
            }
            false => batch,
        };
        let Self {
            ring,
            slicer,
            next_seq,
            next_published_seq,
            clock,
            window_events,
            ros_offset_ns,
            events_made_at,
            ..
        } = self;
        ring.append_each_clock(batch, |change| {
            if let Some(t_us) = change.restart_at_us() {
                tracing::warn!(t_us, "the event clock went back or jumped ahead; slicing and tracking start again");
                slicer.restart_at(t_us);
                *clock += 1;
            }
            if !slice {
                return ControlFlow::Continue(());
            }
            let newest = ring.newest_t_us().unwrap_or(i64::MIN);
            while let Some((window, kind)) = slicer.next_frame(ring, newest, window_events) {
                let seqs = (&mut *next_seq, &mut *next_published_seq);
                let stretched = slicer.stretched(window);
                let times = (*ros_offset_ns, *events_made_at);
                on_frame(Self::numbered(seqs, *clock, (window, kind, stretched), window_events, times))?;
            }
            ControlFlow::Continue(())
        })
    }

    /// The wall-clock timer's frame (a tick every [`SlicerConfig::tick_us`]): the newest
    /// window, or `None` when nothing newer came since the last one or it is sparse (both
    /// counted by the slicer).
    pub fn frame_now(&mut self) -> Option<Frame> {
        let newest = self.ring.newest_t_us()?;
        let (window, kind) = self.slicer.frame_ending_at(&self.ring, newest, &mut self.window_events)?;
        let stretched = self.slicer.stretched(window);
        let seqs = (&mut self.next_seq, &mut self.next_published_seq);
        let times = (self.ros_offset_ns, self.events_made_at);
        Some(Self::numbered(seqs, self.clock, (window, kind, stretched), &self.window_events, times))
    }

    fn numbered(
        (next_seq, next_published_seq): (&mut u64, &mut u64),
        clock: u64,
        (window, kind, stretched): (Window, FrameKind, bool),
        events: &EventBatch,
        (ros, events_made_at): (Option<i64>, Option<Instant>),
    ) -> Frame {
        let seq = *next_seq;
        *next_seq += 1;
        let published_seq = (kind == FrameKind::Published).then(|| {
            *next_published_seq += 1;
            *next_published_seq - 1
        });
        Frame {
            seq,
            published_seq,
            clock,
            window,
            stretched,
            events: events.clone(),
            made_at: Instant::now(),
            events_made_at,
            ros_offset_ns: ros,
        }
    }

    /// At the end of the stream: a frame of its last events when it gave none since the
    /// clock (re)started (a recording shorter than one window), unless they are sparse.
    pub fn finish(&mut self) -> Option<Frame> {
        let newest = self.ring.newest_t_us()?;
        let window = self.slicer.last_frame(&self.ring, newest, &mut self.window_events)?;
        let stretched = self.slicer.stretched(window);
        let seqs = (&mut self.next_seq, &mut self.next_published_seq);
        let sliced = (window, FrameKind::Published, stretched);
        let times = (self.ros_offset_ns, self.events_made_at);
        Some(Self::numbered(seqs, self.clock, sliced, &self.window_events, times))
    }

    /// The ring's counters.
    pub fn ring_stats(&self) -> RingStats {
        self.ring.stats()
    }

    /// The slicer's counters.
    pub fn slicer_stats(&self) -> SlicerStats {
        self.slicer.stats()
    }

    /// The filters' counters.
    pub fn filter_stats(&self) -> FilterStats {
        self.filters.stats()
    }
}

/// A frame through the model: its events as the model's input, ONNX Runtime, then
/// keypoints and descriptors. One per inference worker (each has its own session).
pub struct FeatureExtractor {
    model: Model,
    input: NetworkInput,
    /// The window at full resolution: the model's input unbinned, the refinement's
    /// patches either way.
    frame: GrayFrame,
    params: PairParams,
    binning: Binning,
    /// With binning: the window's events binned, and the model's input made of them.
    binned_events: EventBatch,
    binned_frame: GrayFrame,
}

/// Where one extraction's time went, ms.
#[derive(Clone, Copy, Debug, Default)]
pub struct ExtractionTiming {
    /// The model's input from the window's events.
    pub encode_ms: f64,
    /// ONNX Runtime, and keypoints and descriptors from its outputs.
    pub extract: ExtractTiming,
}

impl FeatureExtractor {
    /// An extractor of frames of `sensor` with `model`, detecting and describing by
    /// `params`, the model's input binned by `binning` ([`Binning::for_sensor`]).
    pub fn new(model: Model, sensor: SensorSize, params: PairParams, binning: Binning) -> Self {
        let input = model.info().input;
        let binned_frame = GrayFrame::zeros(binning.input_size(sensor));
        Self {
            model,
            input,
            frame: GrayFrame::zeros(sensor),
            params,
            binning,
            binned_events: EventBatch::default(),
            binned_frame,
        }
    }

    /// The features of `frame`.
    pub fn extract(&mut self, frame: &Frame) -> Result<(Features, ExtractionTiming), ModelError> {
        let started = Instant::now();
        let all = 0..frame.events.len();
        let refined = self.params.refine.is_some();
        if self.binning == Binning::NONE || refined {
            self.input.encode_into(&frame.events, all.clone(), frame.window, &mut self.frame);
        }
        if self.binning != Binning::NONE {
            self.binning.bin_events(&frame.events, all, &mut self.binned_events);
            let binned = 0..self.binned_events.len();
            self.input.encode_into(&self.binned_events, binned, frame.window, &mut self.binned_frame);
        }
        let encode_ms = started.elapsed().as_secs_f64() * 1e3;
        let input = if self.binning == Binning::NONE { &self.frame } else { &self.binned_frame };
        let (features, extract) = extract_binned(&mut self.model, input, &self.frame, self.binning, &self.params)?;
        Ok((features, ExtractionTiming { encode_ms, extract }))
    }
}

/// An earlier frame a result refers to.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct FrameRef {
    /// Its [`Frame::published_seq`].
    pub seq: u64,
    /// Its window's end, µs.
    pub t_us: i64,
}

/// Features → the tracker → a [`FrameResult`], starting again at each new event clock.
pub struct TrackStep {
    tracker: Tracker,
    clock: u64,
    previous: Option<FrameRef>,
    keyframe: Option<FrameRef>,
    keep_descriptors: bool,
    /// Where the newest published pair to the previous frame spent its time, ms.
    last_pair_ms: [f64; 3],
    /// The frame each live track began in, by track id; a track missing from a frame has
    /// ended and is forgotten (its id is never given again).
    births: std::collections::HashMap<u64, FrameRef>,
    /// Points to follow from their start on, until they are.
    given: Option<GivenPoints>,
}

impl TrackStep {
    /// A tracker with `params`; `keep_descriptors` puts each frame's descriptors in its
    /// result (for subscribers that match on their own).
    pub fn new(params: TrackerParams, keep_descriptors: bool) -> Self {
        Self {
            tracker: Tracker::new(params),
            clock: 0,
            previous: None,
            keyframe: None,
            keep_descriptors,
            last_pair_ms: [0.0; 3],
            births: std::collections::HashMap::new(),
            given: None,
        }
    }

    /// Follows `given` from the first published frame at or after its start.
    pub fn follow_given(&mut self, given: GivenPoints) {
        self.given = Some(given);
    }

    /// Where the newest published frame's pair to the previous frame spent its time, ms:
    /// matching, refining the matches, estimating the homography (zeros without one).
    pub fn last_pair_ms(&self) -> [f64; 3] {
        self.last_pair_ms
    }

    /// Tracks `frame`'s features, shedding what `pace` allows ([`Pace`]): the frame's
    /// result when it is published, `None` for a step (followed, not published).
    pub fn track(&mut self, frame: &Frame, features: Features, pace: Pace) -> Option<FrameResult> {
        if frame.clock != self.clock {
            // A new event clock (a log restarted, a camera reset): its frames are
            // unrelated to the ones before.
            self.tracker.restart();
            (self.clock, self.previous, self.keyframe) = (frame.clock, None, None);
            self.births.clear();
        }
        let Some(seq) = frame.published_seq else {
            self.tracker.step(frame.window.t1_us, features);
            return None;
        };
        let this = FrameRef { seq, t_us: frame.window.t1_us };
        let descriptors = match (&features.descriptors, self.keep_descriptors) {
            (Descriptors::Float(d), true) => Some(d.values().clone()),
            _ => None,
        };
        let keypoints = features.keypoints.clone();
        let mut update = self.tracker.update(frame.window.t1_us, features, pace);
        if let Some(given) = self.given.take_if(|g| frame.window.t1_us >= g.start_us) {
            update.tracks.extend(self.tracker.follow_given(&given.points));
        }
        self.last_pair_ms =
            update.to_previous.as_ref().map_or([0.0; 3], |p| [p.match_ms, p.refine_ms, p.homography_ms]);
        let estimate = |p: &Option<crate::features::pair::PairResult>| {
            p.as_ref().and_then(|p| p.homography.as_ref().ok()).map(|h| (h.homography.0, h.inlier_count))
        };
        let (to_previous, to_keyframe) = (estimate(&update.to_previous), estimate(&update.to_keyframe));
        let track_born: Vec<FrameRef> =
            update.track_ids.iter().map(|id| *self.births.entry(*id).or_insert(this)).collect();
        let tracks_born: Vec<FrameRef> =
            update.tracks.iter().map(|t| *self.births.entry(t.track_id).or_insert(this)).collect();
        let alive: std::collections::HashSet<u64> = update.tracks.iter().map(|t| t.track_id).collect();
        self.births.retain(|id, _| alive.contains(id));
        let result = FrameResult {
            seq,
            window: frame.window,
            features_t_us: crate::encode::features_t_us(frame.window, &frame.events.t_us),
            window_stretched: frame.stretched,
            lag_ms: None,
            ros_time_ns: frame.ros_offset_ns.map(|o| frame.window.t1_us * 1000 + o),
            events: frame.events.len(),
            keypoints,
            track_ids: update.track_ids,
            track_born,
            tracks: update.tracks,
            tracks_born,
            descriptors,
            previous: self.previous.filter(|_| update.to_previous.is_some()),
            keyframe: self.keyframe.filter(|_| update.to_keyframe.is_some()),
            homography_to_previous: to_previous.map(|x| x.0),
            inliers_to_previous: to_previous.map_or(0, |x| x.1),
            homography_to_keyframe: to_keyframe.map(|x| x.0),
            keyframe_t_us: update.keyframe_t_us,
            matches_to_previous: FrameMatch::all_of(&update.to_previous),
            matches_to_keyframe: FrameMatch::all_of(&update.to_keyframe),
        };
        self.previous = Some(this);
        if update.new_keyframe || self.keyframe.is_none() {
            self.keyframe = Some(this);
        }
        Some(result)
    }

    /// The tracker's counters.
    pub fn stats(&self) -> TrackerStats {
        self.tracker.stats()
    }
}

/// A match as the tracker used it: keypoint `i` of the earlier frame (the previous frame
/// or the keyframe) is at `(x, y)` in this one, where this frame's keypoint `j` lies,
/// moved by the match refinement when that is on.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct FrameMatch {
    /// Keypoint index in the earlier frame.
    pub i: u32,
    /// Keypoint index in this frame.
    pub j: u32,
    /// Where the match lies in this frame, pixels (the homography is fitted to these).
    pub x: f32,
    /// Where the match lies in this frame, pixels.
    pub y: f32,
    /// Whether the homography keeps it as an inlier (false without a homography).
    pub inlier: bool,
}

impl FrameMatch {
    /// The matches of a tracker pair.
    fn all_of(pair: &Option<crate::features::pair::PairResult>) -> Vec<FrameMatch> {
        let Some(pair) = pair else { return Vec::new() };
        let inliers = pair.homography.as_ref().ok().map(|h| &h.inliers);
        pair.matches
            .iter()
            .zip(&pair.points_b)
            .enumerate()
            .map(|(k, (m, q))| FrameMatch {
                i: m.i as u32,
                j: m.j as u32,
                x: q[0] as f32,
                y: q[1] as f32,
                inlier: inliers.is_some_and(|v| v[k]),
            })
            .collect()
    }
}

/// What one frame gave.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FrameResult {
    /// The frame's [`Frame::published_seq`].
    pub seq: u64,
    /// The frame's window.
    pub window: Window,
    /// When its keypoints' and tracks' positions hold ([`crate::encode::features_t_us`]).
    pub features_t_us: i64,
    /// Whether the window was stretched past the slicer's window length for structure.
    pub window_stretched: bool,
    /// How far behind the sensor's clock the result was handed to the sinks, ms: from
    /// when its newest events were made (the daemon with a live or paced source; `None`
    /// otherwise).
    pub lag_ms: Option<f64>,
    /// The frame's time (its window's end) on the ROS clock, ns since the epoch, when the
    /// events came from ROS 2 packets (their header stamps).
    pub ros_time_ns: Option<i64>,
    /// Events in it.
    pub events: usize,
    /// Keypoints, strongest first.
    pub keypoints: Vec<Keypoint>,
    /// Track id of each keypoint.
    pub track_ids: Vec<u64>,
    /// The frame each keypoint's track began in (this frame, for a track it starts).
    pub track_born: Vec<FrameRef>,
    /// Every live track's point in this frame, carried on by the homography and refined
    /// on the frame ([`crate::stage::carry`]), oldest first.
    pub tracks: Vec<TrackPoint>,
    /// The frame each of those tracks began in.
    pub tracks_born: Vec<FrameRef>,
    /// The keypoints' descriptors [keypoints, D], when asked for ([`TrackStep::new`]).
    #[serde(skip)]
    pub descriptors: Option<Array2<f32>>,
    /// The previous frame, when matched to one.
    pub previous: Option<FrameRef>,
    /// The keyframe, when matched to one.
    pub keyframe: Option<FrameRef>,
    /// Homography from the previous frame's pixels to this frame's, if estimated.
    pub homography_to_previous: Option<[[f64; 3]; 3]>,
    /// Its inliers (0 without one).
    pub inliers_to_previous: usize,
    /// Homography from the keyframe's pixels to this frame's, if estimated.
    pub homography_to_keyframe: Option<[[f64; 3]; 3]>,
    /// The keyframe's window end.
    pub keyframe_t_us: i64,
    /// The matches to the previous frame.
    pub matches_to_previous: Vec<FrameMatch>,
    /// The matches to the keyframe (the same as to the previous frame when that is the
    /// keyframe).
    pub matches_to_keyframe: Vec<FrameMatch>,
}

/// Counters of a replay.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct ReplayStats {
    /// What the filters before the ring dropped.
    pub filter: FilterStats,
    /// The ring buffer's counters.
    pub ring: RingStats,
    /// The slicer's counters.
    pub slicer: SlicerStats,
    /// The tracker's counters.
    pub tracker: TrackerStats,
    /// What the reader repaired or skipped (by kind: e.g. MCAP packets of an encoding
    /// it does not decode), so that nothing is lost silently.
    pub decode: DecodeReport,
}

/// Why a replay stopped.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    /// The file could not be read.
    #[error(transparent)]
    Read(#[from] ReadError),
    /// The model failed.
    #[error(transparent)]
    Model(#[from] ModelError),
    /// The sink failed.
    #[error("{0}")]
    Sink(String),
    /// A setting does not fit the file (an ROI off its sensor).
    #[error("{0}")]
    Config(String),
    /// The file gives no sensor size.
    #[error("{0}: no sensor size in the file; give one in the read options")]
    NoSensor(std::path::PathBuf),
    /// Nothing in the file decoded to an event.
    #[error("{}: no events decoded{}", path.display(), report.losses_note())]
    NoEvents {
        /// The file.
        path: std::path::PathBuf,
        /// What was skipped instead.
        report: DecodeReport,
    },
}

/// Replays `path` through the chain, handing each frame's result (and its window's
/// events) to `sink`; a sink error stops the replay and is returned.
pub fn replay(
    path: &Path,
    read: &ReadOptions,
    model: Model,
    config: &ReplayConfig,
    mut sink: impl FnMut(FrameResult, &EventBatch) -> Result<(), String>,
) -> Result<ReplayStats, ReplayError> {
    let mut reader = EventReader::open(path, read)?;
    let sensor = reader.sensor().ok_or_else(|| ReplayError::NoSensor(path.to_path_buf()))?;
    let filters = config.filter.build(sensor).map_err(ReplayError::Config)?;
    let mut frames = FrameMaker::new(filters, config.ring_events, config.slicer);
    let binning = Binning::for_sensor(sensor, config.max_input_megapixels);
    let mut extractor = FeatureExtractor::new(model, sensor, config.tracker.pair, binning);
    let mut tracking = TrackStep::new(config.tracker, false);
    if let Some(given) = &config.given {
        tracking.follow_given(given.clone());
    }
    let mut batch = EventBatch::default();
    let mut through = |frame: Frame| -> ControlFlow<ReplayError> {
        let features = match extractor.extract(&frame) {
            Ok((features, _)) => features,
            Err(e) => return ControlFlow::Break(e.into()),
        };
        // A replay waits for every stage: nothing to shed.
        let Some(result) = tracking.track(&frame, features, Pace::OnTime) else { return ControlFlow::Continue(()) };
        match sink(result, &frame.events) {
            Ok(()) => ControlFlow::Continue(()),
            Err(e) => ControlFlow::Break(ReplayError::Sink(e)),
        }
    };
    while reader.next_batch(&mut batch)? {
        frames.set_ros_offset_ns(reader.ros_offset_ns());
        if let ControlFlow::Break(e) = frames.push(&batch, true, &mut through) {
            return Err(e);
        }
    }
    if let Some(frame) = frames.finish()
        && let ControlFlow::Break(e) = through(frame)
    {
        return Err(e);
    }
    let (ring, filter, decode) = (frames.ring_stats(), frames.filter_stats(), reader.report());
    if filter.events_in == 0 && ring.appended == 0 {
        return Err(ReplayError::NoEvents { path: path.to_path_buf(), report: decode });
    }
    Ok(ReplayStats { filter, ring, slicer: frames.slicer_stats(), tracker: tracking.stats(), decode })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `n` events, one every `step_us` from `t0_us`.
    fn events(t0_us: i64, n: usize, step_us: i64) -> EventBatch {
        let mut b = EventBatch::default();
        for k in 0..n {
            b.push_raw(t0_us + k as i64 * step_us, (k % 64) as u16, (k / 64 % 48) as u16, k % 2 == 0);
        }
        b
    }

    /// A frame every 10 ms of 5 ms windows, no step cut and no edge rule.
    fn small_slicer() -> SlicerConfig {
        SlicerConfig {
            period_us: 10_000,
            window_us: 5_000,
            max_window_us: 5_000,
            stretch_edge_events: 0,
            min_events: 10,
            min_edge_events: 0,
            max_step_us: 10_000,
        }
    }

    #[test]
    fn frames_are_numbered_in_order_and_a_clock_reset_starts_a_new_clock() {
        let slicer = small_slicer();
        let mut maker = FrameMaker::new(FilterSection::none().build(SensorSize::new(64, 64)).unwrap(), 1 << 16, slicer);
        let mut frames = Vec::new();
        // 100 ms of events, then the clock starts again from 0 (a log replayed again).
        for batch in [events(1_000_000, 1000, 100), events(0, 1000, 100)] {
            let flow: ControlFlow<()> = maker.push(&batch, true, |f| {
                frames.push(f);
                ControlFlow::Continue(())
            });
            assert!(flow.is_continue());
        }
        let before = frames.iter().filter(|f| f.clock == 0).count();
        assert!(before >= 8 && frames.len() >= before + 8, "{before} then {}", frames.len());
        assert!(frames.iter().enumerate().all(|(k, f)| f.seq == k as u64), "numbered without gaps");
        assert!(frames[..before].iter().all(|f| f.clock == 0 && f.window.t1_us > 1_000_000));
        assert!(frames[before..].iter().all(|f| f.clock == 1 && f.window.t1_us < 200_000));
        assert!(frames.iter().all(|f| f.events.t_us.iter().all(|&t| t >= f.window.t0_us && t < f.window.t1_us)));
        assert_eq!(maker.ring_stats().clock_resets, 1);
        assert_eq!(maker.slicer_stats().frames, frames.len() as u64);
    }

    #[test]
    fn on_the_wall_clock_frames_come_only_when_asked_and_only_with_new_events() {
        let slicer = small_slicer();
        let mut maker = FrameMaker::new(FilterSection::none().build(SensorSize::new(64, 64)).unwrap(), 1 << 16, slicer);
        let flow: ControlFlow<()> = maker.push(&events(0, 500, 100), false, |_| panic!("no slicing on the wall clock"));
        assert!(flow.is_continue());
        let frame = maker.frame_now().expect("the newest window");
        assert_eq!(frame.window.t1_us, 49_901);
        assert!(maker.frame_now().is_none(), "nothing newer since");
        assert_eq!(maker.slicer_stats().skipped_idle, 1);
    }
}
