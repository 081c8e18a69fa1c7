//! The resampling bound: the reference method's reads and interpolations alone, in the render's
//! order (what no method can beat).

use super::{GROUP, Kernel};
use crate::camera::Ray;
use crate::raycast::lanes;
use crate::raycast::lanes::{Batch, Evaluated, HALF, LANES, RayLine};
use glam::Vec3;

/// Scratch of [`Kernel::resample_ray`]: a batch (and a second ray's, joined to it as the render
/// joins them) and what the lanes made of it.
#[derive(Default)]
pub(crate) struct Scratch {
    pub(super) batch: Batch,
    pub(super) second: Batch,
    pub(super) out: Evaluated,
}

impl<'a> Kernel<'a> {
    /// The bare resampling work of one ray: every sample's opacity and, where it is non-zero, its
    /// gradient — the reads and interpolations the reference method does, without shading,
    /// compositing or early termination. Returns (samples, a checksum that keeps the work alive).
    pub fn resample_only(&self, ray: &Ray) -> (u64, f32) {
        self.resample_ray(ray, &mut Scratch::default())
    }

    /// [`Kernel::resample_only`] with the kernel's lane path: 16 samples at a time in SIMD lanes
    /// where the kernel has them.
    pub(crate) fn resample_ray(&self, ray: &Ray, scratch: &mut Scratch) -> (u64, f32) {
        if self.lanes.is_some() {
            return self.resample_group(std::slice::from_ref(ray), scratch);
        }
        let Some((k0, k1, line)) = self.locate(ray) else { return (0, 0.0) };
        let mut sum = 0.0f32;
        for k in k0..=k1 {
            sum += self.resample_point(line.at(k).0);
        }
        ((k1 - k0 + 1) as u64, sum)
    }

    /// [`Kernel::resample_ray`] for up to [`GROUP`] rays walked as [`Kernel::cast_group`] walks the
    /// reference method's: in rounds of [`LANES`] consecutive samples of each ray in turn, so that
    /// the group's reads meet the caches as its casts do.
    pub(crate) fn resample_group(&self, rays: &[Ray], scratch: &mut Scratch) -> (u64, f32) {
        debug_assert!(rays.len() <= GROUP);
        let mut walks: [Option<(i64, i64, RayLine)>; GROUP] = [None; GROUP];
        let (mut samples, mut sum) = (0u64, 0.0f32);
        for (w, ray) in walks.iter_mut().zip(rays) {
            *w = self.locate(ray);
        }
        // Each round takes 16 samples of every ray left, two rays' batches in one evaluation
        // where the render joins them.
        let mut left = true;
        while left {
            left = false;
            let mut waiting = false;
            for w in walks.iter_mut() {
                let Some((k, k1, line)) = w.as_mut() else { continue };
                let batch = if waiting { &mut scratch.second } else { &mut scratch.batch };
                batch.start(*line);
                let stop = (*k1 + 1).min(*k + LANES as i64);
                batch.push_run(*k, stop);
                *k = stop;
                samples += batch.n as u64;
                if *k > *k1 {
                    *w = None;
                } else {
                    left = true;
                }
                if self.join && !waiting && batch.n > HALF {
                    waiting = true;
                    continue;
                }
                if waiting {
                    scratch.batch.join(&scratch.second);
                    waiting = false;
                }
                sum += self.resample_batch(scratch);
            }
            if waiting {
                sum += self.resample_batch(scratch);
            }
        }
        (samples, sum)
    }

    /// The resampling work of the samples in `scratch`'s batch (at least one): in the lanes where
    /// the kernel has them, scalar otherwise. Returns a checksum: from the lanes, their last
    /// sample's values only (the lanes' call cannot be elided, and a sum over every lane would add
    /// a chain of dependent additions the kernel does not have).
    pub(super) fn resample_batch(&self, scratch: &mut Scratch) -> f32 {
        let Scratch { batch, out, .. } = scratch;
        if let (Some(ctx), Some(path)) = (&self.lanes, self.path) {
            lanes::resample(path, ctx, batch, out);
            let last = batch.n - 1;
            return out.alpha[last] + out.diffuse[0][last];
        }
        (0..batch.n).map(|i| self.resample_point(batch.at(i).0)).sum()
    }

    /// The resampling work of one sample, scalar: opacity and, where it is non-zero, the gradient.
    #[inline]
    pub(super) fn resample_point(&self, p: Vec3) -> f32 {
        let alpha = self.sampler.opacity(p);
        if alpha > 0.0 { alpha + self.sampler.gradient(p).x } else { 0.0 }
    }
}
