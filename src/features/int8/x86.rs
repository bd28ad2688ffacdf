//! The x86-64 kernels. All walk `a` in blocks of rows against panels of 16 rows of `b`
//! and do the neighbour bookkeeping on lanes of sums (16 for AVX-512, 8 for AVX2):
//! each lane keeps its own best, second best and argument per row (the columns
//! congruent to it, visited in increasing order, so strict `>` keeps the lowest
//! index), combined per row at the end.

use std::arch::x86_64::*;
use std::sync::OnceLock;

use super::{Nearest, PANEL, Panels, QuantizedDescriptors, RowNearest};
use crate::runtime::simd::Level;

/// Which kernel computes the sums.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Kernel {
    /// AVX2: `vpmaddubsw` multiplies `a + 128` by `b` in pairs and `vpmaddwd`
    /// widens the pairs to 32-bit sums, 8 rows of `b` a register.
    Avx2,
    /// AVX-512 VNNI: one `vpdpbusd` multiplies 16 × 4 byte pairs.
    Vnni,
    /// AMX: one `tdpbssd` multiplies a 16 × 64 by a 64 × 16 tile of bytes.
    Amx,
}

impl Kernel {
    /// The fastest kernel `level` allows on this CPU and OS, if any.
    pub(super) fn for_level(level: Level) -> Option<Kernel> {
        Self::all_available().iter().rev().copied().find(|k| k.level() <= level)
    }

    /// The SIMD level a kernel needs.
    fn level(self) -> Level {
        match self {
            Kernel::Avx2 => Level::Avx2,
            Kernel::Vnni | Kernel::Amx => Level::Avx512,
        }
    }

    /// The kernels this CPU and OS allow, slowest first (checked once).
    pub(super) fn all_available() -> &'static [Kernel] {
        static KERNELS: OnceLock<Vec<Kernel>> = OnceLock::new();
        KERNELS.get_or_init(|| {
            let mut kernels = Vec::new();
            if Level::Avx2.supported() {
                kernels.push(Kernel::Avx2);
            }
            if Level::Avx512.supported() && std::is_x86_feature_detected!("avx512vnni") {
                kernels.push(Kernel::Vnni);
                if amx::enable() {
                    kernels.push(Kernel::Amx);
                }
            }
            kernels
        })
    }

    /// Its name in reports.
    pub(super) fn name(self) -> &'static str {
        match self {
            Kernel::Avx2 => "avx2",
            Kernel::Vnni => "avx512-vnni",
            Kernel::Amx => "amx",
        }
    }
}

/// Neighbour state of one block of rows, 16 lanes each.
struct RowLanes {
    best: Vec<__m512>,
    second: Vec<__m512>,
    arg: Vec<__m512i>,
}

impl RowLanes {
    #[target_feature(enable = "avx512f")]
    fn new(rows: usize) -> Self {
        let min = _mm512_set1_ps(f32::NEG_INFINITY);
        Self { best: vec![min; rows], second: vec![min; rows], arg: vec![_mm512_setzero_si512(); rows] }
    }
}

/// Rescales the integer sums `dot` of row `i` with one panel (`1/s` of its rows in
/// `inverse_b`) to similarities, as the portable loop does: `(dot · 1/s_b) · 1/s_a`.
#[target_feature(enable = "avx512f")]
#[inline]
fn similarities(dot: __m512i, inverse_b: __m512, inverse_a: f32) -> __m512 {
    _mm512_mul_ps(_mm512_mul_ps(_mm512_cvtepi32_ps(dot), inverse_b), _mm512_set1_ps(inverse_a))
}

