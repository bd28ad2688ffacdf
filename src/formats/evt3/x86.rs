//! AVX-512 decoding of 32 words at once.
//!
//! Each register is forward-filled across the chunk: a prefix maximum over lane
//! numbers finds, for every lane, the last word at or before it that set the register,
//! and a permute fetches that word's value. The x base of vector words is the last
//! VECT_BASE_X plus a prefix sum of the spans since. Each lane then holds up to two
//! events, which are compressed into the scratch columns. Chunks with a vector word of
//! three or more events (rare: 1 % of them on a dense recording) or with a TIME_HIGH
//! that could be a rollover are left to the word loop.

use std::arch::x86_64::*;

use super::{ChunkOffers, MAX_WORD_RUN_CHUNKS, Registers, Scratch, TIME_HIGH_HALF_RANGE, decode_word_run};
use crate::runtime::simd::lanes32::{INTERLEAVE_HIGH, INTERLEAVE_LOW};

/// Whether the CPU has what [`chunk`] uses, and the SIMD level in force allows it.
pub(super) fn avx512_available() -> bool {
    crate::runtime::simd::level() >= crate::runtime::simd::Level::Avx512
        && std::is_x86_feature_detected!("avx512f")
        && std::is_x86_feature_detected!("avx512bw")
        && std::is_x86_feature_detected!("avx512bitalg")
        && std::is_x86_feature_detected!("bmi2")
}

/// Whether the CPU has what [`chunk_avx2`] uses, and the SIMD level in force allows it.
pub(super) fn avx2_available() -> bool {
    crate::runtime::simd::level() >= crate::runtime::simd::Level::Avx2
        && std::is_x86_feature_detected!("avx2")
        && std::is_x86_feature_detected!("bmi2")
        && std::is_x86_feature_detected!("popcnt")
}

/// The words of `block`, each chunk of `BYTES` offered to `chunk` as `offers` says,
/// the others decoded by the word loop. Inlined into each kernel's build.
#[inline(always)]
fn offer_chunks<const BYTES: usize>(
    registers: &mut Registers,
    s: &mut Scratch,
    block: &[u8],
    offers: &mut ChunkOffers,
    mut chunk: impl FnMut(&[u8; BYTES], &mut Registers, &mut Scratch, &mut usize, &mut u64) -> bool,
) -> (usize, u64) {
    // A local copy, which the compiler keeps in machine registers.
    let mut r = *registers;
    let (mut n, mut tally) = (0usize, 0u64);
    let mut at = 0;
    while at + BYTES <= block.len() {
        if offers.skip_chunks == 0 {
            if chunk(block[at..at + BYTES].try_into().expect("one chunk"), &mut r, s, &mut n, &mut tally) {
                at += BYTES;
                offers.next_run_chunks = 1;
                continue;
            }
            offers.skip_chunks = offers.next_run_chunks;
            offers.next_run_chunks = (2 * offers.next_run_chunks).min(MAX_WORD_RUN_CHUNKS);
        }
        let run = offers.skip_chunks.min((block.len() - at) / BYTES);
        decode_word_run(&mut r, s, &block[at..at + BYTES * run], &mut n, &mut tally);
        at += BYTES * run;
        offers.skip_chunks -= run;
    }
    decode_word_run(&mut r, s, &block[at..], &mut n, &mut tally);
    *registers = r;
    (n, tally)
}

/// The words of `block` through [`chunk`] and the word loop.
#[target_feature(enable = "avx512f,avx512bw,avx512bitalg,bmi2")]
pub(super) fn decode_words_avx512(
    registers: &mut Registers,
    s: &mut Scratch,
    block: &[u8],
    offers: &mut ChunkOffers,
) -> (usize, u64) {
    offer_chunks::<64>(registers, s, block, offers, |b, r, s, n, t| chunk(b, r, s, n, t))
}

