//! Prophesee EVT 3.0: 16-bit little-endian words, the type in the top 4 bits.
//!
//! Timestamps are 24 bits: `TIME_HIGH` gives bits 23..12 and `TIME_LOW` bits 11..0.
//! Decisions, following OpenEB:
//! - a `TIME_HIGH` word resets the low 12 bits to zero;
//! - words before the first `TIME_HIGH` have no time base and are skipped (counted as
//!   `before_first_time_high`);
//! - when `TIME_LOW` steps back (a camera artefact seen in real files), the decoded time
//!   steps back too: nothing is clamped, and [`DecodeReport::time_backsteps`] counts it;
//! - a `TIME_HIGH` smaller than the previous one by more than half its range is a counter
//!   rollover: 2^24 µs are added from there on ([`DecodeReport::time_rollovers`]).
//!
//! Our writer adds a `% eventpoint_time_base_us N` header line (N a multiple of 2^24)
//! so that absolute timestamps survive a round trip; other readers ignore it.

use std::io::Write;
use std::path::{Path, PathBuf};

use super::prophesee_header::PropheseeHeader;
use super::{ByteSource, DecodeReport, Decoder, EventWriter, OutOfSensor, ReadError, ReadOptions, WriteError};
use crate::events::{EventBatch, PendingTriggers, SensorSize, Trigger};

const TIME_HIGH_HALF_RANGE: u16 = 1 << 11;
const ROLLOVER_US: i64 = 1 << 24;
/// Header key our writer uses for the absolute time of counter value zero.
const TIME_BASE_KEY: &str = "eventpoint_time_base_us";

/// Names of the word types that carry no CD event, by type nibble, for the report.
const SKIPPED_KIND: [&str; 16] =
    ["", "reserved", "", "", "", "", "", "", "", "", "", "", "", "", "others", "continued"];

/// Longest word-loop run after declined chunks, in 32-word chunks: dense data offers
/// one chunk in 256 to the chunk decoder.
#[cfg(target_arch = "x86_64")]
const MAX_WORD_RUN_CHUNKS: usize = 256;
/// Words decoded per inner block; the scratch columns hold the most events a block can
/// give (12 per word, all vector words).
const BLOCK_WORDS: usize = 1024;
const SCRATCH_EVENTS: usize = 16 * 1024;
/// Scratch indices are masked so the compiler drops bounds checks; a block never
/// yields more than `12 * BLOCK_WORDS < SCRATCH_EVENTS` events, so nothing wraps.
const SCRATCH_MASK: usize = SCRATCH_EVENTS - 1;

/// Per word type: which time bits survive, and the factor that places the word's value
/// (TIME_LOW replaces bits 11..0; TIME_HIGH sets bits 23..12 and clears 11..0; other
/// words leave the time alone).
const TIME_RULE: [(i64, i64); 16] = {
    let mut r = [(!0i64, 0i64); 16];
    r[0x6] = (!0xfff, 1);
    r[0x8] = (0, 1 << 12);
    r
};
/// Counters of the words that carry no CD event, packed in 16-bit lanes of one u64
/// (a block has fewer than 2^16 words): triggers, OTHERS, CONTINUED, reserved types.
const TALLY: [u64; 16] = {
    let mut t = [0u64; 16];
    t[0xa] = 1;
    t[0xe] = 1 << 16;
    t[0x7] = 1 << 32;
    t[0xf] = 1 << 32;
    t[0x1] = 1 << 48;
    t[0x9] = 1 << 48;
    t[0xb] = 1 << 48;
    t[0xc] = 1 << 48;
    t[0xd] = 1 << 48;
    t
};

/// Fixed-size scratch columns for one block; `xyp` packs x (bits 10..0), polarity
/// (bit 11) and y (bits 22..12) so the hot loop stores two values per word.
#[derive(Clone, Debug)]
struct Scratch {
    t_us: [i64; SCRATCH_EVENTS],
    xyp: [u32; SCRATCH_EVENTS],
    x: [u16; SCRATCH_EVENTS],
    y: [u16; SCRATCH_EVENTS],
    p: [u8; SCRATCH_EVENTS],
}

/// Streaming EVT 3.0 word decoder, usable on files and on network or MCAP payloads.
///
/// The inner loop decodes a block of words into fixed scratch columns with no bounds
/// checks or allocation; sensor bounds are checked afterwards over whole columns.
#[derive(Clone, Debug)]
pub struct Evt3Decoder {
    sensor: Option<SensorSize>,
    policy: OutOfSensor,
    /// The word registers, kept between blocks (the time base is in their epoch).
    registers: Registers,
    have_time_high: bool,
    report: DecodeReport,
    before_time_high: u64,
    skipped_by_type: [u64; 16],
    scratch: Box<Scratch>,
    /// When the AVX-512 chunk decoder is used; `None` where the CPU lacks it.
    chunk_offers: Option<ChunkOffers>,
    /// EXT_TRIGGER edges not yet taken.
    triggers: PendingTriggers,
}

