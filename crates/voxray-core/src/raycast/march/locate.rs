//! A ray's place in the volume: its line in index space and its first and last sample inside the
//! box (the slab test), one ray at a time or eight in AVX-512 lanes with the same bits.

use super::Kernel;
use crate::accel::intervals::{ROUNDING_MARGIN, STILL, WalkTerms, Walker, fixed};
use crate::camera::Ray;
use crate::raycast::lanes::{RayLine, Simd};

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

/// Rays [`Kernel::locate_many`] takes at once: a vector of `f64` lanes.
pub(crate) const LOCATE: usize = 8;

/// A ray's first and last sample inside the volume, its line and its walker's terms; `None` where
/// it misses the volume.
pub(super) type Located = Option<(i64, i64, RayLine, WalkTerms)>;

impl<'a> Kernel<'a> {
    /// The range of sample indices `k` whose samples lie in the box `[0, dims − 1]` (in index space)
    /// and in the ray's clipping range, or `None` if the ray misses.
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
        if self.simd == Simd::Avx512 {
            // SAFETY: the path was resolved against the running CPU's features.
            unsafe { self.locate_lanes(rays, located) };
            return;
        }
        for (ray, out) in rays.iter().zip(located.iter_mut()) {
            *out = self.locate(ray).map(|(k0, k1, line)| (k0, k1, line, Walker::terms(line.d * line.step)));
        }
    }

    /// [`Kernel::locate_many`] in lanes: each lane performs [`Kernel::line`]'s, [`Kernel::sample_range`]'s
    /// and [`Walker::terms`]'s IEEE operations in their order (the same bits, tested against them),
    /// in AVX-512 vectors of eight `f64` lanes (eight `f32` for the terms' steps): the slab test's
    /// six divisions and the terms' five are most of a ray's setup, one at a time.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f")]
    pub(super) fn locate_lanes(&self, rays: &[Ray], located: &mut [Located; LOCATE]) {
        const N: usize = LOCATE;
        let n = rays.len().min(N);
        if n == 0 {
            return;
        }
        let (m, b) = self.index_from_scene;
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
                    let xy =
                        _mm512_add_pd(_mm512_mul_pd(set(m.x_axis[a]), v[0]), _mm512_mul_pd(set(m.y_axis[a]), v[1]));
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
                let hi = set(self.extent[a]);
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
            let step = set(self.step);
            let floor = |x| _mm512_roundscale_pd::<{ _MM_FROUND_TO_NEG_INF | _MM_FROUND_NO_EXC }>(x);
            let first = _mm512_sub_pd(zero, floor(_mm512_div_pd(_mm512_sub_pd(zero, near_t), step)));
            let last = floor(_mm512_div_pd(far_t, step));
            let finite = |x| _mm512_cmp_pd_mask::<_CMP_LT_OQ>(_mm512_abs_pd(x), set(f64::INFINITY));
            let ordered =
                _mm512_cmp_pd_mask::<_CMP_LE_OQ>(near_t, far_t) & _mm512_cmp_pd_mask::<_CMP_LE_OQ>(first, last);
            missed |= !(ordered & finite(first) & finite(last));
            miss = missed;
            _mm512_storeu_pd(k0.as_mut_ptr(), first);
            _mm512_storeu_pd(k1.as_mut_ptr(), last);
            // `Walker::terms` of the step in index space, `line.d * line.step` in `f32`.
            let step32 = _mm256_set1_ps(self.step as f32);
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
                    step: self.step as f32,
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
}