/// Folds the similarities `s` of row `r` (global index `i`) with panel columns
/// `columns` (lanes past the end of `b` masked off by `valid`) into the row and
/// column state.
#[target_feature(enable = "avx512f")]
#[inline]
#[allow(clippy::too_many_arguments)]
fn fold(
    s: __m512,
    valid: __mmask16,
    columns: __m512i,
    lanes: &mut RowLanes,
    r: usize,
    i: i32,
    cmax: &mut __m512,
    carg: &mut __m512i,
) {
    // Columns past the end read as −∞: never chosen.
    let s = _mm512_mask_mov_ps(_mm512_set1_ps(f32::NEG_INFINITY), valid, s);
    let better = _mm512_cmp_ps_mask::<_CMP_GT_OQ>(s, lanes.best[r]);
    lanes.second[r] = _mm512_mask_blend_ps(better, _mm512_max_ps(lanes.second[r], s), lanes.best[r]);
    lanes.best[r] = _mm512_mask_blend_ps(better, lanes.best[r], s);
    lanes.arg[r] = _mm512_mask_blend_epi32(better, lanes.arg[r], columns);
    let col_better = _mm512_mask_cmp_ps_mask::<_CMP_GT_OQ>(valid, s, *cmax);
    *cmax = _mm512_mask_blend_ps(col_better, *cmax, s);
    *carg = _mm512_mask_blend_epi32(col_better, *carg, _mm512_set1_epi32(i));
}

/// A row's neighbours from its 16 lanes.
#[target_feature(enable = "avx512f")]
fn combine_lanes(best: __m512, second: __m512, arg: __m512i) -> RowNearest {
    let (mut b, mut s, mut a) = ([0f32; PANEL], [0f32; PANEL], [0i32; PANEL]);
    // SAFETY: each store writes one register into a 16-lane array.
    unsafe {
        _mm512_storeu_ps(b.as_mut_ptr(), best);
        _mm512_storeu_ps(s.as_mut_ptr(), second);
        _mm512_storeu_si512(a.as_mut_ptr() as *mut __m512i, arg);
    }
    super::combine_lanes(&b, &s, &a)
}

/// Column state: best sum and its row per column of `b` (padded to the panels).
struct Columns {
    max: Vec<f32>,
    arg: Vec<i32>,
}

impl Columns {
    /// Loads panel `p`'s state into registers, runs `f` on them, stores them back.
    #[target_feature(enable = "avx512f")]
    fn with_panel(&mut self, p: usize, f: impl FnOnce(&mut __m512, &mut __m512i)) {
        let range = p * PANEL..(p + 1) * PANEL;
        // SAFETY: the ranges hold 16 lanes each (the state is padded to the panels).
        unsafe {
            let mut cmax = _mm512_loadu_ps(self.max[range.clone()].as_ptr());
            let mut carg = _mm512_loadu_si512(self.arg[range.clone()].as_ptr() as *const __m512i);
            f(&mut cmax, &mut carg);
            _mm512_storeu_ps(self.max[range.clone()].as_mut_ptr(), cmax);
            _mm512_storeu_si512(self.arg[range].as_mut_ptr() as *mut __m512i, carg);
        }
    }
}

/// Runs `kernel`.
///
/// # Safety
/// The CPU (and, for AMX, the OS) must provide the kernel's instructions: true of
/// every kernel [`Kernel::all_available`] lists.
pub(super) unsafe fn nearest(kernel: Kernel, a: &QuantizedDescriptors, b: &QuantizedDescriptors) -> Nearest {
    let panels = &b.panels;
    let mut columns =
        Columns { max: vec![f32::NEG_INFINITY; panels.count * PANEL], arg: vec![0; panels.count * PANEL] };
    // SAFETY: the caller vouches for the kernel's instructions.
    let rows = unsafe {
        match kernel {
            Kernel::Avx2 => avx2::nearest(a, b.rows, panels, &mut columns),
            Kernel::Vnni => vnni(a, b.rows, panels, &mut columns),
            Kernel::Amx => amx::nearest(a, b.rows, panels, &mut columns),
        }
    };
    columns.arg.truncate(b.rows);
    Nearest { rows, cols: columns.arg.into_iter().map(|i| i as usize).collect() }
}

/// Mask of the lanes of panel `p` that are rows of `b` (of `m`).
fn valid_lanes(p: usize, m: usize) -> __mmask16 {
    let left = m.saturating_sub(p * PANEL);
    if left >= PANEL { 0xffff } else { (1u16 << left) - 1 }
}