impl Evt3Decoder {
    /// A decoder for a sensor of `sensor` size (bounds are not checked when `None`).
    /// `time_base_us` is added to every timestamp.
    pub fn new(sensor: Option<SensorSize>, policy: OutOfSensor, time_base_us: i64) -> Self {
        let scratch = Box::new(Scratch {
            t_us: [0; SCRATCH_EVENTS],
            xyp: [0; SCRATCH_EVENTS],
            x: [0; SCRATCH_EVENTS],
            y: [0; SCRATCH_EVENTS],
            p: [0; SCRATCH_EVENTS],
        });
        Self {
            sensor,
            policy,
            registers: Registers { time: 0, epoch: time_base_us, y: 0, base_x: 0, on: 0 },
            have_time_high: false,
            report: DecodeReport::default(),
            before_time_high: 0,
            skipped_by_type: [0; 16],
            scratch,
            chunk_offers: ChunkOffers::for_this_cpu(),
            triggers: PendingTriggers::default(),
        }
    }

    /// The same decoder without the AVX-512 chunk decoder: every word through the word
    /// loop (identical results; for benchmarks and cross-checks).
    pub fn word_loop_only(mut self) -> Self {
        self.chunk_offers = None;
        self
    }

    /// Counters so far.
    pub fn report(&self) -> DecodeReport {
        let mut r = self.report.clone();
        for (kind, &n) in SKIPPED_KIND.iter().zip(&self.skipped_by_type) {
            if n > 0 {
                r.skip(kind, n);
            }
        }
        if self.before_time_high > 0 {
            r.skip("before_first_time_high", self.before_time_high);
        }
        r.skip_untaken_triggers(&self.triggers);
        r
    }

    /// The EXT_TRIGGER edges decoded since the last call, in order.
    pub fn take_triggers(&mut self) -> Vec<Trigger> {
        self.triggers.take()
    }

    /// Decodes the whole words of `bytes` (an odd trailing byte is ignored; the caller
    /// keeps it). `offset` is the file offset of `bytes[0]`, `path` names it in errors.
    pub fn decode(&mut self, bytes: &[u8], offset: u64, path: &Path, out: &mut EventBatch) -> Result<(), ReadError> {
        let mut bytes = &bytes[..bytes.len() & !1];
        let mut offset = offset;
        if !self.have_time_high {
            // Words before the first TIME_HIGH have no time base (OpenEB skips them too).
            let first = bytes.chunks_exact(2).position(|w| w[1] >> 4 == 0x8);
            let skip = first.map_or(bytes.len(), |i| 2 * i);
            self.before_time_high += skip as u64 / 2;
            bytes = &bytes[skip..];
            offset += skip as u64;
            if bytes.is_empty() {
                return Ok(());
            }
            self.have_time_high = true;
            self.registers.time = ((u16::from_le_bytes([bytes[0], bytes[1]]) & 0xfff) as i64) << 12;
            bytes = &bytes[2..];
            offset += 2;
        }
        for (k, block) in bytes.chunks(2 * BLOCK_WORDS).enumerate() {
            // Ask for the next block's words now, so they arrive while this one decodes.
            #[cfg(target_arch = "x86_64")]
            if let Some(next) = bytes.get((k + 1) * 2 * BLOCK_WORDS..) {
                for line in next.iter().take(2 * BLOCK_WORDS).step_by(64) {
                    // SAFETY: prefetching has no effect on memory; the address is inside `bytes`.
                    unsafe {
                        std::arch::x86_64::_mm_prefetch::<{ std::arch::x86_64::_MM_HINT_T0 }>(
                            (line as *const u8).cast(),
                        )
                    };
                }
            }
            let n = self.decode_block(block, offset + (k * 2 * BLOCK_WORDS) as u64, path)?;
            let s = &self.scratch;
            out.t_us.extend_from_slice(&s.t_us[..n]);
            out.x.extend_from_slice(&s.x[..n]);
            out.y.extend_from_slice(&s.y[..n]);
            out.p.extend_from_slice(&s.p[..n]);
        }
        Ok(())
    }

    /// Decodes one block into the scratch columns; returns the number of events.
    fn decode_block(&mut self, block: &[u8], offset: u64, path: &Path) -> Result<usize, ReadError> {
        let epoch_at_start = self.registers.epoch;
        let (registers_at_start, y_at_start) = (self.registers, self.registers.y as u16);
        let (n, tally) = decode_words(&mut self.registers, &mut self.scratch, block, self.chunk_offers.as_mut());
        if tally & 0xffff > 0 {
            self.keep_triggers(registers_at_start, block);
        }
        let s = &mut *self.scratch;
        let (x_max, y_max) = unpack_addresses(&s.xyp[..n], &mut s.x[..n], &mut s.y[..n], &mut s.p[..n]);
        self.report.time_rollovers += ((self.registers.epoch - epoch_at_start) / ROLLOVER_US) as u64;
        self.report.trigger_events += tally & 0xffff;
        self.skipped_by_type[0xe] += tally >> 16 & 0xffff;
        self.skipped_by_type[0xf] += tally >> 32 & 0xffff;
        self.skipped_by_type[0x1] += tally >> 48;
        if let Some(sensor) = self.sensor {
            // Bounds are checked over the decoded columns' maxima, not per word.
            if x_max >= sensor.width || y_max >= sensor.height {
                return self.drop_outside(n, block, offset, path, y_at_start);
            }
        }
        Ok(n)
    }

