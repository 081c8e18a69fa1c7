//! Two vectors of lanes as one: every operation is applied to both halves in turn, so that two
//! independent chains of dependent instructions (two gathers' waits, two divisions) are in flight
//! together where one vector's chain would leave the core idle.

// The lanes' kernels are `unsafe fn`s whose every vector operation is an `unsafe` `Lanes`
// method (it needs the instruction set): their bodies are the unsafe context, and each function
// says what its caller guarantees. An `unsafe` block around each of the operations would say
// nothing more.
#![allow(unsafe_op_in_unsafe_fn)]

use std::marker::PhantomData;

use super::ops::Lanes;

/// `L`'s vectors in pairs: `2 · L::N` lanes, the low half first.
pub(super) struct Pair<L>(PhantomData<L>);

#[inline(always)]
fn both<T: Copy, U>(a: [T; 2], f: impl Fn(T) -> U) -> [U; 2] {
    [f(a[0]), f(a[1])]
}

#[inline(always)]
fn zip<T: Copy, S: Copy, U>(a: [T; 2], b: [S; 2], f: impl Fn(T, S) -> U) -> [U; 2] {
    [f(a[0], b[0]), f(a[1], b[1])]
}

// SAFETY: every method calls `L`'s, so it runs `L`'s instruction set, and is used only where `L` is.
unsafe impl<L: Lanes> Lanes for Pair<L> {
    const N: usize = 2 * L::N;
    type F = [L::F; 2];
    type I = [L::I; 2];
    type M = [L::M; 2];

    #[inline(always)]
    unsafe fn splat(x: f32) -> Self::F {
        let v = L::splat(x);
        [v, v]
    }
    #[inline(always)]
    unsafe fn load(a: &[f32], at: usize) -> Self::F {
        [L::load(a, at), L::load(a, at + L::N)]
    }
    #[inline(always)]
    unsafe fn store(v: Self::F, a: &mut [f32], at: usize) {
        L::store(v[0], a, at);
        L::store(v[1], a, at + L::N);
    }
    #[inline(always)]
    unsafe fn add(a: Self::F, b: Self::F) -> Self::F {
        zip(a, b, |x, y| L::add(x, y))
    }
    #[inline(always)]
    unsafe fn sub(a: Self::F, b: Self::F) -> Self::F {
        zip(a, b, |x, y| L::sub(x, y))
    }
    #[inline(always)]
    unsafe fn mul(a: Self::F, b: Self::F) -> Self::F {
        zip(a, b, |x, y| L::mul(x, y))
    }
    #[inline(always)]
    unsafe fn div(a: Self::F, b: Self::F) -> Self::F {
        zip(a, b, |x, y| L::div(x, y))
    }
    #[inline(always)]
    unsafe fn sqrt(a: Self::F) -> Self::F {
        both(a, |x| L::sqrt(x))
    }
    #[inline(always)]
    unsafe fn max(a: Self::F, b: Self::F) -> Self::F {
        zip(a, b, |x, y| L::max(x, y))
    }
    #[inline(always)]
    unsafe fn min(a: Self::F, b: Self::F) -> Self::F {
        zip(a, b, |x, y| L::min(x, y))
    }
    #[inline(always)]
    unsafe fn neg(a: Self::F) -> Self::F {
        both(a, |x| L::neg(x))
    }
    #[inline(always)]
    unsafe fn gt(a: Self::F, b: Self::F) -> Self::M {
        zip(a, b, |x, y| L::gt(x, y))
    }
    #[inline(always)]
    unsafe fn select(m: Self::M, t: Self::F, f: Self::F) -> Self::F {
        [L::select(m[0], t[0], f[0]), L::select(m[1], t[1], f[1])]
    }
    #[inline(always)]
    unsafe fn and(a: Self::M, b: Self::M) -> Self::M {
        zip(a, b, |x, y| L::and(x, y))
    }
    #[inline(always)]
    unsafe fn and_not(a: Self::M, b: Self::M) -> Self::M {
        zip(a, b, |x, y| L::and_not(x, y))
    }
    #[inline(always)]
    unsafe fn or(a: Self::M, b: Self::M) -> Self::M {
        zip(a, b, |x, y| L::or(x, y))
    }
    #[inline(always)]
    unsafe fn bits(m: Self::M) -> u32 {
        L::bits(m[0]) | L::bits(m[1]) << L::N
    }
    #[inline(always)]
    unsafe fn from_bits(bits: u32) -> Self::M {
        let low = (1u32 << L::N) - 1;
        [L::from_bits(bits & low), L::from_bits((bits >> L::N) & low)]
    }

