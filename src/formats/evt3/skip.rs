//! Skipping blocks of EVT 3.0 words undecoded: their events counted, the decoder's
//! registers left exactly as decoding them would leave them; and finding footing again
//! after a jump over words unread.
//!
//! A reader that falls behind a fast sensor, or whose events a rate budget would thin
//! anyway, decodes only a share of its blocks ([`super::Evt3Decoder::set_keep_share`]).
//! The rest pass through here: one table-driven pass over the words (an event count
//! per word by popcount, and where each word type was last seen), then the registers are
//! set from the last words of each type, so the next decoded block continues with the
//! right time, row, column and polarity. It costs a fraction of decoding (no event is
//! written), which is what lets a 2-core host keep up with hundreds of Mev/s.

use super::{Evt3Decoder, ROLLOVER_US, Registers, TALLY, TIME_HIGH_HALF_RANGE};

/// Per word type: the bits of the word that are events (one per set bit), and a bit
/// outside them for a word that is one event (ADDR_X).
const EVENT_BITS: [(u32, u32); 16] = {
    let mut t = [(0u32, 0u32); 16];
    t[0x2] = (0, 1 << 16);
    t[0x4] = (0xfff, 0);
    t[0x5] = (0xff, 0);
    t
};

/// Which registers words have set again since a jump, and in how many blocks.
#[derive(Clone, Copy, Debug, Default)]
pub(super) struct Footing {
    time_high: bool,
    addr_y: bool,
    base_x: bool,
    blocks: u32,
}

/// After a jump, a stream without VECT_BASE_X words (no vector words) resumes after
/// this many blocks with a TIME_HIGH and an ADDR_Y.
const FOOTING_BLOCKS: u32 = 8;

impl Evt3Decoder {
    /// Decodes only `share` (0 to 1) of the blocks of words from now on, spread evenly;
    /// the others are skipped undecoded, their events counted
    /// ([`Evt3Decoder::skipped_events`]), the time base and addresses kept exact. For a
    /// reader that must keep up with a sensor faster than it can decode, or whose events
    /// a rate budget would thin anyway: a block is ~1000 words, a few µs of a dense
    /// stream, so the events kept stay spread through every window.
    pub fn set_keep_share(&mut self, share: f64) {
        self.keep_share = share.clamp(0.0, 1.0);
    }

    /// CD events in the blocks skipped undecoded so far.
    pub fn skipped_events(&self) -> u64 {
        self.skipped_events
    }

    /// The registers are unknown from here on (the caller jumped over words unread):
    /// blocks are skipped, their events counted, until words set them again.
    pub fn lose_footing(&mut self) {
        self.footing = Some(Footing::default());
    }

    /// Skips `block` while the registers are unknown after a jump; `false` once they
    /// are known again (the block is then decoded), or for a block with a trigger.
    pub(super) fn find_footing(&mut self, block: &[u8]) -> bool {
        let Some(set) = self.skip_block(block) else {
            return false;
        };
        let f = self.footing.as_mut().expect("only while finding footing");
        (f.time_high, f.addr_y, f.base_x) = (f.time_high | set.time_high, f.addr_y | set.addr_y, f.base_x | set.base_x);
        f.blocks += 1;
        if f.time_high && f.addr_y && (f.base_x || f.blocks >= FOOTING_BLOCKS) {
            self.footing = None;
        }
        true
    }

    /// Skips `block` undecoded, counting its events and words; `None` (nothing done)
    /// for a block with a trigger, which is decoded instead.
    pub(super) fn skip_block(&mut self, block: &[u8]) -> Option<Set> {
        let epoch_at_start = self.registers.epoch;
        let skipped = skip_words(&mut self.registers, block)?;
        self.skipped_events += skipped.events;
        self.report.time_rollovers += ((self.registers.epoch - epoch_at_start) / ROLLOVER_US) as u64;
        self.skipped_by_type[0xe] += skipped.tally >> 16 & 0xffff;
        self.skipped_by_type[0xf] += skipped.tally >> 32 & 0xffff;
        self.skipped_by_type[0x1] += skipped.tally >> 48;
        Some(skipped.set)
    }
}

