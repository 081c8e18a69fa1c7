//! Cameras (SPEC §3, §9): perspective and parallel projection, orbit or explicit eye/target/up,
//! near and far clipping, and the placement of the volume in the scene.
//!
//! Invariant: rays are generated in scene space with unit directions, and `t` along a ray is scene
//! distance from the ray's origin (the eye for perspective, the eye plane for parallel), so sample
//! positions `t_k = k·Δs` are the same for every method that marches the ray.

use glam::{DMat3, DQuat, DVec3};
use serde::{Deserialize, Serialize};

/// Projection of a camera.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase")]
pub enum Projection {
    /// Perspective with a vertical field of view in degrees.
    Perspective {
        /// Vertical field of view, degrees.
        fov_y_deg: f64,
    },
    /// Parallel projection showing `height` scene units vertically.
    Orthographic {
        /// Visible height in scene units.
        height: f64,
    },
}

/// A camera in scene space.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Camera {
    /// Eye position.
    pub eye: DVec3,
    /// Point looked at.
    pub target: DVec3,
    /// Up hint (need not be orthogonal to the view direction).
    pub up: DVec3,
    /// Projection.
    pub projection: Projection,
    /// Near clipping distance along the view direction (≥ 0).
    pub near: f64,
    /// Far clipping distance along the view direction.
    pub far: f64,
}

/// BENCH.md's orbit direction `o(az, el) = (cos el·cos az, cos el·sin az, sin el)`, degrees.
pub fn orbit_direction(az_deg: f64, el_deg: f64) -> DVec3 {
    let (az, el) = (az_deg.to_radians(), el_deg.to_radians());
    DVec3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin())
}

/// Fraction of the image height the bounding sphere fills in an orbit view at zoom 1.
const ORBIT_FILL: f64 = 0.9;

impl Camera {
    /// An orbit camera around `center`: eye at `center + D·o(az, el)`, up +z, with D chosen so that
    /// the sphere of `radius` fills 90 % of the image height at `zoom` 1 (BENCH.md:
    /// `D = R / sin(13.5°)` for a 30° field of view). Larger zoom moves closer.
    pub fn orbit(center: DVec3, radius: f64, az_deg: f64, el_deg: f64, zoom: f64, projection: Projection) -> Camera {
        let dir = orbit_direction(az_deg, el_deg);
        let (distance, projection) = match projection {
            Projection::Perspective { fov_y_deg } => {
                let half = (fov_y_deg * 0.5 * ORBIT_FILL).to_radians();
                (radius / half.sin() / zoom, projection)
            }
            Projection::Orthographic { .. } => {
                (radius * 4.0, Projection::Orthographic { height: 2.0 * radius / ORBIT_FILL / zoom })
            }
        };
        let eye = center + dir * distance;
        Camera { eye, target: center, up: DVec3::Z, projection, near: 0.0, far: f64::INFINITY }
    }

    /// Unit view direction.
    pub fn forward(&self) -> DVec3 {
        (self.target - self.eye).normalize_or(DVec3::NEG_Z)
    }

    /// Right and true-up unit vectors of the image plane. A degenerate up hint (parallel to the view)
    /// falls back to +y, then +x.
    pub fn basis(&self) -> (DVec3, DVec3) {
        let f = self.forward();
        let mut right = f.cross(self.up);
        if right.length_squared() < 1e-18 {
            right = f.cross(DVec3::Y);
            if right.length_squared() < 1e-18 {
                right = f.cross(DVec3::X);
            }
        }
        let right = right.normalize();
        (right, right.cross(f))
    }

    /// The ray through pixel centre `(px + 0.5, py + 0.5)` of a `width × height` image (row 0 at the
    /// top), with its clipping range `[t_near, t_far]` along it.
    pub fn ray(&self, px: usize, py: usize, width: usize, height: usize) -> Ray {
        self.pixels(width, height).ray(px, py)
    }

