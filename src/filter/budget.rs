//! The event-rate budget: beyond a configured rate (in sensor time), events are thinned
//! so that the stages after it see at most that rate, and frames keep coming with fewer
//! events rather than the run falling behind. The rate is measured over short buckets of
//! sensor time; each bucket keeps the share the one before it allowed, so a burst is
//! thinned from its second bucket on and its end lets every event back within one.

use serde::{Deserialize, Serialize};

use super::refractory::{MAX_PERIOD_US, RefractoryFilter};
use crate::events::{EventBatch, SensorSize};

/// Sensor time over which the rate is measured, µs.
pub(super) const BUCKET_US: i64 = 5_000;

/// Random thinning draws its gaps from this many quantiles (a power of two, so a
/// random word's top bits pick one).
const GAP_QUANTILES_LOG2: u32 = 10;
const GAP_QUANTILES: usize = 1 << GAP_QUANTILES_LOG2;

/// Shortest refractory period of [`Thinning::Refractory`], µs: below it, no thinning.
const MIN_REFRACTORY_US: u32 = 50;

/// How a burst is thinned to the budget.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Thinning {
    /// Each event kept with the share the budget allows, at random: every pixel keeps
    /// the same share of its events (the Tencode frame stays alike, fainter).
    #[default]
    Random,
    /// A fixed subset of the pixels kept, the share the budget allows (a coarser
    /// sensor): the pixels kept keep every event, so their timing stays whole.
    Spatial,
    /// A per-pixel refractory period, lengthened while over budget and shortened after:
    /// the busiest pixels lose events first.
    Refractory,
}

/// Thins the stream to a rate.
pub(super) struct RateBudget {
    policy: Thinning,
    /// The budget, events per bucket.
    budget_per_bucket: f64,
    /// Share kept in the current bucket, as a 32-bit threshold (`u32::MAX`: all).
    keep_threshold: u32,
    bucket_end_us: Option<i64>,
    /// Events that reached the budget / that it kept in the current bucket.
    arrived: u64,
    kept: u64,
    /// What [`RateBudget::keep_share`] says.
    last_share: f64,
    random_state: u32,
    /// Random thinning's gaps between kept events ([`RateBudget::set_gaps`]).
    gaps: Box<[u32; GAP_QUANTILES]>,
    /// Events still to drop before the next kept one (carried across runs and batches).
    skip_before_next: usize,
    refractory: RefractoryFilter,
    /// The sensor's pixels.
    pixels: usize,
}

impl RateBudget {
    /// A budget of `max_rate_mev_s` million events per second of sensor time on
    /// `sensor`, thinning by `policy`.
    pub(super) fn new(sensor: SensorSize, max_rate_mev_s: f64, policy: Thinning) -> Self {
        Self {
            policy,
            budget_per_bucket: max_rate_mev_s * BUCKET_US as f64,
            keep_threshold: u32::MAX,
            bucket_end_us: None,
            arrived: 0,
            kept: 0,
            last_share: 1.0,
            random_state: 0x9e37_79b9,
            gaps: Box::new([0; GAP_QUANTILES]),
            skip_before_next: 0,
            refractory: RefractoryFilter::new(sensor, 0),
            pixels: sensor.pixel_count(),
        }
    }

    /// The share of its events the last whole bucket kept (1: none thinned).
    pub(super) fn keep_share(&self) -> f64 {
        self.last_share
    }

    /// Removes the events over budget; returns how many.
    ///
    /// The batch is taken a bucket's run of events at a time: a run the budget lets
    /// through whole is moved in one copy, and random thinning jumps from one kept event
    /// to the next, so a burst costs about its kept events, not every event offered.
    pub(super) fn retain(&mut self, batch: &mut EventBatch, width: u16, height: u16) -> usize {
        let n = batch.len();
        let (mut read, mut write) = (0, 0);
        while read < n {
            let t_us = batch.t_us[read];
            match self.bucket_end_us {
                Some(end) if t_us < end && t_us >= end - BUCKET_US => {}
                Some(end) if t_us >= end => self.next_bucket(t_us),
                // The first event, or time went back (a new clock): a bucket starts here.
                _ => self.bucket_end_us = Some(t_us + BUCKET_US),
            }
            let end_us = self.bucket_end_us.expect("a bucket was just placed");
            let run_end = run_end(&batch.t_us, read, end_us - BUCKET_US, end_us);
            self.arrived += (run_end - read) as u64;
            let before = write;
            write = match self.policy {
                _ if self.passes_whole() => {
                    move_events(batch, read..run_end, write);
                    write + (run_end - read)
                }
                Thinning::Random => self.thin_at_random(batch, read..run_end, write),
                Thinning::Spatial => {
                    let threshold = self.keep_threshold;
                    compact(batch, read..run_end, write, |_, x, y| pixel_rank(x, y) <= threshold)
                }
                Thinning::Refractory => {
                    let refractory = &mut self.refractory;
                    compact(batch, read..run_end, write, |t, x, y| refractory.keep(t, x, y, (width, height)))
                }
            };
            self.kept += (write - before) as u64;
            read = run_end;
        }
        batch.truncate(write);
        n - write
    }

