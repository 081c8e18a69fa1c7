//! The ray kernel: front-to-back emission–absorption along one ray (SPEC §1, Fig. 4.27).
//!
//! Invariant: samples lie at `t_k = k·Δs` from the ray origin, for every integer `k` whose sample
//! falls inside the volume's box and the clipping range; positions are computed from `k` (never
//! accumulated), so any method that visits a subset of the same `k` reads the same positions.

use glam::Vec3;

use super::sample::Sampler;
use super::{Scene, Stats};
use crate::camera::Ray;
use crate::shade::Shader;

/// `α' = 1 − (1 − α)^(Δs/Δs₀)`: opacity of a sample taken over Δs when the transfer function gives it
/// for Δs₀ (SPEC §1, eq. 6.21).
#[derive(Clone, Copy, Debug)]
pub(crate) struct OpacityCorrection {
    exponent: f32,
}

impl OpacityCorrection {
    pub fn new(step: f64, reference: f64) -> Self {
        OpacityCorrection { exponent: (step / reference) as f32 }
    }
    #[inline]
    pub fn apply(&self, alpha: f32) -> f32 {
        if alpha >= 1.0 {
            1.0
        } else if self.exponent == 1.0 {
            alpha
        } else if self.exponent == 0.5 {
            1.0 - (1.0 - alpha).sqrt()
        } else {
            1.0 - (1.0 - alpha).powf(self.exponent)
        }
    }
}

/// One render's kernel state, shared read-only by all threads.
pub(crate) struct Kernel<'a> {
    sampler: Sampler<'a>,
    shader: &'a Shader,
    index_from_scene: (glam::DMat3, glam::DVec3),
    gradient_to_scene: glam::Mat3,
    extent: [f64; 3],
    step: f64,
    correction: OpacityCorrection,
    /// Accumulated opacity at which a ray stops; above 1 means never.
    termination: f32,
    background: Vec3,
}

impl<'a> Kernel<'a> {
    pub fn new(scene: &'a Scene<'a>) -> Kernel<'a> {
        let d = scene.opacity.dims();
        let s = &scene.settings;
        Kernel {
            sampler: Sampler::new(scene.opacity, s.interpolation),
            shader: &scene.shader,
            index_from_scene: scene.index_from_scene,
            gradient_to_scene: scene.gradient_to_scene,
            extent: [(d[0] - 1) as f64, (d[1] - 1) as f64, (d[2] - 1) as f64],
            step: scene.step_length(),
            correction: OpacityCorrection::new(s.step, s.reference_step),
            termination: if s.early_termination >= 1.0 { f32::INFINITY } else { s.early_termination as f32 },
            background: Vec3::new(s.background[0] as f32, s.background[1] as f32, s.background[2] as f32),
        }
    }

    /// The range of sample indices `k` whose samples lie in the box `[0, dims − 1]` (in index space)
    /// and in the ray's clipping range, or `None` if the ray misses.
    #[allow(clippy::neg_cmp_op_on_partial_ord)] // `!(a <= b)` also rejects NaN
    fn sample_range(&self, origin: glam::DVec3, dir: glam::DVec3, ray: &Ray) -> Option<(i64, i64)> {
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
        let k0 = (t0 / self.step).ceil();
        let k1 = (t1 / self.step).floor();
        if !(k0 <= k1) || !k0.is_finite() || !k1.is_finite() {
            return None;
        }
        Some((k0 as i64, k1 as i64))
    }

    /// Casts one ray; returns RGB with the background composited and the accumulated opacity.
    pub fn cast(&self, ray: &Ray, stats: &mut Stats) -> [f32; 4] {
        stats.rays += 1;
        let (m, b) = self.index_from_scene;
        let origin = m * ray.origin + b;
        let dir = m * ray.dir;
        let Some((k0, k1)) = self.sample_range(origin, dir, ray) else {
            let bg = self.background;
            return [bg.x, bg.y, bg.z, 0.0];
        };
        stats.rays_hit += 1;
        let o_idx = origin.as_vec3();
        let d_idx = dir.as_vec3();
        let o_scene = ray.origin.as_vec3();
        let d_scene = ray.dir.as_vec3();
        let view = -d_scene;
        let step = self.step as f32;

        let mut color = Vec3::ZERO;
        let mut transparency = 1.0f32;
        // §2.4: composite every sample front to back.
        for k in k0..=k1 {
            let t = k as f32 * step;
            let p = o_idx + d_idx * t;
            let alpha = self.sampler.opacity(p);
            stats.samples += 1;
            if alpha <= 0.0 {
                continue;
            }
            stats.shaded += 1;
            let a = self.correction.apply(alpha);
            let gradient = self.gradient_to_scene * self.sampler.gradient(p);
            let shading = self.shader.shade(gradient, o_scene + d_scene * t, view);
            let c = shading.diffuse * self.sampler.color(p, alpha) + shading.specular;
            color += c * (transparency * a);
            transparency *= 1.0 - a;
            // §3.2.3: early ray termination.
            if 1.0 - transparency >= self.termination {
                stats.terminated += 1;
                break;
            }
        }
        let c = color + self.background * transparency;
        [c.x, c.y, c.z, 1.0 - transparency]
    }
}
