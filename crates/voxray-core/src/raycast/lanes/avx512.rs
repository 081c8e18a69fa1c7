//! The lanes with AVX-512F: 16 samples per vector, masks in mask registers.

use std::arch::x86_64::*;

use super::batch::{Batch, Evaluated, LaneContext, RayLine};
use super::ops::Lanes;
use super::segment::segment_passes;
use super::shade::evaluate_batch;
use super::walk::{AHEAD, LeapContext, LeapLanes, codes_ahead_lanes, leap_lanes};
use super::weights::weigh_passes;

/// AVX-512F vectors of 16 lanes.
pub(super) struct Avx512;

// SAFETY: every method runs AVX-512F instructions; `Avx512` is only used by `evaluate`, which runs
// with AVX-512F enabled. Each intrinsic call below is sound under that feature.
unsafe impl Lanes for Avx512 {
    const N: usize = 16;
    type F = __m512;
    type I = __m512i;
    type M = __mmask16;

    #[inline(always)]
    unsafe fn splat(x: f32) -> __m512 {
        unsafe { _mm512_set1_ps(x) }
    }
    #[inline(always)]
    unsafe fn load(a: &[f32], at: usize) -> __m512 {
        assert!(at + 16 <= a.len());
        // SAFETY: 16 floats from `at` lie inside `a`.
        unsafe { _mm512_loadu_ps(a.as_ptr().add(at)) }
    }
    #[inline(always)]
    unsafe fn store(v: __m512, a: &mut [f32], at: usize) {
        assert!(at + 16 <= a.len());
        // SAFETY: as in `load`.
        unsafe { _mm512_storeu_ps(a.as_mut_ptr().add(at), v) }
    }
    #[inline(always)]
    unsafe fn add(a: __m512, b: __m512) -> __m512 {
        unsafe { _mm512_add_ps(a, b) }
    }
    #[inline(always)]
    unsafe fn sub(a: __m512, b: __m512) -> __m512 {
        unsafe { _mm512_sub_ps(a, b) }
    }
    #[inline(always)]
    unsafe fn mul(a: __m512, b: __m512) -> __m512 {
        unsafe { _mm512_mul_ps(a, b) }
    }
    #[inline(always)]
    unsafe fn div(a: __m512, b: __m512) -> __m512 {
        unsafe { _mm512_div_ps(a, b) }
    }
    #[inline(always)]
    unsafe fn sqrt(a: __m512) -> __m512 {
        unsafe { _mm512_sqrt_ps(a) }
    }
    #[inline(always)]
    unsafe fn max(a: __m512, b: __m512) -> __m512 {
        unsafe { _mm512_max_ps(a, b) }
    }
    #[inline(always)]
    unsafe fn min(a: __m512, b: __m512) -> __m512 {
        unsafe { _mm512_min_ps(a, b) }
    }
    #[inline(always)]
    unsafe fn neg(a: __m512) -> __m512 {
        unsafe { _mm512_castsi512_ps(_mm512_xor_si512(_mm512_castps_si512(a), _mm512_set1_epi32(i32::MIN))) }
    }
    #[inline(always)]
    unsafe fn gt(a: __m512, b: __m512) -> __mmask16 {
        unsafe { _mm512_cmp_ps_mask::<_CMP_GT_OQ>(a, b) }
    }
    #[inline(always)]
    unsafe fn select(m: __mmask16, t: __m512, f: __m512) -> __m512 {
        unsafe { _mm512_mask_blend_ps(m, f, t) }
    }
    #[inline(always)]
    unsafe fn and(a: __mmask16, b: __mmask16) -> __mmask16 {
        a & b
    }
    #[inline(always)]
    unsafe fn and_not(a: __mmask16, b: __mmask16) -> __mmask16 {
        a & !b
    }
    #[inline(always)]
    unsafe fn or(a: __mmask16, b: __mmask16) -> __mmask16 {
        a | b
    }
    #[inline(always)]
    unsafe fn bits(m: __mmask16) -> u32 {
        m as u32
    }
    #[inline(always)]
    unsafe fn from_bits(bits: u32) -> __mmask16 {
        bits as __mmask16
    }
    #[inline(always)]
    unsafe fn iand(a: __m512i, b: __m512i) -> __m512i {
        unsafe { _mm512_and_si512(a, b) }
    }
    #[inline(always)]
    unsafe fn ior(a: __m512i, b: __m512i) -> __m512i {
        unsafe { _mm512_or_si512(a, b) }
    }
    #[inline(always)]
    unsafe fn imax(a: __m512i, b: __m512i) -> __m512i {
        unsafe { _mm512_max_epi32(a, b) }
    }
    #[inline(always)]
    unsafe fn imin(a: __m512i, b: __m512i) -> __m512i {
        unsafe { _mm512_min_epi32(a, b) }
    }
    #[inline(always)]
    unsafe fn isub(a: __m512i, b: __m512i) -> __m512i {
        unsafe { _mm512_sub_epi32(a, b) }
    }
    #[inline(always)]
    unsafe fn shl(a: __m512i, n: u32) -> __m512i {
        unsafe { _mm512_sllv_epi32(a, _mm512_set1_epi32(n as i32)) }
    }
    #[inline(always)]
    unsafe fn sar(a: __m512i, n: u32) -> __m512i {
        unsafe { _mm512_srav_epi32(a, _mm512_set1_epi32(n as i32)) }
    }
    #[inline(always)]
    unsafe fn iload(a: &[i32], at: usize) -> __m512i {
        assert!(at + 16 <= a.len());
        // SAFETY: 16 integers from `at` lie inside `a`.
        unsafe { _mm512_loadu_si512(a.as_ptr().add(at).cast()) }
    }
    #[inline(always)]
    unsafe fn istore(v: __m512i, a: &mut [i32], at: usize) {
        assert!(at + 16 <= a.len());
        // SAFETY: as in `iload`.
        unsafe { _mm512_storeu_si512(a.as_mut_ptr().add(at).cast(), v) }
    }
    #[inline(always)]
    unsafe fn gather_bytes(v: &[u8], i: __m512i, m: __mmask16) -> __m512i {
        // SAFETY: the caller guarantees 4 bytes from every masked lane's offset lie in `v`.
        unsafe { _mm512_mask_i32gather_epi32::<1>(_mm512_setzero_si512(), m, i, v.as_ptr().cast::<i32>()) }
    }
    #[inline(always)]
    unsafe fn isplat(x: i32) -> __m512i {
        unsafe { _mm512_set1_epi32(x) }
    }
    #[inline(always)]
    unsafe fn iadd(a: __m512i, b: __m512i) -> __m512i {
        unsafe { _mm512_add_epi32(a, b) }
    }
    #[inline(always)]
    unsafe fn imul(a: __m512i, b: __m512i) -> __m512i {
        unsafe { _mm512_mullo_epi32(a, b) }
    }
    #[inline(always)]
    unsafe fn ilt(a: __m512i, b: __m512i) -> __mmask16 {
        unsafe { _mm512_cmplt_epi32_mask(a, b) }
    }
    #[inline(always)]
    unsafe fn iselect(m: __mmask16, t: __m512i, f: __m512i) -> __m512i {
        unsafe { _mm512_mask_blend_epi32(m, f, t) }
    }
    #[inline(always)]
    unsafe fn to_int(a: __m512) -> __m512i {
        unsafe { _mm512_cvttps_epi32(a) }
    }
    #[inline(always)]
    unsafe fn to_float(a: __m512i) -> __m512 {
        unsafe { _mm512_cvtepi32_ps(a) }
    }
    #[inline(always)]
    unsafe fn gather_pair(v: &[u16], i: __m512i, m: __mmask16) -> (__m512, __m512) {
        // SAFETY: the caller guarantees both voxels of every masked lane lie in `v`.
        unsafe { voxels(_mm512_mask_i32gather_epi32::<2>(_mm512_setzero_si512(), m, i, v.as_ptr().cast::<i32>())) }
    }
    #[inline(always)]
    unsafe fn gather_corner(v: &[u16], i: __m512i, m: __mmask16, active: __mmask16) -> (__m512, __m512) {
        // SAFETY: lanes without a neighbour read the pair ending at `i` (`i ≥ 1`), the others the
        // pair starting there; the caller guarantees both lie in `v`.
        unsafe {
            let at = _mm512_mask_blend_epi32(m, _mm512_sub_epi32(i, _mm512_set1_epi32(1)), i);
            let w = _mm512_mask_i32gather_epi32::<2>(_mm512_setzero_si512(), active, at, v.as_ptr().cast::<i32>());
            let hi = _mm512_srli_epi32::<16>(w);
            let lo = _mm512_mask_blend_epi32(m, hi, _mm512_and_si512(w, _mm512_set1_epi32(0xffff)));
            (_mm512_cvtepi32_ps(lo), _mm512_cvtepi32_ps(hi))
        }
    }
    #[inline(always)]
    unsafe fn gather_quad(v: &[u16], i: __m512i, m: __mmask16) -> [__m512; 4] {
        // SAFETY: the caller guarantees the four voxels of every masked lane lie in `v`. Lanes 0–7
        // and 8–15 read one 64-bit word each in two gathers; their low and high 32-bit halves are
        // then gathered into lane order by two permutations.
        unsafe {
            let at = v.as_ptr().cast::<i64>();
            let zero = _mm512_setzero_si512();
            let a = _mm512_mask_i32gather_epi64::<2>(zero, m as __mmask8, _mm512_castsi512_si256(i), at);
            let b = _mm512_mask_i32gather_epi64::<2>(zero, (m >> 8) as __mmask8, _mm512_extracti64x4_epi64::<1>(i), at);
            let even = _mm512_set_epi32(30, 28, 26, 24, 22, 20, 18, 16, 14, 12, 10, 8, 6, 4, 2, 0);
            let odd = _mm512_set_epi32(31, 29, 27, 25, 23, 21, 19, 17, 15, 13, 11, 9, 7, 5, 3, 1);
            let (v0, v1) = voxels(_mm512_permutex2var_epi32(a, even, b));
            let (v2, v3) = voxels(_mm512_permutex2var_epi32(a, odd, b));
            [v0, v1, v2, v3]
        }
    }
}

