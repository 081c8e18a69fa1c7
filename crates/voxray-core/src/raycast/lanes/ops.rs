//! The vector operations the lanes are written in: one trait, implemented for AVX2 and AVX-512
//! vectors and for a pair of vectors whose instructions interleave, so that every kernel in the
//! lanes is written once for any width.

/// The vector operations the lanes need. Implementations wrap one instruction set's intrinsics; every
/// method is `#[inline(always)]` so that it compiles inside the `#[target_feature]` entry point.
///
/// # Safety
/// Implementations may only be used from code running with their instruction set enabled. Every
/// method is `unsafe` for that reason: its caller guarantees the running CPU has the instruction
/// set (it runs inside the implementation's `#[target_feature]` entry point, which a
/// [`super::LanePath`] made by detection leads to).
pub(crate) unsafe trait Lanes {
    const N: usize;
    type F: Copy;
    type I: Copy;
    type M: Copy;

    unsafe fn splat(x: f32) -> Self::F;
    /// Loads `N` floats from `a[at..]` (panics if there are fewer).
    unsafe fn load(a: &[f32], at: usize) -> Self::F;
    unsafe fn store(v: Self::F, a: &mut [f32], at: usize);
    unsafe fn add(a: Self::F, b: Self::F) -> Self::F;
    unsafe fn sub(a: Self::F, b: Self::F) -> Self::F;
    unsafe fn mul(a: Self::F, b: Self::F) -> Self::F;
    unsafe fn div(a: Self::F, b: Self::F) -> Self::F;
    unsafe fn sqrt(a: Self::F) -> Self::F;
    /// `maxps` semantics: `b` where either is NaN.
    unsafe fn max(a: Self::F, b: Self::F) -> Self::F;
    unsafe fn min(a: Self::F, b: Self::F) -> Self::F;
    unsafe fn neg(a: Self::F) -> Self::F;
    unsafe fn gt(a: Self::F, b: Self::F) -> Self::M;
    /// `t` where `m`, else `f`.
    unsafe fn select(m: Self::M, t: Self::F, f: Self::F) -> Self::F;
    unsafe fn and(a: Self::M, b: Self::M) -> Self::M;
    unsafe fn and_not(a: Self::M, b: Self::M) -> Self::M;
    unsafe fn or(a: Self::M, b: Self::M) -> Self::M;
    unsafe fn bits(m: Self::M) -> u32;
    /// The mask with lane `i` set where bit `i` is.
    unsafe fn from_bits(bits: u32) -> Self::M;

    unsafe fn isplat(x: i32) -> Self::I;
    unsafe fn iadd(a: Self::I, b: Self::I) -> Self::I;
    unsafe fn imul(a: Self::I, b: Self::I) -> Self::I;
    unsafe fn ilt(a: Self::I, b: Self::I) -> Self::M;
    unsafe fn iselect(m: Self::M, t: Self::I, f: Self::I) -> Self::I;
    unsafe fn iand(a: Self::I, b: Self::I) -> Self::I;
    unsafe fn ior(a: Self::I, b: Self::I) -> Self::I;
    unsafe fn imax(a: Self::I, b: Self::I) -> Self::I;
    unsafe fn imin(a: Self::I, b: Self::I) -> Self::I;
    unsafe fn isub(a: Self::I, b: Self::I) -> Self::I;
    /// Shifts left by `n` bits.
    unsafe fn shl(a: Self::I, n: u32) -> Self::I;
    /// Shifts right by `n` bits, arithmetically.
    unsafe fn sar(a: Self::I, n: u32) -> Self::I;
    unsafe fn iload(a: &[i32], at: usize) -> Self::I;
    unsafe fn istore(v: Self::I, a: &mut [i32], at: usize);
    /// The 4 bytes at `v[i..]` of each lane of `m`, little-endian (0 in the other lanes, which
    /// read nothing).
    ///
    /// # Safety
    /// `i + 4 ≤ v.len()` in every lane of `m`.
    unsafe fn gather_bytes(v: &[u8], i: Self::I, m: Self::M) -> Self::I;
    /// Truncation towards zero.
    unsafe fn to_int(a: Self::F) -> Self::I;
    unsafe fn to_float(a: Self::I) -> Self::F;
    /// The voxels `v[i]` and `v[i + 1]` of each lane of `m` as floats, read as one 32-bit gather
    /// (0 in the other lanes, which read nothing).
    ///
    /// # Safety
    /// `i + 1 < v.len()` in every lane of `m`.
    unsafe fn gather_pair(v: &[u16], i: Self::I, m: Self::M) -> (Self::F, Self::F);
    /// A cell's two x corners in the lanes of `active`: `v[i]` and `v[i + 1]` where `m` (the cell
    /// has an x neighbour), `v[i]` twice elsewhere.
    ///
    /// # Safety
    /// In the lanes of `active`: `i + 1 < v.len()` where `m`, `1 ≤ i < v.len()` elsewhere.
    unsafe fn gather_corner(v: &[u16], i: Self::I, m: Self::M, active: Self::M) -> (Self::F, Self::F);
    /// The voxels `v[i] … v[i + 3]` of each lane of `m` as floats, read as one 64-bit gather per
    /// lane (0 in the other lanes, which read nothing).
    ///
    /// # Safety
    /// `i + 3 < v.len()` in every lane of `m`.
    unsafe fn gather_quad(v: &[u16], i: Self::I, m: Self::M) -> [Self::F; 4];
}

/// The mask of the low `n` lanes (`n ≤ 32`).
#[inline(always)]
pub(super) fn low_lanes(n: usize) -> u32 {
    if n >= 32 { u32::MAX } else { (1u32 << n) - 1 }
}
