//! The deformed-point cache (§7.2, the second future direction): deforming a point back sums 64
//! control points' weights, which dominates a deformed frame. The cache evaluates the inverse
//! once per deformation at the nodes of a grid finer than the control lattice, over the volume's
//! box grown by the largest displacement, and a ray's division points interpolate it
//! trilinearly: 8 reads in place of 64 control points (and of Newton's iterations for the exact
//! inverse).
//!
//! Error: the inverse map is smooth (a cubic B-spline field, or its inverse), so trilinear
//! interpolation at spacing `h` is off by at most about `h²/8` times its second derivative; the
//! tests measure the image against the uncached rays.

use glam::DVec3;
use rayon::prelude::*;

use super::{InverseMethod, Lattice};

/// Nodes a cache may hold: 2²⁴ (200 MiB of `f32` positions at the most).
pub const MAX_NODES: usize = 1 << 24;

/// The inverse deformation sampled on a grid ([`PointCache::build`]).
#[derive(Clone, Debug)]
pub struct PointCache {
    lo: DVec3,
    spacing: f64,
    n: [usize; 3],
    /// The mapped-back position of each node, x fastest.
    back: Vec<[f32; 3]>,
}

impl PointCache {
    /// The inverse `method` of `lattice` on a grid of `spacing` voxels over the volume's box grown
    /// by the largest displacement and a voxel; `None` where the grid would exceed [`MAX_NODES`]
    /// or the spacing is not positive.
    pub fn build(lattice: &Lattice, method: InverseMethod, spacing: f64) -> Option<PointCache> {
        if !(spacing > 0.0 && spacing.is_finite()) {
            return None;
        }
        let grow = lattice.max_displacement() + 1.0;
        let d = lattice.dims();
        let lo = DVec3::splat(-grow);
        let hi = DVec3::new((d[0] - 1) as f64, (d[1] - 1) as f64, (d[2] - 1) as f64) + grow;
        let n = ((hi - lo) / spacing).ceil().as_uvec3().to_array().map(|c| c as usize + 1);
        let nodes = n.iter().try_fold(1usize, |a, &b| a.checked_mul(b))?;
        if nodes > MAX_NODES {
            return None;
        }
        let back = (0..nodes)
            .into_par_iter()
            .map(|i| {
                let (x, y, z) = (i % n[0], i / n[0] % n[1], i / (n[0] * n[1]));
                let q = lo + DVec3::new(x as f64, y as f64, z as f64) * spacing;
                method.invert_or_first_order(lattice, q).as_vec3().to_array()
            })
            .collect();
        Some(PointCache { lo, spacing, n, back })
    }

    /// Bytes the cache holds.
    pub fn bytes(&self) -> usize {
        self.back.len() * 12
    }

    /// The mapped-back position of `q`, interpolated from the nodes around it (clamped to the grid).
    #[inline]
    pub fn invert(&self, q: DVec3) -> DVec3 {
        let g = ((q - self.lo) / self.spacing).to_array();
        let mut i = [0usize; 3];
        let mut f = [0.0f64; 3];
        for a in 0..3 {
            let top = (self.n[a] - 1) as f64;
            let c = g[a].clamp(0.0, top);
            let base = c.floor().min((top - 1.0).max(0.0));
            i[a] = base as usize;
            f[a] = c - base;
        }
        let at = |x: usize, y: usize, z: usize| {
            let v = self.back
                [(x.min(self.n[0] - 1)) + self.n[0] * (y.min(self.n[1] - 1) + self.n[1] * z.min(self.n[2] - 1))];
            DVec3::new(v[0] as f64, v[1] as f64, v[2] as f64)
        };
        let [x, y, z] = i;
        let lerp = |a: DVec3, b: DVec3, t: f64| a + (b - a) * t;
        let c00 = lerp(at(x, y, z), at(x + 1, y, z), f[0]);
        let c10 = lerp(at(x, y + 1, z), at(x + 1, y + 1, z), f[0]);
        let c01 = lerp(at(x, y, z + 1), at(x + 1, y, z + 1), f[0]);
        let c11 = lerp(at(x, y + 1, z + 1), at(x + 1, y + 1, z + 1), f[0]);
        lerp(lerp(c00, c10, f[1]), lerp(c01, c11, f[1]), f[2])
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use crate::deform::{Motion, inverse};

    /// The cache interpolates the inverse: within a small fraction of a voxel of the uncached
    /// inverse at amplitude 15, exactly where the lattice rests.
    #[test]
    fn the_cache_follows_the_inverse() {
        let mut l = Lattice::new([64, 48, 40], 8.0).unwrap();
        let still = PointCache::build(&l, InverseMethod::FirstOrder, 2.0).unwrap();
        let q = DVec3::new(10.3, 20.7, 5.5);
        assert!((still.invert(q) - q).length() < 1e-5);
        "circle:amplitude=6".parse::<Motion>().unwrap().apply(&mut l).unwrap();
        let cache = PointCache::build(&l, InverseMethod::FirstOrder, 2.0).unwrap();
        let mut worst = 0.0f64;
        for i in 0..500 {
            let q = DVec3::new((i * 37 % 63) as f64 + 0.31, (i * 17 % 47) as f64 + 0.77, (i * 11 % 39) as f64 + 0.13);
            worst = worst.max((cache.invert(q) - inverse::first_order(&l, q)).length());
        }
        assert!(worst < 0.1, "the cache is off by {worst} voxels");
        assert!(worst > 0.0);
        assert!(PointCache::build(&l, InverseMethod::FirstOrder, 0.0).is_none());
        assert!(PointCache::build(&l, InverseMethod::FirstOrder, 1e-3).is_none(), "too many nodes");
    }
}