/// What a skipped block held.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub(super) struct Skipped {
    /// CD events in it.
    pub events: u64,
    /// Its words without CD events, packed as [`TALLY`] packs them.
    pub tally: u64,
    /// Which registers its words set.
    pub set: Set,
}

/// Registers a run of words set (a jump over unread words needs all of them set again).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub(super) struct Set {
    /// A TIME_HIGH word.
    pub time_high: bool,
    /// An ADDR_Y word.
    pub addr_y: bool,
    /// A VECT_BASE_X word.
    pub base_x: bool,
}

/// What one pass over a run of words found: enough to count them and to set the
/// registers as decoding them would.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
struct Summary {
    events: u64,
    /// As [`TALLY`] packs it (EXT_TRIGGER words in the low lane).
    tally: u64,
    /// TIME_HIGH words (from [`summarize_avx2`]: 1 for any).
    highs: u32,
    /// 1-based position of the first TIME_HIGH (0: none), and the smallest and largest
    /// TIME_HIGH value: values within half the counter's range of each other cannot roll
    /// over among themselves, only against the time before the run.
    first_high: usize,
    min_high: u16,
    max_high: u16,
    /// 1-based positions of the last TIME_HIGH, TIME_LOW, ADDR_Y and VECT_BASE_X words
    /// (0: none in the run).
    last_high: usize,
    last_low: usize,
    last_y: usize,
    last_base: usize,
    /// VECT_12 and VECT_8 words after the last VECT_BASE_X (all of them when none): they
    /// move the column on by 12 and 8.
    vectors_after_base: [u32; 2],
}

impl Summary {
    /// This run followed by `later`, which starts `offset` words after this one.
    fn then(self, later: Summary, offset: usize) -> Summary {
        let pick = |a: usize, b: usize| if b > 0 { b + offset } else { a };
        Summary {
            events: self.events + later.events,
            tally: self.tally + later.tally,
            highs: self.highs + later.highs,
            first_high: if self.first_high > 0 { self.first_high } else { pick(0, later.first_high) },
            min_high: self.min_high.min(later.min_high),
            max_high: self.max_high.max(later.max_high),
            last_high: pick(self.last_high, later.last_high),
            last_low: pick(self.last_low, later.last_low),
            last_y: pick(self.last_y, later.last_y),
            last_base: pick(self.last_base, later.last_base),
            vectors_after_base: if later.last_base > 0 {
                later.vectors_after_base
            } else {
                [
                    self.vectors_after_base[0] + later.vectors_after_base[0],
                    self.vectors_after_base[1] + later.vectors_after_base[1],
                ]
            },
        }
    }
}

/// Skips the whole words of `block` (at most 2^16 of them): returns its events and
/// tally and moves `r` to where decoding the block would leave it, or returns `None`
/// and leaves `r` alone when the block has an EXT_TRIGGER word (triggers are rare and
/// never skipped: such a block is decoded).
pub(super) fn skip_words(r: &mut Registers, block: &[u8]) -> Option<Skipped> {
    let block = &block[..block.len() & !1];
    let summary = summarize(block);
    if summary.tally & 0xffff > 0 {
        return None;
    }
    let word = |i: usize| u16::from_le_bytes([block[2 * (i - 1)], block[2 * (i - 1) + 1]]) as u32;
    // Time: every TIME_HIGH in turn for rollovers (real streams have one or none in a
    // block), then the last TIME_HIGH and the TIME_LOW after it.
    let rolls = |high: i64, value: i64| ((high - value > TIME_HIGH_HALF_RANGE as i64) as i64) * ROLLOVER_US;
    let mut high = r.time >> 12;
    if summary.highs > 0 && summary.max_high - summary.min_high < TIME_HIGH_HALF_RANGE {
        r.epoch += rolls(high, (word(summary.first_high) & 0xfff) as i64);
        high = (word(summary.last_high) & 0xfff) as i64;
    } else if summary.highs > 0 {
        for pair in block.chunks_exact(2).filter(|w| w[1] >> 4 == 0x8) {
            let value = (u16::from_le_bytes([pair[0], pair[1]]) & 0xfff) as i64;
            r.epoch += rolls(high, value);
            high = value;
        }
    }
    if summary.last_low > summary.last_high {
        r.time = high << 12 | (word(summary.last_low) & 0xfff) as i64;
    } else if summary.last_high > 0 {
        r.time = high << 12;
    }
    if summary.last_y > 0 {
        r.y = word(summary.last_y) & 0x7ff;
    }
    if summary.last_base > 0 {
        let base = word(summary.last_base);
        (r.base_x, r.on) = ((base & 0x7ff) as u16, base >> 11 & 1);
    }
    let [v12, v8] = summary.vectors_after_base;
    r.base_x = r.base_x.wrapping_add((12 * v12 + 8 * v8) as u16);
    let set = Set { time_high: summary.highs > 0, addr_y: summary.last_y > 0, base_x: summary.last_base > 0 };
    Some(Skipped { events: summary.events, tally: summary.tally, set })
}

