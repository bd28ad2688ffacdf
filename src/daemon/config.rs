//! The daemon's configuration (TOML, see `config/default.toml` for every key): the
//! sections of its components, composed. Each component owns its section and checks it;
//! unknown keys are errors, and `validate` names the key of any value out of range.

use std::path::Path;

use serde::{Deserialize, Serialize};

#[cfg(feature = "zenoh")]
pub use crate::runtime::zenoh_session::ZenohSection;
pub use crate::sink::mcap::RecordSection;
pub use crate::sink::stats::StatsSection;
pub use crate::source::{SourceKind, SourceSection, Speed};
pub use crate::stage::infer::InferenceSection;
pub use crate::stage::queue::Overload;
pub use crate::stage::ring::RingSection;
pub use crate::stage::slicer::{SlicerClock, SlicerSection};
pub use crate::stage::track_config::TrackerSection;

/// Everything `eventpoint run` needs.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DaemonConfig {
    /// The camera.
    pub camera: CameraSection,
    /// Where events come from.
    pub source: SourceSection,
    /// What is dropped before the ring: ROI, noise filters, the event-rate budget.
    pub filter: crate::filter::FilterSection,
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
    /// The Foxglove live view.
    pub foxglove: crate::sink::foxglove::FoxgloveSection,
    /// The zenoh session and what the zenoh sink publishes (cargo feature `zenoh`).
    #[cfg(feature = "zenoh")]
    pub zenoh: ZenohSection,
    /// Publishing the results as ROS 2 messages over rmw_zenoh (cargo feature `zenoh`).
    #[cfg(feature = "zenoh")]
    pub ros2: crate::sink::ros2::Ros2Section,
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

impl DaemonConfig {
    /// Reads and validates a TOML file; errors name the file, the key and the line.
    pub fn from_file(path: &Path) -> Result<Self, String> {
        let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
        let config: DaemonConfig = toml::from_str(&text).map_err(|e| format!("{}: {e}", path.display()))?;
        config.validate().map_err(|e| format!("{}: {e}", path.display()))?;
        Ok(config)
    }

    /// `[filter]` as the pace of the source asks: the rate budget is a rate of sensor
    /// time, which a file replayed ×N brings N times as fast, so it is divided by N (the
    /// budget holds per second of wall time, as for a live camera); a replay as fast as
    /// it reads has no real time to keep, and no budget.
    pub fn filter_for_pace(&self) -> crate::filter::FilterSection {
        let mut filter = self.filter.clone();
        if self.source.kind == SourceKind::File {
            filter.max_rate_mev_s *= self.source.speed.wall_per_event_s().unwrap_or(1.0);
        }
        filter
    }

    /// Checks every value, naming the key of the first bad one.
    pub fn validate(&self) -> Result<(), String> {
        if self.camera.name.is_empty() || self.camera.name.contains(['/', '*', '?', '#', '$']) {
            return Err(format!("camera.name = {:?} must be non-empty without / * ? # $", self.camera.name));
        }
        self.source.validate()?;
        self.filter.validate()?;
        self.ring.validate()?;
        self.slicer.validate()?;
        self.inference.validate()?;
        self.tracker.validate()?;
        self.stats.validate()?;
        self.foxglove.host_port()?;
        #[cfg(feature = "zenoh")]
        if self.zenoh.enabled || self.ros2.enabled || self.source.kind != SourceKind::File {
            self.ros2.validate()?;
            self.zenoh.zenoh_config()?;
        }
        Ok(())
    }
}