    /// Keeps the EXT_TRIGGER words of `block` as [`Trigger`]s: the block's time words
    /// followed again from `start` (the registers before it), as the word loop does.
    /// Triggers are rare, so this second pass costs only blocks that have one.
    #[cold]
    fn keep_triggers(&mut self, start: Registers, block: &[u8]) {
        let (mut time, mut epoch) = (start.time, start.epoch);
        for pair in block.chunks_exact(2) {
            let w = u16::from_le_bytes([pair[0], pair[1]]);
            let kind = (w >> 12) as usize;
            let value = (w & 0xfff) as i64;
            if kind == 0x8 && (time >> 12) - value > TIME_HIGH_HALF_RANGE as i64 {
                epoch += ROLLOVER_US;
            }
            let (keep, scale) = TIME_RULE[kind];
            time = (time & keep) | (value * scale);
            if kind == 0xa {
                // EXT_TRIGGER: the input at bits 11..8, the edge in bit 0.
                self.triggers.push(Trigger { t_us: epoch + time, id: (w >> 8) & 0xf, rising: w & 1 == 1 });
            }
        }
    }

    /// Removes the scratch events outside the sensor (policy `Drop`), or names the first
    /// such word (policy `Error`), found by decoding the block's addresses again.
    #[cold]
    fn drop_outside(
        &mut self,
        n: usize,
        block: &[u8],
        offset: u64,
        path: &Path,
        y_at_start: u16,
    ) -> Result<usize, ReadError> {
        let sensor = self.sensor.expect("bounds are checked only with a sensor");
        if self.policy == OutOfSensor::Error {
            let (mut y, mut base_x) = (y_at_start, 0u16);
            for (j, pair) in block.chunks_exact(2).enumerate() {
                let w = u16::from_le_bytes([pair[0], pair[1]]);
                let xs: Vec<u16> = match w >> 12 {
                    0x0 => {
                        y = w & 0x7ff;
                        vec![]
                    }
                    0x2 => vec![w & 0x7ff],
                    0x3 => {
                        base_x = w & 0x7ff;
                        vec![]
                    }
                    k @ (0x4 | 0x5) => {
                        let (mask, span) = if k == 0x4 { (w & 0xfff, 12) } else { (w & 0xff, 8) };
                        let xs = (0..span).filter(|b| mask >> b & 1 == 1).map(|b| base_x.wrapping_add(b)).collect();
                        base_x = base_x.wrapping_add(span);
                        xs
                    }
                    _ => vec![],
                };
                if let Some(&x) = xs.iter().find(|&&x| !sensor.contains(x, y)) {
                    return Err(ReadError::corrupt(
                        path,
                        offset + 2 * j as u64,
                        format!("event at ({x}, {y}) lies outside the {sensor} sensor"),
                    ));
                }
            }
        }
        let s = &mut *self.scratch;
        let mut kept = 0;
        for i in 0..n {
            if sensor.contains(s.x[i], s.y[i]) {
                s.t_us[kept] = s.t_us[i];
                s.x[kept] = s.x[i];
                s.y[kept] = s.y[i];
                s.p[kept] = s.p[i];
                kept += 1;
            }
        }
        self.report.out_of_sensor_dropped += (n - kept) as u64;
        Ok(kept)
    }
}

crate::simd::multiversion! {
    /// Splits the packed addresses into the x, y and polarity columns and returns the
    /// largest x and y (for the sensor-bounds check): one pass, built per SIMD level so
    /// that it vectorizes at the width the CPU has.
    fn unpack_addresses(xyp: &[u32], x: &mut [u16], y: &mut [u16], p: &mut [u8]) -> (u16, u16) = unpack_addresses_impl;
}

#[inline(always)]
fn unpack_addresses_impl(xyp: &[u32], x: &mut [u16], y: &mut [u16], p: &mut [u8]) -> (u16, u16) {
    let (mut x_max, mut y_max) = (0u16, 0u16);
    for (((&v, x), y), p) in xyp.iter().zip(x.iter_mut()).zip(y.iter_mut()).zip(p.iter_mut()) {
        *x = (v & 0x7ff) as u16;
        *y = (v >> 12 & 0x7ff) as u16;
        *p = (v >> 11 & 1) as u8;
        x_max = x_max.max(*x);
        y_max = y_max.max(*y);
    }
    (x_max, y_max)
}