    /// The rays of a `width × height` image, with the per-image work (basis, field of view) done
    /// once: [`PixelRays::ray`] gives exactly [`Camera::ray`].
    pub fn pixels(&self, width: usize, height: usize) -> PixelRays {
        let (right, up) = self.basis();
        PixelRays {
            forward: self.forward(),
            right,
            up,
            eye: self.eye,
            width: width as f64,
            height: height as f64,
            aspect: width as f64 / height as f64,
            half: match self.projection {
                Projection::Perspective { fov_y_deg } => (fov_y_deg.to_radians() * 0.5).tan(),
                Projection::Orthographic { height: vh } => vh * 0.5,
            },
            perspective: matches!(self.projection, Projection::Perspective { .. }),
            near: self.near.max(0.0),
            far: self.far,
            #[cfg(target_arch = "x86_64")]
            avx512: std::arch::is_x86_feature_detected!("avx512f"),
            #[cfg(not(target_arch = "x86_64"))]
            avx512: false,
        }
    }
}

/// A camera's rays for one image size ([`Camera::pixels`]).
#[derive(Clone, Copy, Debug)]
pub struct PixelRays {
    pub(crate) forward: DVec3,
    pub(crate) right: DVec3,
    pub(crate) up: DVec3,
    pub(crate) eye: DVec3,
    pub(crate) width: f64,
    pub(crate) height: f64,
    pub(crate) aspect: f64,
    /// tan(fov/2) for perspective, half the view height for orthographic.
    pub(crate) half: f64,
    perspective: bool,
    pub(crate) near: f64,
    pub(crate) far: f64,
    /// Whether the CPU has AVX-512F, for [`PixelRays::rays_of_row`] (asked once per image).
    avx512: bool,
}

impl PixelRays {
    /// Where a scene point appears in the image, in pixel units (pixel `(px, py)`'s ray passes
    /// through `(px, py)`), or `None` for a point at or behind the eye of a perspective camera.
    pub fn project(&self, x: DVec3) -> Option<[f64; 2]> {
        let v = x - self.eye;
        let (sx, sy) = if self.perspective {
            let z = v.dot(self.forward);
            if z <= 1e-9 {
                return None;
            }
            (v.dot(self.right) / (z * self.half * self.aspect), v.dot(self.up) / (z * self.half))
        } else {
            (v.dot(self.right) / (self.half * self.aspect), v.dot(self.up) / self.half)
        };
        Some([(sx + 1.0) * 0.5 * self.width - 0.5, (1.0 - sy) * 0.5 * self.height - 0.5])
    }

    /// [`PixelRays::project`] of the points `m·c + offset` for index-space points `c`, prepared so
    /// that the corners of many boxes project quickly ([`BoxProjector::rect`]).
    pub fn box_projector(&self, m: DMat3, offset: DVec3) -> BoxProjector {
        // View coordinates (right, up, forward) of m·c + offset − eye.
        let view = DMat3::from_cols(self.right, self.up, self.forward).transpose();
        let (sx, sy) = (0.5 * self.width / (self.half * self.aspect), 0.5 * self.height / self.half);
        BoxProjector {
            linear: view * m,
            offset: view * (offset - self.eye),
            scale: [sx, -sy],
            center: [0.5 * self.width - 0.5, 0.5 * self.height - 0.5],
            perspective: self.perspective,
        }
    }

    /// Distance of `x` along the view axis from the eye (its depth, which the clipping planes cut).
    pub fn depth(&self, x: DVec3) -> f64 {
        (x - self.eye).dot(self.forward)
    }

    /// The near clipping plane's depth.
    pub fn near(&self) -> f64 {
        self.near
    }

    /// The rays of row `py` through the pixels `xs`, appended to `out`: [`PixelRays::ray`] of each,
    /// with the same bits, eight at a time in AVX-512 lanes where the CPU has them (perspective).
    pub fn rays_of_row(&self, py: usize, xs: &[usize], out: &mut Vec<Ray>) {
        #[cfg(target_arch = "x86_64")]
        if self.perspective && self.avx512 {
            for chunk in xs.chunks(8) {
                // SAFETY: the CPU has AVX-512F (checked above).
                unsafe { self.rays_in_lanes(py, chunk, out) };
            }
            return;
        }
        out.extend(xs.iter().map(|&x| self.ray(x, py)));
    }