/// `vpdpbusd` multiplies unsigned by signed bytes, so `a` enters as `a + 128` and
/// `128 · Σ b` is taken off afterwards: the sums are the exact signed products.
#[target_feature(enable = "avx512f,avx512bw,avx512vnni")]
fn vnni(a: &QuantizedDescriptors, m: usize, panels: &Panels, columns: &mut Columns) -> Vec<RowNearest> {
    const ROWS: usize = 8;
    let (n, stride) = (a.rows, a.stride);
    let groups = stride / 4;
    let a_unsigned = a.first_unsigned();
    let lane_index = _mm512_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15);
    let mut out = Vec::with_capacity(n);
    for i0 in (0..n).step_by(ROWS) {
        let block_rows = ROWS.min(n - i0);
        // Rows past the end repeat the last one; they update nothing.
        let row_ptrs: [*const u8; ROWS] =
            std::array::from_fn(|r| a_unsigned[(i0 + r.min(block_rows - 1)) * stride..].as_ptr());
        let mut lanes = RowLanes::new(ROWS);
        for p in 0..m.div_ceil(PANEL) {
            let valid = valid_lanes(p, m);
            let col_index = _mm512_add_epi32(_mm512_set1_epi32((p * PANEL) as i32), lane_index);
            let mut acc = [_mm512_setzero_si512(); ROWS];
            // SAFETY: reads stay inside the panel (groups × 64 bytes), the `stride`
            // bytes of each row of `a_unsigned` and the panel's 16 offsets.
            let (offset, inverse_b) = unsafe {
                let b_ptr = panels.bytes.as_ptr().add(p * PANEL * stride);
                for g in 0..groups {
                    let bv = _mm512_loadu_si512(b_ptr.add(g * 64) as *const __m512i);
                    for (r, sum) in acc.iter_mut().enumerate() {
                        let quad = (row_ptrs[r].add(g * 4) as *const i32).read_unaligned();
                        *sum = _mm512_dpbusd_epi32(*sum, _mm512_set1_epi32(quad), bv);
                    }
                }
                (
                    _mm512_loadu_si512(panels.offsets.as_ptr().add(p * PANEL) as *const __m512i),
                    _mm512_loadu_ps(panels.inverse_scale.as_ptr().add(p * PANEL)),
                )
            };
            columns.with_panel(p, |cmax, carg| {
                for (r, sum) in acc.iter().enumerate().take(block_rows) {
                    let s = similarities(_mm512_sub_epi32(*sum, offset), inverse_b, a.first.inverse_scale[i0 + r]);
                    fold(s, valid, col_index, &mut lanes, r, (i0 + r) as i32, cmax, carg);
                }
            });
        }
        out.extend((0..block_rows).map(|r| combine_lanes(lanes.best[r], lanes.second[r], lanes.arg[r])));
    }
    out
}

/// The AVX2 kernel: blocks of 4 rows of `a` against one panel (16 rows of `b`, two
/// registers of 8), the neighbour state in 8 lanes per row (columns `8q + lane`).
/// `vpmaddubsw` multiplies `a + 128` by `b` in pairs (never saturating, see the
/// module documentation), `vpmaddwd` widens the pairs to 32-bit sums and
/// `128 · Σ b` is taken off per column at the end.
mod avx2 {
    use std::arch::x86_64::*;

    use super::{Columns, PANEL, Panels};
    use crate::features::int8::{QuantizedDescriptors, RowNearest};

    /// Rows of `a` per block: 4 rows × 2 halves of a panel = 8 accumulators.
    const ROWS: usize = 4;

    /// Lanes of one register of 32-bit sums.
    const LANES: usize = 8;

