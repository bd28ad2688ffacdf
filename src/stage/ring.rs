//! The daemon's event ring buffer: bounded by event count, queried by time window.
//!
//! One producer appends batches; any number of readers copy out the events of a window
//! `[t0_us, t1_us)`. When full, the oldest events are overwritten and counted. Storage is
//! allocated once (struct of arrays); appends copy slices, with no per-event allocation.
//!
//! Timestamps must not decrease for the time index to work. An event older than the
//! newest one already stored is stored with the newest time instead (clamped): this
//! documented repair is counted in [`RingStats::clamped`]. Real EVT3 files step back by a
//! few microseconds now and then, which this absorbs. A step back of more than
//! [`CLOCK_RESET_BACK_US`] is a new clock instead (a replayed log restarted, a camera
//! reset): the stored events are discarded and the ring starts again from that event; a
//! step ahead of more than [`CLOCK_JUMP_AHEAD_US`] is a jump. Both are counted and
//! returned by [`EventRing::append`], so that the slicer and tracker restart too.

use std::ops::ControlFlow;
use std::sync::{Arc, RwLock};

use crate::events::EventBatch;

pub use crate::events::{CLOCK_JUMP_AHEAD_US, CLOCK_RESET_BACK_US};

/// How the event clock moved in one append.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ClockChange {
    /// Forward, or back by jitter only.
    Steady,
    /// Back by more than [`CLOCK_RESET_BACK_US`]: the ring restarted at `to_us`.
    Reset {
        /// The newest time before.
        from_us: i64,
        /// The first time of the new clock.
        to_us: i64,
    },
    /// Ahead by more than [`CLOCK_JUMP_AHEAD_US`].
    JumpedAhead {
        /// The newest time before.
        from_us: i64,
        /// The first time after the jump.
        to_us: i64,
    },
}

impl ClockChange {
    /// Where a slicer must restart after this change (`None`: it goes on).
    pub fn restart_at_us(self) -> Option<i64> {
        match self {
            ClockChange::Steady => None,
            ClockChange::Reset { to_us, .. } | ClockChange::JumpedAhead { to_us, .. } => Some(to_us),
        }
    }
}

/// What [`EventRing::append_part`] took.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct AppendedPart {
    /// Where the next part starts (the batch's length when it is used up).
    pub end: usize,
    /// The change of the event clock at the part's first event.
    pub change: ClockChange,
}

/// Counters of a ring buffer.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct RingStats {
    /// Events ever appended.
    pub appended: u64,
    /// Events evicted to make room (the oldest first).
    pub overwritten: u64,
    /// Events whose timestamp was raised to keep the buffer time-ordered.
    pub clamped: u64,
    /// Window queries that asked for events already overwritten.
    pub late_queries: u64,
    /// Steps back beyond [`CLOCK_RESET_BACK_US`]: new clocks.
    pub clock_resets: u64,
    /// Events discarded at those resets (stored before the clock went back; sliced
    /// already when appended by [`EventRing::append_part`]).
    pub discarded_at_reset: u64,
    /// Steps ahead beyond [`CLOCK_JUMP_AHEAD_US`].
    pub clock_jumps: u64,
}

/// What a window query found.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct WindowRead {
    /// Events copied out.
    pub events: usize,
    /// Whether part of the window had already been overwritten (the window is incomplete).
    pub truncated: bool,
}

struct Ring {
    t_us: Vec<i64>,
    x: Vec<u16>,
    y: Vec<u16>,
    p: Vec<u8>,
    /// Total events ever written; the newest is at logical index `written - 1`.
    written: u64,
    /// Logical index of the first event of the current clock (events before it were
    /// discarded at a reset).
    clock_start: u64,
    last_t_us: i64,
    stats: RingStats,
}

impl Ring {
    fn capacity(&self) -> usize {
        self.t_us.len()
    }

    fn oldest(&self) -> u64 {
        self.written.saturating_sub(self.capacity() as u64).max(self.clock_start)
    }

    fn t_at(&self, logical: u64) -> i64 {
        self.t_us[(logical % self.capacity() as u64) as usize]
    }