    /// The ray through pixel centre `(px + 0.5, py + 0.5)` (row 0 at the top), with its clipping
    /// range `[t_near, t_far]` along it.
    pub fn ray(&self, px: usize, py: usize) -> Ray {
        let (f, right, up, h) = (self.forward, self.right, self.up, self.half);
        // Normalised device coordinates in [-1, 1], y up.
        let sx = ((px as f64 + 0.5) / self.width) * 2.0 - 1.0;
        let sy = 1.0 - ((py as f64 + 0.5) / self.height) * 2.0;
        let (origin, dir) = if self.perspective {
            let d = f + right * (sx * h * self.aspect) + up * (sy * h);
            (self.eye, d.normalize())
        } else {
            (self.eye + right * (sx * h * self.aspect) + up * (sy * h), f)
        };
        // Clipping planes are distances along the view axis; convert to distances along the ray.
        let cos = dir.dot(f).max(1e-12);
        Ray { origin, dir, t_near: self.near / cos, t_far: self.far / cos }
    }
}

/// Projects the corners of boxes given in the coordinates of an affine map into pixels
/// ([`PixelRays::box_projector`]): the same values as [`PixelRays::project`] up to rounding.
#[derive(Clone, Copy, Debug)]
pub struct BoxProjector {
    linear: DMat3,
    offset: DVec3,
    scale: [f64; 2],
    center: [f64; 2],
    perspective: bool,
}

impl BoxProjector {
    /// The rectangle `[x0, x1, y0, y1]` (pixel units) spanned by the projections of the box
    /// `lo ..= hi`'s corners, or `None` where a corner is at or behind a perspective eye.
    pub fn rect(&self, lo: DVec3, hi: DVec3) -> Option<[f64; 4]> {
        let base = self.linear * lo + self.offset;
        let edge = [
            self.linear.x_axis * (hi.x - lo.x),
            self.linear.y_axis * (hi.y - lo.y),
            self.linear.z_axis * (hi.z - lo.z),
        ];
        let mut r = [f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY];
        for k in 0..8 {
            let mut v = base;
            for (a, e) in edge.iter().enumerate() {
                if k >> a & 1 != 0 {
                    v += *e;
                }
            }
            let inv = if self.perspective {
                if v.z <= 1e-9 {
                    return None;
                }
                1.0 / v.z
            } else {
                1.0
            };
            let (x, y) = (v.x * inv * self.scale[0] + self.center[0], v.y * inv * self.scale[1] + self.center[1]);
            r = [r[0].min(x), r[1].max(x), r[2].min(y), r[3].max(y)];
        }
        r.iter().all(|c| c.is_finite()).then_some(r)
    }
}

/// A ray in scene space: `origin + t·dir`, `t ∈ [t_near, t_far]`, `dir` of unit length.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Ray {
    /// Origin.
    pub origin: DVec3,
    /// Unit direction.
    pub dir: DVec3,
    /// Start of the visible range.
    pub t_near: f64,
    /// End of the visible range.
    pub t_far: f64,
}

/// Where the volume sits in the scene: scaled and rotated about its world centre, then translated
/// (the seed program's rotation, scale and translation).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Placement {
    /// Rotation angles about x, then y, then z, degrees.
    pub rotate_deg: [f64; 3],
    /// Uniform scale.
    pub scale: f64,
    /// Translation in scene units.
    pub translate: [f64; 3],
}

impl Default for Placement {
    fn default() -> Self {
        Placement { rotate_deg: [0.0; 3], scale: 1.0, translate: [0.0; 3] }
    }
}

