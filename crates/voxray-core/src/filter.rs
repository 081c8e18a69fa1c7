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

use crate::volume::{Scalars, ValueScaling, Volume};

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
pub fn diffuse(volume: &Volume, p: &Diffusion) -> Volume {
    let [nx, ny, nz] = volume.dims();
    let plane = nx * ny;
    let s = volume.scaling();
    let mut u: Vec<f32> = (0..volume.len()).map(|i| s.apply(volume.scalars().get_f64(i)) as f32).collect();
    let lambda = p.lambda.clamp(0.0, MAX_LAMBDA) as f32;
    let inv_k2 = if p.kappa > 0.0 { (1.0 / (p.kappa * p.kappa)) as f32 } else { f32::INFINITY };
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
    Volume::new(volume.dims(), Scalars::F32(u), spacing, g.origin.to_array(), direction, ValueScaling::IDENTITY)
        .unwrap_or_else(|e| unreachable!("diffusion keeps values finite and geometry valid: {e}"))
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
        let out = diffuse(&v, &Diffusion { iterations: 10, kappa: 10.0, lambda: 0.15 });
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
}