/// The summary of the whole words of `block`: 16 words at a time with AVX2, the rest
/// (and everything at the scalar level) one by one.
fn summarize(block: &[u8]) -> Summary {
    #[cfg(target_arch = "x86_64")]
    if crate::runtime::simd::level() >= crate::runtime::simd::Level::Avx2
        && std::is_x86_feature_detected!("avx2")
        && std::is_x86_feature_detected!("popcnt")
        && std::is_x86_feature_detected!("lzcnt")
    {
        let split = block.len() & !31;
        // SAFETY: the CPU has AVX2, POPCNT and LZCNT (checked just above).
        let head = unsafe { summarize_avx2(&block[..split]) };
        return head.then(summarize_words(&block[split..]), split / 2);
    }
    summarize_words(block)
}

/// [`summarize`] one word at a time, no branch on the word type.
fn summarize_words(block: &[u8]) -> Summary {
    let mut s = Summary { min_high: u16::MAX, ..Summary::default() };
    for (i, pair) in block.chunks_exact(2).enumerate() {
        let w = u16::from_le_bytes([pair[0], pair[1]]) as u32;
        let kind = (w >> 12) as usize;
        let (bits, one) = EVENT_BITS[kind];
        s.events += ((w & bits) | one).count_ones() as u64;
        s.tally += TALLY[kind];
        s.highs += (kind == 0x8) as u32;
        if kind == 0x8 {
            let value = (w & 0xfff) as u16;
            (s.min_high, s.max_high) = (s.min_high.min(value), s.max_high.max(value));
            s.first_high = if s.first_high == 0 { i + 1 } else { s.first_high };
        }
        let at = |last: usize, k: usize| if kind == k { i + 1 } else { last };
        (s.last_high, s.last_low, s.last_y, s.last_base) =
            (at(s.last_high, 0x8), at(s.last_low, 0x6), at(s.last_y, 0x0), at(s.last_base, 0x3));
        s.vectors_after_base = if kind == 0x3 {
            [0, 0]
        } else {
            [s.vectors_after_base[0] + (kind == 0x4) as u32, s.vectors_after_base[1] + (kind == 0x5) as u32]
        };
    }
    s
}

/// Per word type, as a byte table for AVX2 byte shuffles (both 128-bit halves alike).
#[cfg(target_arch = "x86_64")]
const fn by_kind(f: [u8; 16]) -> [u8; 32] {
    let mut t = [0u8; 32];
    let mut i = 0;
    while i < 16 {
        t[i] = f[i];
        t[i + 16] = f[i];
        i += 1;
    }
    t
}

/// A byte table of 1 for the word types in `kinds`, 0 for the others.
#[cfg(target_arch = "x86_64")]
const fn one_for(kinds: &[usize]) -> [u8; 32] {
    let mut f = [0u8; 16];
    let mut i = 0;
    while i < kinds.len() {
        f[kinds[i]] = 1;
        i += 1;
    }
    by_kind(f)
}