    /// # Safety
    /// The CPU must have AVX2.
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn nearest(
        a: &QuantizedDescriptors,
        m: usize,
        panels: &Panels,
        columns: &mut Columns,
    ) -> Vec<RowNearest> {
        let (n, stride) = (a.rows, a.stride);
        let groups = stride / 4;
        let ones = _mm256_set1_epi16(1);
        let lane_index = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
        let min = _mm256_set1_ps(f32::NEG_INFINITY);
        let a_unsigned = a.first_unsigned();
        let mut out = Vec::with_capacity(n);
        for i0 in (0..n).step_by(ROWS) {
            let block_rows = ROWS.min(n - i0);
            // Rows past the end repeat the last one; they update nothing.
            let row_ptrs: [*const u8; ROWS] =
                std::array::from_fn(|r| a_unsigned[(i0 + r.min(block_rows - 1)) * stride..].as_ptr());
            let (mut best, mut second, mut arg) = ([min; ROWS], [min; ROWS], [_mm256_setzero_si256(); ROWS]);
            for p in 0..m.div_ceil(PANEL) {
                let mut acc = [[_mm256_setzero_si256(); 2]; ROWS];
                // SAFETY: reads stay inside the panel (groups × 64 bytes) and the
                // `stride` bytes of each row of `a_unsigned`.
                unsafe {
                    let b_ptr = panels.bytes.as_ptr().add(p * PANEL * stride);
                    for g in 0..groups {
                        let low = _mm256_loadu_si256(b_ptr.add(g * 64) as *const __m256i);
                        let high = _mm256_loadu_si256(b_ptr.add(g * 64 + 32) as *const __m256i);
                        for (r, sums) in acc.iter_mut().enumerate() {
                            let quad = _mm256_set1_epi32((row_ptrs[r].add(g * 4) as *const i32).read_unaligned());
                            let pairs_low = _mm256_maddubs_epi16(quad, low);
                            let pairs_high = _mm256_maddubs_epi16(quad, high);
                            sums[0] = _mm256_add_epi32(sums[0], _mm256_madd_epi16(pairs_low, ones));
                            sums[1] = _mm256_add_epi32(sums[1], _mm256_madd_epi16(pairs_high, ones));
                        }
                    }
                }
                for (half, start) in [p * PANEL, p * PANEL + LANES].into_iter().enumerate() {
                    if start >= m {
                        break;
                    }
                    let columns_here = _mm256_add_epi32(_mm256_set1_epi32(start as i32), lane_index);
                    // Lanes past the end of `b` read as −∞: never chosen.
                    let valid = _mm256_castsi256_ps(_mm256_cmpgt_epi32(_mm256_set1_epi32(m as i32), columns_here));
                    // SAFETY: the column state, offsets and scales are padded to
                    // whole panels.
                    unsafe {
                        let offset = _mm256_loadu_si256(panels.offsets.as_ptr().add(start) as *const __m256i);
                        let inverse_b = _mm256_loadu_ps(panels.inverse_scale.as_ptr().add(start));
                        let mut cmax = _mm256_loadu_ps(columns.max.as_ptr().add(start));
                        let mut carg = _mm256_loadu_si256(columns.arg.as_ptr().add(start) as *const __m256i);
                        for r in 0..block_rows {
                            // As the portable loop: (dot · 1/s_b) · 1/s_a.
                            let dot = _mm256_sub_epi32(acc[r][half], offset);
                            let s = _mm256_mul_ps(
                                _mm256_mul_ps(_mm256_cvtepi32_ps(dot), inverse_b),
                                _mm256_set1_ps(a.first.inverse_scale[i0 + r]),
                            );
                            let s = _mm256_blendv_ps(min, s, valid);
                            let better = _mm256_cmp_ps::<_CMP_GT_OQ>(s, best[r]);
                            second[r] = _mm256_blendv_ps(_mm256_max_ps(second[r], s), best[r], better);
                            best[r] = _mm256_blendv_ps(best[r], s, better);
                            arg[r] = _mm256_blendv_epi8(arg[r], columns_here, _mm256_castps_si256(better));
                            let col_better = _mm256_cmp_ps::<_CMP_GT_OQ>(s, cmax);
                            cmax = _mm256_blendv_ps(cmax, s, col_better);
                            carg = _mm256_blendv_epi8(
                                carg,
                                _mm256_set1_epi32((i0 + r) as i32),
                                _mm256_castps_si256(col_better),
                            );
                        }
                        _mm256_storeu_ps(columns.max.as_mut_ptr().add(start), cmax);
                        _mm256_storeu_si256(columns.arg.as_mut_ptr().add(start) as *mut __m256i, carg);
                    }
                }
            }
            out.extend((0..block_rows).map(|r| {
                let (mut b, mut s, mut j) = ([0f32; LANES], [0f32; LANES], [0i32; LANES]);
                // SAFETY: each store writes one register into an 8-lane array.
                unsafe {
                    _mm256_storeu_ps(b.as_mut_ptr(), best[r]);
                    _mm256_storeu_ps(s.as_mut_ptr(), second[r]);
                    _mm256_storeu_si256(j.as_mut_ptr() as *mut __m256i, arg[r]);
                }
                super::super::combine_lanes(&b, &s, &j)
            }));
        }
        out
    }
}

