//! The daemon's event ring buffer: bounded by event count, queried by time window.
//!
//! One producer appends batches; any number of readers copy out the events of a window
//! `[t0_us, t1_us)`. When full, the oldest events are overwritten and counted. Storage is
//! allocated once (struct of arrays); appends copy slices, with no per-event allocation.
//!
//! Timestamps must not decrease for the time index to work. An event older than the
//! newest one already stored is stored with the newest time instead (clamped): this
//! documented repair is counted in [`RingStats::clamped`]. Real EVT3 files step back by a
//! few microseconds now and then, which this absorbs.

use std::sync::{Arc, RwLock};

use crate::events::EventBatch;

/// Counters of a ring buffer.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct RingStats {
    /// Events ever appended.
    pub appended: u64,
    /// Events evicted to make room (the oldest first).
    pub overwritten: u64,
    /// Events whose timestamp was raised to keep the buffer time-ordered.
    pub clamped: u64,
    /// Window queries that asked for events already overwritten.
    pub late_queries: u64,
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
    last_t_us: i64,
    stats: RingStats,
}

impl Ring {
    fn capacity(&self) -> usize {
        self.t_us.len()
    }

    fn oldest(&self) -> u64 {
        self.written.saturating_sub(self.capacity() as u64)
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
                last_t_us: i64::MIN,
                stats: RingStats::default(),
            })),
        }
    }

    /// Appends a batch, overwriting the oldest events when full.
    pub fn append(&self, batch: &EventBatch) {
        let mut r = self.inner.write().unwrap_or_else(|e| e.into_inner());
        let cap = r.capacity();
        let n = batch.len();
        // Only the newest `cap` events of a batch can survive.
        let skip = n.saturating_sub(cap);
        let mut src = skip;
        let start_written = r.written + skip as u64;
        let mut pos = (start_written % cap as u64) as usize;
        while src < n {
            let k = (n - src).min(cap - pos);
            r.t_us[pos..pos + k].copy_from_slice(&batch.t_us[src..src + k]);
            r.x[pos..pos + k].copy_from_slice(&batch.x[src..src + k]);
            r.y[pos..pos + k].copy_from_slice(&batch.y[src..src + k]);
            r.p[pos..pos + k].copy_from_slice(&batch.p[src..src + k]);
            // Keep time non-decreasing (see the module doc).
            let mut last = r.last_t_us;
            let mut clamped = 0u64;
            for t in &mut r.t_us[pos..pos + k] {
                if *t < last {
                    *t = last;
                    clamped += 1;
                }
                last = *t;
            }
            r.last_t_us = last;
            r.stats.clamped += clamped;
            src += k;
            pos = (pos + k) % cap;
        }
        let before = r.written;
        r.written = before + n as u64;
        let overwritten = r.written.saturating_sub(cap as u64).saturating_sub(before.saturating_sub(cap as u64));
        r.stats.overwritten += overwritten;
        r.stats.appended += n as u64;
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
            // Events before t0 may have been overwritten if the oldest kept one is inside.
            let truncated = start == lo && lo > 0 && r.t_at(lo) > t0_us;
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