    /// Whether the current bucket keeps every event.
    fn passes_whole(&self) -> bool {
        match self.policy {
            Thinning::Refractory => self.refractory.period_us() == 0,
            _ => self.keep_threshold == u32::MAX,
        }
    }

    /// Keeps each event of `run` with the bucket's share, moving the kept ones to
    /// `write` on; returns where the next goes. The gaps between kept events are drawn
    /// from the geometric distribution of the share (each event kept independently, as
    /// a coin per event would), so only the kept events are touched.
    fn thin_at_random(&mut self, batch: &mut EventBatch, run: std::ops::Range<usize>, mut write: usize) -> usize {
        let mut at = run.start + self.skip_before_next;
        while at < run.end {
            (batch.t_us[write], batch.x[write], batch.y[write], batch.p[write]) =
                (batch.t_us[at], batch.x[at], batch.y[at], batch.p[at]);
            write += 1;
            at += 1 + self.draw_gap() as usize;
        }
        self.skip_before_next = at - run.end;
        write
    }

    /// Events dropped before the next kept one, at the bucket's share.
    #[inline(always)]
    fn draw_gap(&mut self) -> u32 {
        // xorshift32: a few cycles, and a replay thins the same events.
        let state = &mut self.random_state;
        *state ^= *state << 13;
        *state ^= *state >> 17;
        *state ^= *state << 5;
        self.gaps[(*state >> (32 - GAP_QUANTILES_LOG2)) as usize]
    }

    /// The gap table for keeping `share` of the events: the quantiles of the geometric
    /// distribution (the count of events dropped before a kept one), so that a uniform
    /// pick from it draws a gap; the pending gap is drawn again at the new share.
    fn set_gaps(&mut self, share: f64) {
        let log_drop = (1.0 - share).ln();
        for (k, gap) in self.gaps.iter_mut().enumerate() {
            let u = (k as f64 + 0.5) / GAP_QUANTILES as f64;
            *gap = if log_drop < 0.0 { ((1.0 - u).ln() / log_drop).floor().min(u32::MAX as f64) as u32 } else { 0 };
        }
        self.skip_before_next = self.draw_gap() as usize;
    }

    /// Closes the bucket before `t_us`: the next keeps what this one's rate allows.
    #[cold]
    fn next_bucket(&mut self, t_us: i64) {
        let arrived = self.arrived as f64;
        self.last_share = if self.arrived == 0 { 1.0 } else { self.kept as f64 / arrived };
        let share = if arrived > self.budget_per_bucket { self.budget_per_bucket / arrived } else { 1.0 };
        self.keep_threshold = if share >= 1.0 { u32::MAX } else { (share * u32::MAX as f64) as u32 };
        if self.policy == Thinning::Random && share < 1.0 {
            self.set_gaps(share);
        }
        if self.policy == Thinning::Refractory {
            let period = self.refractory.period_us();
            let kept = self.kept as f64;
            let period = if kept > self.budget_per_bucket && period == 0 {
                // From no thinning: the period that would keep the budget were the events
                // spread evenly over the pixels (a pixel's events at rate r keep about
                // 1 / (1 + r P) of them); the doubling and halving correct it from there.
                let per_pixel_hz = kept / (BUCKET_US as f64 * 1e-6) / self.pixels as f64;
                let us = (kept / self.budget_per_bucket - 1.0) / per_pixel_hz * 1e6;
                (us as u32).clamp(MIN_REFRACTORY_US, MAX_PERIOD_US)
            } else if kept > self.budget_per_bucket {
                (period * 2).clamp(MIN_REFRACTORY_US, MAX_PERIOD_US)
            } else if kept < self.budget_per_bucket / 2.0 {
                if period / 2 < MIN_REFRACTORY_US { 0 } else { period / 2 }
            } else {
                period
            };
            self.refractory.set_period_us(period);
        }
        (self.arrived, self.kept) = (0, 0);
        let end = self.bucket_end_us.unwrap_or(t_us);
        let buckets = (t_us - end).div_euclid(BUCKET_US) + 1;
        self.bucket_end_us = Some(end + buckets * BUCKET_US);
    }
}