/// The words of `block` through [`chunk_avx2`] and the word loop.
#[target_feature(enable = "avx2,bmi2,popcnt")]
pub(super) fn decode_words_avx2(
    registers: &mut Registers,
    s: &mut Scratch,
    block: &[u8],
    offers: &mut ChunkOffers,
) -> (usize, u64) {
    offer_chunks::<32>(registers, s, block, offers, |b, r, s, n, t| chunk_avx2(b, r, s, n, t))
}

/// Lane numbers 0..32 of a register of 16-bit lanes.
const LANES: [u16; 32] = {
    let mut l = [0u16; 32];
    let mut i = 0;
    while i < 32 {
        l[i] = i as u16;
        i += 1;
    }
    l
};

/// Lane i: the maximum of lanes 0..=i (a log-step scan over 16-bit lanes). With
/// 8-bit values in both bytes of a lane, it scans the two bytes separately.
#[target_feature(enable = "avx512f,avx512bw")]
#[inline]
fn prefix_max_bytes(mut v: __m512i, lanes: __m512i) -> __m512i {
    for shift in [1u32, 2, 4, 8, 16] {
        let from = _mm512_sub_epi16(lanes, _mm512_set1_epi16(shift as i16));
        let shifted = _mm512_maskz_permutexvar_epi16(!0u32 << shift, from, v);
        v = _mm512_max_epu8(v, shifted);
    }
    v
}

/// 16-bit lane 31 of `v`.
#[target_feature(enable = "avx512f,avx512bw")]
#[inline]
fn last_lane(v: __m512i) -> u32 {
    _mm_extract_epi16::<7>(_mm512_extracti32x4_epi32::<3>(v)) as u32
}

/// Lane i: the sum of lanes 0..=i (16-bit lanes, wrapping).
#[target_feature(enable = "avx512f,avx512bw")]
#[inline]
fn prefix_sum(mut v: __m512i, lanes: __m512i) -> __m512i {
    for shift in [1u32, 2, 4, 8, 16] {
        let from = _mm512_sub_epi16(lanes, _mm512_set1_epi16(shift as i16));
        v = _mm512_add_epi16(v, _mm512_maskz_permutexvar_epi16(!0u32 << shift, from, v));
    }
    v
}

/// Trailing zeros of each 16-bit lane (16 for a zero lane).
#[target_feature(enable = "avx512f,avx512bw,avx512bitalg")]
#[inline]
fn trailing_zeros(v: __m512i) -> __m512i {
    let lowest = _mm512_and_si512(v, _mm512_sub_epi16(_mm512_setzero_si512(), v));
    _mm512_popcnt_epi16(_mm512_sub_epi16(lowest, _mm512_set1_epi16(1)))
}