/// The decoder state a word reads and changes.
#[derive(Clone, Copy, Debug)]
struct Registers {
    /// TIME_HIGH in bits 23..12, TIME_LOW in bits 11..0.
    time: i64,
    /// Time of counter value zero: the time base plus the rollovers so far.
    epoch: i64,
    y: u32,
    base_x: u16,
    on: u32,
}

/// When the chunk decoder (AVX-512: 32 words a chunk; AVX2: 16) gets the next chunk.
/// Where it declines one (a vector word with more than two events, a TIME_HIGH that could
/// roll over), the word loop takes that chunk and the next ones, a run that doubles with
/// each decline in a row (up to [`MAX_WORD_RUN_CHUNKS`]): streams that decline often pay
/// for few offers, and the others come back to the chunk decoder after one chunk.
#[derive(Clone, Copy, Debug)]
// Only x86-64 has a chunk decoder to offer chunks to.
#[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
struct ChunkOffers {
    /// Which chunk decoder.
    kernel: ChunkKernel,
    /// Chunks the word loop decodes before the next offer.
    skip_chunks: usize,
    /// Length of the word-loop run after the next decline.
    next_run_chunks: usize,
}

/// The chunk decoders.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
enum ChunkKernel {
    /// 32 words in 16-bit lanes (AVX-512 F/BW/BITALG).
    Avx512,
    /// 16 words in two registers of 32-bit lanes (AVX2, BMI2).
    Avx2,
}

impl ChunkKernel {
    /// Bytes of one chunk.
    #[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
    fn chunk_bytes(self) -> usize {
        match self {
            ChunkKernel::Avx512 => 64,
            ChunkKernel::Avx2 => 32,
        }
    }
}

/// Which decoder EVT3 words go through at the SIMD level in
/// force, for reports.
pub fn kernel_name() -> &'static str {
    match ChunkOffers::for_this_cpu().map(|o| o.kernel) {
        Some(ChunkKernel::Avx512) => "avx512 chunks + word loop",
        Some(ChunkKernel::Avx2) => "avx2 chunks + word loop",
        None => "word loop",
    }
}

impl ChunkOffers {
    /// Offers for this CPU and the SIMD level in force, or `None` without AVX2.
    fn for_this_cpu() -> Option<Self> {
        #[cfg(target_arch = "x86_64")]
        {
            let kernel = if x86::avx512_available() {
                Some(ChunkKernel::Avx512)
            } else if x86::avx2_available() {
                Some(ChunkKernel::Avx2)
            } else {
                None
            };
            if let Some(kernel) = kernel {
                return Some(Self { kernel, skip_chunks: 0, next_run_chunks: 1 });
            }
        }
        None
    }
}

