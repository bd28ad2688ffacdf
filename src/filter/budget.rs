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
            refractory: RefractoryFilter::new(sensor, 0),
            pixels: sensor.pixel_count(),
        }
    }

    /// The share of its events the last whole bucket kept (1: none thinned).
    pub(super) fn keep_share(&self) -> f64 {
        self.last_share
    }

    /// Removes the events over budget; returns how many.
    pub(super) fn retain(&mut self, batch: &mut EventBatch, width: u16, height: u16) -> usize {
        batch.retain(|t, x, y, _| self.keep(t, x, y, (width, height)))
    }

    #[inline(always)]
    fn keep(&mut self, t_us: i64, x: u16, y: u16, sensor: (u16, u16)) -> bool {
        match self.bucket_end_us {
            Some(end) if t_us < end && t_us >= end - BUCKET_US => {}
            Some(end) if t_us >= end => self.next_bucket(t_us),
            // The first event, or time went back (a new clock): a bucket starts here.
            _ => self.bucket_end_us = Some(t_us + BUCKET_US),
        }
        self.arrived += 1;
        let keep = match self.policy {
            _ if self.keep_threshold == u32::MAX && self.policy != Thinning::Refractory => true,
            Thinning::Random => {
                // xorshift32: a few cycles an event, and a replay thins the same events.
                let state = &mut self.random_state;
                *state ^= *state << 13;
                *state ^= *state >> 17;
                *state ^= *state << 5;
                *state <= self.keep_threshold
            }
            Thinning::Spatial => pixel_rank(x, y) <= self.keep_threshold,
            Thinning::Refractory => self.refractory.period_us() == 0 || self.refractory.keep(t_us, x, y, sensor),
        };
        self.kept += keep as u64;
        keep
    }

    /// Closes the bucket before `t_us`: the next keeps what this one's rate allows.
    #[cold]
    fn next_bucket(&mut self, t_us: i64) {
        let arrived = self.arrived as f64;
        self.last_share = if self.arrived == 0 { 1.0 } else { self.kept as f64 / arrived };
        let share = if arrived > self.budget_per_bucket { self.budget_per_bucket / arrived } else { 1.0 };
        self.keep_threshold = if share >= 1.0 { u32::MAX } else { (share * u32::MAX as f64) as u32 };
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