/// The two voxels each 32-bit lane of `w` holds (low half first) as floats.
#[inline(always)]
fn voxels(w: __m512i) -> (__m512, __m512) {
    // SAFETY: AVX-512F, as for every method above.
    unsafe {
        let lo = _mm512_and_si512(w, _mm512_set1_epi32(0xffff));
        (_mm512_cvtepi32_ps(lo), _mm512_cvtepi32_ps(_mm512_srli_epi32::<16>(w)))
    }
}

/// Evaluates `batch`: one vector of 16 lanes, or two (two rays' batches joined) whose instructions
/// interleave.
///
/// # Safety
/// The CPU has AVX-512F; `ctx` satisfies [`LaneContext::supports`].
#[target_feature(enable = "avx512f")]
pub(super) unsafe fn evaluate(ctx: &LaneContext, batch: &Batch, out: &mut Evaluated) {
    // SAFETY: the instruction set is enabled here; the caller vouches for `ctx`.
    unsafe { evaluate_batch::<Avx512, true>(ctx, batch, out) };
}

/// [`super::leap`], two vectors of 16 lanes.
///
/// # Safety
/// The CPU has AVX-512F; `ctx.codes` is padded by 3 bytes.
#[target_feature(enable = "avx512f")]
pub(super) unsafe fn leap(
    ctx: &LeapContext,
    lanes: &mut LeapLanes,
    live: u64,
    fetches: &mut u64,
    stop: &mut dyn FnMut(usize, i32, Option<u8>) -> Option<(i32, bool)>,
) {
    // SAFETY: AVX-512F is enabled here; the caller vouches for `ctx`.
    unsafe { leap_lanes::<Avx512, 4>(ctx, lanes, 0, live, fetches, stop) };
    const _: () = assert!(super::WALKERS == 4 * Avx512::N);
}

