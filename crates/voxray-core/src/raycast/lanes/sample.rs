//! Sampling in the lanes: a sample's cell as `Sampler::cell` takes it, the gathers of its corners
//! and of the gradient's taps, trilinear interpolation, and per-voxel colour, in the scalar
//! sampler's operations and order.

// The lanes' kernels are `unsafe fn`s whose every vector operation is an `unsafe` `Lanes`
// method (it needs the instruction set): their bodies are the unsafe context, and each function
// says what its caller guarantees. An `unsafe` block around each of the operations would say
// nothing more.
#![allow(unsafe_op_in_unsafe_fn)]

use super::batch::LaneContext;
use super::ops::Lanes;

/// A cell as `Sampler::cell` takes it and the trilinear interpolant in it (before scaling).
pub(super) struct Trilinear<L: Lanes> {
    pub(super) i: [L::I; 3],
    pub(super) f: [L::F; 3],
    pub(super) base: L::I,
    /// The first voxels of the cell's rows `(dy, dz)` = (0, 0), (1, 0), (0, 1), (1, 1), and the
    /// step to each one's second voxel (0 on the far x face): `Sampler::cell`'s steps.
    pub(super) rows: [L::I; 4],
    pub(super) dx: L::I,
    /// The x pairs of those rows.
    pub(super) corners: [(L::F, L::F); 4],
    pub(super) raw: L::F,
}

/// `Sampler::trilinear(Sampler::cell(q))` in the lanes of `active` (the others read nothing).
///
/// # Safety
/// Runs with `L`'s instruction set; `ctx` satisfies [`LaneContext::supports`] and its `opacity` has
/// `dims` voxels.
#[inline(always)]
pub(super) unsafe fn trilinear<L: Lanes>(ctx: &LaneContext, q: [L::F; 3], active: L::M) -> Trilinear<L> {
    let cell = locate_cell::<L>(ctx, q);
    let v = ctx.opacity;
    let (rows, next_x) = (cell.rows, cell.has_next[0]);
    // SAFETY: the rows are clamped cell corners; see `locate_cell`.
    let corners = unsafe {
        [
            L::gather_corner(v, rows[0], next_x, active),
            L::gather_corner(v, rows[1], next_x, active),
            L::gather_corner(v, rows[2], next_x, active),
            L::gather_corner(v, rows[3], next_x, active),
        ]
    };
    interpolate::<L>(cell, corners)
}

/// [`trilinear`] reading each of the cell's four rows whole, `V(−1 … 2, dy, dz)` (one 64-bit
/// gather a lane), in the lanes of interior cells: the rows' inner voxels are the corners and
/// their outer ones the gradient's x layers −1 and 2, returned beside the cell. Lanes in border
/// cells read their corners as `trilinear` does (their outer voxels are 0 and unused). Eight
/// gathers a vector where the corners and the x layers took four of 32 bits and eight of 64; for
/// the packets, whose samples lie in material, where an unlit vector (which stops before the
/// gradient and reads only its corners otherwise) is rare.
///
/// # Safety
/// As [`trilinear`].
#[inline(always)]
pub(super) unsafe fn trilinear_by_rows<L: Lanes>(
    ctx: &LaneContext,
    q: [L::F; 3],
    active: L::M,
) -> (Trilinear<L>, OuterVoxels<L>) {
    let cell = locate_cell::<L>(ctx, q);
    let v = ctx.opacity;
    let inner = L::and(active, interior_cells::<L>(ctx, &cell.i));
    let back = L::isplat(-1);
    // SAFETY: an interior cell's rows lie a voxel inside the x faces, so V(−1 … 2) is in the volume.
    let quads = cell.rows.map(|row| unsafe { L::gather_quad(v, L::iadd(row, back), inner) });
    let mut corners = quads.map(|[_, a, b, _]| (a, b));
    let edge = L::and_not(active, inner);
    if L::bits(edge) != 0 {
        for (c, &row) in corners.iter_mut().zip(&cell.rows) {
            // SAFETY: as in `trilinear`.
            let (a, b) = unsafe { L::gather_corner(v, row, cell.has_next[0], edge) };
            *c = (L::select(edge, a, c.0), L::select(edge, b, c.1));
        }
    }
    (interpolate::<L>(cell, corners), quads.map(|[m, _, _, p]| (m, p)))
}