/// Decodes one chunk of 32 words into the scratch columns at slot `n` and returns
/// true, or returns false (changing nothing) when the word loop must decode it: a
/// vector word with more than two events, or a TIME_HIGH that could be a rollover.
///
/// Each lane gives at most two events (an ADDR_X one, a vector word up to two), in
/// word order and, within a vector word, in bit order.
#[target_feature(enable = "avx512f,avx512bw,avx512bitalg,bmi2")]
#[inline]
pub(super) fn chunk(bytes: &[u8; 64], r: &mut Registers, s: &mut Scratch, n: &mut usize, tally: &mut u64) -> bool {
    // SAFETY: `bytes` holds 64 readable bytes; the load has no alignment requirement.
    let w = unsafe { _mm512_loadu_si512(bytes.as_ptr().cast()) };
    let kind = _mm512_srli_epi16::<12>(w);
    let is = |k: i16| _mm512_cmpeq_epi16_mask(kind, _mm512_set1_epi16(k));
    let splat = _mm512_set1_epi16;
    let value = _mm512_and_si512(w, splat(0xfff));
    let (addr_y, addr_x, time_low, time_high) = (is(0x0), is(0x2), is(0x6), is(0x8));
    let (base_set, vect_12, vect_8) = (is(0x3), is(0x4), is(0x5));
    let vector = vect_12 | vect_8;
    // No rollover is possible when every TIME_HIGH lies in [high, high + half range):
    // then no step between two of them goes back by more than half the range.
    let high_now = (r.time >> 12) as i16;
    let ahead = _mm512_sub_epi16(value, splat(high_now));
    if _mm512_mask_cmpge_epu16_mask(time_high, ahead, splat(TIME_HIGH_HALF_RANGE as i16)) != 0 {
        return false;
    }
    // SAFETY: LANES holds 32 u16.
    let lanes = unsafe { _mm512_loadu_si512(LANES.as_ptr().cast()) };
    let numbers = _mm512_add_epi16(lanes, splat(1));
    // Lane numbers + 1 of the words that set each register, two registers a scan
    // (one per byte): y and the low time bits (TIME_LOW sets them, TIME_HIGH clears
    // them); the high time bits and the x base (VECT_BASE_X).
    let pack = |low: __mmask32, high: __mmask32| {
        _mm512_or_si512(
            _mm512_maskz_mov_epi16(low, numbers),
            _mm512_slli_epi16::<8>(_mm512_maskz_mov_epi16(high, numbers)),
        )
    };
    let last = prefix_max_bytes(pack(addr_y, time_low | time_high), lanes);
    let last_2 = prefix_max_bytes(pack(time_high, base_set), lanes);
    let low_byte = |v: __m512i| _mm512_and_si512(v, splat(0xff));
    let (last_y, last_time) = (low_byte(last), _mm512_srli_epi16::<8>(last));
    let (last_high, last_base) = (low_byte(last_2), _mm512_srli_epi16::<8>(last_2));
    // The value of the last setter at or before each lane, or the carried register.
    let fill = |carried: i16, last: __m512i, values: __m512i| {
        let zero = _mm512_setzero_si512();
        let from = _mm512_sub_epi16(last, splat(1));
        _mm512_mask_permutexvar_epi16(splat(carried), _mm512_cmpneq_epi16_mask(last, zero), from, values)
    };
    let y = fill(r.y as i16, last_y, _mm512_and_si512(w, splat(0x7ff)));
    let low = fill((r.time & 0xfff) as i16, last_time, _mm512_maskz_mov_epi16(time_low, value));
    let high = fill(high_now, last_high, value);
    // Each lane's first and second event address, x | p << 11, and which are kept.
    let (first, second, keep_first, keep_second, base_x, on) = if base_set | vector == 0 {
        // Only ADDR_X events (sparse data, most chunks): x and p are in the word.
        (value, value, addr_x, 0, r.base_x, r.on)
    } else {
        // The event bits of the vector words: 12 of a VECT_12, 8 of a VECT_8.
        let bits =
            _mm512_mask_mov_epi16(_mm512_maskz_mov_epi16(vect_12, value), vect_8, _mm512_and_si512(w, splat(0xff)));
        let counts = _mm512_popcnt_epi16(bits);
        if _mm512_cmpgt_epu16_mask(counts, splat(2)) != 0 {
            return false;
        }
        // The x base before each lane: the last VECT_BASE_X value plus the spans
        // (12, 8) of the vector words since, from a prefix sum of spans.
        let span = _mm512_mask_mov_epi16(_mm512_maskz_mov_epi16(vect_12, splat(12)), vect_8, splat(8));
        let spans_through = prefix_sum(span, lanes);
        let spans_before = _mm512_sub_epi16(spans_through, span);
        let x_bits = _mm512_and_si512(w, splat(0x7ff));
        let base_less_spans = fill(r.base_x as i16, last_base, _mm512_sub_epi16(x_bits, spans_before));
        let base = _mm512_add_epi16(base_less_spans, spans_before);
        let on = fill(r.on as i16, last_base, _mm512_and_si512(_mm512_srli_epi16::<11>(w), splat(1)));
        let at_bit = |bit: __m512i| {
            _mm512_or_si512(_mm512_and_si512(_mm512_add_epi16(base, bit), splat(0x7ff)), _mm512_slli_epi16::<11>(on))
        };
        let rest = _mm512_and_si512(bits, _mm512_sub_epi16(bits, splat(1)));
        (
            _mm512_mask_mov_epi16(value, vector, at_bit(trailing_zeros(bits))),
            at_bit(trailing_zeros(rest)),
            addr_x | _mm512_mask_cmpneq_epi16_mask(vector, counts, _mm512_setzero_si512()),
            _mm512_mask_cmpeq_epi16_mask(vector, counts, splat(2)),
            last_lane(_mm512_add_epi16(base_less_spans, spans_through)) as u16,
            last_lane(on),
        )
    };

    let epoch = _mm512_set1_epi64(r.epoch);
    // Stores the `keep` lanes of 16 events (addresses and 32-bit times) at slot n.
    let mut emit = |keep: u16, xyp: __m512i, t: __m512i| {
        if keep == 0 {
            return;
        }
        let xyp = _mm512_maskz_compress_epi32(keep, xyp);
        let t = _mm512_maskz_compress_epi32(keep, t);
        let t_first = _mm512_add_epi64(_mm512_cvtepu32_epi64(_mm512_castsi512_si256(t)), epoch);
        let t_second = _mm512_add_epi64(_mm512_cvtepu32_epi64(_mm512_extracti64x4_epi64::<1>(t)), epoch);
        let at = *n;
        // Whole registers are stored; slots past the kept events are overwritten later.
        let xyp_out = &mut s.xyp[at..at + 16];
        let t_out = &mut s.t_us[at..at + 16];
        // SAFETY: both slices hold 16 elements (64 and 128 bytes); unaligned stores.
        unsafe {
            _mm512_storeu_si512(xyp_out.as_mut_ptr().cast(), xyp);
            _mm512_storeu_si512(t_out.as_mut_ptr().cast(), t_first);
            _mm512_storeu_si512(t_out[8..].as_mut_ptr().cast(), t_second);
        }
        *n = at + keep.count_ones() as usize;
    };
    // SAFETY: both tables hold 16 u32.
    let (pairs_low, pairs_high) = unsafe {
        (_mm512_loadu_si512(INTERLEAVE_LOW.as_ptr().cast()), _mm512_loadu_si512(INTERLEAVE_HIGH.as_ptr().cast()))
    };
    for half in 0..2 {
        let widen = |v: __m512i| {
            let part = if half == 0 { _mm512_castsi512_si256(v) } else { _mm512_extracti64x4_epi64::<1>(v) };
            _mm512_cvtepu16_epi32(part)
        };
        let y_bits = _mm512_slli_epi32::<12>(widen(y));
        let t = _mm512_or_si512(_mm512_slli_epi32::<12>(widen(high)), widen(low));
        let xyp_first = _mm512_or_si512(widen(first), y_bits);
        let (keep_a, keep_b) = ((keep_first >> (16 * half)) as u16, (keep_second >> (16 * half)) as u16);
        if keep_b == 0 {
            emit(keep_a, xyp_first, t);
            continue;
        }
        // Second events: slots interleaved with the first ones, lane by lane.
        let xyp_second = _mm512_or_si512(widen(second), y_bits);
        let keep = _pdep_u32(keep_a as u32, 0x5555_5555) | _pdep_u32(keep_b as u32, 0xaaaa_aaaa);
        emit(
            keep as u16,
            _mm512_permutex2var_epi32(xyp_first, pairs_low, xyp_second),
            _mm512_permutex2var_epi32(t, pairs_low, t),
        );
        emit(
            (keep >> 16) as u16,
            _mm512_permutex2var_epi32(xyp_first, pairs_high, xyp_second),
            _mm512_permutex2var_epi32(t, pairs_high, t),
        );
    }
    r.y = last_lane(y);
    r.time = (last_lane(high) as i64) << 12 | last_lane(low) as i64;
    (r.base_x, r.on) = (base_x, on);
    // The tally of words without events, as the word loop keeps it.
    let (trigger, others, continued) = (is(0xa), is(0xe), is(0x7) | is(0xf));
    let known = addr_y | addr_x | time_low | time_high | base_set | vector | trigger | others | continued;
    let reserved = 32 - known.count_ones() as u64;
    *tally += trigger.count_ones() as u64
        | (others.count_ones() as u64) << 16
        | (continued.count_ones() as u64) << 32
        | reserved << 48;
    true
}