/// The words without CD events, counted by [`summarize_avx2`] as [`TALLY`] groups
/// them, each by a byte table: EXT_TRIGGER, OTHERS, CONTINUED, reserved types.
#[cfg(target_arch = "x86_64")]
const COUNTED: [[u8; 32]; 4] =
    [one_for(&[0xa]), one_for(&[0xe]), one_for(&[0x7, 0xf]), one_for(&[0x1, 0x9, 0xb, 0xc, 0xd])];

/// [`summarize`] of 32-byte chunks (a whole number of them), 16 words a chunk. A
/// forward pass with no branch counts events (event bits masked by type through byte
/// tables, counted by nibble tables) and the words without CD events, and keeps the
/// TIME_HIGH range; the last word of each register's type is then found chunk by chunk
/// back from the end, and the first TIME_HIGH from the start: a few chunks in real
/// streams (the whole block for a type it lacks). Written without closures: a closure
/// is not built with the function's target features, and would not be inlined.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,popcnt,lzcnt")]
fn summarize_avx2(block: &[u8]) -> Summary {
    use std::arch::x86_64::*;
    macro_rules! load {
        ($bytes:expr) => {{
            let bytes: &[u8] = $bytes;
            assert!(bytes.len() >= 32);
            // SAFETY: `bytes` holds 32 readable bytes (checked); no alignment requirement.
            unsafe { _mm256_loadu_si256(bytes.as_ptr().cast()) }
        }};
    }
    macro_rules! table {
        ($t:expr) => {
            load!(&$t[..])
        };
    }
    let mask_low = table!(by_kind([0, 0, 0, 0, 0xff, 0xff, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]));
    let mask_high = table!(by_kind([0, 0, 0, 0, 0x0f, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]));
    let addr_x = table!(by_kind([0, 0, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]));
    let popcount = table!(by_kind([0, 1, 1, 2, 1, 2, 2, 3, 1, 2, 2, 3, 2, 3, 3, 4]));
    let counted = [table!(COUNTED[0]), table!(COUNTED[1]), table!(COUNTED[2]), table!(COUNTED[3])];
    let nibble = _mm256_set1_epi8(0x0f);
    let kind_mask = _mm256_set1_epi16(0xf000u16 as i16);
    let zero = _mm256_setzero_si256();
    let (mut min_high, mut max_high) = (_mm256_set1_epi16(-1), zero);
    let (mut counts, mut total) = (zero, zero);
    // Words of each counted type in 16-bit lanes (a block has under 2^16 words).
    let mut n = [zero; 4];
    let chunks = block.chunks_exact(32);
    for (c, chunk) in chunks.clone().enumerate() {
        let v = load!(chunk);
        // The type in each lane's low byte, its high byte 0x80 so a shuffle gives 0 there.
        let kind = _mm256_or_si256(_mm256_srli_epi16::<12>(v), _mm256_set1_epi16(0x8000u16 as i16));
        let mask = _mm256_or_si256(
            _mm256_shuffle_epi8(mask_low, kind),
            _mm256_slli_epi16::<8>(_mm256_shuffle_epi8(mask_high, kind)),
        );
        let bits = _mm256_and_si256(v, mask);
        let ones = _mm256_add_epi8(
            _mm256_shuffle_epi8(popcount, _mm256_and_si256(bits, nibble)),
            _mm256_shuffle_epi8(popcount, _mm256_and_si256(_mm256_srli_epi16::<4>(bits), nibble)),
        );
        // At most 8 a byte a chunk: bytes are summed into 64-bit lanes every 16 chunks.
        counts = _mm256_add_epi8(counts, _mm256_add_epi8(ones, _mm256_shuffle_epi8(addr_x, kind)));
        if c % 16 == 15 {
            total = _mm256_add_epi64(total, _mm256_sad_epu8(counts, zero));
            counts = zero;
        }
        n[0] = _mm256_add_epi16(n[0], _mm256_shuffle_epi8(counted[0], kind));
        n[1] = _mm256_add_epi16(n[1], _mm256_shuffle_epi8(counted[1], kind));
        n[2] = _mm256_add_epi16(n[2], _mm256_shuffle_epi8(counted[2], kind));
        n[3] = _mm256_add_epi16(n[3], _mm256_shuffle_epi8(counted[3], kind));
        let is_high = _mm256_cmpeq_epi16(_mm256_and_si256(v, kind_mask), _mm256_set1_epi16(0x8000u16 as i16));
        let value = _mm256_andnot_si256(kind_mask, v);
        min_high =
            _mm256_min_epu16(min_high, _mm256_or_si256(value, _mm256_andnot_si256(is_high, _mm256_set1_epi16(-1))));
        max_high = _mm256_max_epu16(max_high, _mm256_and_si256(value, is_high));
    }
    total = _mm256_add_epi64(total, _mm256_sad_epu8(counts, zero));
    // Stored once a block: the lanes summed and reduced as plain integers.
    let (mut events, mut lanes) = ([0u64; 4], [[0u16; 16]; 6]);
    // SAFETY: each array holds 32 writable bytes; no alignment requirement.
    unsafe {
        _mm256_storeu_si256(events.as_mut_ptr().cast(), total);
        for (lanes, v) in lanes.iter_mut().zip([n[0], n[1], n[2], n[3], min_high, max_high]) {
            _mm256_storeu_si256(lanes.as_mut_ptr().cast(), v);
        }
    }
    let sum = |lanes: &[u16; 16]| lanes.iter().map(|&k| k as u64).sum::<u64>();
    let (min_high, max_high) =
        (lanes[4].into_iter().min().unwrap_or(u16::MAX), lanes[5].into_iter().max().unwrap_or(0));
    let any_high = min_high <= max_high;
    let mut s = Summary {
        events: events.iter().sum(),
        tally: sum(&lanes[0]) | sum(&lanes[1]) << 16 | sum(&lanes[2]) << 32 | sum(&lanes[3]) << 48,
        min_high,
        max_high,
        ..Summary::default()
    };
    // One bit a word of the type (its low byte's), at bit 2j for word j of a chunk.
    macro_rules! of_kind {
        ($v:expr, $k:expr) => {
            _mm256_movemask_epi8(_mm256_cmpeq_epi16(
                _mm256_and_si256($v, kind_mask),
                _mm256_set1_epi16((($k as u16) << 12) as i16),
            )) as u32
                & 0x5555_5555
        };
    }
    let last_word = |m: u32| (31 - m.leading_zeros()) as usize / 2;
    let (mut want_high, mut want_low, mut want_y, mut want_base) = (any_high, true, true, true);

    let mut vectors_after = [0u32; 2];
    for (c, chunk) in chunks.clone().enumerate().rev() {
        if !(want_high || want_low || want_y || want_base) {
            break;
        }
        let v = load!(chunk);
        let first = 16 * c + 1;
        let high = of_kind!(v, 0x8);
        if want_low {
            // Only a TIME_LOW after the last TIME_HIGH counts.
            let low = of_kind!(v, 0x6);
            let after_high = if high != 0 { low & !((2u32 << (2 * last_word(high))) - 1) } else { low };
            if after_high != 0 {
                (s.last_low, want_low) = (first + last_word(after_high), false);
            } else if high != 0 {
                want_low = false;
            }
        }
        if want_high && high != 0 {
            (s.last_high, want_high) = (first + last_word(high), false);
        }
        if want_y {
            let y = of_kind!(v, 0x0);
            if y != 0 {
                (s.last_y, want_y) = (first + last_word(y), false);
            }
        }
        if want_base {
            let (base, v12, v8) = (of_kind!(v, 0x3), of_kind!(v, 0x4), of_kind!(v, 0x5));
            let above = if base != 0 { !((2u32 << (2 * last_word(base))) - 1) } else { !0 };
            vectors_after[0] += (v12 & above).count_ones();
            vectors_after[1] += (v8 & above).count_ones();
            if base != 0 {
                (s.last_base, want_base) = (first + last_word(base), false);
            }
        }
    }
    // Without a VECT_BASE_X the looking back went through the whole block: every
    // vector word counted.
    s.vectors_after_base = vectors_after;
    if any_high {
        for (c, chunk) in chunks.enumerate() {
            let high = of_kind!(load!(chunk), 0x8);
            if high != 0 {
                s.first_high = 16 * c + high.trailing_zeros() as usize / 2 + 1;
                break;
            }
        }
        s.highs = 1;
    }
    s
}

