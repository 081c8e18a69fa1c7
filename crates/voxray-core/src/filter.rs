//! Noise suppression before classification (dissertation §2.2, §4.6, Figs. 4.31–4.32): the seed's
//! Engine2 is Engine1 after a non-linear diffusion filter, which raised its coherence distances.
//!
//! Perona–Malik anisotropic diffusion on the physical values, six neighbours, explicit steps:
//! `u ← u + λ·Σₙ g(uₙ − u)·(uₙ − u)` with the edge-stopping function `g(d) = exp(−(d/κ)²)`:
//! differences well below κ (noise) are smoothed, differences well above it (edges) are kept.
//!
//! Invariant: `λ ≤ 1/6` keeps every step a convex combination of neighbours, so values stay inside
//! the input's range and no NaN can appear; the result is deterministic for any thread count.

use rayon::prelude::*;

use crate::volume::{Scalars, ValueScaling, Volume, VolumeError};

/// Why a diffusion cannot run.
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
pub enum FilterError {
    /// κ is not a positive finite number.
    #[error("the edge threshold κ = {0} must be a positive finite number")]
    Kappa(f64),
    /// λ is outside (0, 1/6].
    #[error("the step size λ = {0} must be above 0 and at most 1/6 (larger steps are unstable and amplify noise)")]
    Lambda(f64),
    /// The physical values do not fit the filter's `f32` arithmetic.
    #[error("physical values up to {0:e} do not fit the filter's 32-bit floats (at most {max:e})", max = f32::MAX)]
    Range(f64),
    /// The filtered voxels do not form a volume (cannot happen for valid parameters; reported, not
    /// assumed).
    #[error("the filtered volume: {0}")]
    Volume(#[from] VolumeError),
}

impl Diffusion {
    /// Checks κ and λ.
    pub fn validate(&self) -> Result<(), FilterError> {
        if !(self.kappa.is_finite() && self.kappa > 0.0) {
            return Err(FilterError::Kappa(self.kappa));
        }
        if !(self.lambda > 0.0 && self.lambda <= MAX_LAMBDA) {
            return Err(FilterError::Lambda(self.lambda));
        }
        Ok(())
    }
}

/// Parameters of the diffusion.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Diffusion {
    /// Number of explicit steps.
    pub iterations: u32,
    /// Edge threshold κ in physical units; differences much larger are edges and are kept.
    pub kappa: f64,
    /// Step size λ, at most 1/6.
    pub lambda: f64,
}

/// Largest stable step for six neighbours.
pub const MAX_LAMBDA: f64 = 1.0 / 6.0;

