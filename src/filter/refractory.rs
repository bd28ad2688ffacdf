//! The refractory filter: a pixel's event closer in time than the period to the last
//! one it kept is dropped. Bursts of one pixel (a flickering light, a pixel recovering
//! from its own reset) shrink to one event per period; everything else passes.

use super::stamps::{PREFETCH_AHEAD, StampMap};
use crate::events::{EventBatch, SensorSize};

/// The longest refractory period, µs (also the rate budget's).
pub(super) const MAX_PERIOD_US: u32 = 100_000;

/// Keeps at most one event per pixel per period.
pub(super) struct RefractoryFilter {
    last_kept: StampMap,
    period_us: u32,
}

impl RefractoryFilter {
    /// A filter of `sensor` with a period of `period_us` (at most [`MAX_PERIOD_US`]).
    pub(super) fn new(sensor: SensorSize, period_us: u32) -> Self {
        Self { last_kept: StampMap::new(sensor, MAX_PERIOD_US), period_us: period_us.min(MAX_PERIOD_US) }
    }

    /// The period now, µs.
    pub(super) fn period_us(&self) -> u32 {
        self.period_us
    }

    /// Sets the period (the rate budget's refractory thinning adapts it).
    pub(super) fn set_period_us(&mut self, period_us: u32) {
        self.period_us = period_us.min(MAX_PERIOD_US);
    }

    /// Removes the events within the period of their pixel's last kept one; returns how
    /// many.
    pub(super) fn retain(&mut self, batch: &mut EventBatch, width: u16, height: u16) -> usize {
        batch.retain_looking_ahead(PREFETCH_AHEAD, |next, t, x, y, _| {
            if let Some((nx, ny)) = next {
                self.last_kept.prefetch_one(nx, ny);
            }
            self.keep(t, x, y, (width, height))
        })
    }

    /// Whether the event is kept (and if so, stamps its pixel). Events off the sensor
    /// pass (the ROI, or the ring, counts them).
    #[inline(always)]
    pub(super) fn keep(&mut self, t_us: i64, x: u16, y: u16, (width, height): (u16, u16)) -> bool {
        if x >= width || y >= height {
            return true;
        }
        let now = self.last_kept.offset(t_us);
        let i = self.last_kept.index(x, y);
        // Wrapping: an event a little older than the last kept (unsorted input) passes.
        let keep = now.wrapping_sub(self.last_kept.get(i)) >= self.period_us;
        if keep {
            self.last_kept.set(i, now);
        }
        keep
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_pixel_keeps_one_event_per_period() {
        let sensor = SensorSize::new(8, 8);
        let mut filter = RefractoryFilter::new(sensor, 1000);
        let mut batch = EventBatch::default();
        // Pixel (1, 1) every 300 µs for 3 ms; pixel (2, 2) once.
        (0..10).for_each(|k| batch.push_raw(k * 300, 1, 1, true));
        batch.push_raw(2_950, 2, 2, false);
        let removed = filter.retain(&mut batch, sensor.width, sensor.height);
        let kept: Vec<i64> = batch.iter().filter(|e| e.x == 1).map(|e| e.t_us).collect();
        assert_eq!(kept, [0, 1200, 2400]);
        assert_eq!(removed, 7);
        assert!(batch.iter().any(|e| e.x == 2));
    }
}