#[cfg(test)]
mod tests {
    use super::super::{SCRATCH_EVENTS, Scratch, decode_word_run};
    use super::*;

    /// Registers as a tuple, to compare.
    fn state(r: &Registers) -> (i64, i64, u32, u16, u32) {
        (r.time, r.epoch, r.y, r.base_x, r.on)
    }

    /// Random word streams in blocks: skipping each block leaves the registers where
    /// the word loop leaves them and counts the events it decodes, at every SIMD level.
    #[test]
    fn a_skipped_block_leaves_the_registers_where_decoding_leaves_them() {
        for level in crate::runtime::simd::Level::all_supported() {
            crate::runtime::simd::with_level(level, skipping_matches_decoding).unwrap();
        }
    }

    fn skipping_matches_decoding() {
        let mut rng = crate::rng::Rng::new(5);
        let mut scratch = Box::new(Scratch {
            t_us: [0; SCRATCH_EVENTS],
            xyp: [0; SCRATCH_EVENTS],
            x: [0; SCRATCH_EVENTS],
            y: [0; SCRATCH_EVENTS],
            p: [0; SCRATCH_EVENTS],
        });
        let mut high = 0xff0u16;
        let (mut checked, mut with_trigger) = (0, 0);
        for block_words in [1, 7, 16, 64, 100, 1024] {
            let mut decoded = Registers { time: 0xff0 << 12, epoch: 0, y: 3, base_x: 17, on: 1 };
            for _ in 0..400 {
                let words: Vec<u16> = (0..block_words)
                    .map(|_| {
                        let v = rng.below(1 << 12) as u16;
                        match rng.below(1000) {
                            // TIME_HIGH: mostly a step on, sometimes back, sometimes a rollover.
                            0..=39 => {
                                high = match rng.below(20) {
                                    0 => high.wrapping_sub(rng.below(3) as u16),
                                    1 => rng.below(8) as u16,
                                    _ => high.wrapping_add(rng.below(2) as u16),
                                } & 0xfff;
                                0x8000 | high
                            }
                            40..=239 => 0x6000 | v,
                            240..=339 => v & 0x7ff,
                            340..=439 => 0x3000 | v,
                            440..=639 => 0x4000 | v,
                            640..=739 => 0x5000 | v & 0xff,
                            740..=989 => 0x2000 | v & 0x7ff,
                            990 if rng.below(30) == 0 => 0xa000 | v & 0xf01,
                            _ => (rng.below(16) as u16) << 12 | v,
                        }
                    })
                    .collect();
                let bytes: Vec<u8> = words.iter().flat_map(|w| w.to_le_bytes()).collect();
                let mut skipped = decoded;
                let skip = skip_words(&mut skipped, &bytes);
                let (mut n, mut tally) = (0, 0);
                decode_word_run(&mut decoded, &mut scratch, &bytes, &mut n, &mut tally);
                match skip {
                    Some(s) => {
                        assert_eq!(state(&skipped), state(&decoded), "{words:04x?}");
                        assert_eq!((s.events, s.tally), (n as u64, tally), "{words:04x?}");
                        checked += 1;
                    }
                    None => {
                        assert!(tally & 0xffff > 0, "only a block with a trigger is declined");
                        with_trigger += 1;
                    }
                }
            }
        }
        assert!(checked > 1000 && with_trigger > 100, "{checked} blocks skipped, {with_trigger} declined");
    }
}
