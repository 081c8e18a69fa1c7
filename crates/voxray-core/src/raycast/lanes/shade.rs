//! Evaluation of points in the lanes: opacity and, where it is non-zero, the gradient (as
//! `Sampler::gradient_interior`, or at the border as `Sampler::gradient`), Phong shading (as
//! `Shader::shade`) and the material colour, for a batch of a ray's samples or for the points of
//! rays in packets.

// The lanes' kernels are `unsafe fn`s whose every vector operation is an `unsafe` `Lanes`
// method (it needs the instruction set): their bodies are the unsafe context, and each function
// says what its caller guarantees. An `unsafe` block around each of the operations would say
// nothing more.
#![allow(unsafe_op_in_unsafe_fn)]

use super::batch::{Batch, Evaluated, LaneContext, batch_positions, by_ray};
use super::ops::{Lanes, low_lanes};
#[cfg(target_arch = "x86_64")]
use super::pair;
use super::sample::{Trilinear, axis, interior_cells, lerp2, pair, trilinear, trilinear_by_rows, voxel_colour};
use crate::shade::KernelLight;
use crate::transfer::OPACITY_ONE;

/// Evaluates `batch` (at most `2 · L::N` lanes) into `out`: in one vector of `L`, or in a
/// [`pair::Pair`] of them, whose instructions interleave, where it holds more.
///
/// # Safety
/// As [`evaluate_lanes`].
#[cfg(target_arch = "x86_64")]
#[inline(always)]
pub(crate) unsafe fn evaluate_batch<L: Lanes, const SHADE: bool>(
    ctx: &LaneContext,
    batch: &Batch,
    out: &mut Evaluated,
) {
    debug_assert!(batch.n <= 2 * L::N);
    if batch.n > L::N {
        // SAFETY: the caller's contract.
        unsafe { evaluate_lanes::<pair::Pair<L>, SHADE>(ctx, batch, 0, out) };
    } else {
        // SAFETY: as above.
        unsafe { evaluate_lanes::<L, SHADE>(ctx, batch, 0, out) };
    }
}

/// Evaluates lanes `at .. at + L::N` of `batch` into `out` (lanes past `batch.n` hold stale but
/// finite positions and are ignored by the caller).
///
/// # Safety
/// Runs with `L`'s instruction set; `ctx` satisfies [`LaneContext::supports`] and its `opacity` has
/// `dims` voxels.
#[inline(always)]
pub(crate) unsafe fn evaluate_lanes<L: Lanes, const SHADE: bool>(
    ctx: &LaneContext,
    batch: &Batch,
    at: usize,
    out: &mut Evaluated,
) {
    // Towards the eye: each line's −d_scene.
    let ([a, b], s) = (&batch.lines, batch.split);
    let points = Points::<L> {
        whole_rows: false,
        // Lanes holding a sample of the batch.
        active: L::from_bits((batch.active >> at) & low_lanes(L::N)),
        index: batch_positions::<L>(batch, at, false),
        view: [
            L::neg(by_ray::<L>(s, at, a.d_scene.x, b.d_scene.x)),
            L::neg(by_ray::<L>(s, at, a.d_scene.y, b.d_scene.y)),
            L::neg(by_ray::<L>(s, at, a.d_scene.z, b.d_scene.z)),
        ],
        scene: if ctx.point_lights { Some(batch_positions::<L>(batch, at, true)) } else { None },
    };
    // SAFETY: the caller's contract.
    unsafe { evaluate_points::<L, SHADE>(ctx, &points, out, at) }
}

/// Where lanes sample: the lanes holding a point, each one's index-space position, its view
/// vector (towards the eye) and, where the lights include a point light, its scene position.
pub(crate) struct Points<L: Lanes> {
    /// Whether the cell's four rows are read whole at once (their inner voxels the corners).
    pub whole_rows: bool,
    pub active: L::M,
    pub index: [L::F; 3],
    pub view: [L::F; 3],
    pub scene: Option<[L::F; 3]>,
}

