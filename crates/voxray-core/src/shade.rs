//! Lights, material and Phong shading (SPEC §3, dissertation eqs. 2.28–2.31).
//!
//! Invariant: shading is a pure function of the sample (normal, position, view direction); where the
//! gradient is zero the diffuse and specular terms are zero, and every result is finite.
//!
//! A specular term below 2⁻¹⁰⁰ is taken as zero: `V·R` must exceed `Shader::specular_floor`. Its
//! powers would otherwise fall into the subnormal floats, whose arithmetic this CPU runs up to a
//! hundred times slower, for light no image can show.

use glam::{DVec3, Vec3};
use serde::{Deserialize, Serialize};

/// A light in scene space.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase")]
pub enum Light {
    /// Light from a direction (at infinity).
    Directional {
        /// Direction towards the light.
        towards: [f64; 3],
        /// RGB intensity.
        color: [f64; 3],
    },
    /// A point light with inverse-square falloff, normalised to intensity `color` at distance
    /// `reference_distance` (the volume centre's distance, unless set).
    Point {
        /// Position in scene space.
        position: [f64; 3],
        /// RGB intensity at the reference distance.
        color: [f64; 3],
        /// Distance at which the intensity is `color`; 0 = the distance to the volume centre.
        #[serde(default)]
        reference_distance: f64,
    },
}

/// Phong material (BENCH.md: ka 0.3, kd 0.6, ks 0.3, shininess 20).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Material {
    /// Ambient coefficient.
    pub ambient: f64,
    /// Diffuse coefficient.
    pub diffuse: f64,
    /// Specular coefficient.
    pub specular: f64,
    /// Specular exponent.
    pub shininess: f64,
}

impl Default for Material {
    fn default() -> Self {
        Material { ambient: 0.3, diffuse: 0.6, specular: 0.3, shininess: 20.0 }
    }
}

/// A light prepared for the kernel (f32, directions normalised).
#[derive(Clone, Copy, Debug)]
pub(crate) enum KernelLight {
    Directional { towards: Vec3, color: Vec3 },
    Point { position: Vec3, color: Vec3, ref_dist2: f32 },
}

/// Lighting prepared for one render: Phong with the scene's lights and material, in `f32`, as
/// every renderer shades a sample.
#[derive(Clone, Debug)]
pub struct Shader {
    pub(crate) lights: Vec<KernelLight>,
    pub(crate) ka: f32,
    pub(crate) kd: f32,
    pub(crate) ks: f32,
    pub(crate) shininess: f32,
    /// `V·R` at and below which the specular term is zero: `2^(−100 / shininess)`, so that
    /// `(V·R)^shininess` and every power repeated squaring takes on the way stay at or above
    /// 2⁻¹⁰⁰ (0 for a shininess of 0 or less, whose powers do not fall).
    pub(crate) specular_floor: f32,
}

/// The two terms a sample's colour is made of: `(ambient + diffuse)` multiplies the material colour,
/// `specular` is added as light colour.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Shading {
    /// Ambient plus diffuse light: multiplies the material colour.
    pub diffuse: Vec3,
    /// Specular light: added.
    pub specular: Vec3,
}

impl Shader {
    /// The shader of `lights` and `material` for a volume centred at `volume_center` in the scene
    /// (where a point light's distance is measured from).
    pub fn new(lights: &[Light], material: &Material, volume_center: DVec3) -> Shader {
        let v3 = |a: [f64; 3]| Vec3::new(a[0] as f32, a[1] as f32, a[2] as f32);
        let lights = lights
            .iter()
            .map(|l| match *l {
                Light::Directional { towards, color } => {
                    KernelLight::Directional { towards: v3(towards).normalize_or_zero(), color: v3(color) }
                }
                Light::Point { position, color, reference_distance } => {
                    let d = if reference_distance > 0.0 {
                        reference_distance
                    } else {
                        DVec3::from_array(position).distance(volume_center).max(1e-6)
                    };
                    KernelLight::Point { position: v3(position), color: v3(color), ref_dist2: (d * d) as f32 }
                }
            })
            .collect();
        Shader {
            lights,
            ka: material.ambient as f32,
            kd: material.diffuse as f32,
            ks: material.specular as f32,
            shininess: material.shininess as f32,
            specular_floor: specular_floor(material.shininess as f32),
        }
    }

    /// The specular exponent when it is a whole number up to 128 (the usual case), which
    /// [`Shader::specular_power`] takes by repeated squaring.
    pub(crate) fn whole_power(&self) -> Option<u32> {
        let n = self.shininess;
        (n.fract() == 0.0 && (0.0..=128.0).contains(&n)).then_some(n as u32)
    }

    /// `x^shininess`: by repeated squaring for whole exponents up to 128 (several times cheaper than
    /// `powf`), `powf` otherwise.
    #[inline]
    fn specular_power(&self, x: f32) -> f32 {
        match self.whole_power() {
            Some(mut e) => {
                // Squared only while a bit is left, so no power beyond `x^e` is taken.
                let (mut base, mut acc) = (x, 1.0f32);
                while e > 0 {
                    if e & 1 == 1 {
                        acc *= base;
                    }
                    e >>= 1;
                    if e > 0 {
                        base *= base;
                    }
                }
                acc
            }
            None => x.powf(self.shininess),
        }
    }

