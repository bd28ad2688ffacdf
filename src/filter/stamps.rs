//! A per-pixel map of event times, padded by one pixel on every side so that a
//! neighbourhood needs no bounds checks, stored as 32-bit offsets from a moving origin:
//! half the memory of 64-bit times, which is what the filters' random reads are bound by
//! (3.7 MB at 1280×720).

use crate::events::SensorSize;

/// Never set: older than any window.
pub(super) const NEVER: u32 = 0;

/// Event times per pixel, the padded border never set.
pub(super) struct StampMap {
    /// Padded row length.
    pub(super) stride: usize,
    stamps: Vec<u32>,
    /// Sensor time of offset 0, µs; `i64::MAX` before the first event (every time is
    /// then before it, which rebases).
    origin_us: i64,
    /// The longest span the map is read over, µs: older stamps may be forgotten.
    horizon_us: u32,
}

impl StampMap {
    /// A map of `sensor`'s pixels, read over spans up to `horizon_us`.
    pub(super) fn new(sensor: SensorSize, horizon_us: u32) -> Self {
        let stride = sensor.width as usize + 2;
        Self { stride, stamps: vec![NEVER; stride * (sensor.height as usize + 2)], origin_us: i64::MAX, horizon_us }
    }

    /// The padded index of pixel `(x, y)`.
    #[inline(always)]
    pub(super) fn index(&self, x: u16, y: u16) -> usize {
        (y as usize + 1) * self.stride + x as usize + 1
    }

    /// `t_us` as an offset of the map, moving the origin (and forgetting stamps older than
    /// the horizon) when it leaves the 32-bit range or time goes back.
    #[inline(always)]
    pub(super) fn offset(&mut self, t_us: i64) -> u32 {
        // One unsigned compare: a time before the origin wraps far past the range too.
        let since = t_us.wrapping_sub(self.origin_us) as u64;
        if since < u32::MAX as u64 { since as u32 } else { self.rebase(t_us) }
    }

    #[cold]
    fn rebase(&mut self, t_us: i64) -> u32 {
        // Offsets start past the horizon, so that NEVER (0) is always older than it.
        let new_origin = t_us - self.horizon_us as i64 - 1;
        match new_origin.checked_sub(self.origin_us) {
            Some(shift) if (0..u32::MAX as i64).contains(&shift) => {
                self.stamps.iter_mut().for_each(|s| *s = s.saturating_sub(shift as u32));
            }
            // The first event, time gone back (a new clock) or far ahead: nothing before counts.
            _ => self.stamps.fill(NEVER),
        }
        self.origin_us = new_origin;
        (t_us - new_origin) as u32
    }

    /// The stamp at padded index `i`.
    #[inline(always)]
    pub(super) fn get(&self, i: usize) -> u32 {
        self.stamps[i]
    }

    /// Sets the stamp at padded index `i`.
    #[inline(always)]
    pub(super) fn set(&mut self, i: usize, offset: u32) {
        self.stamps[i] = offset;
    }

    /// Asks the cache for the stamps around pixel `(x, y)` (its three rows), which a
    /// neighbourhood read will want soon. A pixel off the sensor asks for nothing useful
    /// and does no harm.
    #[inline(always)]
    pub(super) fn prefetch_around(&self, x: u16, y: u16) {
        let i = self.index(x, y);
        let s = self.stride;
        [i - s - 1, i - 1, i + s - 1].into_iter().for_each(|row| prefetch(&self.stamps, row));
    }

    /// Asks the cache for pixel `(x, y)`'s stamp.
    #[inline(always)]
    pub(super) fn prefetch_one(&self, x: u16, y: u16) {
        prefetch(&self.stamps, self.index(x, y));
    }

    /// Sets the 8 stamps around padded index `i` (not its own) to `offset`; returns the
    /// stamp `i` had.
    #[inline(always)]
    pub(super) fn replace_around(&mut self, i: usize, offset: u32) -> u32 {
        let s = self.stride;
        // One bounds check for the block of three rows; the rest is within it.
        let block = &mut self.stamps[i - s - 1..i + s + 2];
        let own = block[s + 1];
        block[..3].fill(offset);
        block[s] = offset;
        block[s + 2] = offset;
        block[2 * s..].fill(offset);
        own
    }
}

/// How many events ahead the filters ask the cache for their map entries: enough for
/// the reads of several events to be under way at once, few enough that the lines are
/// still there when they are read.
pub(super) const PREFETCH_AHEAD: usize = 8;

/// Asks the cache for `values[i]`: the filters' maps are read at random pixels, and
/// waiting for those reads one event after another is what bounds them. Nothing is read,
/// so `i` needs no bounds check (a prefetch of an address out of range does nothing).
#[inline(always)]
pub(super) fn prefetch<T>(values: &[T], i: usize) {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::{_MM_HINT_T0, _mm_prefetch};
        // SAFETY: SSE is part of x86_64; a prefetch reads nothing and cannot fault, and
        // the address is only computed (wrapping), never dereferenced.
        unsafe { _mm_prefetch::<_MM_HINT_T0>(values.as_ptr().wrapping_add(i).cast()) };
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = (values, i);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn offsets_survive_a_rebase_and_time_going_back_forgets() {
        let mut map = StampMap::new(SensorSize::new(4, 3), 1000);
        let i = map.index(2, 1);
        let first = map.offset(5_000);
        assert!(first > 1000);
        map.set(i, first);
        // Far later: the origin moves; the old stamp is older than any horizon.
        let later = map.offset(5_000 + u32::MAX as i64 + 10);
        assert!(later.wrapping_sub(map.get(i)) > 1000 || map.get(i) == NEVER);
        // Back in time: everything forgotten.
        let back = map.offset(0);
        map.set(i, back);
        assert_eq!(map.replace_around(i, back + 1), back);
        assert_eq!(map.get(i), back);
        assert_eq!(map.get(i - map.stride - 1), back + 1);
        assert_eq!(map.get(i + map.stride + 2), NEVER);
    }
}
