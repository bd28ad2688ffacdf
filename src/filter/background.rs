//! The background-activity filter: an event with no event at any of its 8 neighbours
//! within the window before it is dropped as noise. Signal comes from edges, which fire
//! neighbouring pixels in quick succession; background activity (leak, shot noise)
//! fires pixels alone. The same test as dv-processing's `BackgroundActivityNoiseFilter`
//! (every event, kept or not, stamps its pixel; support is strictly within the window).

use super::stamps::{PREFETCH_AHEAD, StampMap};
use crate::events::{EventBatch, SensorSize};

/// The longest support window, µs.
pub(super) const MAX_WINDOW_US: u32 = 1_000_000;

/// Drops events without a recent neighbour.
pub(super) struct BackgroundActivityFilter {
    stamps: StampMap,
    window_us: u32,
}

impl BackgroundActivityFilter {
    /// A filter of `sensor` with a support window of `window_us`.
    pub(super) fn new(sensor: SensorSize, window_us: u32) -> Self {
        let window_us = window_us.min(MAX_WINDOW_US);
        Self { stamps: StampMap::new(sensor, window_us), window_us }
    }

    /// Removes the events without support; returns how many. Events off the sensor pass
    /// (the ROI, or the ring, counts them).
    pub(super) fn retain(&mut self, batch: &mut EventBatch, width: u16, height: u16) -> usize {
        let Self { stamps, window_us } = self;
        let window = *window_us;
        // Reads of the map around each event are what this filter waits on: they are
        // asked for a few events ahead.
        batch.retain_looking_ahead(PREFETCH_AHEAD, |next, t, x, y, _| {
            if let Some((nx, ny)) = next {
                stamps.prefetch_around(nx, ny);
            }
            if x >= width || y >= height {
                return true;
            }
            let now = stamps.offset(t);
            let i = stamps.index(x, y);
            // Each pixel's stamp is the newest event of its 8 neighbours (each event stamps
            // the pixels around it, not its own): one read decides, and the writes do not
            // wait. The same test as the newest of the neighbours' own times. Wrapping:
            // never-set stamps and newer ones (unsorted input) are far off.
            let newest_neighbour = stamps.replace_around(i, now);
            now.wrapping_sub(newest_neighbour) < window
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_event_needs_a_neighbour_within_the_window() {
        let sensor = SensorSize::new(10, 10);
        let mut filter = BackgroundActivityFilter::new(sensor, 1000);
        let mut batch = EventBatch::default();
        batch.push_raw(100, 5, 5, true); // alone: no support
        batch.push_raw(600, 6, 5, true); // beside the first, 500 µs later: kept
        batch.push_raw(700, 6, 5, true); // its own pixel is not support, but (5,5) at 100 is
        batch.push_raw(5_000, 0, 0, true); // a corner, alone
        batch.push_raw(5_500, 9, 9, false); // the far corner, alone
        batch.push_raw(5_900, 1, 1, true); // beside (0,0) at 5000
        batch.push_raw(7_000, 1, 2, true); // beside (1,1) at 5900: 1100 µs, too old
        let removed = filter.retain(&mut batch, sensor.width, sensor.height);
        assert_eq!(batch.t_us, [600, 700, 5_900]);
        assert_eq!(removed, 4);
    }
}
