//! The daemon's configuration (TOML, see `config/default.toml` for every key). Unknown
//! keys are errors; `validate` names the key of any value out of range.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::formats::Format;

/// Everything `eventpoint run` needs.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DaemonConfig {
    /// The camera.
    pub camera: CameraSection,
    /// Where events come from.
    pub source: SourceSection,
    /// The ring buffer.
    pub ring: RingSection,
    /// Which windows become frames.
    pub slicer: SlicerSection,
    /// The model and its queue.
    pub inference: InferenceSection,
    /// Tracking.
    pub tracker: TrackerSection,
    /// Recording.
    pub record: RecordSection,
    /// Periodic statistics.
    pub stats: StatsSection,
    /// Publishing over zenoh (cargo feature `zenoh`).
    #[cfg(feature = "zenoh")]
    pub zenoh: crate::publish::zenoh_publisher::ZenohSection,
}

/// `[camera]`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CameraSection {
    /// Name used in topics and messages.
    pub name: String,
}

impl Default for CameraSection {
    fn default() -> Self {
        Self { name: "cam0".into() }
    }
}

/// Replay pace of a file source.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Speed {
    /// `"realtime"` or `"max"` (as fast as it reads).
    Named(String),
    /// A factor over real time, e.g. `2.0`.
    Factor(f64),
}

impl Speed {
    /// Wall seconds per event second; 0 for as fast as possible.
    pub fn wall_per_event_s(&self) -> Result<f64, String> {
        match self {
            Speed::Named(n) if n == "realtime" => Ok(1.0),
            Speed::Named(n) if n == "max" => Ok(0.0),
            Speed::Named(n) => Err(format!("source.speed = \"{n}\": use \"realtime\", \"max\" or a factor like 2.0")),
            Speed::Factor(f) if f.is_finite() && *f > 0.0 => Ok(1.0 / f),
            Speed::Factor(f) => Err(format!("source.speed = {f} must be a positive factor")),
        }
    }
}

/// Where events come from.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SourceKind {
    /// An event file, replayed.
    #[default]
    File,
    /// Event packets on a zenoh key (`eventpoint publish`, see `publish::wire`).
    Zenoh,
}

/// `[source]`: an event file replayed, or a zenoh key.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SourceSection {
    /// `"file"` or `"zenoh"`.
    pub kind: SourceKind,
    /// The zenoh key of event packets (kind = "zenoh").
    pub key: String,
    /// Stop when no packet arrived for this long, seconds (kind = "zenoh"; 0 = never).
    pub idle_timeout_s: f64,
    /// The event file (any supported format).
    pub path: PathBuf,
    /// Its format, instead of detecting it.
    pub format: Option<Format>,
    /// Its sensor size `WxH`, where the file has none.
    pub sensor: Option<String>,
    /// Pace.
    pub speed: Speed,
    /// Start again at the end (times continue, shifted by the file's span).
    #[serde(rename = "loop")]
    pub looped: bool,
}

impl Default for SourceSection {
    fn default() -> Self {
        Self {
            kind: SourceKind::File,
            key: "eventpoint/cam0/events".into(),
            idle_timeout_s: 0.0,
            path: PathBuf::new(),
            format: None,
            sensor: None,
            speed: Speed::Named("realtime".into()),
            looped: false,
        }
    }
}

/// `[ring]`.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RingSection {
    /// Capacity, events.
    pub capacity_events: usize,
}

impl Default for RingSection {
    fn default() -> Self {
        Self { capacity_events: 4 << 20 }
    }
}

/// `[slicer]`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SlicerSection {
    /// Time between frames, milliseconds.
    pub period_ms: f64,
    /// Window length Δt, milliseconds.
    pub window_ms: f64,
    /// Windows with fewer events are skipped.
    pub min_events: usize,
    /// Which clock paces frames.
    pub clock: SlicerClock,
}

impl Default for SlicerSection {
    fn default() -> Self {
        Self { period_ms: 50.0, window_ms: 10.0, min_events: 100, clock: SlicerClock::Auto }
    }
}

