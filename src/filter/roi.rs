//! The region of interest: the rectangles of the sensor the pipeline keeps, as a
//! per-pixel mask (one byte read an event, whatever the number of rectangles).

use serde::{Deserialize, Serialize};

use crate::events::{EventBatch, SensorSize};

/// A rectangle of the sensor, pixels: `[x, y, width, height]` in the config.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(from = "[u16; 4]", into = "[u16; 4]")]
pub struct Rect {
    /// Left column.
    pub x: u16,
    /// Top row.
    pub y: u16,
    /// Columns.
    pub width: u16,
    /// Rows.
    pub height: u16,
}

impl From<[u16; 4]> for Rect {
    fn from([x, y, width, height]: [u16; 4]) -> Self {
        Self { x, y, width, height }
    }
}

impl From<Rect> for [u16; 4] {
    fn from(r: Rect) -> Self {
        [r.x, r.y, r.width, r.height]
    }
}

impl Rect {
    /// Whether the rectangle is not empty and lies on `sensor`.
    pub fn fits(&self, sensor: SensorSize) -> bool {
        self.width > 0
            && self.height > 0
            && self.x as u32 + self.width as u32 <= sensor.width as u32
            && self.y as u32 + self.height as u32 <= sensor.height as u32
    }
}

/// Keeps the events inside any of its rectangles.
pub(super) struct RoiFilter {
    width: usize,
    inside: Vec<bool>,
}

impl RoiFilter {
    /// The mask of `rects` (each fitting `sensor`) on `sensor`.
    pub(super) fn new(sensor: SensorSize, rects: &[Rect]) -> Self {
        let width = sensor.width as usize;
        let mut inside = vec![false; sensor.pixel_count()];
        for r in rects {
            for y in r.y as usize..(r.y + r.height) as usize {
                inside[y * width + r.x as usize..][..r.width as usize].fill(true);
            }
        }
        Self { width, inside }
    }

    /// Removes the events outside; returns how many.
    pub(super) fn retain(&self, batch: &mut EventBatch) -> usize {
        // Events off the sensor (a corrupt packet) are outside too, never an index panic.
        batch.retain(|_, x, y, _| {
            (x as usize) < self.width && self.inside.get(y as usize * self.width + x as usize) == Some(&true)
        })
    }
}
