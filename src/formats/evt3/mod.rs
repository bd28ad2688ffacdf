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

use std::path::{Path, PathBuf};

use super::prophesee_header::PropheseeHeader;
use super::{ByteSource, DecodeReport, Decoder, OutOfSensor, ReadError, ReadOptions};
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
    /// The share of blocks decoded; the others are skipped undecoded (counted).
    keep_share: f64,
    /// Blocks owed to decoding: grows by `keep_share` a block, and a block is decoded
    /// when it reaches one, so the decoded blocks are spread evenly through the stream.
    keep_credit: f64,
    /// CD events in the blocks skipped.
    skipped_events: u64,
    /// After a jump over unread words: the registers not set again yet (TIME_HIGH,
    /// ADDR_Y, VECT_BASE_X), and blocks are skipped until they are.
    footing: Option<skip::Footing>,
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
            keep_share: 1.0,
            keep_credit: 0.0,
            skipped_events: 0,
            footing: None,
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
            if self.footing.is_some() && self.find_footing(block) {
                continue;
            }
            if self.keep_share < 1.0 {
                self.keep_credit += self.keep_share;
                if self.keep_credit < 1.0 && self.skip_block(block).is_some() {
                    continue;
                }
                self.keep_credit = (self.keep_credit - 1.0).max(0.0);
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

crate::runtime::simd::multiversion! {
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

mod skip;
mod writer;
#[cfg(target_arch = "x86_64")]
mod x86;

pub use writer::Evt3Writer;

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

    fn set_keep_share(&mut self, share: f64) -> bool {
        self.words.set_keep_share(share);
        true
    }

    fn skipped_events(&self) -> u64 {
        self.words.skipped_events()
    }

    fn jump(&mut self, bytes: u64) -> Result<Option<u64>, ReadError> {
        let jumped = self.src.skip_up_to(bytes & !1)?;
        self.words.lose_footing();
        Ok(Some(jumped))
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
        for level in crate::runtime::simd::Level::all_supported() {
            crate::runtime::simd::with_level(level, || chunk_decoder_matches_the_word_loop(level)).unwrap();
        }
    }

    fn chunk_decoder_matches_the_word_loop(level: crate::runtime::simd::Level) {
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
        for level in crate::runtime::simd::Level::all_supported() {
            let triggers = crate::runtime::simd::with_level(level, || {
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