/// Per 8-bit mask, the 32-bit lanes it selects, in order (compaction by permute).
const COMPRESS_8: [[u32; 8]; 256] = {
    let mut table = [[0u32; 8]; 256];
    let mut mask = 0;
    while mask < 256 {
        let (mut lane, mut at) = (0u32, 0usize);
        while lane < 8 {
            if mask >> lane & 1 == 1 {
                table[mask][at] = lane;
                at += 1;
            }
            lane += 1;
        }
        mask += 1;
    }
    table
};

/// Lane i of 8 32-bit lanes: lanes 0..=i combined by `op` (an associative operation
/// with 0 as identity: unsigned maximum, sum), in log steps.
#[target_feature(enable = "avx2")]
#[inline]
fn prefix_8(v: __m256i, op: impl Fn(__m256i, __m256i) -> __m256i) -> __m256i {
    let v = op(v, _mm256_slli_si256::<4>(v));
    let v = op(v, _mm256_slli_si256::<8>(v));
    // Lane 3 of the low half into every lane of the high half.
    op(v, _mm256_shuffle_epi32::<0xff>(_mm256_permute2x128_si256::<0x08>(v, v)))
}

/// Lane i of 8 32-bit lanes: the maximum of lanes 0..=i.
#[target_feature(enable = "avx2")]
#[inline]
fn prefix_max_8(v: __m256i) -> __m256i {
    prefix_8(v, |a, b| _mm256_max_epu32(a, b))
}

