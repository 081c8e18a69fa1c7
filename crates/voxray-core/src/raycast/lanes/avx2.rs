//! The lanes with AVX2: 8 samples per vector.

use std::arch::x86_64::*;

use super::batch::{Batch, Evaluated, LaneContext, RayLine};
use super::ops::Lanes;
use super::pair::Pair;
use super::segment::segment_passes;
use super::shade::evaluate_batch;
use super::walk::{AHEAD, LeapContext, LeapLanes, codes_ahead_lanes, leap_lanes};
use super::weights::weigh_passes;

/// AVX2 vectors of 8 lanes; masks are all-ones float lanes.
pub(super) struct Avx2;

// SAFETY: every method runs AVX2 instructions; `Avx2` is only used by `evaluate`, which runs with
// AVX2 enabled. Each intrinsic call below is sound under that feature.
unsafe impl Lanes for Avx2 {
    const N: usize = 8;
    type F = __m256;
    type I = __m256i;
    type M = __m256;

    #[inline(always)]
    unsafe fn splat(x: f32) -> __m256 {
        unsafe { _mm256_set1_ps(x) }
    }
    #[inline(always)]
    unsafe fn load(a: &[f32], at: usize) -> __m256 {
        assert!(at + 8 <= a.len());
        // SAFETY: 8 floats from `at` lie inside `a`.
        unsafe { _mm256_loadu_ps(a.as_ptr().add(at)) }
    }
    #[inline(always)]
    unsafe fn store(v: __m256, a: &mut [f32], at: usize) {
        assert!(at + 8 <= a.len());
        // SAFETY: as in `load`.
        unsafe { _mm256_storeu_ps(a.as_mut_ptr().add(at), v) }
    }
    #[inline(always)]
    unsafe fn add(a: __m256, b: __m256) -> __m256 {
        unsafe { _mm256_add_ps(a, b) }
    }
    #[inline(always)]
    unsafe fn sub(a: __m256, b: __m256) -> __m256 {
        unsafe { _mm256_sub_ps(a, b) }
    }
    #[inline(always)]
    unsafe fn mul(a: __m256, b: __m256) -> __m256 {
        unsafe { _mm256_mul_ps(a, b) }
    }
    #[inline(always)]
    unsafe fn div(a: __m256, b: __m256) -> __m256 {
        unsafe { _mm256_div_ps(a, b) }
    }
    #[inline(always)]
    unsafe fn sqrt(a: __m256) -> __m256 {
        unsafe { _mm256_sqrt_ps(a) }
    }
    #[inline(always)]
    unsafe fn max(a: __m256, b: __m256) -> __m256 {
        unsafe { _mm256_max_ps(a, b) }
    }
    #[inline(always)]
    unsafe fn min(a: __m256, b: __m256) -> __m256 {
        unsafe { _mm256_min_ps(a, b) }
    }
    #[inline(always)]
    unsafe fn neg(a: __m256) -> __m256 {
        unsafe { _mm256_xor_ps(a, _mm256_set1_ps(-0.0)) }
    }
    #[inline(always)]
    unsafe fn gt(a: __m256, b: __m256) -> __m256 {
        unsafe { _mm256_cmp_ps::<_CMP_GT_OQ>(a, b) }
    }
    #[inline(always)]
    unsafe fn select(m: __m256, t: __m256, f: __m256) -> __m256 {
        unsafe { _mm256_blendv_ps(f, t, m) }
    }
    #[inline(always)]
    unsafe fn and(a: __m256, b: __m256) -> __m256 {
        unsafe { _mm256_and_ps(a, b) }
    }
    #[inline(always)]
    unsafe fn and_not(a: __m256, b: __m256) -> __m256 {
        unsafe { _mm256_andnot_ps(b, a) }
    }
    #[inline(always)]
    unsafe fn or(a: __m256, b: __m256) -> __m256 {
        unsafe { _mm256_or_ps(a, b) }
    }
    #[inline(always)]
    unsafe fn bits(m: __m256) -> u32 {
        (unsafe { _mm256_movemask_ps(m) }) as u32
    }
    #[inline(always)]
    unsafe fn from_bits(bits: u32) -> __m256 {
        unsafe {
            let lane = _mm256_setr_epi32(1, 2, 4, 8, 16, 32, 64, 128);
            let b = _mm256_and_si256(_mm256_set1_epi32(bits as i32), lane);
            _mm256_castsi256_ps(_mm256_cmpeq_epi32(b, lane))
        }
    }
    #[inline(always)]
    unsafe fn iand(a: __m256i, b: __m256i) -> __m256i {
        unsafe { _mm256_and_si256(a, b) }
    }
    #[inline(always)]
    unsafe fn ior(a: __m256i, b: __m256i) -> __m256i {
        unsafe { _mm256_or_si256(a, b) }
    }
    #[inline(always)]
    unsafe fn imax(a: __m256i, b: __m256i) -> __m256i {
        unsafe { _mm256_max_epi32(a, b) }
    }
    #[inline(always)]
    unsafe fn imin(a: __m256i, b: __m256i) -> __m256i {
        unsafe { _mm256_min_epi32(a, b) }
    }
    #[inline(always)]
    unsafe fn isub(a: __m256i, b: __m256i) -> __m256i {
        unsafe { _mm256_sub_epi32(a, b) }
    }
    #[inline(always)]
    unsafe fn shl(a: __m256i, n: u32) -> __m256i {
        unsafe { _mm256_sllv_epi32(a, _mm256_set1_epi32(n as i32)) }
    }
    #[inline(always)]
    unsafe fn sar(a: __m256i, n: u32) -> __m256i {
        unsafe { _mm256_srav_epi32(a, _mm256_set1_epi32(n as i32)) }
    }
    #[inline(always)]
    unsafe fn iload(a: &[i32], at: usize) -> __m256i {
        assert!(at + 8 <= a.len());
        // SAFETY: 8 integers from `at` lie inside `a`.
        unsafe { _mm256_loadu_si256(a.as_ptr().add(at).cast()) }
    }
    #[inline(always)]
    unsafe fn istore(v: __m256i, a: &mut [i32], at: usize) {
        assert!(at + 8 <= a.len());
        // SAFETY: as in `iload`.
        unsafe { _mm256_storeu_si256(a.as_mut_ptr().add(at).cast(), v) }
    }
    #[inline(always)]
    unsafe fn gather_bytes(v: &[u8], i: __m256i, m: __m256) -> __m256i {
        // SAFETY: the caller guarantees 4 bytes from every masked lane's offset lie in `v`.
        unsafe {
            _mm256_mask_i32gather_epi32::<1>(
                _mm256_setzero_si256(),
                v.as_ptr().cast::<i32>(),
                i,
                _mm256_castps_si256(m),
            )
        }
    }
    #[inline(always)]
    unsafe fn isplat(x: i32) -> __m256i {
        unsafe { _mm256_set1_epi32(x) }
    }
    #[inline(always)]
    unsafe fn iadd(a: __m256i, b: __m256i) -> __m256i {
        unsafe { _mm256_add_epi32(a, b) }
    }
    #[inline(always)]
    unsafe fn imul(a: __m256i, b: __m256i) -> __m256i {
        unsafe { _mm256_mullo_epi32(a, b) }
    }
    #[inline(always)]
    unsafe fn ilt(a: __m256i, b: __m256i) -> __m256 {
        unsafe { _mm256_castsi256_ps(_mm256_cmpgt_epi32(b, a)) }
    }
    #[inline(always)]
    unsafe fn iselect(m: __m256, t: __m256i, f: __m256i) -> __m256i {
        unsafe { _mm256_castps_si256(_mm256_blendv_ps(_mm256_castsi256_ps(f), _mm256_castsi256_ps(t), m)) }
    }
    #[inline(always)]
    unsafe fn to_int(a: __m256) -> __m256i {
        unsafe { _mm256_cvttps_epi32(a) }
    }
    #[inline(always)]
    unsafe fn to_float(a: __m256i) -> __m256 {
        unsafe { _mm256_cvtepi32_ps(a) }
    }
    #[inline(always)]
    unsafe fn gather_pair(v: &[u16], i: __m256i, m: __m256) -> (__m256, __m256) {
        // SAFETY: the caller guarantees both voxels of every masked lane lie in `v`.
        unsafe {
            voxels(_mm256_mask_i32gather_epi32::<2>(
                _mm256_setzero_si256(),
                v.as_ptr().cast::<i32>(),
                i,
                _mm256_castps_si256(m),
            ))
        }
    }
    #[inline(always)]
    unsafe fn gather_corner(v: &[u16], i: __m256i, m: __m256, active: __m256) -> (__m256, __m256) {
        // SAFETY: lanes without a neighbour read the pair ending at `i` (`i ≥ 1`), the others the
        // pair starting there; the caller guarantees both lie in `v`.
        unsafe {
            let at = _mm256_add_epi32(i, Self::iselect(m, _mm256_set1_epi32(0), _mm256_set1_epi32(-1)));
            let w = _mm256_mask_i32gather_epi32::<2>(
                _mm256_setzero_si256(),
                v.as_ptr().cast::<i32>(),
                at,
                _mm256_castps_si256(active),
            );
            let hi = _mm256_srli_epi32::<16>(w);
            let lo = Self::iselect(m, _mm256_and_si256(w, _mm256_set1_epi32(0xffff)), hi);
            (_mm256_cvtepi32_ps(lo), _mm256_cvtepi32_ps(hi))
        }
    }
    #[inline(always)]
    unsafe fn gather_quad(v: &[u16], i: __m256i, m: __m256) -> [__m256; 4] {
        // SAFETY: the caller guarantees the four voxels of every masked lane lie in `v`. Lanes 0–3
        // and 4–7 read one 64-bit word each in two gathers (each 64-bit mask lane is the sign of
        // its widened 32-bit one); their low and high 32-bit halves are then put in lane order.
        unsafe {
            let at = v.as_ptr().cast::<i64>();
            let zero = _mm256_setzero_si256();
            let mask = _mm256_castps_si256(m);
            let a = _mm256_mask_i32gather_epi64::<2>(
                zero,
                at,
                _mm256_castsi256_si128(i),
                _mm256_cvtepi32_epi64(_mm256_castsi256_si128(mask)),
            );
            let b = _mm256_mask_i32gather_epi64::<2>(
                zero,
                at,
                _mm256_extracti128_si256::<1>(i),
                _mm256_cvtepi32_epi64(_mm256_extracti128_si256::<1>(mask)),
            );
            // Per 128-bit half: a0 a1 b0 b1 | a2 a3 b2 b3 (low words), then lanes 0 1 2 3 | 4 5 6 7.
            let (af, bf) = (_mm256_castsi256_ps(a), _mm256_castsi256_ps(b));
            let near = _mm256_permute4x64_epi64::<0b11_01_10_00>(_mm256_castps_si256(
                _mm256_shuffle_ps::<0b10_00_10_00>(af, bf),
            ));
            let far = _mm256_permute4x64_epi64::<0b11_01_10_00>(_mm256_castps_si256(
                _mm256_shuffle_ps::<0b11_01_11_01>(af, bf),
            ));
            let ((v0, v1), (v2, v3)) = (voxels(near), voxels(far));
            [v0, v1, v2, v3]
        }
    }
}

