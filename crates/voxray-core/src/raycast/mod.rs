//! The ray caster (SPEC §1, §3): a prepared [`Scene`] and a [`Camera`] give a [`Frame`].
//!
//! Rays are cast per pixel, in bands of rows that `rayon` spreads over threads and that are written
//! into the image in place; a band's rays are cast in groups of one tile's columns, and only where
//! they can meet the volume's box (its outline on the image). Each pixel is computed alone from
//! immutable inputs, so the image is bit-identical for any thread count; the
//! statistics are integer sums and equally deterministic.

mod lanes;
mod march;
mod path;
pub mod sample;

pub use march::{Kernel, MarchScratch, OpacityCorrection};
pub use path::{Accumulator, OPAQUE_BELOW, Piece};

use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::Instant;

use glam::{DMat3, DVec3, Mat3};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::accel::Coding;
use crate::accel::blocks::Blocks;
pub use crate::accel::intervals::Method;
use crate::camera::{Camera, PixelRays, Placement, Ray};
use crate::image::{Image, luminance};
use crate::shade::{Light, Material, Shader};
use crate::transfer::OpacityVolume;
use crate::volume::Geometry;
pub use lanes::Simd;
pub use sample::Interpolation;

/// Settings of one render (SPEC §1).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct RenderSettings {
    /// Sample distance Δs in voxels (default 0.5, the seed's `subSampleNums = 2`).
    pub step: f64,
    /// Reference distance Δs₀ in voxels for which the transfer function's opacity is given (1).
    pub reference_step: f64,
    /// Early ray termination at this accumulated opacity; 1.0 or more disables it (default 0.95).
    pub early_termination: f64,
    /// Background colour, composited behind.
    pub background: [f64; 3],
    /// Gray-scale output (Rec. 709 luminance) instead of RGB.
    pub gray: bool,
    /// Reconstruction filter.
    pub interpolation: Interpolation,
    /// Which samples are taken (SPEC §6).
    pub method: Method,
    /// How coherent segments are composited (method `new`).
    pub segments: SegmentMode,
    /// Which SIMD lanes sample (every path gives the same image bytes).
    #[serde(default)]
    pub simd: Simd,
    /// Ordinary samples the accelerated walk takes, at least, where a code gives an ordinary step
    /// (1 is the dissertation's walk, a code read per ordinary sample). Exact samples, so `old`
    /// stays bit-identical to `reference` for any value; `new` takes fewer segments the longer the
    /// run. `None`, the default, takes [`RenderSettings::minimum_run`]'s choice.
    #[serde(default)]
    pub dense_run: Option<u32>,
    /// Leave out the rays that meet no cell a non-empty voxel touches (methods `old` and `new`;
    /// their pixels are the background either way): on by default, off to compare.
    #[serde(default = "on")]
    pub occupancy: bool,
    /// Leap by how far ahead of each cell space is empty, for the octant of directions a group of
    /// rays shares, rather than by the distance to material in any direction (methods `old` and
    /// `new`; the same samples, image and statistics but for fewer fetches,
    /// [`crate::accel::octant`]): on by default, off to compare. Each octant a render uses costs
    /// about a byte per voxel, made once per coding.
    #[serde(default = "on")]
    pub octant_leaps: bool,
    /// Cast the rays of methods `old` and `new` in packets, a ray in each SIMD lane, where the
    /// lanes weigh their samples (opacity correction exponent ½ or 1) and colour them: on by
    /// default, off to compare with batches of one ray's samples in the lanes. The same image
    /// bytes and statistics either way but for the fetches.
    #[serde(default = "on")]
    pub packets: bool,
    /// The fewest samples (steps of Δs) a coherent segment of method `new` spans (at least 2,
    /// Fig. 4.27's rule): 4 by default, which at the half-voxel step is SPEC §6's `d ≥ 2` voxels.
    /// A segment spares the evaluation of the samples inside it for a code read and a segment's
    /// planning and compositing, which cost about three evaluations in the SIMD lanes, so segments
    /// of two or three samples cost more than they save.
    #[serde(default = "default_shortest_segment")]
    pub shortest_segment: u32,
}

/// The minimum run where rays are cast in packets: a lane
/// reads its next code a round ahead, so a run of one sample costs a packet no wait, and the
/// samples a longer run takes in empty cells after a speck of material each cost a lane's round.
pub const PACKET_DENSE_RUN: u32 = 1;

/// The minimum run where a ray's samples are batched in the lanes (the opacity corrections the
/// packets do not weigh): half a batch, measured best on the BENCH.md scenes; each interval is
/// planned in turn there, and shorter runs plan more of them.
pub const BATCH_DENSE_RUN: u32 = 8;

/// [`RenderSettings::shortest_segment`]'s default.
pub const DEFAULT_SHORTEST_SEGMENT: u32 = 4;

fn default_shortest_segment() -> u32 {
    DEFAULT_SHORTEST_SEGMENT
}

/// The default of a switch that is on unless turned off.
fn on() -> bool {
    true
}

/// How a coherent segment is composited (SPEC §6, future direction 1).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SegmentMode {
    /// Loop over the segment's sub-samples with interpolated opacity (Fig. 4.27).
    #[default]
    Loop,
    /// Closed-form transparency and Simpson emission: constant time per segment (eqs. 4.19–4.22).
    Integrate,
}

impl SegmentMode {
    /// Name as the command line spells it.
    pub fn name(self) -> &'static str {
        match self {
            SegmentMode::Loop => "loop",
            SegmentMode::Integrate => "integrate",
        }
    }
}

impl RenderSettings {
    /// The minimum ordinary run the walk takes: [`RenderSettings::dense_run`] where set, else
    /// [`PACKET_DENSE_RUN`] where the opacity correction's exponent (step / reference step) is ½ or
    /// 1, the cases the packets weigh, and [`BATCH_DENSE_RUN`] for any other. The choice follows the
    /// settings only, not the SIMD path nor [`RenderSettings::packets`], so that every path renders
    /// the same bytes.
    pub fn minimum_run(&self) -> u32 {
        let packets = march::OpacityCorrection::new(self.step, self.reference_step).lanes_weigh().is_some();
        self.dense_run.unwrap_or(if packets { PACKET_DENSE_RUN } else { BATCH_DENSE_RUN })
    }
}