/// The clock frames are emitted on.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SlicerClock {
    /// `event` for file sources, `wall` for live (zenoh) sources.
    Auto,
    /// A window ends every period of event time: replays give the same frames at any
    /// speed (deterministic).
    Event,
    /// A frame every period of wall time, of the newest Δt of events received: live
    /// sources keep their frame rate whatever the events' timestamps do.
    Wall,
}

impl SlicerSection {
    /// Whether frames follow the wall clock for a source of `kind`.
    pub fn wall_clock(&self, kind: SourceKind) -> bool {
        match self.clock {
            SlicerClock::Auto => kind == SourceKind::Zenoh,
            SlicerClock::Event => false,
            SlicerClock::Wall => true,
        }
    }
}

/// What to do when frames arrive faster than inference.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Overload {
    /// Drop the oldest waiting frame (counted): the live default.
    DropOldest,
    /// Make the source wait: every frame is processed (deterministic replays).
    Block,
}

/// `[inference]`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct InferenceSection {
    /// The ONNX model (absent: the shipped one, built into the binary).
    pub model: Option<PathBuf>,
    /// ONNX Runtime intra-op threads of each worker (0: every core).
    pub threads: usize,
    /// Inference workers, each with its own session; results reach the tracker in frame
    /// order whatever order they finish in.
    pub workers: usize,
    /// Let ONNX Runtime's threads spin between operators and frames: lower and steadier
    /// inference latency, for CPU time the other stages could have used.
    pub spinning: bool,
    /// Frames that may wait for inference.
    pub queue_frames: usize,
    /// Overload policy.
    pub overload: Overload,
}

impl Default for InferenceSection {
    fn default() -> Self {
        Self { model: None, threads: 0, workers: 1, spinning: false, queue_frames: 2, overload: Overload::DropOldest }
    }
}

/// Largest `tracker.guided_radius_px`: past this a prediction constrains little.
const MAX_GUIDED_RADIUS_PX: usize = 256;

/// `[tracker]`.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrackerSection {
    /// Fewest keyframe inliers before the keyframe is replaced.
    pub min_keyframe_inliers: usize,
    /// The keyframe is also replaced when it keeps fewer inliers than this percentage of
    /// the previous-frame pair's.
    pub min_keyframe_inlier_percent: usize,
    /// Keypoints kept per frame, strongest first (0: all): matching cost grows with
    /// the square of the count.
    pub max_keypoints: usize,
    /// Whether matches are refined on the frames' patches before estimation
    /// ([`crate::features::refine`]).
    pub refine: bool,
    /// Half the side of the refinement's patches, pixels of the level compared (the
    /// search runs at half resolution, the last sub-pixel step at full).
    pub refine_patch_radius: usize,
    /// Farthest refinement moves a match along each axis, half-resolution pixels
    /// (twice that in frame pixels).
    pub refine_search_radius: usize,
    /// How far from where the motion so far predicts a match may lie, pixels (0: every
    /// pair matched over the whole frame); see [`crate::track`].
    pub guided_radius_px: usize,
}

impl TrackerSection {
    /// The refinement settings, `None` when off.
    pub fn refine_params(&self) -> Option<crate::features::RefineParams> {
        self.refine.then_some(crate::features::RefineParams {
            patch_radius: self.refine_patch_radius,
            search_radius: self.refine_search_radius,
        })
    }
}

impl Default for TrackerSection {
    fn default() -> Self {
        let refine = crate::features::RefineParams::default();
        Self {
            min_keyframe_inliers: 20,
            min_keyframe_inlier_percent: (crate::track::MIN_KEYFRAME_INLIER_SHARE * 100.0).round() as usize,
            max_keypoints: 1000,
            // On: what lifts the learned features above classical ones; with the shipped
            // strided-stem model it fits beside inference at 20 frames/s on 2 AVX2 cores.
            refine: true,
            refine_patch_radius: refine.patch_radius,
            refine_search_radius: refine.search_radius,
            guided_radius_px: crate::track::GUIDED_RADIUS_PX as usize,
        }
    }
}