/// The two voxels each 32-bit lane of `w` holds (low half first) as floats.
#[inline(always)]
fn voxels(w: __m256i) -> (__m256, __m256) {
    // SAFETY: AVX2, as for every method above.
    unsafe {
        let lo = _mm256_and_si256(w, _mm256_set1_epi32(0xffff));
        (_mm256_cvtepi32_ps(lo), _mm256_cvtepi32_ps(_mm256_srli_epi32::<16>(w)))
    }
}

/// Evaluates `batch` (one ray's or two rays' halves: the kernel joins two rays' batches only with
/// AVX-512): one vector of 8 lanes, or two whose instructions interleave (their chains of dependent
/// operations overlap: 4–8 % faster than one vector after the other).
///
/// # Safety
/// The CPU has AVX2; `ctx` satisfies [`LaneContext::supports`].
#[target_feature(enable = "avx2")]
pub(super) unsafe fn evaluate(ctx: &LaneContext, batch: &Batch, out: &mut Evaluated) {
    // SAFETY: the instruction set is enabled here; the caller vouches for `ctx`.
    unsafe { evaluate_batch::<Avx2, true>(ctx, batch, out) };
}

/// [`super::leap`], two vectors of 8 lanes at a time.
///
/// # Safety
/// The CPU has AVX2; `ctx.codes` is padded by 3 bytes.
#[target_feature(enable = "avx2")]
pub(super) unsafe fn leap(
    ctx: &LeapContext,
    lanes: &mut LeapLanes,
    live: u64,
    fetches: &mut u64,
    stop: &mut dyn FnMut(usize, i32, Option<u8>) -> Option<(i32, bool)>,
) {
    for at in [0, 32] {
        if (live >> at) & 0xffff_ffff != 0 {
            // SAFETY: AVX2 is enabled here; the caller vouches for `ctx`.
            unsafe { leap_lanes::<Avx2, 4>(ctx, lanes, at, live, fetches, stop) };
        }
    }
}