/// Lane i of 8 32-bit lanes: the sum of lanes 0..=i.
#[target_feature(enable = "avx2")]
#[inline]
fn prefix_sum_8(v: __m256i) -> __m256i {
    prefix_8(v, |a, b| _mm256_add_epi32(a, b))
}

/// Lane 7 of `v` in every lane.
#[target_feature(enable = "avx2")]
#[inline]
fn broadcast_last(v: __m256i) -> __m256i {
    _mm256_permutevar8x32_epi32(v, _mm256_set1_epi32(7))
}

/// Lane 7 of `v`.
#[target_feature(enable = "avx2")]
#[inline]
fn last_lane_8(v: __m256i) -> u32 {
    _mm256_extract_epi32::<7>(v) as u32
}

/// A chunk's 16 words as two registers of 8 32-bit lanes (words 0–7, 8–15).
#[derive(Clone, Copy)]
struct Pair(__m256i, __m256i);

/// The value of the last word at or before each lane that set a register (`set`
/// lanes, all bits), or `carried` before the first: a prefix maximum of keys
/// (lane number + 1) << 16 | value, where `values` are below 2^16.
#[target_feature(enable = "avx2")]
#[inline]
fn fill(set: Pair, values: Pair, carried: u32) -> Pair {
    let numbers_a = _mm256_setr_epi32(1 << 16, 2 << 16, 3 << 16, 4 << 16, 5 << 16, 6 << 16, 7 << 16, 8 << 16);
    let numbers_b = _mm256_add_epi32(numbers_a, _mm256_set1_epi32(8 << 16));
    let key = |set: __m256i, numbers: __m256i, values: __m256i| _mm256_and_si256(set, _mm256_or_si256(numbers, values));
    let a = _mm256_max_epu32(prefix_max_8(key(set.0, numbers_a, values.0)), _mm256_set1_epi32(carried as i32));
    let b = _mm256_max_epu32(prefix_max_8(key(set.1, numbers_b, values.1)), broadcast_last(a));
    let low = _mm256_set1_epi32(0xffff);
    Pair(_mm256_and_si256(a, low), _mm256_and_si256(b, low))
}

