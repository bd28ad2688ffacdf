//! Time surfaces: the timestamp of the latest event per pixel, polarity ignored.

use std::ops::Range;

use super::Window;
use super::frame::GrayFrame;
use crate::events::{EventBatch, SensorSize};

/// `(t − t0) / Δt` of the latest event per pixel, in (0, 1]; 0 where there was none.
pub fn normalized(events: &EventBatch, range: Range<usize>, window: Window, sensor: SensorSize) -> GrayFrame {
    let scale = 1.0 / window.len_us().max(1) as f64;
    surface(events, range, sensor, |t| ((t - window.t0_us + 1) as f64 * scale) as f32)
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
    surface(events, range, sensor, |t| (-((window.t1_us - t) as f64) * inv_tau).exp() as f32)
}

fn surface(events: &EventBatch, range: Range<usize>, sensor: SensorSize, value: impl Fn(i64) -> f32) -> GrayFrame {
    let mut f = GrayFrame::zeros(sensor);
    for i in range {
        let (x, y) = (events.x[i] as usize, events.y[i] as usize);
        if x < f.width && y < f.height {
            f.data[y * f.width + x] = value(events.t_us[i]);
        }
    }
    f
}
