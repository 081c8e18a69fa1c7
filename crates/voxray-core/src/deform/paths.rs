//! Inverse rays (SPEC §8, §6.1–6.2.2): a pixel's straight ray through the deformed volume, mapped
//! back into the volume as a polyline, each segment one straight [`Piece`] the kernel marches with
//! every acceleration (`raycast::render_paths`).
//!
//! The straight ray `q(t) = o + d·t` runs through deformed space (the volume's index frame); at
//! division points every few samples its position is mapped back by the inverse deformation, and
//! consecutive points are joined by a piece whose sample `k` lies on the segment between them, so
//! sample indices continue from piece to piece and each sample's scene position (for lights and the
//! viewer) stays on the straight ray. Pieces are clipped to the volume's box (a sample outside it
//! would read a border voxel). Where the lattice is unmoved the path is the straight ray itself.
//!
//! Shading adjustment (§6.3, with Barr's rule as SPEC §8 says): a piece maps gradients through the
//! inverse transpose of the deformation's Jacobian at its middle, then as the scene does; where
//! the map is singular there, the piece keeps the previous piece's map (the undeformed one at the
//! ray's start). Pieces with maps of their own are marched one sample at a time.
//!
//! Built: adaptive and fixed division (Fig. 6.14), shading adjustment. Not yet built: bricks,
//! opacity compensation.

use glam::DVec3;

use super::{InverseMethod, Lattice, PointCache};
use crate::camera::Ray;
use crate::raycast::{Kernel, Piece};

/// How a deformed ray is cut into pieces.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Division {
    /// A division point every so many voxels of the straight ray in deformed space (at least one
    /// sample apart).
    Fixed(f64),
    /// Pieces as long as the curve allows (§6.2.2–6.2.3): from half a voxel up to half a subcube,
    /// doubled after each piece and halved until the mapped-back curve at a quarter, half and
    /// three quarters of the piece lies within this many voxels (0.5, the dissertation's `d`) of
    /// its chord. (The dissertation bounds the same distance through the local curvature radius,
    /// eqs. 6.8–6.18; measuring it costs three inverse evaluations a trial, cheap with the point
    /// cache.)
    Adaptive(f64),
}

impl Division {
    /// Parses the command-line form: `adaptive` (within half a voxel of the curve), `adaptive:D`
    /// (within D voxels) or `fixed:N` (a division point every N voxels).
    pub fn parse(s: &str) -> Result<Division, String> {
        if s.trim() == "adaptive" {
            return Ok(Division::Adaptive(0.5));
        }
        match s.trim().split_once(':') {
            Some(("adaptive", n)) => match n.trim().parse::<f64>() {
                Ok(v) if v > 0.0 && v.is_finite() && v <= 1e6 => Ok(Division::Adaptive(v)),
                _ => Err(format!("the adaptive division's distance must be a positive number of voxels, not '{n}'")),
            },
            Some(("fixed", n)) => match n.trim().parse::<f64>() {
                Ok(v) if v > 0.0 && v.is_finite() && v <= 1e6 => Ok(Division::Fixed(v)),
                _ => Err(format!("the fixed division's length must be a positive number of voxels, not '{n}'")),
            },
            _ => Err(format!(
                "unknown division '{s}'; must be adaptive, adaptive:D (within D voxels of the curve) or \
                 fixed:N (a division point every N voxels; bricks are not built yet)"
            )),
        }
    }
}

/// A deformation to render: its lattice, the inverse taken and the division of rays.
#[derive(Clone, Debug)]
pub struct Deformation {
    /// The control lattice, moved.
    pub lattice: Lattice,
    /// The inverse taken at the division points.
    pub inverse: InverseMethod,
    /// Where the division points lie.
    pub division: Division,
    /// The inverse on a grid, interpolated at the division points, where one is made.
    pub cache: Option<PointCache>,
    /// Whether normals follow the deformation (shading adjustment).
    pub shading: bool,
}

impl Deformation {
    /// The inverse rays of this deformation.
    pub fn rays(&self) -> InverseRays<'_> {
        InverseRays::new(&self.lattice, self.inverse, self.division, self.cache.as_ref())
            .adjusting_shading(self.shading)
    }
}

/// A deformation as a renderer of paths sees it: the lattice, how points are mapped back, and
/// how rays are divided.
#[derive(Clone, Copy, Debug)]
pub struct InverseRays<'l> {
    lattice: &'l Lattice,
    inverse: InverseMethod,
    division: Division,
    cache: Option<&'l PointCache>,
    /// How far the deformed volume reaches beyond its box, and whether anything moved: read
    /// once, not per ray (each is a pass over the lattice).
    grow: f64,
    deformed: bool,
    shading: bool,
}

impl<'l> InverseRays<'l> {
    /// The rays through `lattice`, mapped back by `inverse` (or interpolated from `cache`, made
    /// from the same lattice) at the points `division` places.
    pub fn new(
        lattice: &'l Lattice,
        inverse: InverseMethod,
        division: Division,
        cache: Option<&'l PointCache>,
    ) -> InverseRays<'l> {
        let (grow, deformed) = (lattice.max_displacement() + 1.0, lattice.is_deformed());
        InverseRays { lattice, inverse, division, cache, grow, deformed, shading: false }
    }

    /// These rays with shading adjustment on or off (off when made).
    pub fn adjusting_shading(self, on: bool) -> InverseRays<'l> {
        InverseRays { shading: on, ..self }
    }
}

