//! Coherent segments' sub-samples in the lanes: between a lane's sample and the next lane's, the
//! opacity interpolated, corrected and shaded with the ends' shading, as
//! `Kernel::composite_segment` composites them.

// The lanes' kernels are `unsafe fn`s whose every vector operation is an `unsafe` `Lanes`
// method (it needs the instruction set): their bodies are the unsafe context, and each function
// says what its caller guarantees. An `unsafe` block around each of the operations would say
// nothing more.
#![allow(unsafe_op_in_unsafe_fn)]

use super::batch::{Evaluated, WIDE};
use super::ops::Lanes;
use super::weights::corrected;

/// Sub-samples of the coherent segments [`super::segments`] prepares (longer ones are composited
/// one by one): E's coherent lengths are nearly all two sub-samples.
pub(crate) const SEGMENT: usize = 4;

/// Each lane's upper neighbour in `out` (lane `i + 1` at `i`; the last lane has none, since a
/// segment's far end is a lane of the batch): opacity, diffuse and specular, for [`segment_lanes`].
pub(crate) fn neighbours(out: &Evaluated) -> [[f32; WIDE]; 7] {
    let mut next = [[0.0f32; WIDE]; 7];
    let up = |next: &mut [f32; WIDE], v: &[f32; WIDE]| next[..WIDE - 1].copy_from_slice(&v[1..]);
    up(&mut next[0], &out.alpha);
    for c in 0..3 {
        up(&mut next[1 + c], &out.diffuse[c]);
        up(&mut next[4 + c], &out.specular[c]);
    }
    next
}

/// [`super::segments`] for lanes `at .. at + L::N`; `next` holds each lane's neighbour above (lane
/// `i + 1` at `i`): opacity, diffuse and specular.
///
/// # Safety
/// Runs with `L`'s instruction set.
#[inline(always)]
pub(crate) unsafe fn segment_lanes<L: Lanes>(
    half: bool,
    (semi, span): &([f32; 3], [f32; 3]),
    n: &[i32; WIDE],
    next: &[[f32; WIDE]; 7],
    subs: usize,
    out: &mut Evaluated,
    at: usize,
) {
    let (zero, one) = (L::splat(0.0), L::splat(1.0));
    let count = L::iload(n, at);
    let (a0, a1) = (L::load(&out.alpha, at), L::load(&next[0], at));
    let (lit0, lit1) = (L::gt(a0, zero), L::gt(a1, zero));
    // `composite_segment`'s shading: the ends' mean where both are lit, else the lit one's.
    let both = L::and(lit0, lit1);
    let only0 = L::and_not(lit0, lit1);
    let mut d = [zero; 3];
    let mut sp = [zero; 3];
    for c in 0..3 {
        d[c] = mean_or_lit::<L>(both, only0, L::load(&out.diffuse[c], at), L::load(&next[1 + c], at));
        sp[c] = mean_or_lit::<L>(both, only0, L::load(&out.specular[c], at), L::load(&next[4 + c], at));
    }
    // Lanes without a segment divide by 1; what they compute is never read.
    let none = L::ilt(count, L::isplat(1));
    let inv = L::div(one, L::to_float(L::iselect(none, L::isplat(1), count)));
    let rise = L::sub(a1, a0);
    for j in 0..subs.min(SEGMENT) {
        let alpha = L::add(a0, L::mul(rise, L::mul(L::splat(j as f32), inv)));
        L::store(alpha, &mut out.seg_alpha[j], at);
        L::store(corrected::<L>(half, alpha), &mut out.seg_weight[j], at);
        for c in 0..3 {
            let material = L::add(L::splat(semi[c]), L::mul(L::splat(span[c]), alpha));
            L::store(L::add(L::mul(d[c], material), sp[c]), &mut out.seg_shaded[j][c], at);
        }
    }
}

/// `(e + f) / 2` in the lanes of `both`, `e` in those of `only_e`, `f` elsewhere. (A function, not
/// a closure: closures are not inlined into the `#[target_feature]` caller.)
#[inline(always)]
pub(super) unsafe fn mean_or_lit<L: Lanes>(both: L::M, only_e: L::M, e: L::F, f: L::F) -> L::F {
    L::select(both, L::mul(L::add(e, f), L::splat(0.5)), L::select(only_e, e, f))
}

/// [`super::segments`] over the lanes below `width`, `L::N` at a time.
///
/// # Safety
/// Runs with `L`'s instruction set.
#[inline(always)]
pub(crate) unsafe fn segment_passes<L: Lanes>(
    half: bool,
    tint: &([f32; 3], [f32; 3]),
    n: &[i32; WIDE],
    width: usize,
    subs: usize,
    out: &mut Evaluated,
) {
    let next = neighbours(out);
    for at in (0..width).step_by(L::N) {
        // SAFETY: the caller's contract.
        unsafe { segment_lanes::<L>(half, tint, n, &next, subs, out, at) };
    }
}
