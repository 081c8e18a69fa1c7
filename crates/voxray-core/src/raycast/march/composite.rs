//! Compositing along a ray: the opacity correction for the sample distance, one sample's
//! resampling (opacity, gradient, Phong, colour), front-to-back compositing with early
//! termination, and coherent segments composited by their sub-samples or in closed form.

use super::Kernel;
use crate::raycast::SegmentMode;
use crate::raycast::lanes::{Evaluated, WIDE};
use crate::raycast::path::Accumulator;
use crate::shade::Shading;
use glam::{Vec3, Vec3A};

/// `α' = 1 − (1 − α)^(Δs/Δs₀)`: opacity of a sample taken over Δs when the transfer function gives it
/// for Δs₀ (SPEC §1, eq. 6.21).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OpacityCorrection {
    exponent: f32,
}

impl OpacityCorrection {
    /// The correction of samples `step` apart when the transfer function's opacity is for
    /// `reference` (both in the same units).
    pub fn new(step: f64, reference: f64) -> Self {
        OpacityCorrection { exponent: (step / reference) as f32 }
    }
    /// Whether the SIMD lanes weigh samples with this correction, the only ones they compute
    /// exactly: `Some(true)` for the exponent ½, `Some(false)` for 1, else `None`.
    pub(crate) fn lanes_weigh(&self) -> Option<bool> {
        match self.exponent {
            0.5 => Some(true),
            1.0 => Some(false),
            _ => None,
        }
    }
    /// The opacity `α'` of a sample whose transfer function gives `alpha`.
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
    /// Optical depth of one step at opacity `alpha`: `−ln(1 − α')`.
    #[inline]
    pub(super) fn depth(&self, alpha: f32) -> f32 {
        -(1.0 - alpha.min(0.999_999)).ln() * self.exponent
    }
}

/// One resampled point: opacity, and for non-zero opacity its shading and material colour.
#[derive(Clone, Copy, Debug, Default)]
pub(super) struct Sample {
    pub(super) alpha: f32,
    pub(super) shading: Shading,
    pub(super) color: Vec3,
}

impl Sample {
    pub(super) fn put(&self, out: &mut Evaluated, i: usize) {
        out.alpha[i] = self.alpha;
        for c in 0..3 {
            out.diffuse[c][i] = self.shading.diffuse[c];
            out.specular[c][i] = self.shading.specular[c];
            out.color[c][i] = self.color[c];
        }
    }
    pub(super) fn get(out: &Evaluated, i: usize) -> Sample {
        let v = |a: &[[f32; WIDE]; 3]| Vec3::new(a[0][i], a[1][i], a[2][i]);
        Sample {
            alpha: out.alpha[i],
            shading: Shading { diffuse: v(&out.diffuse), specular: v(&out.specular) },
            color: v(&out.color),
        }
    }
}

impl<'a> Kernel<'a> {
    /// Resamples at `p` (scene position `pos`), shading only where the opacity is non-zero, the
    /// gradient mapped to the scene by `to_scene`.
    #[inline]
    pub(super) fn sample(&self, p: Vec3, pos: Vec3, view: Vec3, to_scene: &glam::Mat3) -> Sample {
        let alpha = self.sampler.opacity(p);
        if alpha <= 0.0 {
            return Sample::default();
        }
        let gradient = *to_scene * self.sampler.gradient(p);
        Sample { alpha, shading: self.shader.shade(gradient, pos, view), color: self.sampler.color(p, alpha) }
    }

    /// Composites one sample; returns whether the ray is terminated.
    #[inline]
    pub(super) fn composite(&self, acc: &mut Accumulator, alpha: f32, shading: &Shading, color: Vec3) -> bool {
        acc.add(self.correction.apply(alpha), shading, color);
        self.terminated(acc)
    }

    /// §3.2.3: early ray termination, once the accumulated opacity reaches the threshold.
    #[inline(always)]
    pub(super) fn terminated(&self, acc: &Accumulator) -> bool {
        1.0 - acc.transparency >= self.termination
    }

    /// Material colour of a sub-sample of opacity `alpha` at fraction `f` between two ends.
    #[inline]
    pub(super) fn segment_color(&self, s0: &Sample, s1: &Sample, alpha: f32, f: f32) -> Vec3 {
        if self.by_opacity { self.sampler.color_by_opacity(alpha) } else { s0.color.lerp(s1.color, f) }
    }