/// Decodes the words of `block` into the scratch columns from slot 0; returns the
/// number of events and the packed tally of words without CD events ([`TALLY`]).
fn decode_words(r: &mut Registers, s: &mut Scratch, block: &[u8], offers: Option<&mut ChunkOffers>) -> (usize, u64) {
    let (mut n, mut tally) = (0usize, 0u64);
    #[cfg(target_arch = "x86_64")]
    if let Some(offers) = offers {
        let chunks = block.len() / offers.kernel.chunk_bytes();
        if offers.skip_chunks < chunks {
            // SAFETY: offers of a kernel exist only where `x86::avx512_available()` or
            // `x86::avx2_available()` found what it needs.
            return unsafe {
                match offers.kernel {
                    ChunkKernel::Avx512 => x86::decode_words_avx512(r, s, block, offers),
                    ChunkKernel::Avx2 => x86::decode_words_avx2(r, s, block, offers),
                }
            };
        }
        // A whole block for the word loop: no entry into the SIMD build at all.
        offers.skip_chunks -= chunks;
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = offers;
    decode_word_run(r, s, block, &mut n, &mut tally);
    (n, tally)
}

/// Decodes the whole words of `bytes` one by one, four per load, from slot `n`.
///
/// Not inlined, and with the registers in plain locals: built apart from the AVX-512
/// caller, this loop keeps its state in machine registers and runs ~10 % faster.
#[inline(never)]
fn decode_word_run(r: &mut Registers, s: &mut Scratch, bytes: &[u8], n: &mut usize, tally: &mut u64) {
    let Registers { mut time, mut epoch, mut y, mut base_x, mut on } = *r;
    let (mut slot, mut counts) = (*n, *tally);
    // A macro rather than a closure: the compiler would not inline a closure used at
    // five call sites, and the call costs a third of the loop.
    macro_rules! step {
        ($w:expr) => {{
            let w: u32 = $w;
            let kind = (w >> 12) as usize;
            let value = (w & 0xfff) as i64;
            // A TIME_HIGH far below the last one is a rollover (rare); computed without a
            // branch on the word type, which alternates too irregularly to predict.
            let rolled = (kind == 0x8) & ((time >> 12) - value > TIME_HIGH_HALF_RANGE as i64);
            epoch += rolled as i64 * ROLLOVER_US;
            // Branch-free for the frequent words: `time = (time & keep) | value * scale`
            // with keep and scale looked up by word type, and every word writes a candidate
            // event at the next slot, which only an ADDR_X keeps.
            let (keep, scale) = TIME_RULE[kind];
            time = (time & keep) | (value * scale);
            counts += TALLY[kind];
            y = if kind == 0x0 { w & 0x7ff } else { y };
            let i = slot & SCRATCH_MASK;
            s.t_us[i] = epoch + time;
            s.xyp[i] = (w & 0xfff) | y << 12;
            slot += (kind == 0x2) as usize;
            if (kind as u32).wrapping_sub(3) < 3 {
                // VECT_BASE_X, VECT_12, VECT_8: ordinary branches.
                if kind == 0x3 {
                    base_x = (w & 0x7ff) as u16;
                    on = w >> 11 & 1;
                } else {
                    let (mut mask, span) = if kind == 0x4 { (w & 0xfff, 12) } else { (w & 0xff, 8) };
                    let (t, yp) = (epoch + time, y << 12 | on << 11);
                    while mask != 0 {
                        let i = slot & SCRATCH_MASK;
                        s.t_us[i] = t;
                        s.xyp[i] = yp | base_x.wrapping_add(mask.trailing_zeros() as u16) as u32 & 0x7ff;
                        slot += 1;
                        mask &= mask - 1;
                    }
                    base_x = base_x.wrapping_add(span);
                }
            }
        }};
    }
    let mut quads = bytes.chunks_exact(8);
    for q in &mut quads {
        let v = u64::from_le_bytes(q.try_into().expect("8 bytes"));
        step!(v as u32 & 0xffff);
        step!((v >> 16) as u32 & 0xffff);
        step!((v >> 32) as u32 & 0xffff);
        step!((v >> 48) as u32);
    }
    for pair in quads.remainder().chunks_exact(2) {
        step!(u16::from_le_bytes([pair[0], pair[1]]) as u32);
    }
    *r = Registers { time, epoch, y, base_x, on };
    (*n, *tally) = (slot, counts);
}

/// AVX-512 decoding of 32 words at once.
///
/// Each register is forward-filled across the chunk: a prefix maximum over lane
/// numbers finds, for every lane, the last word at or before it that set the register,
/// and a permute fetches that word's value. The x base of vector words is the last
/// VECT_BASE_X plus a prefix sum of the spans since. Each lane then holds up to two
/// events, which are compressed into the scratch columns. Chunks with a vector word of
/// three or more events (rare: 1 % of them on a dense recording) or with a TIME_HIGH
/// that could be a rollover are left to the word loop.
#[cfg(target_arch = "x86_64")]
mod x86 {
    use std::arch::x86_64::*;

    use super::{ChunkOffers, MAX_WORD_RUN_CHUNKS, Registers, Scratch, TIME_HIGH_HALF_RANGE, decode_word_run};
    use crate::simd::lanes32::{INTERLEAVE_HIGH, INTERLEAVE_LOW};

    /// Whether the CPU has what [`chunk`] uses, and the SIMD level in force allows it.
    pub(super) fn avx512_available() -> bool {
        crate::simd::level() >= crate::simd::Level::Avx512
            && std::is_x86_feature_detected!("avx512f")
            && std::is_x86_feature_detected!("avx512bw")
            && std::is_x86_feature_detected!("avx512bitalg")
            && std::is_x86_feature_detected!("bmi2")
    }

    /// Whether the CPU has what [`chunk_avx2`] uses, and the SIMD level in force allows it.
    pub(super) fn avx2_available() -> bool {
        crate::simd::level() >= crate::simd::Level::Avx2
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
                _mm512_or_si512(
                    _mm512_and_si512(_mm512_add_epi16(base, bit), splat(0x7ff)),
                    _mm512_slli_epi16::<11>(on),
                )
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
        let key =
            |set: __m256i, numbers: __m256i, values: __m256i| _mm256_and_si256(set, _mm256_or_si256(numbers, values));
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
    pub(super) fn chunk_avx2(
        bytes: &[u8; 32],
        r: &mut Registers,
        s: &mut Scratch,
        n: &mut usize,
        tally: &mut u64,
    ) -> bool {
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
            Pair(
                _mm256_cvtepu16_epi32(_mm256_castsi256_si128(v)),
                _mm256_cvtepu16_epi32(_mm256_extracti128_si256::<1>(v)),
            )
        };
        let widen_mask = |m: __m256i| {
            Pair(
                _mm256_cvtepi16_epi32(_mm256_castsi256_si128(m)),
                _mm256_cvtepi16_epi32(_mm256_extracti128_si256::<1>(m)),
            )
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
        *tally +=
            count(trigger) as u64 | (count(others) as u64) << 16 | (count(continued) as u64) << 32 | reserved << 48;
        true
    }
}

/// [`Decoder`] over an EVT 3.0 `.raw` file.
pub(crate) struct Evt3FileDecoder {
    src: ByteSource,
    words: Evt3Decoder,
}

impl Evt3FileDecoder {
    pub fn new(mut src: ByteSource, options: &ReadOptions) -> Result<Self, ReadError> {
        let header = PropheseeHeader::parse(&mut src)?;
        let sensor = options.sensor.or(header.sensor());
        let time_base_us = match header.get(TIME_BASE_KEY) {
            None => 0,
            Some(v) => v.parse::<i64>().map_err(|_| {
                ReadError::corrupt(src.path(), 0, format!("header `{TIME_BASE_KEY} {v}` is not an integer"))
            })?,
        };
        Ok(Self { src, words: Evt3Decoder::new(sensor, options.out_of_sensor, time_base_us) })
    }
}

impl Decoder for Evt3FileDecoder {
    fn decode(&mut self, out: &mut EventBatch, batch_events: usize) -> Result<bool, ReadError> {
        let offset = self.src.offset();
        let bytes = self.src.peek(batch_events * 2)?;
        if bytes.len() < 2 {
            if bytes.len() == 1 {
                return Err(ReadError::truncated(self.src.path(), offset, "EVT3 word: 1 byte of 2"));
            }
            return Ok(false);
        }
        let n = bytes.len().min(batch_events * 2) & !1;
        let path: PathBuf = self.src.path().to_path_buf();
        self.words.decode(&self.src.available()[..n], offset, &path, out)?;
        self.src.consume(n);
        Ok(true)
    }

    fn position(&self) -> u64 {
        self.src.offset()
    }

    fn sensor(&self) -> Option<SensorSize> {
        self.words.sensor
    }

    fn report(&self) -> DecodeReport {
        self.words.report()
    }

    fn take_triggers(&mut self) -> Vec<Trigger> {
        self.words.take_triggers()
    }
}

/// Writes EVT 3.0 with a `%` header: `TIME_HIGH`, `TIME_LOW`, `ADDR_Y` when they change,
/// then one `ADDR_X` per event (no vector words, which every EVT3 reader accepts).
pub struct Evt3Writer<W: Write> {
    out: W,
    path: PathBuf,
    sensor: Option<SensorSize>,
    time_base_us: Option<i64>,
    high: i64,
    low: Option<u16>,
    y: Option<u16>,
    index: u64,
    words: Vec<u8>,
}

impl<W: Write> Evt3Writer<W> {
    /// A writer on `out`; the header is written with the first events.
    pub fn new(out: W, path: &Path, sensor: Option<SensorSize>) -> Result<Self, WriteError> {
        if let Some(s) = sensor
            && (s.width > 2048 || s.height > 2048)
        {
            return Err(WriteError::Unrepresentable {
                path: path.to_path_buf(),
                index: 0,
                what: format!("EVT3 addresses are 11 bits; sensor {s} is too large"),
            });
        }
        Ok(Self {
            out,
            path: path.to_path_buf(),
            sensor,
            time_base_us: None,
            high: 0,
            low: None,
            y: None,
            index: 0,
            words: Vec::with_capacity(1 << 16),
        })
    }

    fn io(&self, source: std::io::Error) -> WriteError {
        WriteError::Io { path: self.path.clone(), source }
    }

    fn write_header(&mut self, time_base_us: i64) -> Result<(), WriteError> {
        let mut h = String::from("% evt 3.0\n");
        if let Some(s) = self.sensor {
            h += &format!("% format EVT3;height={};width={}\n% geometry {s}\n", s.height, s.width);
        }
        h += &format!("% {TIME_BASE_KEY} {time_base_us}\n% end\n");
        self.out.write_all(h.as_bytes()).map_err(|e| self.io(e))?;
        self.time_base_us = Some(time_base_us);
        Ok(())
    }

    fn word(&mut self, w: u16) {
        self.words.extend_from_slice(&w.to_le_bytes());
    }

    fn bad(&self, what: String) -> WriteError {
        WriteError::Unrepresentable { path: self.path.clone(), index: self.index, what }
    }
}

impl<W: Write> EventWriter for Evt3Writer<W> {
    fn write_batch(&mut self, events: &EventBatch) -> Result<(), WriteError> {
        if events.is_empty() {
            return Ok(());
        }
        let base = match self.time_base_us {
            Some(b) => b,
            None => {
                let b = events.t_us[0].div_euclid(ROLLOVER_US) * ROLLOVER_US;
                self.write_header(b)?;
                // Start one step before the first time so its TIME_HIGH is written.
                self.high = -1;
                b
            }
        };
        for i in 0..events.len() {
            let (t, x, y, on) = (events.t_us[i], events.x[i], events.y[i], events.p[i] != 0);
            if x >= 2048 || y >= 2048 {
                return Err(self.bad(format!("address ({x}, {y}) does not fit EVT3's 11 bits")));
            }
            if let Some(s) = self.sensor.filter(|s| !s.contains(x, y)) {
                return Err(self.bad(format!("event at ({x}, {y}) lies outside the {s} sensor")));
            }
            let rel = t - base;
            let high = rel >> 12;
            if high < self.high {
                return Err(
                    self.bad(format!("time {t} us steps back across a 4096 us boundary, which EVT3 cannot encode"))
                );
            }
            if high != self.high {
                // Intermediate TIME_HIGH words keep every step under half the counter
                // range, so readers unwrap rollovers correctly over long gaps.
                while high - self.high > 1024 && self.high >= 0 {
                    self.high += 1024;
                    self.word(0x8000 | (self.high & 0xfff) as u16);
                }
                self.high = high;
                self.word(0x8000 | (high & 0xfff) as u16);
                self.low = None;
            }
            let low = (rel & 0xfff) as u16;
            if self.low != Some(low) {
                self.word(0x6000 | low);
                self.low = Some(low);
            }
            if self.y != Some(y) {
                self.word(y);
                self.y = Some(y);
            }
            self.word(0x2000 | ((on as u16) << 11) | x);
            self.index += 1;
        }
        self.out.write_all(&self.words).map_err(|e| self.io(e))?;
        self.words.clear();
        Ok(())
    }

    fn finish(mut self: Box<Self>) -> Result<(), WriteError> {
        if self.time_base_us.is_none() {
            self.write_header(0)?;
        }
        self.out.flush().map_err(|e| self.io(e))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn decode(
        words: &[u16],
        sensor: Option<SensorSize>,
        policy: OutOfSensor,
    ) -> Result<(EventBatch, DecodeReport), ReadError> {
        let bytes: Vec<u8> = words.iter().flat_map(|w| w.to_le_bytes()).collect();
        let mut d = Evt3Decoder::new(sensor, policy, 0);
        let mut out = EventBatch::default();
        d.decode(&bytes, 0, Path::new("w"), &mut out)?;
        Ok((out, d.report()))
    }

    #[test]
    fn vectors_time_and_rollover() {
        let words = [
            0x2005,                    // ADDR_X before any TIME_HIGH: skipped
            0x8fff,                    // TIME_HIGH 0xfff
            0x6003,                    // TIME_LOW 3
            0x0007,                    // y = 7
            0x3800 | 10,               // base x 10, ON
            0x4000 | 0b1000_0000_0101, // x 10, 12, 21
            0x5000 | 0b1,              // x 22
            0x8001,                    // rollover: high 1, low reset
            0x2000 | 4,                // OFF at x 4
        ];
        let (ev, rep) = decode(&words, None, OutOfSensor::Error).unwrap();
        let t0 = (0xfff << 12) + 3;
        let want = [(t0, 10), (t0, 12), (t0, 21), (t0, 22), ((1 << 24) + (1 << 12), 4)];
        assert_eq!(ev.len(), want.len());
        for (i, (t, x)) in want.iter().enumerate() {
            assert_eq!((ev.t_us[i], ev.x[i], ev.y[i]), (*t, *x, 7));
        }
        assert_eq!(ev.p, vec![1, 1, 1, 1, 0]);
        assert_eq!(rep.time_rollovers, 1);
        assert_eq!(rep.skipped["before_first_time_high"], 1);
    }

    /// Random word streams: each chunk decoder this CPU has (AVX-512, AVX2) gives exactly
    /// what the word loop gives (events and report), for sparse and dense mixes, with
    /// TIME_HIGH steps forward, small steps back and rollovers, and every word type.
    #[test]
    fn chunk_decoders_match_the_word_loop() {
        for level in crate::simd::Level::all_supported() {
            crate::simd::with_level(level, || chunk_decoder_matches_the_word_loop(level)).unwrap();
        }
    }

    fn chunk_decoder_matches_the_word_loop(level: crate::simd::Level) {
        eprintln!("SIMD level {}: {}", level.name(), kernel_name());
        let mut rng = crate::rng::Rng::new(7);
        for (case, vector_share) in [0.0, 0.0005, 0.02, 0.15, 0.4].into_iter().enumerate() {
            let mut high = 0xf00u16;
            let words: Vec<u16> = (0..200_000)
                .map(|_| {
                    let u = rng.unit();
                    let v = rng.below(1 << 12) as u16;
                    if u < vector_share {
                        // Vector words mostly with 0–2 events (as recorded), some with more.
                        let few = (1u16 << rng.below(13)) & 0xfff | (1u16 << rng.below(13)) & 0xfff;
                        let bits = if rng.below(8) == 0 { v } else { few };
                        match rng.below(4) {
                            0 => 0x3000 | v,
                            1 => 0x5000 | bits & 0xff,
                            _ => 0x4000 | bits,
                        }
                    } else if u < 0.15 {
                        high = match rng.below(100) {
                            0 => high.wrapping_sub(rng.below(40) as u16),
                            1..=3 => high.wrapping_add(rng.below(3000) as u16),
                            _ => high.wrapping_add(rng.below(2) as u16),
                        } & 0xfff;
                        0x8000 | high
                    } else if u < 0.4 {
                        0x6000 | v
                    } else if u < 0.6 {
                        v & 0x7ff
                    } else if u < 0.9 {
                        0x2000 | v
                    } else {
                        (rng.below(16) as u16) << 12 | v
                    }
                })
                .collect();
            let bytes: Vec<u8> = words.iter().flat_map(|w| w.to_le_bytes()).collect();
            let kept = crate::formats::fuzzing::evt3_decoders_agree(&bytes, None);
            assert!(kept > 10_000, "case {case}: {kept} events");
        }
    }

    /// EXT_TRIGGER words come out as [`Trigger`]s with the times, inputs and edges the
    /// `evt3` crate reads, through every chunk decoder this CPU has and the word loop,
    /// in a stream of CD, vector and time words with a rollover, decoded in pieces.
    #[test]
    fn ext_trigger_words_are_kept_as_the_evt3_crate_reads_them() {
        let mut rng = crate::rng::Rng::new(11);
        let mut high = 0u16;
        let mut words = vec![0x8000u16];
        for i in 0..120_000 {
            let v = rng.below(1 << 12) as u16;
            if i == 60_000 {
                // Past the top of the 24-bit counter (reached by now): a rollover.
                high = 0x003;
                words.push(0x8000 | high);
            }
            words.push(match rng.below(100) {
                0..=1 => 0xa000 | v & 0xf01,
                2..=11 => {
                    high = (high + rng.below(3) as u16).min(0xfff);
                    0x8000 | high
                }
                12..=39 => 0x6000 | v,
                40..=54 => v & 0x7ff,
                55..=59 => 0x3000 | v,
                60..=64 => 0x4000 | 1 << rng.below(12),
                _ => 0x2000 | v & 0x7ff,
            });
        }
        let bytes: Vec<u8> = words.iter().flat_map(|w| w.to_le_bytes()).collect();

        let (mut cd, mut reference) = (Vec::new(), Vec::new());
        evt3::Evt3Decoder::new().decode_buffer(&words, &mut cd, &mut reference);
        let reference: Vec<Trigger> = reference
            .iter()
            .map(|t| Trigger { t_us: t.timestamp as i64, id: t.id as u16, rising: t.value == 1 })
            .collect();
        assert!(reference.len() > 1500, "{} triggers", reference.len());
        assert!(reference.iter().any(|t| t.t_us >= ROLLOVER_US), "the stream rolls over");

        let decode = |decoder: Evt3Decoder| {
            let (mut decoder, mut out, mut triggers) = (decoder, EventBatch::default(), Vec::new());
            // Uneven pieces: a block boundary falls anywhere, also between a time word
            // and the trigger after it.
            for piece in bytes.chunks(2 * 777) {
                decoder.decode(piece, 0, Path::new("w"), &mut out).unwrap();
                triggers.extend(decoder.take_triggers());
            }
            assert_eq!(decoder.report().trigger_events, triggers.len() as u64);
            triggers
        };
        for level in crate::simd::Level::all_supported() {
            let triggers = crate::simd::with_level(level, || {
                eprintln!("SIMD level {}: {}", level.name(), kernel_name());
                decode(Evt3Decoder::new(None, OutOfSensor::Error, 0))
            })
            .unwrap();
            assert_eq!(triggers, reference, "level {}", level.name());
        }
        let word_loop = decode(Evt3Decoder::new(None, OutOfSensor::Error, 0).word_loop_only());
        assert_eq!(word_loop, reference, "word loop");
    }

    #[test]
    fn out_of_sensor_is_an_error_with_offset_or_a_counted_drop() {
        let words = [0x8000, 0x0002, 0x2000 | 9, 0x2000 | 1];
        let sensor = Some(SensorSize::new(8, 8));
        let err = decode(&words, sensor, OutOfSensor::Error).unwrap_err().to_string();
        assert!(err.contains("byte 4") && err.contains("(9, 2)"), "{err}");
        let (ev, rep) = decode(&words, sensor, OutOfSensor::Drop).unwrap();
        assert_eq!((ev.len(), rep.out_of_sensor_dropped), (1, 1));
        // A vector running past the right edge: x 6, 7 kept, 8, 9 outside.
        let words = [0x8000, 0x0003, 0x3000 | 6, 0x4000 | 0b1111];
        let (ev, rep) = decode(&words, sensor, OutOfSensor::Drop).unwrap();
        assert_eq!((ev.x.clone(), rep.out_of_sensor_dropped), (vec![6, 7], 2));
        let err = decode(&words, sensor, OutOfSensor::Error).unwrap_err().to_string();
        assert!(err.contains("byte 6") && err.contains("(8, 3)"), "{err}");
    }
}