/// Sample distances (and reference distances) a render takes, in voxels: below the lower end the
/// samples say nothing the trilinear field does not say at a hundredth of a voxel, above the upper
/// end a sample falls more than a brick of 64 voxels from the next.
pub const STEP_RANGE: (f64, f64) = (0.01, 64.0);

/// The most samples one ray may take through the volume's box: a million, 600 times what a ray
/// through a 512³ volume takes at the default step.
pub const MAX_SAMPLES_PER_RAY: f64 = (1u64 << 20) as f64;

/// The most samples a frame may take, every ray counted at its longest: 2³⁸, 8192² rays of 4 000
/// samples each. Beyond it a frame runs for hours on an ordinary CPU.
pub const MAX_SAMPLES_PER_FRAME: f64 = (1u64 << 38) as f64;

/// Vertical fields of view a perspective camera may have, degrees.
pub const FOV_RANGE: (f64, f64) = (0.01, 170.0);

/// Uniform scales of the volume in the scene.
pub const SCALE_RANGE: (f64, f64) = (1e-3, 1e3);

/// Why a render would not be done: settings out of range, or more work than a frame may take.
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
pub enum RenderError {
    /// A setting outside its range.
    #[error("{what} is {}; it must be between {} and {}", number(*.value), number(*.lo), number(*.hi))]
    OutOfRange {
        /// The setting.
        what: &'static str,
        /// Its value.
        value: f64,
        /// The smallest value allowed.
        lo: f64,
        /// The largest value allowed.
        hi: f64,
    },
    /// A scene of method `old` or `new` without the coding it walks (or, in a session, asked for
    /// before its classification and coding were prepared).
    #[error("method {0} walks a coding array: prepare one (Coding::build) and give it to the scene")]
    Unprepared(&'static str),
    /// The parts of a scene disagree on the volume's dims.
    #[error("{what} is for {dims:?} voxels but the opacity volume has {opacity:?}")]
    Mismatch {
        /// The part that disagrees.
        what: &'static str,
        /// Its dims.
        dims: [usize; 3],
        /// The opacity volume's.
        opacity: [usize; 3],
    },
    /// The volume's box has no extent: a single voxel, nothing for a ray to cross.
    #[error("the volume is a single voxel ({0}×{1}×{2}); a render needs at least two voxels along some axis")]
    Degenerate(usize, usize, usize),
    /// A ray through the volume's box would take more samples than [`MAX_SAMPLES_PER_RAY`].
    #[error(
        "a ray through the volume would take up to {samples:.0} samples (the box is {voxels:.0} of its shortest \
         voxel edges across, at a step of {step} voxels), more than {MAX_SAMPLES_PER_RAY:.0}; take a larger \
         step or resample the volume (very anisotropic spacing makes the shortest edge tiny)"
    )]
    RayTooLong {
        /// Samples the longest ray takes.
        samples: f64,
        /// The box's diameter in voxel lengths.
        voxels: f64,
        /// The step in voxels.
        step: f64,
    },
    /// The frame's rays would take more samples than [`MAX_SAMPLES_PER_FRAME`].
    #[error(
        "the frame would take up to {samples:.3e} samples ({width}×{height} rays of up to {per_ray:.0}), more than \
         {MAX_SAMPLES_PER_FRAME:.3e}; render a smaller image or take a larger step"
    )]
    FrameTooLarge {
        /// Samples of the whole frame, at most.
        samples: f64,
        /// Image width.
        width: usize,
        /// Image height.
        height: usize,
        /// Samples of the longest ray.
        per_ray: f64,
    },
    /// A piece of a ray's path ([`Piece::new`]) that no ray can take.
    #[error("{0}")]
    BadPiece(String),
}

/// A number as a message shows it: plainly where that is short, in exponent form where not.
fn number(x: f64) -> String {
    if x.is_infinite() {
        return if x > 0.0 { "infinity".into() } else { "−infinity".into() };
    }
    if x == 0.0 || (1e-4..1e9).contains(&x.abs()) { format!("{x}") } else { format!("{x:e}") }
}

/// `value` if it lies in `range`, else the [`RenderError::OutOfRange`] naming `what`.
fn in_range(what: &'static str, value: f64, (lo, hi): (f64, f64)) -> Result<(), RenderError> {
    if (lo..=hi).contains(&value) { Ok(()) } else { Err(RenderError::OutOfRange { what, value, lo, hi }) }
}

impl RenderSettings {
    /// Checks the settings' ranges: the step and reference step within [`STEP_RANGE`], the
    /// early-termination opacity within [0, 1] (1 turns it off), the background's channels within
    /// [0, 1], and the shortest segment at least 2 samples.
    pub fn validate(&self) -> Result<(), RenderError> {
        in_range("the step (voxels)", self.step, STEP_RANGE)?;
        in_range("the reference step (voxels)", self.reference_step, STEP_RANGE)?;
        in_range("the early-termination opacity", self.early_termination, (0.0, 1.0))?;
        for c in self.background {
            in_range("a background channel", c, (0.0, 1.0))?;
        }
        in_range("the shortest segment (samples)", f64::from(self.shortest_segment), (2.0, 4096.0))?;
        if let Some(run) = self.dense_run {
            in_range("the dense run (samples)", f64::from(run), (1.0, 4096.0))?;
        }
        Ok(())
    }
}

/// Checks a camera's projection: a perspective field of view within [`FOV_RANGE`], an orthographic
/// height positive and finite, finite eye, target and up, an eye apart from its target, and near
/// and far planes with `0 ≤ near < far`.
pub fn validate_camera(camera: &Camera) -> Result<(), RenderError> {
    match camera.projection {
        crate::camera::Projection::Perspective { fov_y_deg } => {
            in_range("the field of view (degrees)", fov_y_deg, FOV_RANGE)?
        }
        crate::camera::Projection::Orthographic { height } => {
            in_range("the orthographic view height", height, (f64::MIN_POSITIVE, f64::MAX))?
        }
    }
    for (what, v) in [("the eye", camera.eye), ("the target", camera.target), ("the up vector", camera.up)] {
        for c in v.to_array() {
            in_range(what, c, (-f64::MAX, f64::MAX))?;
        }
    }
    in_range("the distance from eye to target", camera.eye.distance(camera.target), (1e-9, f64::INFINITY))?;
    in_range("the near plane", camera.near, (0.0, f64::MAX))?;
    in_range("the far plane", camera.far, (camera.near.max(0.0) + f64::MIN_POSITIVE, f64::INFINITY))?;
    Ok(())
}