/// Evaluates the lanes of `points` into lanes `at .. at + L::N` of `out`: opacity, and where it is
/// non-zero the gradient, Phong shading and material colour, as the scalar sampler and shader do.
///
/// # Safety
/// As [`evaluate_lanes`].
#[inline(always)]
pub(crate) unsafe fn evaluate_points<L: Lanes, const SHADE: bool>(
    ctx: &LaneContext,
    points: &Points<L>,
    out: &mut Evaluated,
    at: usize,
) {
    let v = ctx.opacity;
    let zero = L::splat(0.0);
    let (active, position) = (points.active, points.index);
    // SAFETY (both): the caller's contract.
    let (cell, rows_read) = if points.whole_rows {
        let (cell, outer) = unsafe { trilinear_by_rows::<L>(ctx, position, active) };
        (cell, Some(outer))
    } else {
        (unsafe { trilinear::<L>(ctx, position, active) }, None)
    };
    let Trilinear { i, f, base, rows, dx, corners: [c00, c10, c01, c11], raw } = cell;
    let (sy, sz) = (L::isplat(ctx.stride_y), L::isplat(ctx.stride_z));
    let alpha = L::mul(raw, L::splat(1.0 / OPACITY_ONE));
    let lit = L::gt(alpha, zero);
    L::store(L::select(lit, alpha, zero), &mut out.alpha, at);
    let lit_bits = L::bits(lit);
    if lit_bits == 0 {
        for c in 0..3 {
            L::store(zero, &mut out.diffuse[c], at);
            L::store(zero, &mut out.specular[c], at);
            L::store(zero, &mut out.color[c], at);
        }
        return;
    }
    let inside = interior_cells::<L>(ctx, &i);
    let border = L::and_not(lit, inside);

    // Gradient, as `Sampler::gradient_interior`, on interior cells; other lanes read a safe
    // interior cell and are discarded. Every read below lies within one voxel below and two above
    // an interior cell, so inside the volume. The reads do not wait for the opacity: unlit lanes
    // read too (their gradient is discarded), so the gathers issue alongside the corners'.
    let gmask = L::and(inside, active);
    let safe = L::iadd(L::iadd(L::isplat(1), sy), sz);
    let b = L::iselect(gmask, base, safe);
    let (fx, fy, fz) = (f[0], f[1], f[2]);
    // SAFETY (all `pair` calls): see above.
    // The cell's own four rows V(0|1, dy, dz), dy, dz ∈ {0, 1}, are the opacity's corners: in an
    // interior cell every corner has its neighbour.
    // x layers −1 and 2: each of the four rows V(−1 … 2, dy, dz) read whole, one 64-bit gather a
    // lane where the pairs at x − 1 and x + 1 took two 32-bit ones, for its outer two voxels (the
    // inner two are the corners, read already here; reading whole rows for the corners too would
    // make an unlit batch, which stops before the gradient, read more; the packets do, in
    // `trilinear_by_rows`). In the lanes of `gmask` the cell's `rows` are an interior cell's; the
    // others read nothing.
    let back = L::isplat(-1);
    let mut outer = [(zero, zero); 4];
    if let Some(read) = rows_read {
        outer = read;
    } else {
        for (o, &row) in outer.iter_mut().zip(&rows) {
            // SAFETY: see above.
            let [m, _, _, p] = unsafe { L::gather_quad(v, L::iadd(row, back), gmask) };
            *o = (m, p);
        }
    }
    let [(m00, p00), (m10, p10), (m01, p01), (m11, p11)] = outer;
    // x layers: lerp(lerp(V(k,0,0), V(k,1,0), fy), lerp(V(k,0,1), V(k,1,1), fy), fz).
    let gx = axis::<L>(
        lerp2::<L>(m00, m10, m01, m11, fy, fz),
        lerp2::<L>(c00.0, c10.0, c01.0, c11.0, fy, fz),
        lerp2::<L>(c00.1, c10.1, c01.1, c11.1, fy, fz),
        lerp2::<L>(p00, p10, p01, p11, fy, fz),
        fx,
    );
    // y layers: lerp(lerp(V(0,k,0), V(0,k,1), fz), lerp(V(1,k,0), V(1,k,1), fz), fx).
    let (ym0, ym1, yp0, yp1) = unsafe {
        (
            pair::<L>(v, b, gmask, sy, sz, [0, -1, 0]),
            pair::<L>(v, b, gmask, sy, sz, [0, -1, 1]),
            pair::<L>(v, b, gmask, sy, sz, [0, 2, 0]),
            pair::<L>(v, b, gmask, sy, sz, [0, 2, 1]),
        )
    };
    let gy = axis::<L>(
        lerp2::<L>(ym0.0, ym1.0, ym0.1, ym1.1, fz, fx),
        lerp2::<L>(c00.0, c01.0, c00.1, c01.1, fz, fx),
        lerp2::<L>(c10.0, c11.0, c10.1, c11.1, fz, fx),
        lerp2::<L>(yp0.0, yp1.0, yp0.1, yp1.1, fz, fx),
        fy,
    );
    // z layers: lerp(lerp(V(0,0,k), V(1,0,k), fx), lerp(V(0,1,k), V(1,1,k), fx), fy).
    let (zm0, zm1, zp0, zp1) = unsafe {
        (
            pair::<L>(v, b, gmask, sy, sz, [0, 0, -1]),
            pair::<L>(v, b, gmask, sy, sz, [0, 1, -1]),
            pair::<L>(v, b, gmask, sy, sz, [0, 0, 2]),
            pair::<L>(v, b, gmask, sy, sz, [0, 1, 2]),
        )
    };
    let gz = axis::<L>(
        lerp2::<L>(zm0.0, zm0.1, zm1.0, zm1.1, fx, fy),
        lerp2::<L>(c00.0, c00.1, c10.0, c10.1, fx, fy),
        lerp2::<L>(c01.0, c01.1, c11.0, c11.1, fx, fy),
        lerp2::<L>(zp0.0, zp0.1, zp1.0, zp1.1, fx, fy),
        fz,
    );
    let inv = L::splat(1.0 / OPACITY_ONE);
    let mut g = [L::mul(gx, inv), L::mul(gy, inv), L::mul(gz, inv)];
    if L::bits(border) != 0 {
        // At the border, as `Sampler::gradient`: `(f(p + e) − f(p − e)) / 2` per axis, with the
        // sample's own (unclamped) position and each tap a clamped trilinear sample.
        let (one, half) = (L::splat(1.0), L::splat(0.5));
        for a in 0..3 {
            let (mut ahead, mut behind) = (position, position);
            ahead[a] = L::add(position[a], one);
            behind[a] = L::sub(position[a], one);
            // SAFETY: the caller's contract.
            let (plus, minus) =
                unsafe { (trilinear::<L>(ctx, ahead, border).raw, trilinear::<L>(ctx, behind, border).raw) };
            let d = L::sub(L::mul(plus, inv), L::mul(minus, inv));
            g[a] = L::select(border, L::mul(d, half), g[a]);
        }
    }
    if !SHADE {
        // The resampling bound: the index-space gradient, unshaded.
        for (c, g) in g.iter().enumerate() {
            L::store(*g, &mut out.diffuse[c], at);
        }
        return;
    }
    // Scene space, as `Mat3 * Vec3`: x_axis·gx + y_axis·gy + z_axis·gz.
    let m = &ctx.to_scene;
    let mut gs = [zero; 3];
    for (c, out) in gs.iter_mut().enumerate() {
        let t = L::add(L::mul(L::splat(m[0][c]), g[0]), L::mul(L::splat(m[1][c]), g[1]));
        *out = L::add(t, L::mul(L::splat(m[2][c]), g[2]));
    }

    // Phong, as `Shader::shade`.
    let len2 = dot::<L>(gs, gs);
    let shaded = L::gt(len2, L::splat(1e-20));
    let r = L::div(L::splat(1.0), L::sqrt(len2));
    let n = [L::mul(L::neg(gs[0]), r), L::mul(L::neg(gs[1]), r), L::mul(L::neg(gs[2]), r)];
    let ambient = L::splat(ctx.ka);
    let mut diffuse = [ambient; 3];
    let mut specular = [zero; 3];
    let view = points.view;
    for light in ctx.lights {
        let (to_light, intensity) = match *light {
            KernelLight::Directional { towards, color } => (
                [L::splat(towards.x), L::splat(towards.y), L::splat(towards.z)],
                [L::splat(color.x), L::splat(color.y), L::splat(color.z)],
            ),
            KernelLight::Point { position, color, ref_dist2 } => {
                let pos = points.scene.unwrap_or([zero; 3]);
                let d = [
                    L::sub(L::splat(position.x), pos[0]),
                    L::sub(L::splat(position.y), pos[1]),
                    L::sub(L::splat(position.z), pos[2]),
                ];
                let dist2 = L::max(dot::<L>(d, d), L::splat(1e-12));
                let k = L::div(L::splat(1.0), L::sqrt(dist2));
                let fall = L::div(L::splat(ref_dist2), dist2);
                (
                    [L::mul(d[0], k), L::mul(d[1], k), L::mul(d[2], k)],
                    [L::mul(L::splat(color.x), fall), L::mul(L::splat(color.y), fall), L::mul(L::splat(color.z), fall)],
                )
            }
        };
        let ndl = dot::<L>(n, to_light);
        let facing = L::gt(ndl, zero);
        if L::bits(facing) == 0 {
            continue;
        }
        let kd = L::mul(L::splat(ctx.kd), ndl);
        let two = L::mul(L::splat(2.0), ndl);
        let refl = [
            L::sub(L::mul(n[0], two), to_light[0]),
            L::sub(L::mul(n[1], two), to_light[1]),
            L::sub(L::mul(n[2], two), to_light[2]),
        ];
        let vdr = dot::<L>(view, refl);
        let shine = L::and(facing, L::gt(vdr, L::splat(ctx.specular_floor)));
        // `Shader::specular_power`: repeated squaring, of 1 in the lanes without a specular term
        // (so that no lane's powers fall into the subnormals, which slow the whole vector).
        let (mut e, mut base, mut pw) = (ctx.power, L::select(shine, vdr, L::splat(1.0)), L::splat(1.0));
        while e > 0 {
            if e & 1 == 1 {
                pw = L::mul(pw, base);
            }
            e >>= 1;
            if e > 0 {
                base = L::mul(base, base);
            }
        }
        let ks = L::mul(L::splat(ctx.ks), pw);
        for c in 0..3 {
            diffuse[c] = L::select(facing, L::add(diffuse[c], L::mul(intensity[c], kd)), diffuse[c]);
            specular[c] = L::select(shine, L::add(specular[c], L::mul(intensity[c], ks)), specular[c]);
        }
    }
    let ok = L::and(shaded, lit);
    let voxel = match ctx.rgb {
        // SAFETY: the rows are clamped cells of the volume, whose colours `rgb` holds.
        Some(rgb) => Some(unsafe { voxel_colour::<L>(rgb, &rows, dx, &f, lit) }),
        None => None,
    };
    for c in 0..3 {
        let d = L::select(shaded, diffuse[c], ambient);
        L::store(L::select(lit, d, zero), &mut out.diffuse[c], at);
        L::store(L::select(ok, specular[c], zero), &mut out.specular[c], at);
        let col = match (ctx.tint, &voxel) {
            (Some((semi, span)), _) => L::add(L::splat(semi[c]), L::mul(L::splat(span[c]), alpha)),
            (None, Some(voxel)) => voxel[c],
            (None, None) => zero,
        };
        L::store(L::select(lit, col, zero), &mut out.color[c], at);
    }
}

#[inline(always)]
unsafe fn dot<L: Lanes>(a: [L::F; 3], b: [L::F; 3]) -> L::F {
    L::add(L::add(L::mul(a[0], b[0]), L::mul(a[1], b[1])), L::mul(a[2], b[2]))
}