impl Placement {
    /// Rotation matrix (x first, then y, then z).
    pub fn rotation(&self) -> DMat3 {
        let [x, y, z] = self.rotate_deg.map(f64::to_radians);
        DMat3::from_quat(DQuat::from_rotation_z(z) * DQuat::from_rotation_y(y) * DQuat::from_rotation_x(x))
    }
    /// Linear part and offset of `scene_from_world`, pivoting about `center_in_world`.
    pub fn scene_from_world(&self, center_in_world: DVec3) -> (DMat3, DVec3) {
        let m = self.rotation() * self.scale;
        let t = center_in_world + DVec3::from_array(self.translate) - m * center_in_world;
        (m, t)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A row's rays in lanes are [`PixelRays::ray`]'s, bit for bit, for cameras from many sides,
    /// fields of view and image shapes, clipped or not, every run of pixels a call takes.
    #[test]
    fn rays_of_a_row_are_the_pixels_rays() {
        let bits = |r: &Ray| {
            (
                r.origin.to_array().map(f64::to_bits),
                r.dir.to_array().map(f64::to_bits),
                r.t_near.to_bits(),
                r.t_far.to_bits(),
            )
        };
        for (k, (az, el, fov)) in
            [(30.0, 20.0, 30.0), (200.0, -70.0, 60.0), (91.0, 89.0, 5.0), (0.0, 0.0, 120.0)].into_iter().enumerate()
        {
            let mut cam =
                Camera::orbit(DVec3::new(1.0, -2.0, 0.5), 7.0, az, el, 1.0, Projection::Perspective { fov_y_deg: fov });
            if k % 2 == 1 {
                cam.near = 3.0;
                cam.far = 12.5;
            }
            let (w, h) = (37 + k * 10, 23 + k * 7);
            let pixels = cam.pixels(w, h);
            for y in 0..h {
                let xs: Vec<usize> = (0..w).filter(|x| (x + y) % (k + 1) != 1).collect();
                let mut got = Vec::new();
                pixels.rays_of_row(y, &xs, &mut got);
                assert_eq!(got.len(), xs.len());
                for (&x, r) in xs.iter().zip(&got) {
                    assert_eq!(bits(r), bits(&pixels.ray(x, y)), "pixel ({x}, {y}), camera {k}");
                }
            }
        }
    }

    #[test]
    fn orbit_fills_ninety_percent() {
        let cam = Camera::orbit(DVec3::ZERO, 10.0, 30.0, 20.0, 1.0, Projection::Perspective { fov_y_deg: 30.0 });
        let d = cam.eye.length();
        assert!((d - 10.0 / 13.5f64.to_radians().sin()).abs() < 1e-9);
        // The top pixel row looks 15° above the axis; the sphere spans asin(R/D) = 13.5°.
        let r = cam.ray(0, 0, 1, 1000);
        let ang = r.dir.angle_between(cam.forward()).to_degrees();
        assert!((ang - 15.0).abs() < 0.05, "{ang}");
    }

    #[test]
    fn clipping_is_along_the_view_axis() {
        let mut cam = Camera::orbit(DVec3::ZERO, 1.0, 0.0, 0.0, 1.0, Projection::Perspective { fov_y_deg: 60.0 });
        cam.near = 2.0;
        let r = cam.ray(0, 0, 10, 10);
        assert!((r.t_near * r.dir.dot(cam.forward()) - 2.0).abs() < 1e-9);
        let up = cam.basis().1;
        assert!(up.z > 0.99);
    }

    #[test]
    fn placement_pivots_about_the_centre() {
        let p = Placement { rotate_deg: [0.0, 0.0, 90.0], scale: 2.0, translate: [1.0, 0.0, 0.0] };
        let c = DVec3::new(5.0, 5.0, 5.0);
        let (m, t) = p.scene_from_world(c);
        assert!(((m * c + t) - (c + DVec3::X)).length() < 1e-12);
        let q = m * (c + DVec3::X) + t;
        assert!((q - (c + DVec3::X + DVec3::Y * 2.0)).length() < 1e-12);
    }
}
