//! The event model: one event, columnar batches of events, and the sensor size.
//!
//! Pixel convention, used everywhere in EventPoint: an event at `(x, y)` belongs to the
//! pixel whose centre is at the continuous coordinate `(x, y)` (integer coordinates are
//! pixel centres, as in OpenCV and SuperPoint); `x` grows to the right, `y` downwards.

pub mod stats;

use serde::{Deserialize, Serialize};

/// A step back of the event clock beyond this is a new clock, not jitter: two slicer
/// periods, far beyond the microseconds real sensors step back.
pub const CLOCK_RESET_BACK_US: i64 = 100_000;

/// A step ahead of the event clock beyond this is a jump (a corrupt timestamp, a camera
/// reset to a later time), from which the slicer resumes rather than walk the empty gap
/// one window at a time. A minute: longer than any pause of a live sensor, which sends
/// noise events even when nothing moves.
pub const CLOCK_JUMP_AHEAD_US: i64 = 60_000_000;

/// Width and height of an event sensor in pixels.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct SensorSize {
    /// Number of pixel columns; valid `x` are `0..width`.
    pub width: u16,
    /// Number of pixel rows; valid `y` are `0..height`.
    pub height: u16,
}

impl SensorSize {
    /// A sensor of `width` × `height` pixels.
    pub const fn new(width: u16, height: u16) -> Self {
        Self { width, height }
    }

    /// Whether `(x, y)` is a pixel of this sensor.
    #[inline]
    pub fn contains(&self, x: u16, y: u16) -> bool {
        x < self.width && y < self.height
    }

    /// Number of pixels.
    pub fn pixel_count(&self) -> usize {
        self.width as usize * self.height as usize
    }
}

impl std::fmt::Display for SensorSize {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}x{}", self.width, self.height)
    }
}

impl std::str::FromStr for SensorSize {
    type Err = String;

    /// Parses `WIDTHxHEIGHT`, e.g. `640x480`.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let (w, h) = s.split_once(['x', 'X']).ok_or_else(|| format!("sensor size `{s}` is not WIDTHxHEIGHT"))?;
        let parse = |v: &str| {
            v.trim()
                .parse::<u16>()
                .ok()
                .filter(|&n| n > 0)
                .ok_or_else(|| format!("sensor size `{s}`: `{v}` is not a positive 16-bit integer"))
        };
        Ok(Self::new(parse(w)?, parse(h)?))
    }
}

/// One brightness-change event.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct Event {
    /// Timestamp in microseconds, in the recording's own clock.
    pub t_us: i64,
    /// Pixel column.
    pub x: u16,
    /// Pixel row.
    pub y: u16,
    /// `true` for an ON (brightness increase) event, `false` for OFF.
    pub on: bool,
}

/// An external trigger edge: a signal on one of the sensor's trigger inputs, kept apart
/// from the brightness-change events (EVT3 `EXT_TRIGGER` words, ROS 2 `trigger` packets).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Trigger {
    /// Time, µs, in the recording's clock (as the CD events' `t_us`).
    pub t_us: i64,
    /// Which trigger input.
    pub id: u16,
    /// Rising (true) or falling edge.
    pub rising: bool,
}

/// Trigger edges a decoder has read and its caller not yet taken, at most
/// [`PendingTriggers::CAPACITY`]: a caller that never takes them (one that reads only CD
/// events) costs bounded memory, and the edges beyond are counted, not kept silently.
#[derive(Clone, Debug, Default)]
pub struct PendingTriggers {
    edges: Vec<Trigger>,
    overflowed: u64,
}

impl PendingTriggers {
    /// Most edges kept between two [`take`](Self::take)s.
    pub const CAPACITY: usize = 1 << 16;

    /// Keeps `edge`, or counts it when [`Self::CAPACITY`] edges wait already.
    pub fn push(&mut self, edge: Trigger) {
        if self.edges.len() < Self::CAPACITY {
            self.edges.push(edge);
        } else {
            self.overflowed += 1;
        }
    }

    /// The edges kept since the last call, in order.
    pub fn take(&mut self) -> Vec<Trigger> {
        std::mem::take(&mut self.edges)
    }

    /// Edges not kept because none were taken for too long.
    pub fn overflowed(&self) -> u64 {
        self.overflowed
    }
}

/// Events stored column by column (struct of arrays), the unit every stage passes on.
///
/// Columns always have equal length. Polarity is `1` for ON and `0` for OFF.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct EventBatch {
    /// Timestamps in microseconds.
    pub t_us: Vec<i64>,
    /// Pixel columns.
    pub x: Vec<u16>,
    /// Pixel rows.
    pub y: Vec<u16>,
    /// Polarities: 1 = ON, 0 = OFF.
    pub p: Vec<u8>,
}

impl EventBatch {
    /// An empty batch with room for `n` events.
    pub fn with_capacity(n: usize) -> Self {
        Self {
            t_us: Vec::with_capacity(n),
            x: Vec::with_capacity(n),
            y: Vec::with_capacity(n),
            p: Vec::with_capacity(n),
        }
    }

    /// Number of events.
    #[inline]
    pub fn len(&self) -> usize {
        self.t_us.len()
    }

    /// Whether the batch holds no event.
    #[inline]
    pub fn is_empty(&self) -> bool {
        self.t_us.is_empty()
    }

    /// Removes every event, keeping the allocations.
    pub fn clear(&mut self) {
        self.t_us.clear();
        self.x.clear();
        self.y.clear();
        self.p.clear();
    }