/// Checks a placement: its scale within [`SCALE_RANGE`], finite angles and translation.
pub fn validate_placement(placement: &Placement) -> Result<(), RenderError> {
    in_range("the scale", placement.scale, SCALE_RANGE)?;
    for a in placement.rotate_deg {
        in_range("a rotation angle (degrees)", a, (-1e6, 1e6))?;
    }
    for t in placement.translate {
        in_range("a translation", t, (-f64::MAX, f64::MAX))?;
    }
    Ok(())
}

impl RenderSettings {
    /// The defaults with method `reference`: every sample taken, no coding needed.
    pub fn reference() -> RenderSettings {
        RenderSettings { method: Method::Reference, ..RenderSettings::default() }
    }
}

impl Default for RenderSettings {
    /// The command line's defaults: method `new`, a half-voxel step, early termination at 0.95,
    /// trilinear sampling, the widest SIMD path, packets, octant leaps and occupancy on.
    fn default() -> Self {
        RenderSettings {
            step: 0.5,
            reference_step: 1.0,
            early_termination: 0.95,
            background: [0.0; 3],
            gray: false,
            interpolation: Interpolation::Trilinear,
            method: Method::New,
            segments: SegmentMode::Loop,
            simd: Simd::Auto,
            dense_run: None,
            occupancy: true,
            octant_leaps: true,
            packets: true,
            shortest_segment: DEFAULT_SHORTEST_SEGMENT,
        }
    }
}

/// What a render did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Stats {
    /// Rays cast (one per pixel).
    pub rays: u64,
    /// Rays that met the volume's box.
    pub rays_hit: u64,
    /// Opacity resamplings (SPEC: one trilinear interpolation, with or without a gradient).
    pub samples: u64,
    /// Samples of non-zero opacity, which were shaded.
    pub shaded: u64,
    /// Rays stopped by early termination.
    pub terminated: u64,
    /// Coding-array reads (distance fetches). The SIMD paths walk a batch ahead of compositing, so
    /// after an early termination they count reads the scalar path never makes.
    pub fetches: u64,
    /// Coherent segments composited.
    pub segments: u64,
    /// Samples evaluated, counting those the walk took ahead of an early termination and that were
    /// never composited.
    #[serde(default)]
    pub evaluated: u64,
    /// Points composited: ordinary samples and the sub-samples of coherent segments.
    #[serde(default)]
    pub composited: u64,
    /// Wall-clock time of the render, milliseconds.
    pub time_ms: f64,
}

impl Stats {
    /// Distance fetches per ray that met the volume.
    pub fn fetches_per_ray(&self) -> f64 {
        self.fetches as f64 / self.rays_hit.max(1) as f64
    }
    /// Samples per ray that met the volume.
    pub fn samples_per_ray(&self) -> f64 {
        self.samples as f64 / self.rays_hit.max(1) as f64
    }
    fn add(&mut self, o: &Stats) {
        self.rays += o.rays;
        self.rays_hit += o.rays_hit;
        self.samples += o.samples;
        self.shaded += o.shaded;
        self.terminated += o.terminated;
        self.fetches += o.fetches;
        self.segments += o.segments;
        self.evaluated += o.evaluated;
        self.composited += o.composited;
    }
}

/// A rendered image and its statistics.
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    /// The image.
    pub image: Image,
    /// The statistics.
    pub stats: Stats,
}

/// Where a volume's box lies in the scene.
struct BoxInScene {
    /// Linear part and offset of the scene position of an index-space point.
    scene_from_index: DMat3,
    scene_offset_of_index: DVec3,
    center_in_scene: DVec3,
    /// The corners of the box `[0, dims − 1]`.
    corners: [DVec3; 8],
}

impl BoxInScene {
    fn new(geometry: &Geometry, placement: &Placement) -> BoxInScene {
        let world_from_index = geometry.world_from_index;
        let extent =
            DVec3::new((geometry.dims[0] - 1) as f64, (geometry.dims[1] - 1) as f64, (geometry.dims[2] - 1) as f64);
        let center_in_world = geometry.origin + world_from_index * (extent * 0.5);
        let (scene_from_world, scene_offset) = placement.scene_from_world(center_in_world);
        let scene_from_index: DMat3 = scene_from_world * world_from_index;
        let scene_offset_of_index = scene_from_world * geometry.origin + scene_offset;
        let center_in_scene = scene_from_world * center_in_world + scene_offset;
        let corners: [DVec3; 8] = std::array::from_fn(|k| {
            let c = DVec3::new(
                if k & 1 != 0 { extent.x } else { 0.0 },
                if k & 2 != 0 { extent.y } else { 0.0 },
                if k & 4 != 0 { extent.z } else { 0.0 },
            );
            scene_from_index * c + scene_offset_of_index
        });
        BoxInScene { scene_from_index, scene_offset_of_index, center_in_scene, corners }
    }

    fn radius(&self) -> f64 {
        self.corners.iter().map(|c| c.distance(self.center_in_scene)).fold(0.0, f64::max)
    }
}

/// The centre of a volume's box placed in the scene, and the radius of the sphere about it that
/// holds the box: what [`Scene::center`] and [`Scene::radius`] give, without classifying.
pub fn bounds_in_scene(geometry: &Geometry, placement: &Placement) -> (DVec3, f64) {
    let b = BoxInScene::new(geometry, placement);
    (b.center_in_scene, b.radius())
}

