//! Where results go. Every sink sends the typed [`messages`]: [`zenoh`] publishes them
//! under `eventpoint/<camera>/{features,matches,homography,stats}` (cargo feature
//! `zenoh`), [`mcap`] records them with the Tencode frames to an MCAP log that Foxglove
//! opens, [`stats`] gathers every component's counters for the heartbeat.

pub mod mcap;
pub mod messages;
pub mod stats;
#[cfg(feature = "zenoh")]
pub mod zenoh;