    /// First logical index in `[lo, hi)` whose time is `>= t`.
    fn lower_bound(&self, t: i64, mut lo: u64, mut hi: u64) -> u64 {
        while lo < hi {
            let mid = lo + (hi - lo) / 2;
            if self.t_at(mid) < t {
                lo = mid + 1;
            } else {
                hi = mid;
            }
        }
        lo
    }
    /// Stores the events `from..to` of `batch` (see [`EventRing::append`]).
    fn append_range(&mut self, batch: &EventBatch, from: usize, to: usize) {
        let cap = self.capacity();
        let n = to - from;
        // Only the newest `cap` events of a range can survive.
        let skip = n.saturating_sub(cap);
        let mut src = from + skip;
        let start_written = self.written + skip as u64;
        let mut pos = (start_written % cap as u64) as usize;
        let oldest_before = self.oldest();
        while src < to {
            let k = (to - src).min(cap - pos);
            self.t_us[pos..pos + k].copy_from_slice(&batch.t_us[src..src + k]);
            self.x[pos..pos + k].copy_from_slice(&batch.x[src..src + k]);
            self.y[pos..pos + k].copy_from_slice(&batch.y[src..src + k]);
            self.p[pos..pos + k].copy_from_slice(&batch.p[src..src + k]);
            // Keep time non-decreasing (see the module doc).
            let mut last = self.last_t_us;
            let mut clamped = 0u64;
            for t in &mut self.t_us[pos..pos + k] {
                if *t < last {
                    *t = last;
                    clamped += 1;
                }
                last = *t;
            }
            self.last_t_us = last;
            self.stats.clamped += clamped;
            src += k;
            pos = (pos + k) % cap;
        }
        self.written += n as u64;
        // Evicted: what left the valid range, and the range's own events beyond `cap`.
        self.stats.overwritten += self.oldest() - oldest_before;
        self.stats.appended += n as u64;
    }
}

/// A shared, bounded event buffer. Clone it to hand a reader to another thread.
#[derive(Clone)]
pub struct EventRing {
    inner: Arc<RwLock<Ring>>,
}

impl EventRing {
    /// A buffer holding at most `capacity` events (at least 1).
    pub fn new(capacity: usize) -> Self {
        let capacity = capacity.max(1);
        Self {
            inner: Arc::new(RwLock::new(Ring {
                t_us: vec![0; capacity],
                x: vec![0; capacity],
                y: vec![0; capacity],
                p: vec![0; capacity],
                written: 0,
                clock_start: 0,
                last_t_us: i64::MIN,
                stats: RingStats::default(),
            })),
        }
    }

    /// Appends a batch, overwriting the oldest events when full; returns the last change
    /// of the event clock in it (each one counted). A caller that slices the ring appends
    /// with [`EventRing::append_each_clock`] instead, so that the old clock's windows are
    /// sliced before a reset discards them.
    pub fn append(&self, batch: &EventBatch) -> ClockChange {
        let mut last_change = ClockChange::Steady;
        let _: ControlFlow<()> = self.append_each_clock(batch, |change| {
            if change != ClockChange::Steady {
                last_change = change;
            }
            ControlFlow::Continue(())
        });
        last_change
    }

    /// Appends a batch one event clock at a time ([`EventRing::append_part`]), calling
    /// `after_part` with each part's clock change once the part is stored (and the lock
    /// released, so that it may slice); stops early when it breaks.
    pub fn append_each_clock<B>(
        &self,
        batch: &EventBatch,
        mut after_part: impl FnMut(ClockChange) -> ControlFlow<B>,
    ) -> ControlFlow<B> {
        let mut from = 0;
        while from < batch.len() {
            let part = self.append_part(batch, from);
            from = part.end;
            after_part(part.change)?;
        }
        ControlFlow::Continue(())
    }