/// Runs the diffusion and returns an f32 volume of physical values with the same geometry.
///
/// Fails for parameters [`Diffusion::validate`] refuses and for physical values beyond `f32`.
pub fn diffuse(volume: &Volume, p: &Diffusion) -> Result<Volume, FilterError> {
    p.validate()?;
    let (lo, hi) = volume.physical_range();
    let largest = lo.abs().max(hi.abs());
    if largest > f64::from(f32::MAX) / 8.0 {
        return Err(FilterError::Range(largest));
    }
    let [nx, ny, nz] = volume.dims();
    let plane = nx * ny;
    let s = volume.scaling();
    let mut u: Vec<f32> = (0..volume.len()).map(|i| s.apply(volume.scalars().get_f64(i)) as f32).collect();
    let lambda = p.lambda as f32;
    // 1/κ² saturates at f32::MAX rather than becoming infinite, so that g(0) is 0·e⁰ = 0 and never
    // 0·∞ = NaN for a tiny κ (which makes every difference an edge: nothing is smoothed).
    let inv_k2 = (1.0 / (p.kappa * p.kappa)).min(f64::from(f32::MAX)) as f32;
    let g = |d: f32| d * (-(d * d) * inv_k2).exp();
    for _ in 0..p.iterations {
        let src = u.clone();
        u.par_chunks_mut(plane).enumerate().for_each(|(z, slab)| {
            for y in 0..ny {
                for x in 0..nx {
                    let i = x + y * nx + z * plane;
                    let c = src[i];
                    let mut flux = 0.0f32;
                    // Neighbours outside the volume mirror the centre (no flux across the border).
                    if x > 0 {
                        flux += g(src[i - 1] - c);
                    }
                    if x + 1 < nx {
                        flux += g(src[i + 1] - c);
                    }
                    if y > 0 {
                        flux += g(src[i - nx] - c);
                    }
                    if y + 1 < ny {
                        flux += g(src[i + nx] - c);
                    }
                    if z > 0 {
                        flux += g(src[i - plane] - c);
                    }
                    if z + 1 < nz {
                        flux += g(src[i + plane] - c);
                    }
                    slab[x + y * nx] = c + lambda * flux;
                }
            }
        });
    }
    let g = volume.geometry();
    let spacing = [0, 1, 2].map(|i| g.world_from_index.col(i).length());
    let direction = [0, 1, 2].map(|r| [0, 1, 2].map(|c| g.world_from_index.col(c)[r] / spacing[c]));
    Ok(Volume::new(volume.dims(), Scalars::F32(u), spacing, g.origin.to_array(), direction, ValueScaling::IDENTITY)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn smooths_noise_and_keeps_an_edge() {
        // A step from 0 to 100 along x with ±3 noise.
        let n = 16;
        let data: Vec<f32> = (0..n * n * n)
            .map(|i| {
                let x = i % n;
                let noise = ((i * 7919) % 13) as f32 / 2.0 - 3.0;
                if x < n / 2 { noise } else { 100.0 + noise }
            })
            .collect();
        let v = Volume::from_scalars([n, n, n], Scalars::F32(data)).unwrap();
        let out = diffuse(&v, &Diffusion { iterations: 10, kappa: 10.0, lambda: 0.15 }).unwrap();
        let Scalars::F32(u) = out.scalars() else { panic!() };
        let spread = |lo: usize, hi: usize| {
            let vals: Vec<f32> = (0..u.len()).filter(|i| (lo..hi).contains(&(i % n))).map(|i| u[i]).collect();
            let mean = vals.iter().sum::<f32>() / vals.len() as f32;
            (mean, vals.iter().map(|v| (v - mean).abs()).fold(0.0, f32::max))
        };
        let (m0, s0) = spread(1, 6);
        let (m1, s1) = spread(10, 15);
        assert!(s0 < 1.0 && s1 < 1.0, "noise should shrink from ±3: {s0} {s1}");
        assert!((m1 - m0) > 95.0, "the edge must stay: {m0} → {m1}");
        let (lo, hi) = out.physical_range();
        assert!(lo >= -3.0 && hi <= 103.0, "values stay in the input range");
    }

    #[test]
    fn tiny_kappa_keeps_every_edge_and_bad_parameters_are_refused() {
        // κ = 1e-30: 1/κ² overflows f32; every difference is an edge, so nothing moves (it was NaN).
        let v = Volume::from_scalars([4, 4, 4], Scalars::U8((0..64).map(|i| (i * 37 % 251) as u8).collect())).unwrap();
        let out = diffuse(&v, &Diffusion { iterations: 3, kappa: 1e-30, lambda: 0.1 }).unwrap();
        let Scalars::F32(u) = out.scalars() else { panic!() };
        assert!(u.iter().zip(0..).all(|(&x, i)| x == (i * 37 % 251) as f32));
        for (kappa, lambda) in [(0.0, 0.1), (f64::NAN, 0.1), (-1.0, 0.1), (1.0, 0.0), (1.0, 0.2), (1.0, f64::NAN)] {
            let p = Diffusion { iterations: 1, kappa, lambda };
            assert!(diffuse(&v, &p).is_err(), "κ {kappa} λ {lambda}");
        }
    }
}