/// Everything a render needs besides the camera, prepared once: the classified volume, where it sits
/// in the scene, lights, material and settings. Immutable and shared by all threads.
pub struct Scene<'a> {
    opacity: &'a OpacityVolume,
    coding: Option<&'a Coding>,
    /// Linear part and offset of `index_from_scene`.
    index_from_scene: (DMat3, DVec3),
    /// Transposed linear part: turns an index-space gradient into a scene-space one.
    gradient_to_scene: Mat3,
    /// Scene length of one voxel (the shortest voxel edge, scaled by the placement).
    voxel_length: f64,
    center_in_scene: DVec3,
    radius_in_scene: f64,
    /// The corners of the volume's box in the scene.
    corners: [DVec3; 8],
    /// Linear part and offset of the scene position of an index-space point.
    scene_from_index: (DMat3, DVec3),
    shader: Shader,
    settings: RenderSettings,
}

impl<'a> Scene<'a> {
    /// Prepares a scene. `geometry` places `opacity`'s voxels in the world; `placement` places the
    /// world in the scene; `coding` is the coding array methods `old` and `new` walk (the
    /// reference takes none).
    ///
    /// Fails where the parts do not fit together — the geometry, the opacity volume and the
    /// coding of different dims, method `old` or `new` without a coding — or the settings are out
    /// of range ([`RenderSettings::validate`]).
    pub fn new(
        opacity: &'a OpacityVolume,
        coding: Option<&'a Coding>,
        geometry: &Geometry,
        placement: &Placement,
        lights: &[Light],
        material: &Material,
        settings: RenderSettings,
    ) -> Result<Scene<'a>, RenderError> {
        settings.validate()?;
        if opacity.dims() != geometry.dims {
            return Err(RenderError::Mismatch { what: "the geometry", dims: geometry.dims, opacity: opacity.dims() });
        }
        match coding {
            Some(c) if c.dims() != opacity.dims() => {
                return Err(RenderError::Mismatch {
                    what: "the coding array",
                    dims: c.dims(),
                    opacity: opacity.dims(),
                });
            }
            None if settings.method != Method::Reference => {
                return Err(RenderError::Unprepared(settings.method.name()));
            }
            _ => {}
        }
        let placed = BoxInScene::new(geometry, placement);
        let radius_in_scene = placed.radius();
        let BoxInScene { scene_from_index, scene_offset_of_index, center_in_scene, corners } = placed;
        // scene = S·(origin + W·index) + s  ⇒  index = (S·W)⁻¹ · (scene − S·origin − s)
        let index_from_scene = scene_from_index.inverse();
        let offset = -(index_from_scene * scene_offset_of_index);
        let m = index_from_scene.as_mat3();
        Ok(Scene {
            opacity,
            coding,
            index_from_scene: (index_from_scene, offset),
            gradient_to_scene: m.transpose(),
            voxel_length: geometry.voxel_length() * placement.scale.abs(),
            center_in_scene,
            radius_in_scene,
            corners,
            scene_from_index: (scene_from_index, scene_offset_of_index),
            shader: Shader::new(lights, material, center_in_scene),
            settings,
        })
    }

    /// Centre of the volume's box in the scene.
    pub fn center(&self) -> DVec3 {
        self.center_in_scene
    }
    /// Radius of the sphere around [`Scene::center`] that holds the volume's box.
    pub fn radius(&self) -> f64 {
        self.radius_in_scene
    }
    /// The settings.
    pub fn settings(&self) -> &RenderSettings {
        &self.settings
    }
    /// Scene distance between samples.
    pub fn step_length(&self) -> f64 {
        self.settings.step * self.voxel_length
    }

    /// Checks that a `width × height` frame of this scene is bounded work: the settings in their
    /// ranges, no ray through the volume's bounding sphere taking more than [`MAX_SAMPLES_PER_RAY`]
    /// samples, and all of them together no more than [`MAX_SAMPLES_PER_FRAME`]. Returns the
    /// samples of the longest ray.
    pub fn check_work(&self, width: usize, height: usize) -> Result<f64, RenderError> {
        self.settings.validate()?;
        if self.radius_in_scene <= 0.0 {
            let [x, y, z] = self.opacity.dims();
            return Err(RenderError::Degenerate(x, y, z));
        }
        let per_ray = (2.0 * self.radius_in_scene / self.step_length()).ceil() + 1.0;
        // NaN (a degenerate scene) counts as too long.
        if per_ray.is_nan() || per_ray > MAX_SAMPLES_PER_RAY {
            let voxels = 2.0 * self.radius_in_scene / self.voxel_length;
            return Err(RenderError::RayTooLong { samples: per_ray, voxels, step: self.settings.step });
        }
        let samples = per_ray * width as f64 * height as f64;
        if samples > MAX_SAMPLES_PER_FRAME {
            return Err(RenderError::FrameTooLarge { samples, width, height, per_ray });
        }
        Ok(per_ray)
    }
}

/// Columns of a group of rays.
const TILE: usize = 16;
/// Rows of a band, cast together as groups of rays.
const GROUP_ROWS: usize = march::GROUP / TILE;
const _: () = assert!(GROUP_ROWS * TILE == march::GROUP);

/// The pixels whose rays can meet the volume's box: per image row, the columns `[x0, x1)` where
/// the convex hull of the box's projected corners lies within two pixels of the row, two pixels
/// wider on either side for rounding; every column when a corner is at or behind a perspective
/// eye. A ray outside its row's span misses the box, since every point of the box projects into
/// the corners' convex hull (for a box wholly in front of the eye).
fn footprint(scene: &Scene, pixels: &PixelRays, width: usize, height: usize) -> Vec<[usize; 2]> {
    const MARGIN: f64 = 2.0;
    let all = vec![[0, width]; height];
    let mut points = Vec::with_capacity(8);
    for c in &scene.corners {
        match pixels.project(*c) {
            Some(p) if p[0].is_finite() && p[1].is_finite() => points.push(p),
            _ => return all,
        }
    }
    let hull = convex_hull(points);
    let clamp = |v: f64| v.clamp(0.0, width as f64) as usize;
    (0..height)
        .map(|y| {
            // The hull's extent in x over the strip of rows within the margin: at its vertices
            // inside the strip and where its edges cross the strip's two edges.
            let (lo, hi) = (y as f64 - MARGIN, y as f64 + MARGIN);
            let (mut x0, mut x1) = (f64::INFINITY, f64::NEG_INFINITY);
            let mut take = |x: f64| {
                x0 = x0.min(x);
                x1 = x1.max(x);
            };
            for (i, a) in hull.iter().enumerate() {
                if (lo..=hi).contains(&a[1]) {
                    take(a[0]);
                }
                let b = hull[(i + 1) % hull.len()];
                let (ya, yb) = (a[1].min(b[1]), a[1].max(b[1]));
                for edge in [lo, hi] {
                    if ya < edge && edge < yb {
                        take(a[0] + (b[0] - a[0]) * (edge - a[1]) / (b[1] - a[1]));
                    }
                }
            }
            if x0 > x1 { [0, 0] } else { [clamp(x0.floor() - MARGIN), clamp(x1.ceil() + MARGIN + 1.0)] }
        })
        .collect()
}

