//! A row's camera rays in AVX-512 lanes, eight pixels at a time: the lane path of
//! [`PixelRays::rays_of_row`], which chooses it (a perspective camera, a CPU with AVX-512F) and
//! computes every other ray itself.
//!
//! Invariant: each lane performs [`PixelRays::ray`]'s IEEE operations in their order, so a lane's
//! ray has the scalar ray's bits.

use glam::DVec3;

use crate::camera::{PixelRays, Ray};

impl PixelRays {
    /// [`PixelRays::rays_of_row`] for up to 8 pixels of a perspective camera: each lane performs
    /// [`PixelRays::ray`]'s IEEE operations in their order (glam's sums and its `normalize`, a
    /// square root and a reciprocal), so the same bits.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f")]
    pub(crate) fn rays_in_lanes(&self, py: usize, xs: &[usize], out: &mut Vec<Ray>) {
        use std::arch::x86_64::*;
        let n = xs.len().min(8);
        let px: [f64; 8] = std::array::from_fn(|i| xs[if i < n { i } else { 0 }] as f64);
        let (f, right, up, h) = (self.forward, self.right, self.up, self.half);
        let sy = 1.0 - ((py as f64 + 0.5) / self.height) * 2.0;
        let (mut dir, mut t_near, mut t_far) = ([[0.0f64; 8]; 3], [0.0f64; 8], [0.0f64; 8]);
        // SAFETY: AVX-512F is enabled here; every store is of an array of 8 lanes.
        unsafe {
            let set = _mm512_set1_pd;
            let x = _mm512_loadu_pd(px.as_ptr());
            let sx = _mm512_sub_pd(
                _mm512_mul_pd(_mm512_div_pd(_mm512_add_pd(x, set(0.5)), set(self.width)), set(2.0)),
                set(1.0),
            );
            let across = _mm512_mul_pd(_mm512_mul_pd(sx, set(h)), set(self.aspect));
            let d: [__m512d; 3] = std::array::from_fn(|a| {
                _mm512_add_pd(_mm512_add_pd(set(f[a]), _mm512_mul_pd(set(right[a]), across)), set(up[a] * (sy * h)))
            });
            let dot = |u: &[__m512d; 3], v: &[__m512d; 3]| {
                _mm512_add_pd(
                    _mm512_add_pd(_mm512_mul_pd(u[0], v[0]), _mm512_mul_pd(u[1], v[1])),
                    _mm512_mul_pd(u[2], v[2]),
                )
            };
            let recip = _mm512_div_pd(set(1.0), _mm512_sqrt_pd(dot(&d, &d)));
            let unit: [__m512d; 3] = std::array::from_fn(|a| _mm512_mul_pd(d[a], recip));
            // `f64::max` with a constant: a NaN takes the constant either way.
            let cos = _mm512_max_pd(dot(&unit, &[set(f.x), set(f.y), set(f.z)]), set(1e-12));
            for a in 0..3 {
                _mm512_storeu_pd(dir[a].as_mut_ptr(), unit[a]);
            }
            _mm512_storeu_pd(t_near.as_mut_ptr(), _mm512_div_pd(set(self.near), cos));
            _mm512_storeu_pd(t_far.as_mut_ptr(), _mm512_div_pd(set(self.far), cos));
        }
        out.extend((0..n).map(|i| Ray {
            origin: self.eye,
            dir: DVec3::new(dir[0][i], dir[1][i], dir[2][i]),
            t_near: t_near[i],
            t_far: t_far[i],
        }));
    }
}
