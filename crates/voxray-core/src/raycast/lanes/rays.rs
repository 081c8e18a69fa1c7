//! Ray set-up in AVX-512 lanes, eight rays at a time: a row's camera rays (the lane path of
//! [`PixelRays::rays_of_row`], which chooses it: a perspective camera, a CPU with AVX-512F) and
//! the rays' lines, sample ranges and walker terms in the volume (the lane path of the kernel's
//! `locate_many`).
//!
//! Invariant: each lane performs the scalar set-up's IEEE operations in their order, so a lane's
//! results have the scalar ones' bits.

use glam::{DMat3, DVec3};

use super::RayLine;
use crate::accel::intervals::{ROUNDING_MARGIN, STILL, WalkTerms, fixed};
use crate::camera::{PixelRays, Ray};

/// Rays `locate_rays` takes at once: a vector of `f64` lanes.
pub(crate) const LOCATE: usize = 8;

/// A ray's first and last sample inside the volume, its line and its walker's terms; `None` where
/// it misses the volume.
pub(crate) type Located = Option<(i64, i64, RayLine, WalkTerms)>;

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

/// `Kernel::locate_many` in lanes: each lane performs `Kernel::line`'s, `Kernel::sample_range`'s
/// and [`Walker::terms`](crate::accel::intervals::Walker::terms)'s IEEE operations in their order (the same bits, tested against them),
/// in AVX-512 vectors of eight `f64` lanes (eight `f32` for the terms' steps): the slab test's
/// six divisions and the terms' five are most of a ray's setup, one at a time.
#[cfg(target_arch = "x86_64")]
pub(crate) fn locate_rays(
    _avx512: super::dispatch::Avx512,
    index_from_scene: &(DMat3, DVec3),
    extent: [f64; 3],
    sample_step: f64,
    rays: &[Ray],
    located: &mut [Located; LOCATE],
) {
    // SAFETY: the proof says the running CPU has AVX-512F.
    unsafe { locate_in_lanes(index_from_scene, extent, sample_step, rays, located) }
}