/// Intel AMX through inline assembly (its intrinsics are not stable Rust): tiles of
/// 16 rows × 64 bytes, `tdpbssd` accumulating signed byte products into 16 × 16 i32.
mod amx {
    use std::arch::asm;
    use std::arch::x86_64::*;

    use super::{Columns, PANEL, Panels, RowLanes, combine_lanes, fold, similarities, valid_lanes};
    use crate::features::int8::{QuantizedDescriptors, RowNearest};

    /// Rows of `a` per block: two tiles.
    const ROWS: usize = 32;

    /// Whether the CPU has AMX-INT8 and Linux lets this process use its tile state.
    pub(super) fn enable() -> bool {
        // CPUID leaf 7: EDX bit 24 AMX-TILE, bit 25 AMX-INT8.
        let edx = __cpuid_count(7, 0).edx;
        if edx >> 24 & 3 != 3 {
            return false;
        }
        request_tile_permission()
    }

    #[cfg(target_os = "linux")]
    fn request_tile_permission() -> bool {
        const SYS_ARCH_PRCTL: i64 = 158;
        const ARCH_REQ_XCOMP_PERM: i64 = 0x1023;
        const XFEATURE_XTILEDATA: i64 = 18;
        let ret: i64;
        // SAFETY: arch_prctl(ARCH_REQ_XCOMP_PERM) only changes this process's
        // permitted XSAVE features; it reads no memory of ours.
        unsafe {
            asm!("syscall", inlateout("rax") SYS_ARCH_PRCTL => ret, in("rdi") ARCH_REQ_XCOMP_PERM,
                 in("rsi") XFEATURE_XTILEDATA, lateout("rcx") _, lateout("r11") _, options(nostack));
        }
        ret == 0
    }

    #[cfg(not(target_os = "linux"))]
    fn request_tile_permission() -> bool {
        false
    }

    /// The tile configuration: palette 1; tiles 0–3 the 16 × 16 i32 sums of a 32 × 32
    /// block, 4–5 two 16-row slices of `a`, 6–7 two panels of `b` (16 groups of 4
    /// components each), all 16 rows × 64 bytes.
    #[repr(C, align(64))]
    struct TileConfig([u8; 64]);

    impl TileConfig {
        fn new() -> Self {
            let mut c = [0u8; 64];
            c[0] = 1;
            for t in 0..8 {
                c[16 + 2 * t..18 + 2 * t].copy_from_slice(&64u16.to_le_bytes());
                c[48 + t] = 16;
            }
            Self(c)
        }
    }

    /// Sums of a 32 × 32 block, as `tilestored` leaves them.
    #[repr(C, align(64))]
    struct Block([[i32; 32]; 32]);

