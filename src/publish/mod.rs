//! Sinks: where results go. [`mcap_recorder`] writes MCAP logs that Foxglove opens.

pub mod mcap_recorder;
