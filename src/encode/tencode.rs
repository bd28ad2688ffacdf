//! Tencode (paper eq. 3): polarity and time of the latest event per pixel in one frame.
//!
//! For a window of length Δt whose latest event is at `t_max`, an event at `t` sets its
//! pixel to `(255, 255·(t_max − t)/Δt, 0)` if ON and `(0, 255·(t_max − t)/Δt, 255)` if
//! OFF; later events overwrite earlier ones, pixels without events stay black. The green
//! value is truncated to an integer, as an 8-bit image stores it.

use std::ops::Range;

use super::Window;
use super::frame::{GrayFrame, RgbFrame, luma};
use crate::events::{EventBatch, SensorSize};

/// Latest timestamp in `range`, and the green-channel scale `255 / Δt`.
fn time_scale(events: &EventBatch, range: &Range<usize>, window: Window) -> (i64, f32) {
    let t_max = events.t_us[range.clone()].iter().copied().max().unwrap_or(window.t1_us);
    (t_max, 255.0 / window.len_us().max(1) as f32)
}

/// The green value of an event at `t_us`.
#[inline(always)]
fn green(t_max: i64, t_us: i64, scale: f32) -> u8 {
    ((t_max - t_us) as f32 * scale).clamp(0.0, 255.0) as u8
}

/// Tencode in RGB of the events `range` (sorted by time) over `window`.
pub fn rgb(events: &EventBatch, range: Range<usize>, window: Window, sensor: SensorSize) -> RgbFrame {
    let mut frame = RgbFrame::black(sensor);
    rgb_into(events, range, window, &mut frame);
    frame
}

/// As [`rgb`], into an existing black frame (to reuse its allocation).
pub fn rgb_into(events: &EventBatch, range: Range<usize>, window: Window, frame: &mut RgbFrame) {
    let data = &mut frame.data;
    paint(events, range, window, frame.width, frame.height, |pixel, on, g| {
        data[3 * pixel..3 * pixel + 3].copy_from_slice(&if on { [255, g, 0] } else { [0, g, 255] });
    });
}

/// Calls `set(pixel_index, on, green)` for each event of `range` that lies in a
/// `width` × `height` frame, in order, so later events overwrite earlier ones.
#[inline(always)]
fn paint(
    events: &EventBatch,
    range: Range<usize>,
    window: Window,
    width: usize,
    height: usize,
    mut set: impl FnMut(usize, bool, u8),
) {
    let (t_max, scale) = time_scale(events, &range, window);
    let (ts, xs, ys, ps) =
        (&events.t_us[range.clone()], &events.x[range.clone()], &events.y[range.clone()], &events.p[range]);
    for i in 0..ts.len() {
        let (x, y) = (xs[i] as usize, ys[i] as usize);
        if x < width && y < height {
            set(y * width + x, ps[i] != 0, green(t_max, ts[i], scale));
        }
    }
}

/// Tencode as the network's gray input: [`luma`] of the RGB Tencode, computed directly.
pub fn gray(events: &EventBatch, range: Range<usize>, window: Window, sensor: SensorSize) -> GrayFrame {
    let mut frame = GrayFrame::zeros(sensor);
    gray_into(events, range, window, &mut frame);
    frame
}

/// Gray values of an ON and an OFF pixel for each green value.
struct GrayTables {
    on: [f32; 256],
    off: [f32; 256],
}

fn gray_tables() -> &'static GrayTables {
    static TABLES: std::sync::OnceLock<GrayTables> = std::sync::OnceLock::new();
    TABLES.get_or_init(|| GrayTables {
        on: std::array::from_fn(|g| luma(255, g as u8, 0)),
        off: std::array::from_fn(|g| luma(0, g as u8, 255)),
    })
}

/// As [`gray`], into an existing zeroed frame (to reuse its allocation).
pub fn gray_into(events: &EventBatch, range: Range<usize>, window: Window, frame: &mut GrayFrame) {
    let tables = gray_tables();
    let data = &mut frame.data;
    paint(events, range, window, frame.width, frame.height, |pixel, on, g| {
        data[pixel] = if on { tables.on[g as usize] } else { tables.off[g as usize] };
    });
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::events::Event;

    #[test]
    fn follows_equation_3() {
        let sensor = SensorSize::new(4, 2);
        let events: EventBatch = [
            Event { t_us: 1000, x: 0, y: 0, on: true },
            Event { t_us: 1500, x: 1, y: 0, on: false },
            Event { t_us: 1900, x: 0, y: 0, on: false }, // overwrites pixel (0, 0)
            Event { t_us: 2000, x: 3, y: 1, on: true },  // t_max
        ]
        .into_iter()
        .collect();
        let window = Window::starting_at(1000, 1000);
        let f = rgb(&events, 0..4, window, sensor);
        assert_eq!(f.at(0, 0), [0, (255.0 * 100.0 / 1000.0) as u8, 255]);
        assert_eq!(f.at(1, 0), [0, (255.0 * 500.0 / 1000.0) as u8, 255]);
        assert_eq!(f.at(3, 1), [255, 0, 0]);
        assert_eq!(f.at(2, 0), [0, 0, 0]);
        let g = gray(&events, 0..4, window, sensor);
        assert_eq!(g, f.to_gray(), "the direct gray path equals luma of the RGB frame");
    }
}