/// A pixel's fixed place in the spatial thinning order, spread over `u32` (Fibonacci
/// hashing of its index): the pixels kept at a share are the ones ranked below it, so a
/// falling share drops pixels and never swaps one for another.
#[inline(always)]
fn pixel_rank(x: u16, y: u16) -> u32 {
    ((x as u32) | ((y as u32) << 16)).wrapping_mul(0x9e37_79b9).rotate_left(16).wrapping_mul(0x85eb_ca6b)
}

/// The end of the run of events from `from` on whose times lie in `[start_us, end_us)`:
/// tested 16 at a time without an early exit, which the compiler vectorises.
fn run_end(t_us: &[i64], from: usize, start_us: i64, end_us: i64) -> usize {
    let inside = |t: i64| t >= start_us && t < end_us;
    let mut at = from;
    while let Some(chunk) = t_us.get(at..at + 16) {
        if !chunk.iter().fold(true, |all, &t| all & inside(t)) {
            break;
        }
        at += 16;
    }
    at + t_us[at..].iter().position(|&t| !inside(t)).unwrap_or(t_us.len() - at)
}

/// Moves the events of `from` to `to` on (`to <= from.start`).
fn move_events(batch: &mut EventBatch, from: std::ops::Range<usize>, to: usize) {
    if from.start != to {
        batch.t_us.copy_within(from.clone(), to);
        batch.x.copy_within(from.clone(), to);
        batch.y.copy_within(from.clone(), to);
        batch.p.copy_within(from, to);
    }
}

/// Moves the events of `run` that `keep` keeps to `write` on, in order; returns where
/// the next goes. Written either way and counted only when kept: no branch to
/// mispredict on decisions as random as a burst's.
fn compact(
    batch: &mut EventBatch,
    run: std::ops::Range<usize>,
    mut write: usize,
    mut keep: impl FnMut(i64, u16, u16) -> bool,
) -> usize {
    for read in run {
        let (t, x, y, p) = (batch.t_us[read], batch.x[read], batch.y[read], batch.p[read]);
        (batch.t_us[write], batch.x[write], batch.y[write], batch.p[write]) = (t, x, y, p);
        write += keep(t, x, y) as usize;
    }
    write
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `mev_s` of events spread over a 100×100 sensor for `ms` from `t0_us`.
    fn uniform(t0_us: i64, ms: i64, mev_s: f64) -> EventBatch {
        let mut batch = EventBatch::default();
        let n = (mev_s * ms as f64 * 1e3) as i64;
        for k in 0..n {
            batch.push_raw(t0_us + k * ms * 1000 / n, (k % 100) as u16, (k / 100 % 100) as u16, k % 2 == 0);
        }
        batch
    }

    #[test]
    fn random_thinning_keeps_the_share_the_budget_allows_in_order() {
        let sensor = SensorSize::new(100, 100);
        let mut budget = RateBudget::new(sensor, 1.0, Thinning::Random);
        // 10 Mev/s against 1 Mev/s: after the first bucket about a tenth is kept.
        let mut burst = uniform(0, 200, 10.0);
        let offered = burst.len();
        let dropped = budget.retain(&mut burst, 100, 100);
        assert_eq!(offered - dropped, burst.len());
        assert!(burst.t_us.windows(2).all(|w| w[0] <= w[1]), "kept events stay in order");
        let kept_after_first = burst.window(BUCKET_US, 200_000).len() as f64 / 0.195 / 1e6;
        assert!((0.95..1.05).contains(&kept_after_first), "{kept_after_first:.3} Mev/s kept of 10");
        assert!((budget.keep_share() - 0.1).abs() < 0.01, "share {}", budget.keep_share());
        // Under the budget again: within a bucket every event passes.
        let mut quiet = uniform(200_000, 50, 0.5);
        let offered = quiet.len();
        budget.retain(&mut quiet, 100, 100);
        assert!(quiet.window(205_000, 250_000).len() as f64 >= 0.89 * offered as f64, "the quiet part passes");
    }

    #[test]
    fn a_clock_that_goes_back_starts_a_bucket_and_loses_nothing_under_budget() {
        let mut budget = RateBudget::new(SensorSize::new(100, 100), 10.0, Thinning::Random);
        let mut batch = uniform(1_000_000, 20, 1.0);
        batch.extend_from(&uniform(0, 20, 1.0));
        let offered = batch.len();
        assert_eq!(budget.retain(&mut batch, 100, 100), 0);
        assert_eq!(batch.len(), offered);
    }
}
