//! Where results go. Every sink sends the typed [`messages`]: [`zenoh`] publishes them
//! under `eventpoint/<camera>/{features,matches,homography,stats,health}` (cargo feature
//! `zenoh`), [`mcap`] records them with the Tencode frames to an MCAP log that Foxglove
//! opens, [`foxglove`] serves them live to the Foxglove app, `ros2` publishes them as
//! ROS 2 messages over rmw_zenoh (their definitions, type hashes and CDR:
//! [`crate::formats::ros2_types`]), [`stats`] gathers every component's counters for the
//! heartbeat and [`health`] judges them.

pub mod foxglove;
pub mod health;
pub mod mcap;
pub mod messages;
#[cfg(feature = "zenoh")]
pub mod ros2;
pub mod stats;
#[cfg(feature = "zenoh")]
pub mod zenoh;