    /// Appends the events of `batch` from `from` on, up to where the event clock goes
    /// back or jumps again: the change at `from` itself, if any, is applied first (a reset
    /// discards what is stored) and returned. Call again from [`AppendedPart::end`] until
    /// the batch is used up, slicing between calls ([`EventRing::append_each_clock`] does).
    pub fn append_part(&self, batch: &EventBatch, from: usize) -> AppendedPart {
        let mut r = self.inner.write().unwrap_or_else(|e| e.into_inner());
        let mut change = ClockChange::Steady;
        let mut last = r.last_t_us;
        let mut end = batch.len();
        for (i, &t) in batch.t_us.iter().enumerate().skip(from) {
            let step = if last == i64::MIN {
                ClockChange::Steady
            } else if t < last - CLOCK_RESET_BACK_US {
                ClockChange::Reset { from_us: last, to_us: t }
            } else if t > last + CLOCK_JUMP_AHEAD_US {
                ClockChange::JumpedAhead { from_us: last, to_us: t }
            } else {
                ClockChange::Steady
            };
            if step != ClockChange::Steady {
                if i > from {
                    // The next part starts here.
                    end = i;
                    break;
                }
                change = step;
                if let ClockChange::Reset { .. } = step {
                    // A new clock: what is stored belongs to the old one.
                    let discarded = r.written - r.oldest();
                    r.clock_start = r.written;
                    r.last_t_us = i64::MIN;
                    r.stats.clock_resets += 1;
                    r.stats.discarded_at_reset += discarded;
                } else {
                    r.stats.clock_jumps += 1;
                }
                last = t;
                continue;
            }
            last = last.max(t);
        }
        r.append_range(batch, from, end);
        AppendedPart { end, change }
    }

    /// Clears `out` and copies into it the stored events with `t0_us <= t < t1_us`.
    pub fn read_window(&self, t0_us: i64, t1_us: i64, out: &mut EventBatch) -> WindowRead {
        out.clear();
        let (start, end, truncated) = {
            let r = self.inner.read().unwrap_or_else(|e| e.into_inner());
            let (lo, hi) = (r.oldest(), r.written);
            if lo == hi || t1_us <= t0_us {
                return WindowRead { events: 0, truncated: false };
            }
            let start = r.lower_bound(t0_us, lo, hi);
            let end = r.lower_bound(t1_us, start, hi);
            // Events before t0 may have been overwritten if the oldest kept one is inside
            // (not at a clock reset: the events before it belong to another clock).
            let truncated = start == lo && lo > r.clock_start && r.t_at(lo) > t0_us;
            let cap = r.capacity() as u64;
            out.reserve((end - start) as usize);
            let mut i = start;
            while i < end {
                let pos = (i % cap) as usize;
                let k = ((end - i) as usize).min(cap as usize - pos);
                out.t_us.extend_from_slice(&r.t_us[pos..pos + k]);
                out.x.extend_from_slice(&r.x[pos..pos + k]);
                out.y.extend_from_slice(&r.y[pos..pos + k]);
                out.p.extend_from_slice(&r.p[pos..pos + k]);
                i += k as u64;
            }
            (start, end, truncated)
        };
        if truncated {
            let mut r = self.inner.write().unwrap_or_else(|e| e.into_inner());
            r.stats.late_queries += 1;
        }
        WindowRead { events: (end - start) as usize, truncated }
    }

    /// Timestamp of the newest stored event, `None` when empty.
    pub fn newest_t_us(&self) -> Option<i64> {
        let r = self.inner.read().unwrap_or_else(|e| e.into_inner());
        (r.written > 0).then(|| r.t_at(r.written - 1))
    }

    /// Timestamp of the oldest stored event, `None` when empty.
    pub fn oldest_t_us(&self) -> Option<i64> {
        let r = self.inner.read().unwrap_or_else(|e| e.into_inner());
        (r.written > 0).then(|| r.t_at(r.oldest()))
    }

    /// Number of events stored now.
    pub fn len(&self) -> usize {
        let r = self.inner.read().unwrap_or_else(|e| e.into_inner());
        (r.written - r.oldest()) as usize
    }

    /// Whether nothing is stored.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The counters.
    pub fn stats(&self) -> RingStats {
        self.inner.read().unwrap_or_else(|e| e.into_inner()).stats
    }
}

/// `[ring]`.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RingSection {
    /// Capacity, events.
    pub capacity_events: usize,
}

impl Default for RingSection {
    fn default() -> Self {
        Self { capacity_events: 4 << 20 }
    }
}