impl InverseRays<'_> {
    /// Pushes the pieces of pixel ray `ray`'s path through the deformed volume onto `out`, front
    /// to back (as `raycast::PathOf` asks): none where it meets nothing.
    #[allow(clippy::neg_cmp_op_on_partial_ord)] // `!(a <= b)` also rejects NaN
    pub fn path(&self, kernel: &Kernel, ray: &Ray, out: &mut Vec<Piece>) {
        if !self.deformed {
            out.extend(kernel.straight(ray));
            return;
        }
        let (o, d) = kernel.index_ray(ray);
        let step = kernel.step();
        let dims = kernel.dims();
        let hi = DVec3::new((dims[0] - 1) as f64, (dims[1] - 1) as f64, (dims[2] - 1) as f64);
        // The deformed volume lies within the box grown by the largest displacement.
        let grow = self.grow;
        let Some((t0, t1)) = slab(o, d, DVec3::splat(-grow), hi + grow, (ray.t_near, ray.t_far)) else { return };
        let (k0, k1) = ((t0 / step).ceil(), (t1 / step).floor());
        if !(k0 <= k1) || !k0.is_finite() || !k1.is_finite() {
            return;
        }
        let (k0, k1) = (k0 as i64, k1 as i64);
        let per_sample = d.length() * step;
        let samples_of = |voxels: f64| ((voxels / per_sample).round() as i64).max(1);
        let back = |k: i64| {
            let q = o + d * (k as f64 * step);
            match self.cache {
                Some(cache) => cache.invert(q),
                None => self.inverse.invert_or_first_order(self.lattice, q),
            }
        };
        let scene_map = kernel.gradient_to_scene();
        let mut normals = scene_map;
        let mut a = k0;
        let mut pa = back(a);
        // The adaptive division's bounds and its last piece's length, in samples.
        let (shortest, longest) = (samples_of(0.5), samples_of(self.lattice.subcube() * 0.5));
        let mut length = longest;
        while a <= k1 {
            let (b, pb) = match self.division {
                Division::Fixed(voxels) => {
                    let b = (a + samples_of(voxels)).min(k1 + 1);
                    (b, back(b))
                }
                Division::Adaptive(within) => {
                    length = (length * 2).min(longest);
                    loop {
                        let b = (a + length).min(k1 + 1);
                        let pb = back(b);
                        // The curve against the chord at a quarter, half and three quarters.
                        let near = |m: i64| {
                            let chord = pa + (pb - pa) * ((m - a) as f64 / (b - a) as f64);
                            back(m).distance(chord) <= within
                        };
                        let quarters = [(b - a) / 4, (b - a) / 2, 3 * (b - a) / 4].map(|j| a + j);
                        if length <= shortest || b - a < 2 || quarters.into_iter().all(near) {
                            break (b, pb);
                        }
                        length = (length / 2).max(shortest);
                    }
                }
            };
            // Samples a .. b (the last piece takes k1 too, as `b = k1 + 1`), on the segment pa → pb.
            let dir = (pb - pa) / ((b - a) as f64 * step);
            let origin = pa - dir * (a as f64 * step);
            if let Some((t0, t1)) = slab(origin, dir, DVec3::ZERO, hi, (a as f64 * step, (b - 1) as f64 * step)) {
                if self.shading {
                    // The inverse transpose of the Jacobian at the piece's middle (undeformed
                    // space), then the scene's map; a singular map keeps the previous piece's.
                    if let Some(n) = self.lattice.normal_map((pa + pb) * 0.5) {
                        normals = scene_map * n.as_mat3();
                    }
                }
                let (first, last) = ((t0 / step).ceil() as i64, (t1 / step).floor() as i64);
                let piece = Piece::new(
                    origin.as_vec3(),
                    dir.as_vec3(),
                    ray.origin.as_vec3(),
                    ray.dir.as_vec3(),
                    step as f32,
                    (first.max(a), last.min(b - 1)),
                    normals,
                );
                out.extend(piece.ok());
            }
            (a, pa) = (b, pb);
        }
    }
}

/// The parameter range `t` within `range` where `o + d·t` lies in the box `[lo, hi]`, or `None`.
#[allow(clippy::neg_cmp_op_on_partial_ord)] // `!(a <= b)` also rejects NaN
fn slab(o: DVec3, d: DVec3, lo: DVec3, hi: DVec3, (mut t0, mut t1): (f64, f64)) -> Option<(f64, f64)> {
    for a in 0..3 {
        if d[a].abs() < 1e-300 {
            if o[a] < lo[a] || o[a] > hi[a] {
                return None;
            }
            continue;
        }
        let (mut ta, mut tb) = ((lo[a] - o[a]) / d[a], (hi[a] - o[a]) / d[a]);
        if ta > tb {
            std::mem::swap(&mut ta, &mut tb);
        }
        t0 = t0.max(ta);
        t1 = t1.min(tb);
    }
    (t0 <= t1).then_some((t0, t1))
}