/// [`super::resample`].
///
/// # Safety
/// The CPU has AVX-512F; `ctx` satisfies [`LaneContext::supports`].
#[target_feature(enable = "avx512f")]
pub(super) unsafe fn resample(ctx: &LaneContext, batch: &Batch, out: &mut Evaluated) {
    // SAFETY: the instruction set is enabled here; the caller vouches for `ctx`.
    unsafe { evaluate_batch::<Avx512, false>(ctx, batch, out) };
}

/// [`super::weigh`].
///
/// # Safety
/// The CPU has AVX-512F.
#[target_feature(enable = "avx512f")]
pub(super) unsafe fn weigh(half: bool, width: usize, out: &mut Evaluated) {
    // SAFETY: the instruction set is enabled here.
    unsafe { weigh_passes::<Avx512>(half, width, out) };
}

/// [`super::segments`].
///
/// # Safety
/// The CPU has AVX-512F.
#[target_feature(enable = "avx512f")]
pub(super) unsafe fn segments(
    half: bool,
    tint: &([f32; 3], [f32; 3]),
    n: &[i32; super::WIDE],
    width: usize,
    subs: usize,
    out: &mut Evaluated,
) {
    // SAFETY: the instruction set is enabled here.
    unsafe { segment_passes::<Avx512>(half, tint, n, width, subs, out) };
}

/// [`super::codes_ahead`].
///
/// # Safety
/// The CPU has AVX-512F; `ctx.codes` is padded by 3 bytes.
#[target_feature(enable = "avx512f")]
pub(super) unsafe fn codes_ahead(ctx: &LeapContext, line: &RayLine, k: i32, out: &mut [i32; AHEAD]) {
    // SAFETY: the instruction set is enabled here; the caller vouches for `ctx`.
    unsafe { codes_ahead_lanes::<Avx512>(ctx, line, k, out) };
}

/// [`super::cast_packets`], in two vectors.
///
/// # Safety
/// The CPU has the instruction set; as [`super::packet::cast_lanes`].
#[target_feature(enable = "avx512f")]
#[allow(clippy::too_many_arguments)]
pub(super) unsafe fn cast_packets(
    ctx: &LaneContext,
    leap: &LeapContext,
    pc: &super::PacketContext,
    rays: &[super::PacketRay],
    queue: (&[super::Entry], &mut Vec<super::Entry>, &mut Vec<super::Entry>),
    results: &mut [[f32; 4]],
    stats: &mut crate::raycast::Stats,
    st: (&mut super::PacketLanes, &mut u32),
    out: &mut Evaluated,
) {
    // SAFETY: the instruction set is enabled here; the caller vouches for the rest.
    unsafe {
        super::packet::cast_lanes::<super::pair::Pair<Avx512>>(ctx, leap, pc, rays, queue, results, stats, st, out)
    };
}