/// The convex hull of `points`, counter-clockwise (Andrew's monotone chain); a lone point or a
/// segment for degenerate input.
fn convex_hull(mut points: Vec<[f64; 2]>) -> Vec<[f64; 2]> {
    points.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
    points.dedup();
    if points.len() < 3 {
        return points;
    }
    let cross = |o: [f64; 2], a: [f64; 2], b: [f64; 2]| (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]);
    let mut hull: Vec<[f64; 2]> = Vec::with_capacity(2 * points.len());
    for pass in [&points[..], &points.iter().rev().copied().collect::<Vec<_>>()[..]] {
        let base = hull.len();
        for &p in pass {
            while hull.len() >= base + 2 && cross(hull[hull.len() - 2], hull[hull.len() - 1], p) <= 0.0 {
                hull.pop();
            }
            hull.push(p);
        }
        hull.pop();
    }
    hull
}

/// The pixels of the footprint whose rays may meet a live block of cells ([`Blocks`]): a bit per
/// pixel, row after row. Every other ray's samples all have opacity 0, so its pixel is the
/// background, as a ray that misses the box gives it; such rays are not cast. Only where a walk by
/// the coding array is asked for (methods `old` and `new`: the reference takes every sample), and
/// only where every block it projects lies in front of the eye (`None` otherwise, as in the inner
/// view). Each block's box of sample positions, half a voxel wider for rounding, projects into the
/// convex hull of its corners' projections, which lies in the rectangle they span; a pixel of
/// margin more. When the whole volume lies beyond the near plane, a ray enters the live blocks
/// from outside them, so the blocks on their boundary suffice ([`Blocks::surface`]).
fn occupancy(scene: &Scene, pixels: &PixelRays, width: usize, height: usize) -> Option<Occupied> {
    const PAD: f64 = 0.5;
    const MARGIN: f64 = 1.0;
    let coding = scene.coding.filter(|_| scene.settings.method != Method::Reference && scene.settings.occupancy)?;
    let blocks = coding.blocks();
    let dims = scene.opacity.dims();
    let (m, offset) = scene.scene_from_index;
    let outside = scene.corners.iter().all(|&c| pixels.depth(c) > pixels.near());
    let list = if outside { blocks.surface() } else { blocks.live() };
    let words = width.div_ceil(64);
    let project = pixels.box_projector(m, offset);
    // Blocks in chunks over the threads, each into a mask of its own, OR-ed together.
    let mark = |mut bits: Vec<u64>, blocks: &[[u32; 3]]| -> Option<Vec<u64>> {
        for &b in blocks {
            let (lo, hi) = Blocks::bounds(b, dims);
            let [x0, x1, y0, y1] =
                project.rect(DVec3::from(lo) - DVec3::splat(PAD), DVec3::from(hi) + DVec3::splat(PAD))?;
            // Pixels from ⌊a⌋ − MARGIN to ⌈b⌉ + MARGIN, by truncations one pixel wider (baseline
            // x86-64 has no rounding instruction: `floor` would be a call).
            let span = |a: f64, b: f64, n: usize| {
                let clamp = |v: f64| v.clamp(0.0, n as f64) as usize;
                clamp(a - MARGIN - 1.0)..clamp(b + MARGIN + 2.0)
            };
            let xs = span(x0, x1, width);
            if xs.is_empty() {
                continue;
            }
            // The words of the columns `xs`: the first and last partly, those between wholly.
            let (wa, wb) = (xs.start / 64, (xs.end - 1) / 64);
            let (low, high) = (!0u64 << (xs.start % 64), !0u64 >> (63 - (xs.end - 1) % 64));
            for y in span(y0, y1, height) {
                let row = &mut bits[y * words..][..words];
                if wa == wb {
                    row[wa] |= low & high;
                } else {
                    row[wa] |= low;
                    row[wa + 1..wb].fill(!0);
                    row[wb] |= high;
                }
            }
        }
        Some(bits)
    };
    let chunk = list.len().div_ceil(rayon::current_num_threads()).max(256);
    let bits = list.par_chunks(chunk).map(|blocks| mark(vec![0u64; words * height], blocks)).reduce(
        || Some(vec![0u64; words * height]),
        |a, b| {
            let (mut a, b) = (a?, b?);
            a.iter_mut().zip(&b).for_each(|(x, y)| *x |= y);
            Some(a)
        },
    )?;
    Some(Occupied { words, bits })
}

/// A bit per pixel ([`occupancy`]).
struct Occupied {
    words: usize,
    bits: Vec<u64>,
}

impl Occupied {
    /// Whether pixel `(x, y)`'s ray is cast.
    #[inline]
    fn has(&self, x: usize, y: usize) -> bool {
        self.bits[y * self.words + x / 64] >> (x % 64) & 1 != 0
    }
}

/// Renders `scene` seen by `camera` into a `width × height` image.
pub fn render(scene: &Scene, camera: &Camera, width: usize, height: usize) -> Frame {
    render_with_progress(scene, camera, width, height, &|_, _| {})
}