impl RingSection {
    /// Checks the capacity, naming the key.
    pub fn validate(&self) -> Result<(), String> {
        if self.capacity_events == 0 {
            return Err("ring.capacity_events must be at least 1".into());
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::events::Event;

    fn batch(ts: impl IntoIterator<Item = i64>) -> EventBatch {
        ts.into_iter().map(|t| Event { t_us: t, x: t as u16, y: 1, on: t % 2 == 0 }).collect()
    }

    #[test]
    fn windows_across_wraparound_and_overwrite_counts() {
        let ring = EventRing::new(8);
        ring.append(&batch(0..5));
        ring.append(&batch(5..11)); // 11 written, 3 overwritten, wraps
        let s = ring.stats();
        assert_eq!((s.appended, s.overwritten), (11, 3));
        let mut out = EventBatch::default();
        let r = ring.read_window(4, 9, &mut out);
        assert_eq!(out.t_us, vec![4, 5, 6, 7, 8]);
        assert!(!r.truncated);
        let r = ring.read_window(0, 5, &mut out);
        assert_eq!(out.t_us, vec![3, 4]);
        assert!(r.truncated);
        assert_eq!(ring.stats().late_queries, 1);
        assert_eq!((ring.oldest_t_us(), ring.newest_t_us(), ring.len()), (Some(3), Some(10), 8));
    }

    #[test]
    fn a_batch_larger_than_the_ring_keeps_its_newest_events() {
        let ring = EventRing::new(4);
        ring.append(&batch(0..10));
        let mut out = EventBatch::default();
        ring.read_window(i64::MIN, i64::MAX, &mut out);
        assert_eq!(out.t_us, vec![6, 7, 8, 9]);
        assert_eq!(ring.stats().overwritten, 6);
    }

    #[test]
    fn a_clock_that_goes_back_restarts_the_ring_and_one_that_jumps_is_reported() {
        let ring = EventRing::new(64);
        let step = CLOCK_RESET_BACK_US / 4;
        assert_eq!(ring.append(&batch((0..8).map(|k| 10 * CLOCK_RESET_BACK_US + k * step))), ClockChange::Steady);
        // A replay restarted mid-batch: the events up to the step are stored, then dropped.
        let restarted = batch([12 * CLOCK_RESET_BACK_US, 100, 200, 300]);
        let change = ring.append(&restarted);
        assert_eq!(change, ClockChange::Reset { from_us: 12 * CLOCK_RESET_BACK_US, to_us: 100 });
        assert_eq!(change.restart_at_us(), Some(100));
        let s = ring.stats();
        assert_eq!((s.clock_resets, s.discarded_at_reset, s.clamped, s.appended), (1, 9, 0, 12));
        assert_eq!((ring.oldest_t_us(), ring.newest_t_us(), ring.len()), (Some(100), Some(300), 3));
        let mut out = EventBatch::default();
        let read = ring.read_window(0, 1000, &mut out);
        assert_eq!(out.t_us, vec![100, 200, 300]);
        assert!(!read.truncated, "nothing of the new clock was lost");
        // A small step back is still jitter, clamped.
        assert_eq!(ring.append(&batch([250])), ClockChange::Steady);
        assert_eq!(ring.stats().clamped, 1);
        let jump = ring.append(&batch([300 + CLOCK_JUMP_AHEAD_US + 1]));
        assert_eq!(jump, ClockChange::JumpedAhead { from_us: 300, to_us: 301 + CLOCK_JUMP_AHEAD_US });
        assert_eq!((ring.stats().clock_jumps, ring.len()), (1, 5), "a jump keeps what is stored");
    }

    #[test]
    fn backward_times_are_clamped_and_counted() {
        let ring = EventRing::new(16);
        ring.append(&batch([10, 12, 11, 13]));
        let mut out = EventBatch::default();
        ring.read_window(0, 100, &mut out);
        assert_eq!(out.t_us, vec![10, 12, 12, 13]);
        assert_eq!(ring.stats().clamped, 1);
    }

    #[test]
    fn readers_on_other_threads_see_consistent_windows() {
        let ring = EventRing::new(1000);
        let reader = ring.clone();
        let handle = std::thread::spawn(move || {
            let mut out = EventBatch::default();
            for _ in 0..200 {
                reader.read_window(0, i64::MAX, &mut out);
                assert!(out.t_us.windows(2).all(|w| w[0] <= w[1]));
            }
        });
        for k in 0..200 {
            ring.append(&batch(k * 10..k * 10 + 10));
        }
        handle.join().unwrap();
        assert_eq!(ring.stats().appended, 2000);
    }
}
