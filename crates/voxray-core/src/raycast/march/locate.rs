//! A ray's place in the volume: its line in index space and its first and last sample inside the
//! box (the slab test), one ray at a time or eight in AVX-512 lanes with the same bits.

use super::Kernel;
use crate::accel::intervals::Walker;
use crate::camera::Ray;
use crate::raycast::lanes::{self, LOCATE, LanePath, Located, RayLine};

/// `x.floor()`, exactly, without the libm call baseline x86-64 makes for it (it has no rounding
/// instruction): truncation where that is exact, adjusted down for negative fractions.
#[inline]
pub(super) fn floor(x: f64) -> f64 {
    if x.abs() < (1u64 << 52) as f64 {
        let t = x as i64 as f64;
        if t > x { t - 1.0 } else { t }
    } else {
        x.floor()
    }
}

impl<'a> Kernel<'a> {
    /// The range of sample indices `k` whose samples lie in the box `[0, dims − 1]` (in index space)
    /// and in the ray's clipping range, or `None` if the ray misses.
    #[inline]
    #[allow(clippy::neg_cmp_op_on_partial_ord)] // `!(a <= b)` also rejects NaN
    pub(super) fn sample_range(&self, origin: glam::DVec3, dir: glam::DVec3, ray: &Ray) -> Option<(i64, i64)> {
        // Slab test in index space, in f64; t stays scene distance because dir is not normalised.
        let (mut t0, mut t1) = (ray.t_near, ray.t_far);
        for a in 0..3 {
            let (o, d, hi) = (origin[a], dir[a], self.extent[a]);
            if d.abs() < 1e-300 {
                if o < 0.0 || o > hi {
                    return None;
                }
                continue;
            }
            let (mut ta, mut tb) = ((0.0 - o) / d, (hi - o) / d);
            if ta > tb {
                std::mem::swap(&mut ta, &mut tb);
            }
            t0 = t0.max(ta);
            t1 = t1.min(tb);
        }
        if !(t0 <= t1) {
            return None;
        }
        let k0 = -floor(-t0 / self.step);
        let k1 = floor(t1 / self.step);
        if !(k0 <= k1) || !k0.is_finite() || !k1.is_finite() {
            return None;
        }
        Some((k0 as i64, k1 as i64))
    }

    /// The ray in index space (`f64`, for its sample range) and the line its samples lie on.
    #[inline(always)]
    pub(super) fn line(&self, ray: &Ray) -> (glam::DVec3, glam::DVec3, RayLine) {
        let (m, b) = self.index_from_scene;
        let (origin, dir) = (m * ray.origin + b, m * ray.dir);
        let line = RayLine {
            o: origin.as_vec3(),
            d: dir.as_vec3(),
            o_scene: ray.origin.as_vec3(),
            d_scene: ray.dir.as_vec3(),
            step: self.step as f32,
        };
        (origin, dir, line)
    }

    /// The ray's first and last sample index inside the volume and its line: `None` if it misses.
    #[inline(always)]
    pub(super) fn locate(&self, ray: &Ray) -> Option<(i64, i64, RayLine)> {
        let (origin, dir, line) = self.line(ray);
        let (k0, k1) = self.sample_range(origin, dir, ray)?;
        Some((k0, k1, line))
    }

    /// [`Kernel::locate`] and the walker's terms ([`Walker::terms`]) of each ray of `rays` (at most
    /// [`LOCATE`]) into `located`: in AVX-512 lanes where the kernel's path has them, else one ray
    /// at a time, with the same bits either way.
    pub(super) fn locate_many(&self, rays: &[Ray], located: &mut [Located; LOCATE]) {
        debug_assert!(rays.len() <= LOCATE);
        #[cfg(target_arch = "x86_64")]
        if let Some(avx512) = self.path.and_then(LanePath::avx512) {
            lanes::locate_rays(avx512, &self.index_from_scene, self.extent, self.step, rays, located);
            return;
        }
        for (ray, out) in rays.iter().zip(located.iter_mut()) {
            *out = self.locate(ray).map(|(k0, k1, line)| (k0, k1, line, Walker::terms(line.d * line.step)));
        }
    }
}
