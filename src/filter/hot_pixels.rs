//! Hot pixels, learnt from their rates as the stream goes: a pixel firing far more
//! often than the pixels around the scene (at least `RATE_FACTOR` times the mean of
//! the active pixels, and at least the configured rate) is hot, and its events are
//! dropped. A pixel must keep it up: one over the threshold in a learning period is a
//! candidate, and a candidate that crosses it again in the next period turns hot at once
//! (a high-contrast edge fires a burst of events as it passes, never period after
//! period); each period's counts decide the next one's candidates and hot pixels, so a
//! pixel that heals is let back in. The first period is short (`FIRST_PERIOD_US`) and
//! each next one twice as long up to the configured one, so that a stream's hot pixels
//! are found within its first ~150 ms.

use super::stamps::{PREFETCH_AHEAD, prefetch};
use crate::events::{EventBatch, SensorSize};

/// How many times the mean active pixel's rate a hot pixel fires at least: signal pixels
/// on the busiest edges stay well below it (a moving edge fires a pixel a few times as it
/// passes), a stuck or flickering pixel far above.
pub(super) const RATE_FACTOR: f64 = 10.0;

/// A pixel's cell: its count this period in the low 14 bits, whether it was over the
/// threshold in the last period (a candidate) and whether it is hot in the top two (one
/// random access an event rather than three).
const HOT: u16 = 1 << 15;
const CANDIDATE: u16 = 1 << 14;
const COUNT: u16 = CANDIDATE - 1;

/// The first learning period, µs.
const FIRST_PERIOD_US: i64 = 50_000;

/// Drops the events of pixels firing far above the rest.
pub(super) struct HotPixelFilter {
    width: usize,
    /// Per pixel: [`COUNT`], [`CANDIDATE`] and [`HOT`].
    cells: Vec<u16>,
    hot_count: usize,
    /// The configured learning period, µs, and the current one (shorter at the start).
    learn_us: i64,
    period_us: i64,
    min_rate_hz: f64,
    /// End of the current learning period, µs (`None` before the first event).
    period_end_us: Option<i64>,
    /// Events within a period from which a pixel is hot.
    threshold: u16,
}

impl HotPixelFilter {
    /// A filter of `sensor` relearning every `learn_us`, calling hot no pixel below
    /// `min_rate_hz`.
    pub(super) fn new(sensor: SensorSize, learn_us: i64, min_rate_hz: f64) -> Self {
        let n = sensor.pixel_count();
        let mut filter = Self {
            width: sensor.width as usize,
            cells: vec![0; n],
            hot_count: 0,
            learn_us: learn_us.max(1),
            period_us: learn_us.clamp(1, FIRST_PERIOD_US),
            min_rate_hz,
            period_end_us: None,
            threshold: u16::MAX,
        };
        filter.threshold = filter.count_at(min_rate_hz);
        filter
    }

    /// Pixels hot now.
    pub(super) fn hot_count(&self) -> usize {
        self.hot_count
    }

    /// Events in one period at `rate_hz`, at least 2 (one event is no rate).
    fn count_at(&self, rate_hz: f64) -> u16 {
        (rate_hz * self.period_us as f64 * 1e-6).ceil().clamp(2.0, COUNT as f64) as u16
    }

    /// Removes hot pixels' events; returns how many.
    pub(super) fn retain(&mut self, batch: &mut EventBatch) -> usize {
        batch.retain_looking_ahead(PREFETCH_AHEAD, |next, t, x, y, _| {
            if let Some((nx, ny)) = next {
                prefetch(&self.cells, ny as usize * self.width + nx as usize);
            }
            self.keep(t, x, y)
        })
    }

    #[inline(always)]
    fn keep(&mut self, t_us: i64, x: u16, y: u16) -> bool {
        match self.period_end_us {
            Some(end) if t_us < end && t_us >= end - self.period_us => {}
            Some(end) if t_us >= end => self.learn(t_us),
            // The first event, or time went back (a new clock): a period starts here.
            _ => self.period_end_us = Some(t_us + self.period_us),
        }
        if x as usize >= self.width {
            return true; // off the sensor: the ring counts it
        }
        let i = y as usize * self.width + x as usize;
        let Some(cell) = self.cells.get_mut(i) else { return true };
        let count = ((*cell & COUNT) + 1).min(COUNT);
        let was_hot = *cell & HOT != 0;
        let hot = was_hot || (*cell & CANDIDATE != 0 && count >= self.threshold);
        self.hot_count += (hot && !was_hot) as usize;
        *cell = count | (*cell & CANDIDATE) | if hot { HOT } else { 0 };
        !hot
    }

    /// Ends the learning period before `t_us`: the hot pixels of the next one are those
    /// of this one's counts.
    #[cold]
    fn learn(&mut self, t_us: i64) {
        // The mean of the active pixels that are not hot already: a thousand hot pixels
        // must not raise the bar above themselves.
        let below = self.threshold;
        let (active, total) = self
            .cells
            .iter()
            .map(|&c| c & COUNT)
            .filter(|&c| c > 0 && c < below)
            .fold((0u64, 0u64), |(n, sum), c| (n + 1, sum + c as u64));
        let mean = if active == 0 { 0.0 } else { total as f64 / active as f64 };
        let by_mean = (mean * RATE_FACTOR).ceil().min(COUNT as f64) as u16;
        let passed_us = self.period_us;
        self.threshold = self.count_at(self.min_rate_hz).max(by_mean);
        // Each pixel's state for the next period, its count back to 0: over the threshold
        // again, a candidate turns (or stays) hot; over it once, a pixel is a candidate.
        let threshold = self.threshold;
        self.cells.iter_mut().for_each(|c| {
            *c = match (*c & COUNT >= threshold, *c & CANDIDATE != 0) {
                (true, true) => HOT | CANDIDATE,
                (true, false) => CANDIDATE,
                (false, _) => 0,
            }
        });
        self.hot_count = self.cells.iter().filter(|&&c| c & HOT != 0).count();
        // The next period, up to the configured length; its threshold scales with it.
        self.period_us = (self.period_us * 2).min(self.learn_us);
        let scaled = (self.threshold as f64 * self.period_us as f64 / passed_us as f64).ceil().min(COUNT as f64);
        self.threshold = (scaled as u16).max(self.count_at(self.min_rate_hz));
        let end = self.period_end_us.unwrap_or(t_us);
        // Whole periods on from the last end: a gap in the stream skips periods.
        let periods = (t_us - end).div_euclid(self.period_us) + 1;
        self.period_end_us = Some(end + periods * self.period_us);
    }
}