/// [`super::resample`].
///
/// # Safety
/// The CPU has AVX2; `ctx` satisfies [`LaneContext::supports`].
#[target_feature(enable = "avx2")]
pub(super) unsafe fn resample(ctx: &LaneContext, batch: &Batch, out: &mut Evaluated) {
    // SAFETY: the instruction set is enabled here; the caller vouches for `ctx`.
    unsafe { evaluate_batch::<Avx2, false>(ctx, batch, out) };
}

/// [`super::weigh`].
///
/// # Safety
/// The CPU has AVX2.
#[target_feature(enable = "avx2")]
pub(super) unsafe fn weigh(half: bool, width: usize, out: &mut Evaluated) {
    // SAFETY: the instruction set is enabled here.
    unsafe { weigh_passes::<Pair<Avx2>>(half, width, out) };
}

/// [`super::segments`].
///
/// # Safety
/// The CPU has AVX2.
#[target_feature(enable = "avx2")]
pub(super) unsafe fn segments(
    half: bool,
    tint: &([f32; 3], [f32; 3]),
    n: &[i32; super::WIDE],
    width: usize,
    subs: usize,
    out: &mut Evaluated,
) {
    // SAFETY: the instruction set is enabled here.
    unsafe { segment_passes::<Pair<Avx2>>(half, tint, n, width, subs, out) };
}

/// [`super::codes_ahead`].
///
/// # Safety
/// The CPU has AVX2; `ctx.codes` is padded by 3 bytes.
#[target_feature(enable = "avx2")]
pub(super) unsafe fn codes_ahead(ctx: &LeapContext, line: &RayLine, k: i32, out: &mut [i32; AHEAD]) {
    // SAFETY: the instruction set is enabled here; the caller vouches for `ctx`.
    unsafe { codes_ahead_lanes::<Avx2>(ctx, line, k, out) };
}

/// [`super::cast_packets`], in two vectors.
///
/// # Safety
/// The CPU has the instruction set; as [`super::packet::cast_lanes`].
#[target_feature(enable = "avx2")]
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
        super::packet::cast_lanes::<super::pair::Pair<Avx2>>(ctx, leap, pc, rays, queue, results, stats, st, out)
    };
}
