//! Brute-force EDC (§4.4.2, Fig. 4.22) and its 26-direction variant.
//!
//! For a non-empty voxel and a candidate distance `d`, every direction from the voxel to a voxel on
//! the surface of the cube of half-edge `d` (`24d² + 2` of them, Fig. 4.20b) is followed by a
//! 6-connected Bresenham path (never DDA, which skips voxels, Figs. 3.5–3.6) and the linearisation
//! error of eq. 4.1 — the sum of |opacity − chord| over the path's inner voxels — is compared with
//! the bound; `d` is lowered until every direction passes or `d ≤ 1`. The start is the
//! dissertation's: the distance to the nearest empty voxel, or 1 + the smallest coherence distance
//! among the 26 neighbours if that is smaller (Fig. 4.21).
//!
//! Slices are encoded in parallel. So that the result does not depend on the thread count, the
//! neighbour rule reads final distances of neighbours in the same z-slice (already encoded, in
//! raster order) and the start distances of neighbours in the adjacent slices.
//!
//! [`Directions::Axes26`] tests only the 26 axis and diagonal directions: far faster, but a thin
//! structure off those directions can be missed (Fig. 4.23), so its distances can be too long.

use rayon::prelude::*;

use super::unit;
use crate::accel::MAX_DISTANCE;
use crate::transfer::OpacityVolume;

/// Which directions the search tests.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Directions {
    /// Every voxel on the cube's surface.
    All,
    /// The 26 axis and diagonal directions only.
    Axes26,
}

/// Read access to the opacity with coordinates clamped to the volume.
pub(crate) struct Field<'a> {
    op: &'a [u16],
    dims: [i64; 3],
}

impl<'a> Field<'a> {
    pub fn new(v: &'a OpacityVolume) -> Self {
        let d = v.dims();
        Field { op: v.opacity(), dims: [d[0] as i64, d[1] as i64, d[2] as i64] }
    }
    #[inline]
    pub fn at(&self, p: [i64; 3]) -> f32 {
        let c = |i: usize| p[i].clamp(0, self.dims[i] - 1);
        unit(self.op[(c(0) + self.dims[0] * (c(1) + self.dims[1] * c(2))) as usize])
    }
}

/// Eq. 4.1 along the 6-connected Bresenham path from `a` to `a + d`, stopping once the error
/// reaches `limit`. Returns whether the error stayed below `limit`.
pub(crate) fn path_passes(field: &Field, a: [i64; 3], d: [i64; 3], limit: f32) -> bool {
    let n = [d[0].abs(), d[1].abs(), d[2].abs()];
    let steps = n[0] + n[1] + n[2];
    if steps < 2 {
        return true;
    }
    let sign = [d[0].signum(), d[1].signum(), d[2].signum()];
    let f0 = field.at(a);
    let f1 = field.at([a[0] + d[0], a[1] + d[1], a[2] + d[2]]);
    let mut p = a;
    let mut done = [0i64; 3];
    let mut err = 0.0f32;
    for i in 1..steps {
        // 6-connected step: advance the axis whose next voxel boundary the line crosses first,
        // i.e. the smallest (2·doneₐ + 1) / nₐ, compared in integers; ties go to the lower axis.
        let mut best = usize::MAX;
        for ax in 0..3 {
            if done[ax] < n[ax] && (best == usize::MAX || (2 * done[ax] + 1) * n[best] < (2 * done[best] + 1) * n[ax]) {
                best = ax;
            }
        }
        done[best] += 1;
        p[best] += sign[best];
        let chord = f0 + (f1 - f0) * (i as f32 / steps as f32);
        err += (field.at(p) - chord).abs();
        if err >= limit {
            return false;
        }
    }
    true
}

/// Whether every tested direction from voxel `a` at distance `d` passes eq. 4.1 under `bound`.
pub fn passes(opacity: &OpacityVolume, a: [usize; 3], d: i64, bound: f64, dirs: Directions) -> bool {
    distance_passes(&Field::new(opacity), [a[0] as i64, a[1] as i64, a[2] as i64], d, bound as f32, dirs)
}