/// The voxels `V(−1, dy, dz)` and `V(2, dy, dz)` of a cell's four rows, in `rows` order.
pub(super) type OuterVoxels<L> = [(<L as Lanes>::F, <L as Lanes>::F); 4];

/// The lanes whose cells `i` are interior (`0 < i < dims − 2` along every axis), where the
/// gradient's taps one voxel below and two above lie inside the volume.
#[inline(always)]
pub(super) unsafe fn interior_cells<L: Lanes>(ctx: &LaneContext, i: &[L::I; 3]) -> L::M {
    let mut inside = L::from_bits(u32::MAX);
    for (&i, &n) in i.iter().zip(&ctx.dims) {
        inside = L::and(inside, L::and(L::ilt(L::isplat(0), i), L::ilt(L::iadd(i, L::isplat(2)), L::isplat(n))));
    }
    inside
}

/// Where a sample's cell lies ([`trilinear`] before its reads).
struct Cell<L: Lanes> {
    i: [L::I; 3],
    f: [L::F; 3],
    has_next: [L::M; 3],
    base: L::I,
    rows: [L::I; 4],
}

/// The cell of positions `q`, as `Sampler::cell` takes it: clamped, its first voxel, and its rows.
/// A lane without an x neighbour sits on the far x face, so its row index is at least 1 (dims ≥ 4)
/// and the pair ending there exists.
#[inline(always)]
unsafe fn locate_cell<L: Lanes>(ctx: &LaneContext, q: [L::F; 3]) -> Cell<L> {
    let zero = L::splat(0.0);
    let mut p = [zero; 3];
    let mut f = [zero; 3];
    let mut i = [L::isplat(0); 3];
    let mut has_next = [L::gt(zero, zero); 3];
    for a in 0..3 {
        // `Vec3::clamp`: max with 0, then min with the far face.
        p[a] = L::min(L::max(q[a], zero), L::splat(ctx.max[a]));
        i[a] = L::to_int(p[a]);
        f[a] = L::sub(p[a], L::to_float(i[a]));
        has_next[a] = L::ilt(L::iadd(i[a], L::isplat(1)), L::isplat(ctx.dims[a]));
    }
    let (sy, sz) = (L::isplat(ctx.stride_y), L::isplat(ctx.stride_z));
    let base = L::iadd(L::iadd(i[0], L::imul(i[1], sy)), L::imul(i[2], sz));
    let zi = L::isplat(0);
    let dy = L::iselect(has_next[1], sy, zi);
    let dz = L::iselect(has_next[2], sz, zi);
    let rows = [base, L::iadd(base, dy), L::iadd(base, dz), L::iadd(L::iadd(base, dz), dy)];
    Cell { i, f, has_next, base, rows }
}

/// [`trilinear`] from the cell's corners.
#[inline(always)]
unsafe fn interpolate<L: Lanes>(cell: Cell<L>, corners: [(L::F, L::F); 4]) -> Trilinear<L> {
    let Cell { i, f, has_next, base, rows } = cell;
    let zi = L::isplat(0);
    let [c00, c10, c01, c11] = corners;
    let x00 = lerp::<L>(c00.0, c00.1, f[0]);
    let x10 = lerp::<L>(c10.0, c10.1, f[0]);
    let x01 = lerp::<L>(c01.0, c01.1, f[0]);
    let x11 = lerp::<L>(c11.0, c11.1, f[0]);
    let y0 = lerp::<L>(x00, x10, f[1]);
    let y1 = lerp::<L>(x01, x11, f[1]);
    let dx = L::iselect(has_next[0], L::isplat(1), zi);
    Trilinear { i, f, base, rows, dx, corners, raw: lerp::<L>(y0, y1, f[2]) }
}

