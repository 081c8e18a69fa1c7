//! A ray's path: the chain of straight pieces the kernel marches through (DESIGN.md's interval
//! seam, consumer side). A straight ray is one piece ([`super::Kernel::straight`]); a ray bent by a
//! deformation is a polyline of many, each with its own line in index space and the transform that
//! maps a gradient there to the scene's normal; a renderer that composites slices walks pieces of
//! one sample each. The kernel samples, shades and composites every piece exactly as a straight ray
//! over the same samples, and carries the [`Accumulator`] from one piece to the next.
//!
//! Invariant: piece `i` holds samples `first ..= last` with sample `k` at `origin + direction·(k·step)`
//! in index space and `scene_origin + scene_direction·(k·step)` in the scene, computed in `f32` in
//! that order (so a straight ray cut into pieces at any sample gives the same positions, and the same
//! image bytes on every path, methods `reference` and `old`; `new` takes no coherent segment across
//! a piece's end, so its image changes only within its error bound).

use glam::{Mat3, Vec3, Vec3A};

use super::RenderError;
use super::lanes::RayLine;
use crate::shade::Shading;

/// One straight piece of a ray's path.
#[derive(Clone, Copy, Debug)]
pub struct Piece {
    pub(crate) line: RayLine,
    pub(crate) first: i64,
    pub(crate) last: i64,
    pub(crate) gradient_to_scene: Mat3,
}

/// Sample indices a piece may hold, either way of 0: far beyond any frame's samples per ray
/// ([`super::Scene::check_work`]), and exact in `f32` positions' index arithmetic up to 2²⁴.
const MAX_INDEX: i64 = 1 << 40;

impl Piece {
    /// The piece whose sample `k` (for `first ..= last`) lies at `origin + direction·(k·step)` in
    /// the volume's index space and at `scene_origin + scene_direction·(k·step)` in the scene (where
    /// point lights and the viewer are; the view direction is `−scene_direction`), a gradient in
    /// index space mapping to the scene's normal by `gradient_to_scene`
    /// ([`super::Kernel::gradient_to_scene`] for an undeformed volume).
    ///
    /// Positions outside the volume are clamped to its box, as every sample's are. Errors where a
    /// value is not finite, the step is not positive, or `first > last`.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        origin: Vec3,
        direction: Vec3,
        scene_origin: Vec3,
        scene_direction: Vec3,
        step: f32,
        (first, last): (i64, i64),
        gradient_to_scene: Mat3,
    ) -> Result<Piece, RenderError> {
        let finite = [origin, direction, scene_origin, scene_direction].iter().all(|v| v.is_finite())
            && gradient_to_scene.is_finite();
        if !finite {
            return Err(RenderError::BadPiece("a piece of a ray's path has a coordinate that is not finite".into()));
        }
        if !(step > 0.0 && step.is_finite()) {
            return Err(RenderError::BadPiece(format!("a piece's step must be positive, not {step}")));
        }
        if first > last || first.abs() > MAX_INDEX || last.abs() > MAX_INDEX {
            return Err(RenderError::BadPiece(format!(
                "a piece's samples {first} ..= {last} are empty or beyond ±{MAX_INDEX}"
            )));
        }
        let line = RayLine { o: origin, d: direction, o_scene: scene_origin, d_scene: scene_direction, step };
        Ok(Piece { line, first, last, gradient_to_scene })
    }

    /// The first and last sample index.
    pub fn samples(&self) -> (i64, i64) {
        (self.first, self.last)
    }

    /// Sample `k`'s position in index space and in the scene.
    pub fn at(&self, k: i64) -> (Vec3, Vec3) {
        self.line.at(k)
    }

    /// The index-space displacement of one sample.
    pub fn step_in_index(&self) -> Vec3 {
        self.line.d * self.line.step
    }

    /// The transform of a gradient in index space to the scene's normal.
    pub fn gradient_to_scene(&self) -> Mat3 {
        self.gradient_to_scene
    }

    /// The piece cut at sample `k`: samples `first .. k` and `k ..= last` on the same line, `None`
    /// where either would be empty.
    pub fn split(&self, k: i64) -> Option<(Piece, Piece)> {
        (self.first < k && k <= self.last).then(|| (Piece { last: k - 1, ..*self }, Piece { first: k, ..*self }))
    }
}

