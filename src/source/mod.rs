//! Where events come from. Each source owns its part of `[source]`, learns the sensor
//! size before the stages start, and then sends [`Ingest`] batches to the slicer stage
//! until its end or the daemon's [`crate::runtime::Shutdown`]:
//!
//! - `file`: any event file the readers decode, paced (real time, ×N, max) and looped;
//! - [`zenoh`]: event packets ([`wire`]) published on a zenoh key;
//! - [`ros2`]: a ROS 2 camera's `EventPacket` topic over rmw_zenoh.

pub mod file;
pub mod keep_up;
#[cfg(feature = "zenoh")]
pub mod ros2;
pub mod wire;
#[cfg(feature = "zenoh")]
pub mod zenoh;

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::Mutex;

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use crate::events::EventBatch;
use crate::formats::{DecodeReport, Format};

/// What flows into the slicer stage: from the source, and from the wall-clock timer.
#[derive(Debug)]
pub enum Ingest {
    /// Events from the source.
    Events(Arrival),
    /// The wall-clock timer: make a frame of the newest window now (`slicer.clock = "wall"`).
    Tick,
    /// The source has ended; nothing follows.
    End,
}

/// A batch of events as a source hands it on.
#[derive(Debug)]
pub struct Arrival {
    /// The events, in time order.
    pub batch: EventBatch,
    /// The ROS clock against their sensor clock, ns (ROS 2 sources).
    pub ros_offset_ns: Option<i64>,
    /// When the batch's newest event was made, on this machine's clock: a live source's
    /// receipt of its packet, a paced replay's due time. `None` for a replay as fast as
    /// it reads, which has no real time to fall behind. What a frame's lag is measured
    /// from.
    pub made_at: Option<std::time::Instant>,
}

/// What a zenoh source heard on one key.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
pub struct PacketCounts {
    /// Samples received.
    pub received: u64,
    /// Of which not an event packet we decode (each logged with its reason).
    pub malformed: u64,
    /// Packets that never came: gaps in a ROS 2 publisher's sequence numbers.
    pub lost: u64,
    /// ROS 2 samples whose rmw_zenoh attachment could not be read.
    pub bad_attachments: u64,
    /// ROS 2 samples whose sequence number is not after the one before (decoded anyway).
    pub out_of_order: u64,
    /// ROS 2 samples of an EventPacket type whose hash is not the definition's we decode
    /// (another version of event_camera_msgs; decoded anyway, warned once).
    pub type_hash_mismatches: u64,
}

/// What a source has read and heard so far.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SourceCounts {
    /// Events handed on.
    pub events: u64,
    /// Events a paced replay skipped undecoded to keep up with the sensor's clock, or
    /// because the rate budget would have thinned them anyway.
    pub skipped_to_keep_up: u64,
    /// Events estimated in the bytes a paced replay jumped over unread, when it fell
    /// behind even skipping (from the bytes and the stream's events per byte).
    pub unread_to_keep_up: u64,
    /// What the reader (or a ROS 2 stream's decoder) repaired or skipped.
    pub decode: DecodeReport,
    /// A zenoh or ROS 2 source's packets, by key.
    pub packets: BTreeMap<String, PacketCounts>,
}

/// Where a source counts, shared with whoever reports the run (the daemon's stats
/// board reads it at every heartbeat).
#[derive(Debug, Default)]
pub struct SourceCounters {
    counts: Mutex<SourceCounts>,
}

impl SourceCounters {
    /// Changes the counts.
    pub fn update(&self, change: impl FnOnce(&mut SourceCounts)) {
        change(&mut self.counts.lock().expect("source counters lock"));
    }

    /// The counts now.
    pub fn snapshot(&self) -> SourceCounts {
        self.counts.lock().expect("source counters lock").clone()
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
    /// Event packets on a zenoh key (`eventpoint publish`, see [`wire`]).
    Zenoh,
    /// A ROS 2 `event_camera_msgs/msg/EventPacket` topic over rmw_zenoh (`topic`,
    /// `ros_domain_id`).
    Ros2,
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
    /// The event topic: of a ROS 2 MCAP log or rosbag2 bag with several (absent: the
    /// first), or the one a ros2 source subscribes to (required there).
    pub topic: Option<String>,
    /// The ROS 2 domain of a ros2 source (`ROS_DOMAIN_ID`).
    pub ros_domain_id: u32,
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
            topic: None,
            ros_domain_id: 0,
            speed: Speed::Named("realtime".into()),
            looped: false,
        }
    }
}

impl SourceSection {
    /// Checks every value, naming the key.
    pub fn validate(&self) -> Result<(), String> {
        match self.kind {
            SourceKind::File if self.path.as_os_str().is_empty() => {
                return Err("source.path is required for a file source".into());
            }
            SourceKind::Zenoh if !cfg!(feature = "zenoh") => {
                return Err("source.kind = \"zenoh\" needs the `zenoh` cargo feature".into());
            }
            SourceKind::Zenoh if self.key.is_empty() => return Err("source.key is required".into()),
            SourceKind::Ros2 if !cfg!(feature = "zenoh") => {
                return Err("source.kind = \"ros2\" needs the `zenoh` cargo feature (rmw_zenoh)".into());
            }
            SourceKind::Ros2 if self.topic.as_deref().is_none_or(|t| t.trim_matches('/').is_empty()) => {
                return Err("source.topic is required for a ros2 source, e.g. \"/event_camera/events\"".into());
            }
            SourceKind::Ros2 if self.ros_domain_id > 232 => {
                return Err(format!("source.ros_domain_id = {} must be at most 232", self.ros_domain_id));
            }
            _ => {}
        }
        if !(self.idle_timeout_s.is_finite() && self.idle_timeout_s >= 0.0) {
            return Err(format!("source.idle_timeout_s = {} must be 0 or more", self.idle_timeout_s));
        }
        self.speed.wall_per_event_s()?;
        self.sensor_size()?;
        Ok(())
    }

    /// `source.sensor` parsed (`None` when not given).
    pub fn sensor_size(&self) -> Result<Option<crate::events::SensorSize>, String> {
        self.sensor.as_ref().map(|s| s.parse().map_err(|e| format!("source.sensor: {e}"))).transpose()
    }
}
