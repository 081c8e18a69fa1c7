//! Taylor-expansion EDC (§4.4.3, eqs. 4.9–4.18), with a bound that cannot under-estimate and an
//! exact O(N) flood fill.
//!
//! **Bound.** Along a segment `a + s·u`, `‖u‖∞ = 1`, `s ∈ [0, l]`, a function whose second
//! derivative along the segment stays within `M` deviates from the chord through the ends by at most
//! `M·s(l − s)/2`, so the error integral is at most `M·l³/12`, and `l = ∛(12·err_max / M)` keeps it
//! under the bound. `M` is the largest absolute second difference along any of the 13 axis and
//! diagonal directions `u ∈ {−1, 0, 1}³` (SPEC §5's "largest absolute second derivative along any
//! direction", sampled where the voxels are). Eq. 4.17's `|f_xx + f_yy + f_zz + f_xy + f_xz + f_yz|`
//! is the second derivative along no direction in particular and vanishes on curved saddles
//! (`f = x² − y²` gives 0), which is why it can under-bound; the diagonal difference along
//! `(1, 1, 1)`, by contrast, is exactly `f_xx + f_yy + f_zz + 2(f_xy + f_xz + f_yz)` there. A bound
//! over all of `Σ|Hᵢⱼ|` would be safer still but, on CT noise, leaves almost no coherence (the
//! average distance on E-semi drops to 1.04); the tests check this choice against the brute force
//! and along random rays.
//!
//! **Flood fill.** Fig. 4.25 lowers every voxel in the cube of radius `l(u)` around each `u` to
//! `l(u)`: O(N·l³). Here the distance of `v` is `min_u max(‖u − v‖∞, l(u))` — the largest `r` such
//! that every voxel within `r − 1` of `v` allows `r`, so a segment of length `r` only passes voxels
//! whose bound allows it (the dissertation's fill can let a voxel at distance `l(u) + 1` through).
//! Before it, each radius is replaced by the smallest in its 3×3×3 neighbourhood, so the voxels
//! within `r` (not only `r − 1`) of `v` must allow `r`: the cells a segment crosses have their
//! corners there. It is computed exactly by the separable transform of [`crate::accel::minmax`] in O(N), the job
//! the dissertation's unbuilt min-pyramid (Fig. 4.26) was meant for.

use rayon::prelude::*;

use crate::accel::MAX_DISTANCE;
use crate::accel::minmax::{neighbour_min, transform_3d};
use crate::transfer::OpacityVolume;

/// The 13 directions `u` with `u` and `−u` counted once.
const DIRECTIONS: [[i64; 3]; 13] = [
    [1, 0, 0],
    [0, 1, 0],
    [0, 0, 1],
    [1, 1, 0],
    [1, -1, 0],
    [1, 0, 1],
    [1, 0, -1],
    [0, 1, 1],
    [0, 1, -1],
    [1, 1, 1],
    [1, 1, -1],
    [1, -1, 1],
    [1, -1, -1],
];

/// The bound `M` of the module doc at every voxel: `max_u |f(x + u) − 2f(x) + f(x − u)|`, neighbours
/// clamped at the border.
pub fn second_derivative_bound(opacity: &OpacityVolume) -> Vec<f32> {
    let scale = 1.0 / crate::transfer::OPACITY_ONE;
    map_bound(opacity, |m| m as f32 * scale)
}

/// `f(M)` at every voxel, with `M` in quantised opacity units (see [`second_derivative_bound`]),
/// without storing `M` itself.
fn map_bound<T: Copy + Default + Send + Sync>(opacity: &OpacityVolume, f: impl Fn(i32) -> T + Sync) -> Vec<T> {
    let [nx, ny, nz] = opacity.dims();
    let op = opacity.opacity();
    let plane = nx * ny;
    let mut out = vec![T::default(); op.len()];
    out.par_chunks_mut(plane).enumerate().for_each_init(
        || vec![0i32; nx],
        |m, (z, slab)| {
            let clamp = |v: i64, n: usize| v.clamp(0, n as i64 - 1) as usize;
            for y in 0..ny {
                m.fill(0);
                let row = y * nx + z * plane;
                let interior = z > 0 && z + 1 < nz && y > 0 && y + 1 < ny && nx > 2;
                if interior {
                    // Away from the border, a row at a time per direction: contiguous, vectorisable.
                    for u in &DIRECTIONS {
                        let o = u[0] as isize + u[1] as isize * nx as isize + u[2] as isize * plane as isize;
                        let (lo, hi) = ((row as isize + 1 - o) as usize, (row as isize + 1 + o) as usize);
                        let (minus, plus, mid) =
                            (&op[lo..lo + nx - 2], &op[hi..hi + nx - 2], &op[row + 1..row + nx - 1]);
                        for (((acc, &a), &b), &c) in m[1..nx - 1].iter_mut().zip(minus).zip(plus).zip(mid) {
                            *acc = (*acc).max((a as i32 + b as i32 - 2 * c as i32).abs());
                        }
                    }
                }
                // The border voxels (all of them off the interior rows) with clamped neighbours.
                for x in 0..nx {
                    if interior && x > 0 && x + 1 < nx {
                        continue;
                    }
                    let at = |d: [i64; 3]| {
                        let (a, b, c) =
                            (clamp(x as i64 + d[0], nx), clamp(y as i64 + d[1], ny), clamp(z as i64 + d[2], nz));
                        op[a + b * nx + c * plane] as i32
                    };
                    let c2 = 2 * op[row + x] as i32;
                    m[x] =
                        DIRECTIONS.iter().map(|u| (at(*u) + at([-u[0], -u[1], -u[2]]) - c2).abs()).max().unwrap_or(0);
                }
                for (o, &v) in slab[y * nx..(y + 1) * nx].iter_mut().zip(m.iter()) {
                    *o = f(v);
                }
            }
        },
    );
    out
}