/// `[record]`.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RecordSection {
    /// Record frames, keypoints and features to this MCAP file.
    pub mcap: Option<PathBuf>,
}

/// `[stats]`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct StatsSection {
    /// Seconds between statistics heartbeats (log line and zenoh `stats`), sent whether or
    /// not frames come.
    pub period_s: f64,
}

impl Default for StatsSection {
    fn default() -> Self {
        Self { period_s: 1.0 }
    }
}

impl DaemonConfig {
    /// Reads and validates a TOML file; errors name the file, the key and the line.
    pub fn from_file(path: &Path) -> Result<Self, String> {
        let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
        let config: DaemonConfig = toml::from_str(&text).map_err(|e| format!("{}: {e}", path.display()))?;
        config.validate().map_err(|e| format!("{}: {e}", path.display()))?;
        Ok(config)
    }

    /// Checks every value, naming the key of the first bad one.
    pub fn validate(&self) -> Result<(), String> {
        match self.source.kind {
            SourceKind::File if self.source.path.as_os_str().is_empty() => {
                return Err("source.path is required for a file source".into());
            }
            SourceKind::Zenoh if !cfg!(feature = "zenoh") => {
                return Err("source.kind = \"zenoh\" needs the `zenoh` cargo feature".into());
            }
            SourceKind::Zenoh if self.source.key.is_empty() => return Err("source.key is required".into()),
            _ => {}
        }
        if !(self.source.idle_timeout_s.is_finite() && self.source.idle_timeout_s >= 0.0) {
            return Err(format!("source.idle_timeout_s = {} must be 0 or more", self.source.idle_timeout_s));
        }
        if self.inference.model.as_ref().is_some_and(|m| m.as_os_str().is_empty()) {
            return Err("inference.model is empty: name a model file, or leave the key out for the built-in one".into());
        }
        self.source.speed.wall_per_event_s()?;
        if let Some(s) = &self.source.sensor {
            s.parse::<crate::SensorSize>().map_err(|e| format!("source.sensor: {e}"))?;
        }
        let positive = [
            ("slicer.period_ms", self.slicer.period_ms),
            ("slicer.window_ms", self.slicer.window_ms),
            ("stats.period_s", self.stats.period_s),
        ];
        for (key, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("{key} = {v} must be positive"));
            }
        }
        if self.ring.capacity_events == 0 {
            return Err("ring.capacity_events must be at least 1".into());
        }
        if self.inference.queue_frames == 0 {
            return Err("inference.queue_frames must be at least 1".into());
        }
        if self.inference.workers == 0 {
            return Err("inference.workers must be at least 1".into());
        }
        if self.tracker.refine_patch_radius == 0 {
            return Err("tracker.refine_patch_radius must be at least 1".into());
        }
        let max_search = crate::features::refine::MAX_SEARCH_RADIUS;
        if self.tracker.min_keyframe_inlier_percent > 100 {
            return Err(format!(
                "tracker.min_keyframe_inlier_percent = {} must be at most 100",
                self.tracker.min_keyframe_inlier_percent
            ));
        }
        if self.tracker.guided_radius_px > MAX_GUIDED_RADIUS_PX {
            return Err(format!(
                "tracker.guided_radius_px = {} must be at most {MAX_GUIDED_RADIUS_PX} (0 turns guided matching off)",
                self.tracker.guided_radius_px
            ));
        }
        if self.tracker.refine_search_radius > max_search {
            return Err(format!(
                "tracker.refine_search_radius = {} must be at most {max_search}",
                self.tracker.refine_search_radius
            ));
        }
        #[cfg(feature = "zenoh")]
        if self.zenoh.enabled {
            self.zenoh.zenoh_config()?;
        }
        if self.camera.name.is_empty() || self.camera.name.contains(['/', '*', '?', '#', '$']) {
            return Err(format!("camera.name = {:?} must be non-empty without / * ? # $", self.camera.name));
        }
        Ok(())
    }
}