    #[inline(always)]
    unsafe fn isplat(x: i32) -> Self::I {
        let v = L::isplat(x);
        [v, v]
    }
    #[inline(always)]
    unsafe fn iadd(a: Self::I, b: Self::I) -> Self::I {
        zip(a, b, |x, y| L::iadd(x, y))
    }
    #[inline(always)]
    unsafe fn imul(a: Self::I, b: Self::I) -> Self::I {
        zip(a, b, |x, y| L::imul(x, y))
    }
    #[inline(always)]
    unsafe fn ilt(a: Self::I, b: Self::I) -> Self::M {
        zip(a, b, |x, y| L::ilt(x, y))
    }
    #[inline(always)]
    unsafe fn iselect(m: Self::M, t: Self::I, f: Self::I) -> Self::I {
        [L::iselect(m[0], t[0], f[0]), L::iselect(m[1], t[1], f[1])]
    }
    #[inline(always)]
    unsafe fn iand(a: Self::I, b: Self::I) -> Self::I {
        zip(a, b, |x, y| L::iand(x, y))
    }
    #[inline(always)]
    unsafe fn ior(a: Self::I, b: Self::I) -> Self::I {
        zip(a, b, |x, y| L::ior(x, y))
    }
    #[inline(always)]
    unsafe fn imax(a: Self::I, b: Self::I) -> Self::I {
        zip(a, b, |x, y| L::imax(x, y))
    }
    #[inline(always)]
    unsafe fn imin(a: Self::I, b: Self::I) -> Self::I {
        zip(a, b, |x, y| L::imin(x, y))
    }
    #[inline(always)]
    unsafe fn isub(a: Self::I, b: Self::I) -> Self::I {
        zip(a, b, |x, y| L::isub(x, y))
    }
    #[inline(always)]
    unsafe fn shl(a: Self::I, n: u32) -> Self::I {
        [L::shl(a[0], n), L::shl(a[1], n)]
    }
    #[inline(always)]
    unsafe fn sar(a: Self::I, n: u32) -> Self::I {
        [L::sar(a[0], n), L::sar(a[1], n)]
    }
    #[inline(always)]
    unsafe fn iload(a: &[i32], at: usize) -> Self::I {
        [L::iload(a, at), L::iload(a, at + L::N)]
    }
    #[inline(always)]
    unsafe fn istore(v: Self::I, a: &mut [i32], at: usize) {
        L::istore(v[0], a, at);
        L::istore(v[1], a, at + L::N);
    }
    #[inline(always)]
    unsafe fn gather_bytes(v: &[u8], i: Self::I, m: Self::M) -> Self::I {
        // SAFETY: the caller's contract, half by half.
        unsafe { [L::gather_bytes(v, i[0], m[0]), L::gather_bytes(v, i[1], m[1])] }
    }
    #[inline(always)]
    unsafe fn to_int(a: Self::F) -> Self::I {
        both(a, |x| L::to_int(x))
    }
    #[inline(always)]
    unsafe fn to_float(a: Self::I) -> Self::F {
        both(a, |x| L::to_float(x))
    }
    #[inline(always)]
    unsafe fn gather_pair(v: &[u16], i: Self::I, m: Self::M) -> (Self::F, Self::F) {
        // SAFETY: the caller's contract, half by half.
        let (a, b) = unsafe { (L::gather_pair(v, i[0], m[0]), L::gather_pair(v, i[1], m[1])) };
        ([a.0, b.0], [a.1, b.1])
    }
    #[inline(always)]
    unsafe fn gather_corner(v: &[u16], i: Self::I, m: Self::M, active: Self::M) -> (Self::F, Self::F) {
        // SAFETY: the caller's contract, half by half.
        let (a, b) =
            unsafe { (L::gather_corner(v, i[0], m[0], active[0]), L::gather_corner(v, i[1], m[1], active[1])) };
        ([a.0, b.0], [a.1, b.1])
    }
    #[inline(always)]
    unsafe fn gather_quad(v: &[u16], i: Self::I, m: Self::M) -> [Self::F; 4] {
        // SAFETY: the caller's contract, half by half.
        let (a, b) = unsafe { (L::gather_quad(v, i[0], m[0]), L::gather_quad(v, i[1], m[1])) };
        [[a[0], b[0]], [a[1], b[1]], [a[2], b[2]], [a[3], b[3]]]
    }
}
