//! The time-window (polarity) frame: which polarity the latest event of each pixel had.

use std::ops::Range;

use super::frame::GrayFrame;
use crate::events::{EventBatch, SensorSize};

/// 1 where the latest event was ON, 0 where it was OFF, 0.5 where there was none.
pub fn polarity(events: &EventBatch, range: Range<usize>, sensor: SensorSize) -> GrayFrame {
    let mut f = GrayFrame::zeros(sensor);
    polarity_into(events, range, &mut f);
    f
}

/// As [`polarity`], into an existing frame (to reuse its allocation; every pixel is
/// written).
pub fn polarity_into(events: &EventBatch, range: Range<usize>, f: &mut GrayFrame) {
    f.data.fill(0.5);
    for i in range {
        let (x, y) = (events.x[i] as usize, events.y[i] as usize);
        if x < f.width && y < f.height {
            f.data[y * f.width + x] = events.p[i] as f32;
        }
    }
}