    /// Phong at a sample. `gradient` is the opacity gradient in scene space (pointing into the
    /// material), `view` the unit direction from the sample towards the eye.
    #[inline]
    #[allow(clippy::neg_cmp_op_on_partial_ord)] // `!(x > eps)` also catches NaN
    pub fn shade(&self, gradient: Vec3, pos: Vec3, view: Vec3) -> Shading {
        let ambient = Vec3::splat(self.ka);
        let len2 = gradient.length_squared();
        if !(len2 > 1e-20) {
            return Shading { diffuse: ambient, specular: Vec3::ZERO };
        }
        // The surface normal points out of the material: against the opacity gradient.
        let n = -gradient * len2.sqrt().recip();
        let mut diffuse = ambient;
        let mut specular = Vec3::ZERO;
        for l in &self.lights {
            let (to_light, intensity) = match *l {
                KernelLight::Directional { towards, color } => (towards, color),
                KernelLight::Point { position, color, ref_dist2 } => {
                    let d = position - pos;
                    let dist2 = d.length_squared().max(1e-12);
                    (d * dist2.sqrt().recip(), color * (ref_dist2 / dist2))
                }
            };
            let ndl = n.dot(to_light);
            if ndl > 0.0 {
                diffuse += intensity * (self.kd * ndl);
                let r = n * (2.0 * ndl) - to_light;
                let vdr = view.dot(r);
                if vdr > self.specular_floor {
                    specular += intensity * (self.ks * self.specular_power(vdr));
                }
            }
        }
        Shading { diffuse, specular }
    }
}

/// [`Shader::specular_floor`] for a specular exponent.
fn specular_floor(shininess: f32) -> f32 {
    if shininess > 0.0 { (-100.0 / f64::from(shininess)).exp2() as f32 } else { 0.0 }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn headlight() -> Shader {
        let l = Light::Directional { towards: [0.0, 0.0, 1.0], color: [1.0; 3] };
        Shader::new(&[l], &Material::default(), DVec3::ZERO)
    }

    #[test]
    fn facing_the_light_gives_full_phong() {
        // Material below the surface: opacity grows towards -z, the normal is +z.
        let s = headlight().shade(Vec3::new(0.0, 0.0, -2.0), Vec3::ZERO, Vec3::Z);
        assert!((s.diffuse - Vec3::splat(0.9)).length() < 1e-6);
        assert!((s.specular - Vec3::splat(0.3)).length() < 1e-6);
    }

    #[test]
    fn whole_exponents_match_powf() {
        let sh = headlight();
        for x in [0.0f32, 0.3, 0.77, 0.999, 1.0] {
            assert!((sh.specular_power(x) - x.powf(20.0)).abs() < 1e-6, "{x}");
        }
    }

    /// Above the floor the specular term is a normal float of at least `ks·2⁻¹⁰¹`, and so is every
    /// power repeated squaring takes on the way; at and below it the term is zero.
    #[test]
    fn the_specular_term_stays_out_of_the_subnormals() {
        let light = Light::Directional { towards: [0.0, 0.0, 1.0], color: [1.0; 3] };
        for shininess in [1.0, 7.0, 20.0, 64.0, 128.0, 37.5, 300.0] {
            let sh = Shader::new(&[light], &Material { shininess, ..Material::default() }, DVec3::ZERO);
            let floor = sh.specular_floor;
            assert!(floor > 0.0 && floor < 1.0, "{shininess}: {floor}");
            let least = (-101.0f32).exp2();
            let above = f32::from_bits(floor.to_bits() + 1);
            assert!(sh.specular_power(above) >= least, "{shininess}");
            if let Some(e) = sh.whole_power() {
                // Every power 2^j up to the exponent's highest bit, as the squaring takes them.
                let mut base = above;
                for _ in 1..(u32::BITS - e.leading_zeros()) {
                    base *= base;
                    assert!(base >= least, "{shininess}");
                }
            }
            // The normal +z reflects the light into +z; the view at angle θ has V·R = cos θ.
            for i in 0..=2000 {
                let t = i as f32 / 2000.0 * std::f32::consts::FRAC_PI_2;
                let view = Vec3::new(t.sin(), 0.0, t.cos());
                let s = sh.shade(Vec3::new(0.0, 0.0, -1.0), Vec3::ZERO, view).specular.x;
                let vdr = view.dot(Vec3::Z);
                if vdr > floor {
                    assert!(s >= sh.ks * least, "{shininess} at {vdr}: {s}");
                } else {
                    assert_eq!(s, 0.0, "{shininess} at {vdr}");
                }
            }
        }
    }

    #[test]
    fn zero_gradient_is_ambient_only() {
        let s = headlight().shade(Vec3::ZERO, Vec3::ZERO, Vec3::Z);
        assert_eq!(s, Shading { diffuse: Vec3::splat(0.3), specular: Vec3::ZERO });
    }

    #[test]
    fn point_light_falls_off_with_distance_squared() {
        let l = Light::Point { position: [0.0, 0.0, 10.0], color: [1.0; 3], reference_distance: 10.0 };
        let sh = Shader::new(&[l], &Material { specular: 0.0, ambient: 0.0, ..Material::default() }, DVec3::ZERO);
        let g = Vec3::new(0.0, 0.0, -1.0);
        let near = sh.shade(g, Vec3::ZERO, Vec3::Z).diffuse.x;
        let far = sh.shade(g, Vec3::new(0.0, 0.0, -10.0), Vec3::Z).diffuse.x;
        assert!((near / far - 4.0).abs() < 1e-4, "{near} {far}");
    }
}
