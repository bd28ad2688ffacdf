//! The time-window (polarity) frame: which polarity the latest event of each pixel had.

use std::ops::Range;

use super::frame::GrayFrame;
use crate::events::{EventBatch, SensorSize};

/// 1 where the latest event was ON, 0 where it was OFF, 0.5 where there was none.
pub fn polarity(events: &EventBatch, range: Range<usize>, sensor: SensorSize) -> GrayFrame {
    let mut f = GrayFrame::filled(sensor, 0.5);
    for i in range {
        let (x, y) = (events.x[i] as usize, events.y[i] as usize);
        if x < f.width && y < f.height {
            f.data[y * f.width + x] = events.p[i] as f32;
        }
    }
    f
}
