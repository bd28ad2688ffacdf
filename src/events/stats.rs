//! Summary figures of an event stream, as `eventpoint info` prints them.

use serde::Serialize;

use crate::events::EventBatch;

/// Running statistics over batches of events, in constant memory.
#[derive(Clone, Debug, Serialize, PartialEq, Default)]
pub struct StreamStats {
    /// Number of events.
    pub count: u64,
    /// Number of ON events.
    pub on_count: u64,
    /// First timestamp (µs), `None` when empty.
    pub t_first_us: Option<i64>,
    /// Last timestamp (µs).
    pub t_last_us: Option<i64>,
    /// Smallest and largest timestamp (µs), which differ from first/last when not monotonic.
    pub t_min_us: Option<i64>,
    /// Largest timestamp (µs).
    pub t_max_us: Option<i64>,
    /// Smallest and largest x.
    pub x_range: Option<(u16, u16)>,
    /// Smallest and largest y.
    pub y_range: Option<(u16, u16)>,
    /// Number of events whose timestamp is smaller than the previous one.
    pub time_backsteps: u64,
    /// Largest backwards step (µs).
    pub max_backstep_us: i64,
}

impl StreamStats {
    /// Adds a batch.
    pub fn add(&mut self, b: &EventBatch) {
        if b.is_empty() {
            return;
        }
        self.count += b.len() as u64;
        self.on_count += b.p.iter().map(|&p| p as u64).sum::<u64>();
        self.t_first_us.get_or_insert(b.t_us[0]);
        let mut last = self.t_last_us.unwrap_or(b.t_us[0]);
        let (mut tmin, mut tmax) = (self.t_min_us.unwrap_or(i64::MAX), self.t_max_us.unwrap_or(i64::MIN));
        for &t in &b.t_us {
            if t < last {
                self.time_backsteps += 1;
                self.max_backstep_us = self.max_backstep_us.max(last - t);
            }
            last = t;
            tmin = tmin.min(t);
            tmax = tmax.max(t);
        }
        self.t_last_us = Some(last);
        self.t_min_us = Some(tmin);
        self.t_max_us = Some(tmax);
        let range = |v: &[u16], r: Option<(u16, u16)>| {
            let (lo, hi) = v.iter().fold(r.unwrap_or((u16::MAX, 0)), |(lo, hi), &x| (lo.min(x), hi.max(x)));
            Some((lo, hi))
        };
        self.x_range = range(&b.x, self.x_range);
        self.y_range = range(&b.y, self.y_range);
    }

    /// Statistics of one batch.
    pub fn of(b: &EventBatch) -> Self {
        let mut s = Self::default();
        s.add(b);
        s
    }

    /// Time from the smallest to the largest timestamp, in seconds.
    pub fn span_s(&self) -> f64 {
        match (self.t_min_us, self.t_max_us) {
            (Some(a), Some(b)) => (b - a) as f64 * 1e-6,
            _ => 0.0,
        }
    }

    /// Mean event rate over the span, in events per second.
    pub fn rate_ev_s(&self) -> f64 {
        let span = self.span_s();
        if span > 0.0 { self.count as f64 / span } else { 0.0 }
    }

    /// Fraction of ON events.
    pub fn on_fraction(&self) -> f64 {
        if self.count > 0 { self.on_count as f64 / self.count as f64 } else { 0.0 }
    }
}