/// Trailing zeros of each lane holding a power of two (the float exponent).
#[target_feature(enable = "avx2")]
#[inline]
fn log2_of_power(v: __m256i) -> __m256i {
    let exponent = _mm256_srli_epi32::<23>(_mm256_castps_si256(_mm256_cvtepi32_ps(v)));
    _mm256_sub_epi32(exponent, _mm256_set1_epi32(127))
}

/// [`chunk`] for AVX2: decodes 16 words into the scratch columns at slot `n` and
/// returns true, or returns false (changing nothing) when the word loop must decode
/// them: a vector word with more than two events, or a TIME_HIGH that could be a
/// rollover. Registers are forward-filled by prefix maxima of (lane, value) keys in
/// 32-bit lanes, the events of the lanes compacted by permutes from a mask table.
#[target_feature(enable = "avx2,bmi2,popcnt")]
#[inline]
pub(super) fn chunk_avx2(bytes: &[u8; 32], r: &mut Registers, s: &mut Scratch, n: &mut usize, tally: &mut u64) -> bool {
    // SAFETY: `bytes` holds 32 readable bytes; the load has no alignment requirement.
    let w16 = unsafe { _mm256_loadu_si256(bytes.as_ptr().cast()) };
    let kind = _mm256_srli_epi16::<12>(w16);
    let is = |k: i16| _mm256_cmpeq_epi16(kind, _mm256_set1_epi16(k));
    // Two mask bits per word.
    let count = |m: __m256i| (_mm256_movemask_epi8(m) as u32).count_ones() / 2;
    let (addr_y, addr_x, base_set, vect_12, vect_8, time_low, time_high) =
        (is(0x0), is(0x2), is(0x3), is(0x4), is(0x5), is(0x6), is(0x8));
    // No rollover is possible when every TIME_HIGH lies in [high, high + half range).
    let high_now = (r.time >> 12) as u32;
    let ahead = _mm256_sub_epi16(w16, _mm256_set1_epi16((0x8000 | high_now) as i16));
    let far = _mm256_and_si256(ahead, _mm256_set1_epi16(!(TIME_HIGH_HALF_RANGE as i16 - 1)));
    if _mm256_testz_si256(far, time_high) == 0 {
        return false;
    }
    let vector = _mm256_or_si256(vect_12, vect_8);
    let has_vectors = _mm256_testz_si256(_mm256_or_si256(vector, base_set), _mm256_set1_epi16(-1)) == 0;
    let widen = |v: __m256i| {
        Pair(_mm256_cvtepu16_epi32(_mm256_castsi256_si128(v)), _mm256_cvtepu16_epi32(_mm256_extracti128_si256::<1>(v)))
    };
    let widen_mask = |m: __m256i| {
        Pair(_mm256_cvtepi16_epi32(_mm256_castsi256_si128(m)), _mm256_cvtepi16_epi32(_mm256_extracti128_si256::<1>(m)))
    };
    let w = widen(w16);
    // The same operation on both registers of a pair.
    macro_rules! both {
        (|$v:ident| $e:expr) => {
            Pair(
                {
                    let $v = 0;
                    $e
                },
                {
                    let $v = 1;
                    $e
                },
            )
        };
    }
    let and = |p: Pair, c: i32| {
        Pair(_mm256_and_si256(p.0, _mm256_set1_epi32(c)), _mm256_and_si256(p.1, _mm256_set1_epi32(c)))
    };
    let pick = |p: Pair, k: usize| if k == 0 { p.0 } else { p.1 };
    let value = and(w, 0xfff);
    let y = fill(widen_mask(addr_y), and(w, 0x7ff), r.y);
    // TIME_LOW sets the low bits, TIME_HIGH clears them.
    let low_set = widen_mask(_mm256_or_si256(time_low, time_high));
    let low_only = widen_mask(time_low);
    let low_values = both!(|k| _mm256_and_si256(pick(low_only, k), pick(value, k)));
    let low = fill(low_set, low_values, (r.time & 0xfff) as u32);
    let high = fill(widen_mask(time_high), value, high_now);
    let t = both!(|k| _mm256_or_si256(_mm256_slli_epi32::<12>(pick(high, k)), pick(low, k)));
    let y_bits = both!(|k| _mm256_slli_epi32::<12>(pick(y, k)));
    let addr_x_lanes = widen_mask(addr_x);
    let plain = both!(|k| _mm256_or_si256(pick(value, k), pick(y_bits, k)));
    let epoch = _mm256_set1_epi64x(r.epoch);
    // Stores the `keep` lanes of 8 events (addresses and times) at slot n.
    let mut emit = |keep: u32, xyp: __m256i, t: __m256i| {
        if keep == 0 {
            return;
        }
        // SAFETY: COMPRESS_8 rows hold 8 u32.
        let order = unsafe { _mm256_loadu_si256(COMPRESS_8[keep as usize].as_ptr().cast()) };
        let xyp = _mm256_permutevar8x32_epi32(xyp, order);
        let t = _mm256_permutevar8x32_epi32(t, order);
        let t_first = _mm256_add_epi64(_mm256_cvtepu32_epi64(_mm256_castsi256_si128(t)), epoch);
        let t_second = _mm256_add_epi64(_mm256_cvtepu32_epi64(_mm256_extracti128_si256::<1>(t)), epoch);
        let at = *n;
        // Whole registers are stored; slots past the kept events are overwritten later.
        let xyp_out = &mut s.xyp[at..at + 8];
        let t_out = &mut s.t_us[at..at + 8];
        // SAFETY: both slices hold 8 elements (32 and 64 bytes); unaligned stores.
        unsafe {
            _mm256_storeu_si256(xyp_out.as_mut_ptr().cast(), xyp);
            _mm256_storeu_si256(t_out.as_mut_ptr().cast(), t_first);
            _mm256_storeu_si256(t_out[4..].as_mut_ptr().cast(), t_second);
        }
        *n = at + keep.count_ones() as usize;
    };
    let lanes = |m: __m256i| _mm256_movemask_ps(_mm256_castsi256_ps(m)) as u32;
    if !has_vectors {
        // Only ADDR_X events (sparse data, most chunks): x and p are in the word.
        emit(lanes(addr_x_lanes.0), plain.0, t.0);
        emit(lanes(addr_x_lanes.1), plain.1, t.1);
    } else {
        let (vect_12, vect_8, vector, base_set) =
            (widen_mask(vect_12), widen_mask(vect_8), widen_mask(vector), widen_mask(base_set));
        let low_byte = and(w, 0xff);
        // The event bits of the vector words: 12 of a VECT_12, 8 of a VECT_8.
        let bits = both!(|k| _mm256_or_si256(
            _mm256_and_si256(pick(vect_12, k), pick(value, k)),
            _mm256_and_si256(pick(vect_8, k), pick(low_byte, k))
        ));
        let minus_one = |v: __m256i| _mm256_sub_epi32(v, _mm256_set1_epi32(1));
        let rest = both!(|k| _mm256_and_si256(pick(bits, k), minus_one(pick(bits, k))));
        let beyond = both!(|k| _mm256_and_si256(pick(rest, k), minus_one(pick(rest, k))));
        if _mm256_testz_si256(_mm256_or_si256(beyond.0, beyond.1), _mm256_set1_epi32(-1)) == 0 {
            return false;
        }
        // The x base before each lane: the last VECT_BASE_X value plus the spans
        // (12, 8) of the vector words since, from a prefix sum of spans (mod 2^11,
        // as addresses are).
        let span = both!(|k| _mm256_or_si256(
            _mm256_and_si256(pick(vect_12, k), _mm256_set1_epi32(12)),
            _mm256_and_si256(pick(vect_8, k), _mm256_set1_epi32(8))
        ));
        let through_a = prefix_sum_8(span.0);
        let through = Pair(through_a, _mm256_add_epi32(prefix_sum_8(span.1), broadcast_last(through_a)));
        let before = both!(|k| _mm256_sub_epi32(pick(through, k), pick(span, k)));
        // Per base word: (x − spans before) mod 2^11, and the polarity in bit 11.
        let base_value = |w: __m256i, before: __m256i| {
            _mm256_or_si256(
                _mm256_and_si256(_mm256_sub_epi32(w, before), _mm256_set1_epi32(0x7ff)),
                _mm256_and_si256(w, _mm256_set1_epi32(0x800)),
            )
        };
        let carried = (r.base_x & 0x7ff) as u32 | r.on << 11;
        let base_on = fill(base_set, both!(|k| base_value(pick(w, k), pick(before, k))), carried);
        let base_less_spans = and(base_on, 0x7ff);
        let base = both!(|k| _mm256_add_epi32(pick(base_less_spans, k), pick(before, k)));
        let on_bit = and(base_on, 0x800);
        let at_bit = |base: __m256i, on: __m256i, y: __m256i, single: __m256i| {
            let x = _mm256_and_si256(_mm256_add_epi32(base, log2_of_power(single)), _mm256_set1_epi32(0x7ff));
            _mm256_or_si256(_mm256_or_si256(x, on), y)
        };
        let lowest = |v: __m256i| _mm256_and_si256(v, _mm256_sub_epi32(_mm256_setzero_si256(), v));
        let nonzero =
            |v: __m256i| _mm256_xor_si256(_mm256_cmpeq_epi32(v, _mm256_setzero_si256()), _mm256_set1_epi32(-1));
        for half in 0..2 {
            let (vector, bits, rest) = (pick(vector, half), pick(bits, half), pick(rest, half));
            let (base, on, y_bits) = (pick(base, half), pick(on_bit, half), pick(y_bits, half));
            let first = _mm256_blendv_epi8(pick(plain, half), at_bit(base, on, y_bits, lowest(bits)), vector);
            let keep_a = lanes(_mm256_or_si256(pick(addr_x_lanes, half), _mm256_and_si256(vector, nonzero(bits))));
            let keep_b = lanes(_mm256_and_si256(vector, nonzero(rest)));
            let t = pick(t, half);
            if keep_b == 0 {
                emit(keep_a, first, t);
                continue;
            }
            // Second events: slots interleaved with the first ones, lane by lane.
            let second = at_bit(base, on, y_bits, lowest(rest));
            let keep = _pdep_u32(keep_a, 0x5555) | _pdep_u32(keep_b, 0xaaaa);
            let (xyp_low, xyp_high) = (_mm256_unpacklo_epi32(first, second), _mm256_unpackhi_epi32(first, second));
            let (t_low, t_high) = (_mm256_unpacklo_epi32(t, t), _mm256_unpackhi_epi32(t, t));
            emit(
                keep & 0xff,
                _mm256_permute2x128_si256::<0x20>(xyp_low, xyp_high),
                _mm256_permute2x128_si256::<0x20>(t_low, t_high),
            );
            emit(
                keep >> 8,
                _mm256_permute2x128_si256::<0x31>(xyp_low, xyp_high),
                _mm256_permute2x128_si256::<0x31>(t_low, t_high),
            );
        }
        let end = last_lane_8(base_on.1);
        r.base_x = ((end & 0x7ff) + last_lane_8(through.1)) as u16 & 0x7ff;
        r.on = end >> 11 & 1;
    }
    r.y = last_lane_8(y.1);
    r.time = (last_lane_8(high.1) as i64) << 12 | last_lane_8(low.1) as i64;
    // The tally of words without events, as the word loop keeps it.
    let (trigger, others, continued) = (is(0xa), is(0xe), _mm256_or_si256(is(0x7), is(0xf)));
    let known = [addr_y, base_set, vect_12, vect_8, time_low, time_high, trigger, others, continued]
        .into_iter()
        .fold(addr_x, |acc, m| _mm256_or_si256(acc, m));
    let reserved = 16 - count(known) as u64;
    *tally += count(trigger) as u64 | (count(others) as u64) << 16 | (count(continued) as u64) << 32 | reserved << 48;
    true
}