/// The bound a render cannot beat: the same rays and sample positions as the reference method,
/// doing only the voxel reads and interpolation a sample needs (the 8-voxel trilinear gather and,
/// where opacity is non-zero, the gradient taps), in the render's order — the same footprint,
/// bands, groups and threads, a group's rays in rounds of 16 consecutive samples each, as
/// [`render`] walks the reference method — and in the SIMD lanes the scene's settings choose (one
/// ray at a time on the scalar path, as it renders). Returns (samples, milliseconds).
pub fn resample_bound(scene: &Scene, camera: &Camera, width: usize, height: usize) -> (u64, f64) {
    let start = Instant::now();
    let kernel = march::Kernel::new(scene);
    let pixels = camera.pixels(width, height);
    let spans = footprint(scene, &pixels, width, height);
    let (samples, sum) = (0..height.div_ceil(GROUP_ROWS))
        .into_par_iter()
        .map_init(march::Scratch::default, |scratch, band| {
            let (y0, y1) = (band * GROUP_ROWS, (band * GROUP_ROWS + GROUP_ROWS).min(height));
            let (mut n, mut sum) = (0u64, 0.0f32);
            band_groups(&pixels, &spans[y0..y1], None, y0, |rays, _| {
                let (k, s) = if kernel.simd() == Simd::Scalar {
                    rays.iter().map(|r| kernel.resample_ray(r, scratch)).fold((0, 0.0), |a, b| (a.0 + b.0, a.1 + b.1))
                } else {
                    kernel.resample_group(rays, scratch)
                };
                n += k;
                sum += s;
            });
            (n, sum)
        })
        .reduce(|| (0, 0.0), |a, b| (a.0 + b.0, a.1 + b.1));
    std::hint::black_box(sum);
    (samples, start.elapsed().as_secs_f64() * 1e3)
}

thread_local! {
    /// Each thread's group scratch, kept from render to render.
    static SCRATCH: std::cell::RefCell<Box<march::GroupScratch>> = std::cell::RefCell::default();
    /// Each thread's packet scratch and a band's rays, their pixels and results.
    #[allow(clippy::type_complexity)]
    static PACKETS: std::cell::RefCell<(march::PacketScratch, Vec<Ray>, Vec<(usize, usize)>, Vec<[f32; 4]>)> =
        std::cell::RefCell::default();
}

/// Casts the rays of the band of rows from `y0` whose pixels are `px`, each row at the columns of
/// its span that `occupied` (where there is one) keeps, into `px`.
#[allow(clippy::too_many_arguments)]
fn cast_band(
    kernel: &march::Kernel,
    pixels: &PixelRays,
    spans: &[[usize; 2]],
    occupied: Option<&Occupied>,
    y0: usize,
    width: usize,
    px: &mut [[f32; 4]],
    stats: &mut Stats,
) {
    if kernel.simd() == Simd::Scalar {
        band_groups(pixels, spans, occupied, y0, |rays, at| {
            let leap_codes = kernel.octant_codes(rays);
            for (ray, &(y, x)) in rays.iter().zip(at) {
                px[(y - y0) * width + x] = kernel.cast_one(ray, stats, leap_codes);
            }
        });
        return;
    }
    if kernel.casts_packets() {
        PACKETS.with_borrow_mut(|(scratch, rays, at, out)| {
            // The band's groups, cast together while they leap by the same codes (a group's
            // octant's where its rays share one, as in `cast_group`).
            let mut cast = |codes: Option<&[u8]>, rays: &mut Vec<Ray>, at: &mut Vec<(usize, usize)>| {
                out.resize(rays.len(), [0.0; 4]);
                kernel.cast_packet(rays, codes, stats, scratch, out);
                for (&(y, x), p) in at.iter().zip(out.iter()) {
                    px[(y - y0) * width + x] = *p;
                }
                rays.clear();
                at.clear();
            };
            rays.clear();
            at.clear();
            let mut codes = None;
            band_groups(pixels, spans, occupied, y0, |r, a| {
                let these = kernel.octant_codes(r);
                if !rays.is_empty() && these.map(<[u8]>::as_ptr) != codes.map(<[u8]>::as_ptr) {
                    cast(codes, rays, at);
                }
                codes = these;
                rays.extend_from_slice(r);
                at.extend_from_slice(a);
            });
            if !rays.is_empty() {
                cast(codes, rays, at);
            }
        });
        return;
    }
    SCRATCH.with_borrow_mut(|scratch| {
        scratch.start_band();
        let mut out = [[0.0f32; 4]; march::GROUP];
        band_groups(pixels, spans, occupied, y0, |rays, at| {
            kernel.cast_group(rays, stats, scratch, &mut out[..rays.len()]);
            for (&(y, x), p) in at.iter().zip(&out) {
                px[(y - y0) * width + x] = *p;
            }
        });
    });
}

/// The groups of rays of the band of rows from `y0` (each row at the columns of its span that
/// `occupied`, where there is one, keeps): the band's rows at one `TILE`-wide range of columns,
/// left to right. Calls `each(rays, at)` with a group's rays, row after row, and each ray's pixel
/// `(y, x)`.
fn band_groups(
    pixels: &PixelRays,
    spans: &[[usize; 2]],
    occupied: Option<&Occupied>,
    y0: usize,
    mut each: impl FnMut(&[Ray], &[(usize, usize)]),
) {
    // The rows that have rays to cast, each with its span of columns.
    let rows = || spans.iter().enumerate().filter(|(_, [a, b])| a < b).map(|(r, &s)| (y0 + r, s));
    let (Some(first), Some(last)) = (rows().map(|(_, [a, _])| a).min(), rows().map(|(_, [_, b])| b).max()) else {
        return;
    };
    let mut rays = Vec::with_capacity(march::GROUP);
    let mut at = Vec::with_capacity(march::GROUP);
    let mut xs = Vec::with_capacity(TILE);
    let mut x = first;
    while x < last {
        let end = (x - x % TILE + TILE).min(last);
        rays.clear();
        at.clear();
        for (y, [a, b]) in rows() {
            xs.clear();
            xs.extend((a.max(x)..b.min(end)).filter(|&x| occupied.is_none_or(|o| o.has(x, y))));
            pixels.rays_of_row(y, &xs, &mut rays);
            at.extend(xs.iter().map(|&x| (y, x)));
        }
        if !rays.is_empty() {
            each(&rays, &at);
        }
        x = end;
    }
}