/// Eq. 4.18 with the sound bound: the largest whole `l ≥ 0` with `M·l³/12 ≤ err_max` (127 where
/// `M = 0`); 0 means no coherence at all.
#[inline]
pub fn radius(m: f32, err_max: f64) -> u8 {
    if m <= 0.0 {
        return MAX_DISTANCE;
    }
    let l = (12.0 * err_max / m as f64).cbrt().floor();
    l.clamp(0.0, MAX_DISTANCE as f64) as u8
}

/// Rays read the trilinear interpolant, whose curvature along an oblique line inside one cell comes
/// from the cell's mixed differences (`f_xy`, …), which the centred second differences along the 13
/// directions only approximate: at a sharp edge they can see less than the line does. The bound is
/// widened by this factor; the random-ray test (sharp-edged ball, 4 random directions per voxel)
/// shows 1 is not enough there and this is.
const TRILINEAR_FACTOR: f32 = 1.5;

/// The largest second difference `M` of quantised opacities: `|a + b − 2c|` with `a, b, c ≤ 65535`.
const MAX_BOUND: i32 = 2 * u16::MAX as i32;

/// Coherence distances of every voxel, already capped by the distance to the nearest empty voxel.
pub fn encode(opacity: &OpacityVolume, err_max: f64) -> Vec<u8> {
    // Pass 1 (eq. 4.18): a radius per voxel from its local second differences.
    let scale = TRILINEAR_FACTOR / crate::transfer::OPACITY_ONE;
    // `M` is a whole number of quantised opacity units, at most |a + b − 2c| ≤ 2·65535: a table of
    // the radius of every possible `M` (131 071 cube roots) instead of one per voxel.
    let table: Vec<u8> = (0..=MAX_BOUND).map(|m| radius(m as f32 * scale, err_max)).collect();
    let mut field: Vec<u8> = map_bound(opacity, |m| table[m as usize]);
    // A segment of length r from v crosses cells whose corners lie within r of v: take each voxel's
    // radius as the smallest in its 3×3×3 neighbourhood, so the fill below covers them all.
    neighbour_min(&mut field, opacity.dims(), true);
    // The wavefront initialisation (distance to the nearest empty voxel) rides along: the transform
    // of a pointwise minimum is the minimum of the transforms, and the distance to the empty set is
    // the transform of 0 on it. So empty voxels get radius 0 and one transform does both.
    field.par_iter_mut().zip(opacity.opacity().par_iter()).for_each(|(l, &q)| {
        if q == 0 {
            *l = 0;
        }
    });
    // Pass 2: the flood fill, as an exact min–max transform.
    transform_3d(&mut field, opacity.dims());
    field
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn saddle_is_not_mistaken_for_flat() {
        // f = x² − y² has f_xx + f_yy + … = 0 (eq. 4.17 would give the maximum distance) but curves
        // by 2 per voxel² along x.
        let dims = [7, 7, 3];
        let op: Vec<u16> = (0..147)
            .map(|i| {
                let (x, y) = ((i % 7) as f32 - 3.0, ((i / 7) % 7) as f32 - 3.0);
                (20000.0 + 1000.0 * (x * x - y * y)) as u16
            })
            .collect();
        let v = OpacityVolume::from_parts(
            dims,
            op,
            crate::transfer::VoxelColor::ByOpacity { semi: [1.0; 3], opaque: [1.0; 3] },
        );
        let m = second_derivative_bound(&v);
        let centre = 3 + 3 * 7 + 49;
        assert!((m[centre] - 2000.0 / crate::transfer::OPACITY_ONE).abs() < 1e-5, "{}", m[centre]);
        assert!(radius(m[centre], 0.015) < MAX_DISTANCE);
    }

    #[test]
    fn radius_follows_the_cube_root() {
        assert_eq!(radius(0.0, 0.015), MAX_DISTANCE);
        // 12 · 0.015 / M = 9  ⇒  l = ⌊∛9⌋ = 2.
        assert_eq!(radius((12.0 * 0.015 / 9.0) as f32, 0.015), 2);
        assert_eq!(radius(0.1, 0.015), 1);
        assert_eq!(radius(100.0, 0.015), 0);
    }
}
