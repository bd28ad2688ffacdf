//! Evaluation against exact ground truth (simulated planar scenes).
//!
//! [`metrics`] holds the measures of the paper's planar protocol (Sec. 4, HVGA ATIS) and
//! of SuperPoint's homography benchmark, computed from one frame pair; [`planar`] runs
//! the planar protocol over simulated scenes and tabulates it ([`plot`] charts it);
//! [`rpg`] makes qualitative pictures on real recordings; [`baseline`] runs ORB, SIFT,
//! ECC and, with [`corners`], the paper's event-corner detectors; [`track`] runs the
//! daemon itself over simulated sequences and scores what it publishes; [`denoise`] scores
//! the noise filters on labelled streams.

pub mod baseline;
pub mod corners;
pub mod denoise;
#[cfg(feature = "dsec")]
pub mod dsec;
pub mod feature_age;
pub mod klt;
pub mod metrics;
pub mod ncaltech;
pub mod planar;
pub mod plot;
pub mod rpg;
pub mod track;
pub mod track_summary;

use crate::encode::{GrayFrame, Window, tencode};
use crate::events::{EventBatch, SensorSize};

/// One window of events as every evaluated method takes it: the events themselves (for
/// the event-corner baselines) and their Tencode frame (for the model and the
/// frame-based baselines).
pub struct EvalFrame<'a> {
    /// The sequence's events, sorted by time (the window's and those before it).
    pub events: &'a EventBatch,
    /// The frame's window.
    pub window: Window,
    /// The sensor.
    pub sensor: SensorSize,
    /// The window's Tencode frame.
    pub tencode: GrayFrame,
}

impl<'a> EvalFrame<'a> {
    /// The frame of `window` in `events`, with its Tencode frame.
    pub fn new(events: &'a EventBatch, window: Window, sensor: SensorSize) -> Self {
        let tencode = tencode::gray(events, events.window(window.t0_us, window.t1_us), window, sensor);
        Self { events, window, sensor, tencode }
    }
}