/// [`render`], calling `progress(bands_done, bands_total)` as bands of rows finish (from any thread).
pub fn render_with_progress(
    scene: &Scene,
    camera: &Camera,
    width: usize,
    height: usize,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Frame {
    let never = AtomicBool::new(false);
    render_cancellable(scene, camera, width, height, progress, &never)
        .unwrap_or_else(|| Frame { image: Image::new(width, height), stats: Stats::default() })
}

/// [`render_with_progress`] that stops when `cancel` is set: each band checks it before its rays
/// are cast, so a render stops within a band's time of the flag; a cancelled render returns
/// `None` (no partial frame). The frame of a render that was not cancelled is the same as
/// [`render`]'s.
pub fn render_cancellable(
    scene: &Scene,
    camera: &Camera,
    width: usize,
    height: usize,
    progress: &(dyn Fn(usize, usize) + Sync),
    cancel: &AtomicBool,
) -> Option<Frame> {
    let start = Instant::now();
    let kernel = march::Kernel::new(scene);
    let pixels = camera.pixels(width, height);
    let spans = footprint(scene, &pixels, width, height);
    let occupied = occupancy(scene, &pixels, width, height);
    // The octants' leap codes the frame's corner rays need, side by side (others are made when a
    // group first asks).
    if width > 0 && height > 0 {
        let corners = [(0, 0), (width - 1, 0), (0, height - 1), (width - 1, height - 1)];
        kernel.prepare_octants(&corners.map(|(x, y)| pixels.ray(x, y)));
    }
    // Pixels outside the footprint miss the volume, and those outside the occupied blocks' meet
    // only opacity 0: background, without a ray.
    let mut image = Image::filled(width, height, kernel.miss());
    let bands = height.div_ceil(GROUP_ROWS);
    let done = AtomicUsize::new(0);
    // Bands of `GROUP_ROWS` rows, written in place; a band's groups are its `TILE`-wide columns,
    // cast from left to right with one scratch (reset per band, so that a band's batches, and the
    // statistics that count them, do not depend on the bands a thread did before).
    let stats = image
        .pixels_mut()
        .par_chunks_mut(width * GROUP_ROWS)
        .enumerate()
        .map(|(band, px)| {
            let (y0, y1) = (band * GROUP_ROWS, (band * GROUP_ROWS + GROUP_ROWS).min(height));
            let mut stats = Stats::default();
            if cancel.load(Ordering::Relaxed) {
                return stats;
            }
            cast_band(&kernel, &pixels, &spans[y0..y1], occupied.as_ref(), y0, width, px, &mut stats);
            // Every pixel is a ray cast (`begin` counted those in the spans).
            stats.rays = px.len() as u64;
            progress(done.fetch_add(1, Ordering::Relaxed) + 1, bands);
            stats
        })
        .reduce(Stats::default, |mut a, b| {
            a.add(&b);
            a
        });
    finish(scene, image, stats, start, cancel)
}

/// A frame from a render's image and statistics: gray where the settings say, timed; `None` where
/// the render was cancelled.
fn finish(scene: &Scene, mut image: Image, mut stats: Stats, start: Instant, cancel: &AtomicBool) -> Option<Frame> {
    if cancel.load(Ordering::Relaxed) {
        return None;
    }
    if scene.settings.gray {
        for p in image.pixels_mut() {
            let l = luminance(p);
            *p = [l, l, l, p[3]];
        }
    }
    stats.time_ms = start.elapsed().as_secs_f64() * 1e3;
    Some(Frame { image, stats })
}

/// A ray's path as a renderer that bends or cuts rays makes it: `path(kernel, ray, pieces)` pushes
/// the pieces of pixel ray `ray`'s path onto `pieces`, in order from the eye (none where the ray
/// meets nothing). [`Kernel::straight`] gives the straight ray's one piece.
pub type PathOf<'p> = dyn Fn(&Kernel, &Ray, &mut Vec<Piece>) + Sync + 'p;

/// Renders `scene` seen by `camera` with every pixel's ray marched along the path `path` makes
/// of it (a deformed volume's polylines, for instance): bands of rows over threads as [`render`]
/// does, each band's paths cast together on the kernel's fastest path ([`Kernel::march_many`]),
/// each pixel its path's colour over the background. Every pixel's path is asked for (a bent
/// ray may meet the volume where its straight ray does not). With straight paths it gives
/// [`render`]'s image bytes. Cancelled as [`render_cancellable`] is, between bands.
pub fn render_paths(
    scene: &Scene,
    camera: &Camera,
    (width, height): (usize, usize),
    path: &PathOf,
    progress: &(dyn Fn(usize, usize) + Sync),
    cancel: &AtomicBool,
) -> Result<Option<Frame>, RenderError> {
    let start = Instant::now();
    let kernel = march::Kernel::new(scene);
    let pixels = camera.pixels(width, height);
    let mut image = Image::new(width, height);
    let bands = height.div_ceil(GROUP_ROWS);
    let done = AtomicUsize::new(0);
    let stats = image
        .pixels_mut()
        .par_chunks_mut(width.max(1) * GROUP_ROWS)
        .enumerate()
        .map_init(
            || (MarchScratch::default(), Vec::new(), Vec::new(), Vec::new()),
            |(scratch, pieces, ends, accs), (band, px)| {
                let mut stats = Stats::default();
                if cancel.load(Ordering::Relaxed) {
                    return Ok(stats);
                }
                pieces.clear();
                ends.clear();
                for (i, _) in px.iter().enumerate() {
                    let (x, y) = (i % width, band * GROUP_ROWS + i / width);
                    path(&kernel, &pixels.ray(x, y), pieces);
                    ends.push(pieces.len());
                }
                let paths: Vec<&[Piece]> =
                    (0..ends.len()).map(|i| &pieces[if i == 0 { 0 } else { ends[i - 1] }..ends[i]]).collect();
                accs.clear();
                accs.resize(px.len(), Accumulator::EMPTY);
                kernel.march_many(&paths, accs, &mut stats, scratch)?;
                for (p, acc) in px.iter_mut().zip(accs.iter()) {
                    *p = kernel.over_background(acc);
                }
                stats.rays = px.len() as u64;
                stats.rays_hit = paths.iter().filter(|p| !p.is_empty()).count() as u64;
                progress(done.fetch_add(1, Ordering::Relaxed) + 1, bands);
                Ok(stats)
            },
        )
        .try_reduce(Stats::default, |mut a, b| {
            a.add(&b);
            Ok(a)
        })?;
    Ok(finish(scene, image, stats, start, cancel))
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use crate::camera::Projection;

    /// The minimum run follows the step (packets at ½ and 1 of the reference step, batches at any
    /// other), a set value wins, and settings stored before it was optional still read.
    #[test]
    fn the_minimum_run_follows_the_step_unless_set() {
        let s = RenderSettings::default();
        assert_eq!(s.minimum_run(), PACKET_DENSE_RUN);
        assert_eq!(RenderSettings { step: 1.0, ..s }.minimum_run(), PACKET_DENSE_RUN);
        assert_eq!(RenderSettings { step: 0.25, ..s }.minimum_run(), BATCH_DENSE_RUN);
        assert_eq!(RenderSettings { step: 0.8, reference_step: 1.6, ..s }.minimum_run(), PACKET_DENSE_RUN);
        assert_eq!(RenderSettings { step: 0.25, dense_run: Some(3), ..s }.minimum_run(), 3);
        let mut json = serde_json::to_value(s).unwrap();
        assert_eq!(json["dense_run"], serde_json::Value::Null);
        json["dense_run"] = 8.into();
        assert_eq!(serde_json::from_value::<RenderSettings>(json.clone()).unwrap().minimum_run(), 8);
        json.as_object_mut().unwrap().remove("dense_run");
        assert_eq!(serde_json::from_value::<RenderSettings>(json).unwrap().dense_run, None);
    }

    /// Every pixel left out of the footprint has a ray that misses the volume's box, for cameras
    /// near and far, perspective and orthographic, with the box off-centre; and the footprint is
    /// tight.
    #[test]
    fn pixels_outside_the_footprint_miss_the_box() {
        let dims = [9, 6, 13];
        let o = OpacityVolume::from_parts(
            dims,
            vec![1000; 9 * 6 * 13],
            crate::transfer::VoxelColor::ByOpacity { semi: [1.0; 3], opaque: [1.0; 3] },
        );
        let v = crate::Volume::from_scalars(dims, crate::Scalars::U8(vec![0; 9 * 6 * 13])).unwrap();
        let scene = Scene::new(
            &o,
            None,
            &v.geometry(),
            &Placement::default(),
            &[],
            &Material::default(),
            RenderSettings::reference(),
        )
        .unwrap();
        let kernel = march::Kernel::new(&scene);
        let (w, h) = (161, 127);
        let (mut culled, mut kept, mut missed_inside) = (0, 0, 0);
        for (az, el, zoom, perspective) in
            [(30.0, 20.0, 1.0, true), (200.0, -60.0, 3.0, true), (90.0, 10.0, 0.4, false), (10.0, 85.0, 2.0, false)]
        {
            let p = if perspective {
                Projection::Perspective { fov_y_deg: 40.0 }
            } else {
                Projection::Orthographic { height: 1.0 }
            };
            let mut cam = Camera::orbit(scene.center(), scene.radius(), az, el, zoom, p);
            cam.target += DVec3::new(0.3, -0.2, 0.1) * scene.radius();
            let pixels = cam.pixels(w, h);
            let spans = footprint(&scene, &pixels, w, h);
            for (y, &[x0, x1]) in spans.iter().enumerate() {
                for x in 0..w {
                    let hit = kernel.range(&pixels.ray(x, y)).is_some();
                    if (x0..x1).contains(&x) {
                        kept += 1;
                        missed_inside += !hit as usize;
                        continue;
                    }
                    culled += 1;
                    assert!(!hit, "pixel ({x}, {y}) outside its row's span {x0}..{x1} meets the box");
                }
            }
        }
        assert!(culled > 1000, "the footprint culled only {culled} pixels");
        // The spans follow the box's outline, not a rectangle around it: few rays in them miss
        // (those within the rounding margin of the outline: 6 % here, 12 % with each row's span
        // widened to the rectangle around them all).
        assert!(missed_inside * 10 < kept, "{missed_inside} of {kept} rays in the spans miss the box");
    }

    /// The resampling bound takes exactly the reference method's samples (no early termination),
    /// on every SIMD path: the same rays, bands and groups, each ray's samples all taken once.
    #[test]
    fn the_bound_resamples_the_reference_samples() {
        let dims = [23, 17, 29];
        let n: usize = dims.iter().product();
        // Some voxels empty, so that some batches have no lit lane.
        let op: Vec<u16> = (0..n).map(|i| if i % 7 < 3 { 0 } else { (i * 977 % 60000) as u16 }).collect();
        let o = OpacityVolume::from_parts(
            dims,
            op,
            crate::transfer::VoxelColor::ByOpacity { semi: [0.2, 0.4, 0.6], opaque: [1.0; 3] },
        );
        let v = crate::Volume::from_scalars(dims, crate::Scalars::U8(vec![0; n])).unwrap();
        let lights = [Light::Directional { towards: [0.3, 0.5, 0.8], color: [1.0; 3] }];
        for simd in [Simd::Scalar, Simd::Avx2, Simd::Avx512] {
            let settings =
                RenderSettings { method: Method::Reference, early_termination: 1.0, simd, ..Default::default() };
            let scene =
                Scene::new(&o, None, &v.geometry(), &Placement::default(), &lights, &Material::default(), settings)
                    .unwrap();
            let cam = Camera::orbit(
                scene.center(),
                scene.radius(),
                40.0,
                25.0,
                1.3,
                Projection::Perspective { fov_y_deg: 30.0 },
            );
            let (w, h) = (70, 45);
            let frame = render(&scene, &cam, w, h);
            let (samples, _) = resample_bound(&scene, &cam, w, h);
            assert!(frame.stats.samples > 10_000, "{} samples", frame.stats.samples);
            assert_eq!(samples, frame.stats.samples, "{}: the bound's samples", simd.name());
        }
    }
}