/// Colour and transparency accumulated along a ray, front to back: what a piece passes to the
/// next. The colour in one 16-byte vector and the transparency apart: the recurrence is
/// sequential, and packing the two together only adds shuffles to its chain.
///
/// Invariant: the transparency is 1 at the start, only falls, and is exactly 0 once below
/// [`OPAQUE_BELOW`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Accumulator {
    pub(crate) color: Vec3A,
    pub(crate) transparency: f32,
}

/// Transparency below which a ray counts as opaque (T = 0): 2⁻⁶⁴. What it would still let through
/// cannot change a pixel, and carried on it falls into the subnormal floats, whose arithmetic this
/// CPU runs up to a hundred times slower (a ray through opaque material without early termination
/// takes every sample behind it). Every method and path composites so.
pub const OPAQUE_BELOW: f32 = f32::from_bits(63 << 23);

impl Default for Accumulator {
    fn default() -> Self {
        Accumulator::EMPTY
    }
}

impl Accumulator {
    /// Nothing accumulated: no colour, transparency 1.
    pub const EMPTY: Accumulator = Accumulator { color: Vec3A::ZERO, transparency: 1.0 };

    /// The accumulated colour (premultiplied by opacity, background not composited).
    pub fn color(&self) -> [f32; 3] {
        self.color.to_array()
    }

    /// The transparency left, `1 − accumulated opacity`.
    pub fn transparency(&self) -> f32 {
        self.transparency
    }

    /// Colour and transparency as `[r, g, b, T]` (as the SIMD packets carry them).
    pub fn to_array(&self) -> [f32; 4] {
        [self.color.x, self.color.y, self.color.z, self.transparency]
    }

    /// [`Accumulator::to_array`]'s inverse; the transparency is clamped to `[0, 1]`, and 0 below
    /// [`OPAQUE_BELOW`].
    pub fn from_array([r, g, b, t]: [f32; 4]) -> Accumulator {
        let t = if t.is_nan() { 0.0 } else { t.clamp(0.0, 1.0) };
        Accumulator { color: Vec3A::new(r, g, b), transparency: if t < OPAQUE_BELOW { 0.0 } else { t } }
    }

    /// `[r, g, b, T]` taken as they are (from the lanes, which accumulate as [`Accumulator::add`]).
    #[inline(always)]
    pub(crate) fn raw([r, g, b, t]: [f32; 4]) -> Accumulator {
        Accumulator { color: Vec3A::new(r, g, b), transparency: t }
    }

    /// Front to back: adds the shaded colour `diffuse·material + specular` at weight `T·a`, then
    /// `T ← T·(1 − a)`.
    #[inline(always)]
    pub fn add(&mut self, a: f32, shading: &Shading, material: Vec3) {
        self.add_shaded(a, Vec3A::from(shading.diffuse) * Vec3A::from(material) + Vec3A::from(shading.specular));
    }

    /// [`Accumulator::add`] of a colour already shaded.
    #[inline(always)]
    pub fn add_shaded(&mut self, a: f32, shaded: Vec3A) {
        let w = self.transparency * a;
        self.color += shaded * w;
        self.attenuate(1.0 - a);
    }

    /// `T ← T·f`, and 0 below [`OPAQUE_BELOW`].
    #[inline(always)]
    pub fn attenuate(&mut self, f: f32) {
        self.transparency *= f;
        if self.transparency < OPAQUE_BELOW {
            self.transparency = 0.0;
        }
    }
}