    /// §6, Fig. 4.27: composites the `n` sub-samples of a coherent segment from `s0` to `s1` with
    /// opacity interpolated linearly and the two ends' shading averaged. Returns whether the ray is
    /// terminated.
    #[inline(always)]
    pub(super) fn composite_segment(&self, acc: &mut Accumulator, s0: &Sample, s1: &Sample, n: i64) -> bool {
        if s0.alpha <= 0.0 && s1.alpha <= 0.0 {
            return false;
        }
        // An end of opacity 0 has no shading (no normal): use the other end's.
        let shading = match (s0.alpha > 0.0, s1.alpha > 0.0) {
            (true, true) => Shading {
                diffuse: (s0.shading.diffuse + s1.shading.diffuse) * 0.5,
                specular: (s0.shading.specular + s1.shading.specular) * 0.5,
            },
            (true, false) => s0.shading,
            _ => s1.shading,
        };
        match self.segments {
            SegmentMode::Loop => {
                let inv = 1.0 / n as f32;
                // A local copy, so that the recurrence stays in registers.
                let mut local = *acc;
                for j in 0..n {
                    let f = j as f32 * inv;
                    let alpha = s0.alpha + (s1.alpha - s0.alpha) * f;
                    if alpha > 0.0 && self.composite(&mut local, alpha, &shading, self.segment_color(s0, s1, alpha, f))
                    {
                        *acc = local;
                        return true;
                    }
                }
                *acc = local;
                false
            }
            SegmentMode::Integrate => self.integrate_segment(acc, s0, s1, &shading, n),
        }
    }

    /// Future direction 1 (§4.7, eqs. 4.19–4.22): the segment in constant time. The loop composites
    /// sub-samples `j = 0 … n − 1`; here their optical depths `σⱼ = −ln(1 − α'ⱼ)` are taken linear in
    /// `j` between the ends, so the transparency before sub-sample `j` has the closed form
    /// `Tⱼ = exp(−jσ₀ − (σ₁ − σ₀)·j(j − 1)/2n)` (eq. 4.20, discrete), the segment's transparency is
    /// exactly `T_n`, and the emission `Σⱼ Tⱼ·(1 − e^(−σⱼ))·cⱼ` is the integral of that summand over
    /// `[−½, n − ½]` by Simpson's rule on 4 panels (eq. 4.22).
    pub(super) fn integrate_segment(
        &self,
        acc: &mut Accumulator,
        s0: &Sample,
        s1: &Sample,
        shading: &Shading,
        n: i64,
    ) -> bool {
        let nf = n as f32;
        let (d0, d1) = (self.correction.depth(s0.alpha), self.correction.depth(s1.alpha));
        let slope = (d1 - d0) / nf;
        let depth_before = |u: f32| u * d0 + slope * u * (u - 1.0) * 0.5;
        let term = |u: f32| {
            let f = u / nf;
            let alpha = (s0.alpha + (s1.alpha - s0.alpha) * f).max(0.0);
            let c = shading.diffuse * self.segment_color(s0, s1, alpha, f) + shading.specular;
            let a = 1.0 - (-(d0 + slope * u).max(0.0)).exp();
            c * (a * (-depth_before(u)).exp())
        };
        const PANELS: usize = 4;
        let (lo, h) = (-0.5f32, nf / PANELS as f32);
        let mut sum = term(lo) + term(lo + nf);
        for i in 1..PANELS {
            sum += term(lo + i as f32 * h) * if i % 2 == 1 { 4.0 } else { 2.0 };
        }
        acc.color += Vec3A::from(sum * (h / 3.0 * acc.transparency));
        acc.attenuate((-depth_before(nf)).exp());
        self.terminated(acc)
    }

    /// Composites lane `i` of a point the lanes weighed (its corrected opacity `weight` and shaded
    /// colour `shaded`: a sample, or a prepared segment's sub-sample); returns whether the ray is
    /// terminated.
    #[inline(always)]
    pub(super) fn add_weighed(
        &self,
        acc: &mut Accumulator,
        weight: &[f32; WIDE],
        shaded: &[[f32; WIDE]; 3],
        i: usize,
    ) -> bool {
        acc.add_shaded(weight[i], Vec3A::new(shaded[0][i], shaded[1][i], shaded[2][i]));
        self.terminated(acc)
    }
}