/// Whether every tested direction at distance `d` passes.
fn distance_passes(field: &Field, a: [i64; 3], d: i64, limit: f32, dirs: Directions) -> bool {
    match dirs {
        Directions::Axes26 => {
            for dz in -1..=1 {
                for dy in -1..=1 {
                    for dx in -1..=1 {
                        if (dx, dy, dz) != (0, 0, 0) && !path_passes(field, a, [dx * d, dy * d, dz * d], limit) {
                            return false;
                        }
                    }
                }
            }
            true
        }
        Directions::All => {
            // The surface of the cube: the two z faces whole, then the ring of the side faces.
            for dz in [-d, d] {
                for dy in -d..=d {
                    for dx in -d..=d {
                        if !path_passes(field, a, [dx, dy, dz], limit) {
                            return false;
                        }
                    }
                }
            }
            for dz in -d + 1..d {
                for dy in -d..=d {
                    for dx in -d..=d {
                        if (dx.abs() == d || dy.abs() == d) && !path_passes(field, a, [dx, dy, dz], limit) {
                            return false;
                        }
                    }
                }
            }
            true
        }
    }
}

/// The largest useful coherence distance in a volume of `dims`: its longest edge in voxels (at
/// least 1, at most [`MAX_DISTANCE`]).
pub(crate) fn coherence_cap(dims: [usize; 3]) -> u8 {
    (dims.iter().copied().max().unwrap_or(1).saturating_sub(1)).clamp(1, MAX_DISTANCE as usize) as u8
}

/// Coherence distances of every non-empty voxel; `inside` is each voxel's distance to the nearest
/// empty voxel (the start of the search).
pub fn encode(opacity: &OpacityVolume, inside: &[u8], err_max: f64, dirs: Directions) -> Vec<u8> {
    let [nx, ny, nz] = opacity.dims();
    let plane = nx * ny;
    let field = Field::new(opacity);
    let op = opacity.opacity();
    let limit = err_max as f32;
    let mut out = vec![1u8; op.len()];
    // No segment inside the volume is longer (chessboard) than its largest edge: where nothing empty
    // is near (`inside` is then unbounded) the search starts there, not at MAX_DISTANCE.
    let longest = coherence_cap(opacity.dims()) as i64;
    out.par_chunks_mut(plane).enumerate().for_each(|(z, slab)| {
        for y in 0..ny {
            for x in 0..nx {
                let i = x + y * nx + z * plane;
                if op[i] == 0 {
                    continue;
                }
                // Fig. 4.21: start at min(distance to empty, 1 + smallest neighbour distance).
                let mut neighbour = u8::MAX;
                for dz in -1i64..=1 {
                    for dy in -1i64..=1 {
                        for dx in -1i64..=1 {
                            let (qx, qy, qz) = (x as i64 + dx, y as i64 + dy, z as i64 + dz);
                            if (dx, dy, dz) == (0, 0, 0)
                                || !(0..nx as i64).contains(&qx)
                                || !(0..ny as i64).contains(&qy)
                                || !(0..nz as i64).contains(&qz)
                            {
                                continue;
                            }
                            let j = qx as usize + qy as usize * nx + qz as usize * plane;
                            let already = dz == 0 && (dy < 0 || (dy == 0 && dx < 0));
                            let d = if already { slab[j - z * plane] } else { inside[j] };
                            neighbour = neighbour.min(d);
                        }
                    }
                }
                let mut d = (inside[i].min(neighbour.saturating_add(1)).min(MAX_DISTANCE) as i64).min(longest);
                let a = [x as i64, y as i64, z as i64];
                while d > 1 && !distance_passes(&field, a, d, limit, dirs) {
                    d -= 1;
                }
                slab[x + y * nx] = d as u8; // 1 ≤ d ≤ inside[i] ≤ 127
            }
        }
    });
    out
}