    /// Reserves room for `n` more events.
    pub fn reserve(&mut self, n: usize) {
        self.t_us.reserve(n);
        self.x.reserve(n);
        self.y.reserve(n);
        self.p.reserve(n);
    }

    /// Appends one event given by its fields.
    #[inline(always)]
    pub fn push_raw(&mut self, t_us: i64, x: u16, y: u16, on: bool) {
        self.t_us.push(t_us);
        self.x.push(x);
        self.y.push(y);
        self.p.push(on as u8);
    }

    /// Appends one event.
    #[inline]
    pub fn push(&mut self, e: Event) {
        self.push_raw(e.t_us, e.x, e.y, e.on);
    }

    /// The event at index `i`.
    #[inline]
    pub fn get(&self, i: usize) -> Event {
        Event { t_us: self.t_us[i], x: self.x[i], y: self.y[i], on: self.p[i] != 0 }
    }

    /// Iterates over the events in order.
    pub fn iter(&self) -> impl ExactSizeIterator<Item = Event> + '_ {
        (0..self.len()).map(|i| self.get(i))
    }

    /// Appends all events of `other`.
    pub fn extend_from(&mut self, other: &EventBatch) {
        self.extend_from_range(other, 0..other.len());
    }

    /// Appends the events `range` of `other`.
    pub fn extend_from_range(&mut self, other: &EventBatch, range: std::ops::Range<usize>) {
        self.t_us.extend_from_slice(&other.t_us[range.clone()]);
        self.x.extend_from_slice(&other.x[range.clone()]);
        self.y.extend_from_slice(&other.y[range.clone()]);
        self.p.extend_from_slice(&other.p[range]);
    }

    /// Index range of the events with `t0_us <= t < t1_us`, assuming sorted timestamps.
    pub fn window(&self, t0_us: i64, t1_us: i64) -> std::ops::Range<usize> {
        let start = self.t_us.partition_point(|&t| t < t0_us);
        let end = start + self.t_us[start..].partition_point(|&t| t < t1_us);
        start..end
    }

    /// A new batch with the events of `range`.
    pub fn slice(&self, range: std::ops::Range<usize>) -> EventBatch {
        let mut out = EventBatch::with_capacity(range.len());
        out.extend_from_range(self, range);
        out
    }

    /// Keeps the events for which `keep(t_us, x, y, p)` holds, in order, and returns
    /// how many it removed. One pass, compacting the columns in place: what every filter
    /// before the ring uses.
    #[inline]
    pub fn retain(&mut self, mut keep: impl FnMut(i64, u16, u16, u8) -> bool) -> usize {
        self.retain_looking_ahead(0, |_, t, x, y, p| keep(t, x, y, p))
    }

    /// [`EventBatch::retain`] for filters bound by random reads of a per-pixel map:
    /// `keep` also gets the pixel of the event `ahead` places on (`None` near the end), so
    /// that it can ask the cache for that pixel's entries, which are then on their way
    /// from memory by the time they are read.
    #[inline]
    pub fn retain_looking_ahead(
        &mut self,
        ahead: usize,
        mut keep: impl FnMut(Option<(u16, u16)>, i64, u16, u16, u8) -> bool,
    ) -> usize {
        let n = self.len();
        let mut kept = 0;
        for i in 0..n {
            let next = (i + ahead < n).then(|| (self.x[i + ahead], self.y[i + ahead]));
            let (t, x, y, p) = (self.t_us[i], self.x[i], self.y[i], self.p[i]);
            // Written either way, counted only when kept: no branch to mispredict on
            // decisions as random as noise.
            (self.t_us[kept], self.x[kept], self.y[kept], self.p[kept]) = (t, x, y, p);
            kept += keep(next, t, x, y, p) as usize;
        }
        self.truncate(kept);
        n - kept
    }

    /// Keeps the first `len` events.
    pub fn truncate(&mut self, len: usize) {
        self.t_us.truncate(len);
        self.x.truncate(len);
        self.y.truncate(len);
        self.p.truncate(len);
    }

    /// Adds `offset_us` to every timestamp.
    pub fn shift_time(&mut self, offset_us: i64) {
        self.t_us.iter_mut().for_each(|t| *t += offset_us);
    }
}

impl FromIterator<Event> for EventBatch {
    fn from_iter<I: IntoIterator<Item = Event>>(iter: I) -> Self {
        let mut b = EventBatch::default();
        iter.into_iter().for_each(|e| b.push(e));
        b
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sensor_size_parses_and_rejects() {
        assert_eq!("640x480".parse::<SensorSize>().unwrap(), SensorSize::new(640, 480));
        assert!("640".parse::<SensorSize>().is_err());
        assert!("0x480".parse::<SensorSize>().is_err());
        assert!("70000x1".parse::<SensorSize>().is_err());
    }

    #[test]
    fn window_is_half_open() {
        let b: EventBatch = [1, 2, 2, 3, 5].iter().map(|&t| Event { t_us: t, x: 0, y: 0, on: true }).collect();
        assert_eq!(b.window(2, 5), 1..4);
        assert_eq!(b.window(0, 1), 0..0);
        assert_eq!(b.window(5, 9), 4..5);
    }

    #[test]
    fn retain_keeps_order_and_counts_what_it_removed() {
        let mut b: EventBatch = (0..6).map(|t| Event { t_us: t, x: t as u16, y: 1, on: t % 2 == 0 }).collect();
        assert_eq!(b.retain(|t, _, _, p| t != 3 && p == 1), 3);
        assert_eq!(b.t_us, [0, 2, 4]);
        assert_eq!(b.x, [0, 2, 4]);
        assert_eq!(b.p, [1, 1, 1]);
    }
}