/// [`locate_rays`] with AVX-512F enabled.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn locate_in_lanes(
    index_from_scene: &(DMat3, DVec3),
    extent: [f64; 3],
    sample_step: f64,
    rays: &[Ray],
    located: &mut [Located; LOCATE],
) {
    const N: usize = LOCATE;
    let n = rays.len().min(N);
    if n == 0 {
        return;
    }
    let (m, b) = *index_from_scene;
    let (mut ro, mut rd) = ([[0.0f64; N]; 3], [[0.0f64; N]; 3]);
    let (mut t0, mut t1) = ([0.0f64; N], [0.0f64; N]);
    // Lanes past the rays repeat the first (their results are not used).
    for i in 0..N {
        let r = &rays[if i < n { i } else { 0 }];
        for a in 0..3 {
            ro[a][i] = r.origin[a];
            rd[a][i] = r.dir[a];
        }
        t0[i] = r.t_near;
        t1[i] = r.t_far;
    }
    use std::arch::x86_64::*;
    let (mut o, mut d) = ([[0.0f64; N]; 3], [[0.0f64; N]; 3]);
    let (mut k0, mut k1) = ([0.0f64; N], [0.0f64; N]);
    let mut s = [[0.0f32; N]; 3];
    let mut along = [[0.0f32; N]; 3];
    let (mut per_voxel, mut margin) = ([0.0f64; N], [0.0f64; N]);
    let miss: u8;
    // SAFETY: AVX-512F is enabled here; every load and store is of an array of 8 lanes.
    unsafe {
        let set = _mm512_set1_pd;
        let zero = _mm512_setzero_pd();
        let load = |a: &[f64; N]| _mm512_loadu_pd(a.as_ptr());
        let r_o = [load(&ro[0]), load(&ro[1]), load(&ro[2])];
        let r_d = [load(&rd[0]), load(&rd[1]), load(&rd[2])];
        let (mut near_t, mut far_t) = (load(&t0), load(&t1));
        let mut missed: __mmask8 = 0;
        let mut dv = [zero; 3];
        for a in 0..3 {
            // `Kernel::line`: `DMat3::mul_vec3`'s sums, in its order, then the translation.
            let sum = |v: &[__m512d; 3]| {
                let xy = _mm512_add_pd(_mm512_mul_pd(set(m.x_axis[a]), v[0]), _mm512_mul_pd(set(m.y_axis[a]), v[1]));
                _mm512_add_pd(xy, _mm512_mul_pd(set(m.z_axis[a]), v[2]))
            };
            let oa = _mm512_add_pd(sum(&r_o), set(b[a]));
            let da = sum(&r_d);
            _mm512_storeu_pd(o[a].as_mut_ptr(), oa);
            _mm512_storeu_pd(d[a].as_mut_ptr(), da);
            dv[a] = da;
            // `Kernel::sample_range`'s slab test, its branches as masks. (Max and min differ
            // from `f64::max` and `min` only for NaN, which no lane that uses them holds, and
            // in the sign of a zero, which no sample index sees.)
            let hi = set(extent[a]);
            let still = _mm512_cmp_pd_mask::<_CMP_LT_OQ>(_mm512_abs_pd(da), set(1e-300));
            let ta = _mm512_div_pd(_mm512_sub_pd(zero, oa), da);
            let tb = _mm512_div_pd(_mm512_sub_pd(hi, oa), da);
            let swap = _mm512_cmp_pd_mask::<_CMP_GT_OQ>(ta, tb);
            let near = _mm512_mask_blend_pd(swap, ta, tb);
            let far = _mm512_mask_blend_pd(swap, tb, ta);
            let outside = _mm512_cmp_pd_mask::<_CMP_LT_OQ>(oa, zero) | _mm512_cmp_pd_mask::<_CMP_GT_OQ>(oa, hi);
            missed |= still & outside;
            near_t = _mm512_mask_max_pd(near_t, !still, near_t, near);
            far_t = _mm512_mask_min_pd(far_t, !still, far_t, far);
        }
        let step = set(sample_step);
        let floor = |x| _mm512_roundscale_pd::<{ _MM_FROUND_TO_NEG_INF | _MM_FROUND_NO_EXC }>(x);
        let first = _mm512_sub_pd(zero, floor(_mm512_div_pd(_mm512_sub_pd(zero, near_t), step)));
        let last = floor(_mm512_div_pd(far_t, step));
        let finite = |x| _mm512_cmp_pd_mask::<_CMP_LT_OQ>(_mm512_abs_pd(x), set(f64::INFINITY));
        let ordered = _mm512_cmp_pd_mask::<_CMP_LE_OQ>(near_t, far_t) & _mm512_cmp_pd_mask::<_CMP_LE_OQ>(first, last);
        missed |= !(ordered & finite(first) & finite(last));
        miss = missed;
        _mm512_storeu_pd(k0.as_mut_ptr(), first);
        _mm512_storeu_pd(k1.as_mut_ptr(), last);
        // `Walker::terms` of the step in index space, `line.d * line.step` in `f32`.
        let step32 = _mm256_set1_ps(sample_step as f32);
        let sign = _mm256_set1_ps(-0.0);
        let still = _mm256_set1_ps(STILL);
        let mut longest = _mm256_setzero_ps();
        for a in (0..3).rev() {
            let sa = _mm256_mul_ps(_mm512_cvtpd_ps(dv[a]), step32);
            _mm256_storeu_ps(s[a].as_mut_ptr(), sa);
            let x = _mm256_andnot_ps(sign, sa);
            let inverse = _mm256_min_ps(_mm256_div_ps(_mm256_set1_ps(1.0), x), still);
            let moving = _mm256_cmp_ps::<_CMP_GT_OQ>(x, _mm256_setzero_ps());
            _mm256_storeu_ps(along[a].as_mut_ptr(), _mm256_blendv_ps(still, inverse, moving));
            // `max_element`: x.max(y.max(z)), taken from z.
            longest = if a == 2 { x } else { _mm256_max_ps(x, longest) };
        }
        let longest = _mm512_cvtps_pd(longest);
        _mm512_storeu_pd(per_voxel.as_mut_ptr(), _mm512_div_pd(set(1.0), longest));
        _mm512_storeu_pd(margin.as_mut_ptr(), _mm512_div_pd(set(ROUNDING_MARGIN), longest));
    }
    let miss: [bool; N] = std::array::from_fn(|i| miss >> i & 1 == 1);
    for i in 0..n {
        located[i] = (!miss[i]).then(|| {
            let line = RayLine {
                o: glam::Vec3::new(o[0][i] as f32, o[1][i] as f32, o[2][i] as f32),
                d: glam::Vec3::new(d[0][i] as f32, d[1][i] as f32, d[2][i] as f32),
                o_scene: rays[i].origin.as_vec3(),
                d_scene: rays[i].dir.as_vec3(),
                step: sample_step as f32,
            };
            let terms = WalkTerms {
                along: [along[0][i], along[1][i], along[2][i]],
                down: [s[0][i] < 0.0, s[1][i] < 0.0, s[2][i] < 0.0],
                per_voxel: fixed(per_voxel[i]),
                margin: fixed(margin[i]) + 1,
            };
            (k0[i] as i64, k1[i] as i64, line, terms)
        });
    }
}