    /// # Safety
    /// AMX must be enabled ([`enable`]) and the CPU must have AVX-512.
    #[target_feature(enable = "avx512f,avx512bw")]
    pub(super) unsafe fn nearest(
        a: &QuantizedDescriptors,
        m: usize,
        panels: &Panels,
        columns: &mut Columns,
    ) -> Vec<RowNearest> {
        let (n, stride) = (a.rows, a.stride);
        // `a` padded with zero rows to whole blocks, so every tile load is in bounds.
        let mut a_padded = a.first.codes.clone();
        a_padded.resize(n.div_ceil(ROWS) * ROWS * stride, 0);
        let chunks = stride / 64;
        let panel_bytes = PANEL * stride;
        let config = TileConfig::new();
        let mut block = Block([[0; 32]; 32]);
        let lane_index = _mm512_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15);
        let mut out = Vec::with_capacity(n);
        // SAFETY: the configuration is valid for palette 1; tiles are released below.
        unsafe { asm!("ldtilecfg [{}]", in(reg) config.0.as_ptr(), options(nostack, readonly)) };
        for i0 in (0..n).step_by(ROWS) {
            let block_rows = ROWS.min(n - i0);
            let mut lanes = RowLanes::new(ROWS);
            for p0 in (0..m.div_ceil(PANEL)).step_by(2) {
                let a0 = a_padded[i0 * stride..].as_ptr();
                let a1 = a_padded[(i0 + 16) * stride..].as_ptr();
                let b0 = panels.bytes[p0 * panel_bytes..].as_ptr();
                let b1 = panels.bytes[(p0 + 1) * panel_bytes..].as_ptr();
                // SAFETY: each load reads 16 rows × 64 bytes inside `a_padded` (rows
                // i0..i0 + 32 exist) or inside panels p0, p0 + 1 (the panel count is
                // even); the stores write the 4 KiB of `block`.
                unsafe {
                    asm!("tilezero tmm0", "tilezero tmm1", "tilezero tmm2", "tilezero tmm3", options(nostack, nomem));
                    for k in 0..chunks {
                        asm!(
                            "tileloadd tmm4, [{a0} + {sa}*1]",
                            "tileloadd tmm5, [{a1} + {sa}*1]",
                            "tileloadd tmm6, [{b0} + {sb}*1]",
                            "tileloadd tmm7, [{b1} + {sb}*1]",
                            "tdpbssd tmm0, tmm4, tmm6",
                            "tdpbssd tmm1, tmm4, tmm7",
                            "tdpbssd tmm2, tmm5, tmm6",
                            "tdpbssd tmm3, tmm5, tmm7",
                            a0 = in(reg) a0.add(k * 64),
                            a1 = in(reg) a1.add(k * 64),
                            b0 = in(reg) b0.add(k * 1024),
                            b1 = in(reg) b1.add(k * 1024),
                            sa = in(reg) stride,
                            sb = in(reg) 64usize,
                            options(nostack, readonly),
                        );
                    }
                    let c = block.0.as_mut_ptr() as *mut u8;
                    asm!(
                        "tilestored [{c00} + {s}*1], tmm0",
                        "tilestored [{c01} + {s}*1], tmm1",
                        "tilestored [{c10} + {s}*1], tmm2",
                        "tilestored [{c11} + {s}*1], tmm3",
                        c00 = in(reg) c,
                        c01 = in(reg) c.add(64),
                        c10 = in(reg) c.add(16 * 128),
                        c11 = in(reg) c.add(16 * 128 + 64),
                        s = in(reg) 128usize,
                        options(nostack),
                    );
                }
                for half in 0..2 {
                    let p = p0 + half;
                    let valid = valid_lanes(p, m);
                    if valid == 0 {
                        continue;
                    }
                    let col_index = _mm512_add_epi32(_mm512_set1_epi32((p * PANEL) as i32), lane_index);
                    // SAFETY: the panel's 16 scales (padded to whole panels).
                    let inverse_b = unsafe { _mm512_loadu_ps(panels.inverse_scale.as_ptr().add(p * PANEL)) };
                    columns.with_panel(p, |cmax, carg| {
                        for r in 0..block_rows {
                            // SAFETY: 16 lanes of row r of the block.
                            let dot = unsafe { _mm512_loadu_si512(block.0[r][half * 16..].as_ptr() as *const __m512i) };
                            let s = similarities(dot, inverse_b, a.first.inverse_scale[i0 + r]);
                            fold(s, valid, col_index, &mut lanes, r, (i0 + r) as i32, cmax, carg);
                        }
                    });
                }
            }
            out.extend((0..block_rows).map(|r| combine_lanes(lanes.best[r], lanes.second[r], lanes.arg[r])));
        }
        // SAFETY: returns the tile state to its initial, released condition.
        unsafe { asm!("tilerelease", options(nostack, nomem)) };
        out
    }
}
