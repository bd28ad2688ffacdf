//! Time surfaces: the timestamp of the latest event per pixel, polarity ignored.

use std::ops::Range;

use super::Window;
use super::frame::GrayFrame;
use crate::events::{EventBatch, SensorSize};

/// `(t − t0) / Δt` of the latest event per pixel, in (0, 1]; 0 where there was none.
pub fn normalized(events: &EventBatch, range: Range<usize>, window: Window, sensor: SensorSize) -> GrayFrame {
    let mut f = GrayFrame::zeros(sensor);
    normalized_into(events, range, window, &mut f);
    f
}

/// As [`normalized`], into an existing frame (to reuse its allocation; every pixel is
/// written).
pub fn normalized_into(events: &EventBatch, range: Range<usize>, window: Window, frame: &mut GrayFrame) {
    let scale = 1.0 / window.len_us().max(1) as f64;
    frame.data.fill(0.0);
    paint(events, range, frame, |t| ((t - window.t0_us + 1) as f64 * scale) as f32);
}

/// `exp(−(t1 − t) / τ)` of the latest event per pixel; 0 where there was none.
pub fn exponential(
    events: &EventBatch,
    range: Range<usize>,
    window: Window,
    sensor: SensorSize,
    tau_us: f64,
) -> GrayFrame {
    let inv_tau = 1.0 / tau_us.max(1e-9);
    let mut f = GrayFrame::zeros(sensor);
    paint(events, range, &mut f, |t| (-((window.t1_us - t) as f64) * inv_tau).exp() as f32);
    f
}

/// Writes `value(t)` of each event at its pixel, in order (the latest event wins).
fn paint(events: &EventBatch, range: Range<usize>, f: &mut GrayFrame, value: impl Fn(i64) -> f32) {
    for i in range {
        let (x, y) = (events.x[i] as usize, events.y[i] as usize);
        if x < f.width && y < f.height {
            f.data[y * f.width + x] = value(events.t_us[i]);
        }
    }
}