#[inline(always)]
unsafe fn lerp<L: Lanes>(a: L::F, b: L::F, t: L::F) -> L::F {
    L::add(a, L::mul(t, L::sub(b, a)))
}

/// The voxels `V(ox, oy, oz)` and `V(ox + 1, oy, oz)` around base voxels `b`.
///
/// # Safety
/// Both lie inside `v` in every lane.
#[inline(always)]
pub(super) unsafe fn pair<L: Lanes>(
    v: &[u16],
    b: L::I,
    m: L::M,
    sy: L::I,
    sz: L::I,
    [ox, oy, oz]: [i32; 3],
) -> (L::F, L::F) {
    let r = L::iadd(L::iadd(b, L::isplat(ox)), L::iadd(L::imul(L::isplat(oy), sy), L::imul(L::isplat(oz), sz)));
    // SAFETY: the caller's contract.
    unsafe { L::gather_pair(v, r, m) }
}

#[inline(always)]
pub(super) unsafe fn lerp2<L: Lanes>(a: L::F, b: L::F, c: L::F, d: L::F, s: L::F, t: L::F) -> L::F {
    lerp::<L>(lerp::<L>(a, b, s), lerp::<L>(c, d, s), t)
}

/// One axis of `Sampler::gradient_interior` from its four layers.
#[inline(always)]
pub(super) unsafe fn axis<L: Lanes>(m1: L::F, c0: L::F, c1: L::F, c2: L::F, t: L::F) -> L::F {
    let one_t = L::sub(L::splat(1.0), t);
    L::mul(L::add(L::mul(one_t, L::sub(c1, m1)), L::mul(t, L::sub(c2, c0))), L::splat(0.5))
}

/// `Sampler::color` with per-voxel colours, in the lanes of `m`: each channel trilinear from the
/// cell's eight corners (the [`Trilinear`] cell's `rows` and their step `dx`), in the scalar
/// sampler's order, then scaled by 1/255.
///
/// # Safety
/// Runs with `L`'s instruction set; `rows` and `dx` are a [`Trilinear`] cell's, whose voxels'
/// colours `rgb` holds at 4 bytes a voxel with byte offsets below 2³¹.
#[inline(always)]
pub(super) unsafe fn voxel_colour<L: Lanes>(
    rgb: &[u8],
    rows: &[L::I; 4],
    dx: L::I,
    f: &[L::F; 3],
    m: L::M,
) -> [L::F; 3] {
    let mut words = [L::isplat(0); 8];
    for (r, &row) in rows.iter().enumerate() {
        // SAFETY: the caller's contract; every corner is a voxel of the volume.
        unsafe {
            words[2 * r] = L::gather_bytes(rgb, L::shl(row, 2), m);
            words[2 * r + 1] = L::gather_bytes(rgb, L::shl(L::iadd(row, dx), 2), m);
        }
    }
    let mut out = [L::splat(0.0); 3];
    for (c, out) in out.iter_mut().enumerate() {
        let mut v = [L::splat(0.0); 8];
        for (v, &w) in v.iter_mut().zip(&words) {
            *v = L::to_float(L::iand(L::sar(w, 8 * c as u32), L::isplat(0xff)));
        }
        let x00 = lerp::<L>(v[0], v[1], f[0]);
        let x10 = lerp::<L>(v[2], v[3], f[0]);
        let x01 = lerp::<L>(v[4], v[5], f[0]);
        let x11 = lerp::<L>(v[6], v[7], f[0]);
        let y = lerp::<L>(lerp::<L>(x00, x10, f[1]), lerp::<L>(x01, x11, f[1]), f[2]);
        *out = L::mul(y, L::splat(1.0 / 255.0));
    }
    out
}
