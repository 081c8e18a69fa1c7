//! Compositing weights in the lanes: each sample's opacity corrected for the step
//! (`OpacityCorrection::apply` where the lanes compute it exactly, exponent ½ or 1) and its shaded
//! colour, as `Kernel::composite` weighs a sample.

// The lanes' kernels are `unsafe fn`s whose every vector operation is an `unsafe` `Lanes`
// method (it needs the instruction set): their bodies are the unsafe context, and each function
// says what its caller guarantees. An `unsafe` block around each of the operations would say
// nothing more.
#![allow(unsafe_op_in_unsafe_fn)]

use super::batch::Evaluated;
use super::ops::Lanes;

/// [`super::weigh`] for lanes `at .. at + L::N`.
///
/// # Safety
/// Runs with `L`'s instruction set.
#[inline(always)]
pub(crate) unsafe fn weigh_lanes<L: Lanes>(half: bool, out: &mut Evaluated, at: usize) {
    let alpha = L::load(&out.alpha, at);
    L::store(corrected::<L>(half, alpha), &mut out.weight, at);
    for c in 0..3 {
        let d = L::load(&out.diffuse[c], at);
        let m = L::load(&out.color[c], at);
        let s = L::load(&out.specular[c], at);
        L::store(L::add(L::mul(d, m), s), &mut out.shaded[c], at);
    }
}

/// `OpacityCorrection::apply` in the lanes, where it is exact: `1 − √(1 − α)` (`half`: exponent ½)
/// or `α` (exponent 1), and 1 at `α ≥ 1`.
#[inline(always)]
pub(super) unsafe fn corrected<L: Lanes>(half: bool, alpha: L::F) -> L::F {
    let one = L::splat(1.0);
    let c = if half { L::sub(one, L::sqrt(L::sub(one, alpha))) } else { alpha };
    L::select(L::gt(one, alpha), c, one)
}

/// [`super::weigh`] over the lanes below `width`, `L::N` at a time.
///
/// # Safety
/// Runs with `L`'s instruction set.
#[inline(always)]
pub(crate) unsafe fn weigh_passes<L: Lanes>(half: bool, width: usize, out: &mut Evaluated) {
    for at in (0..width).step_by(L::N) {
        // SAFETY: the caller's contract.
        unsafe { weigh_lanes::<L>(half, out, at) };
    }
}
