//! A render's settings, their ranges and defaults, and the errors of a render's configuration.

use serde::{Deserialize, Serialize};

use super::{Interpolation, Method, Simd, march};
use crate::camera::{Camera, Placement};

/// Settings of one render (SPEC §1): what every renderer takes, the renderer, and what the ray
/// caster alone takes.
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
    /// Which SIMD lanes sample (every path gives the same image bytes).
    #[serde(default)]
    pub simd: Simd,
    /// Which renderer makes the image (in JSON: `"method": "new"`).
    #[serde(rename = "method")]
    pub renderer: Renderer,
    /// What the ray caster alone takes (in JSON: beside the shared settings).
    #[serde(flatten)]
    pub ray: RayCasting,
}

/// The renderer a render takes. Every renderer renders a scene with the shared settings; each
/// variant carries what it alone chooses.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Renderer {
    /// The ray caster, cutting rays into intervals by `Method` (SPEC §6).
    RayCaster(Method),
}

impl Renderer {
    /// Name as the command line spells it (a ray caster's: its method's).
    pub fn name(self) -> &'static str {
        match self {
            Renderer::RayCaster(m) => m.name(),
        }
    }
    /// Parses a command-line name.
    pub fn parse(s: &str) -> Option<Renderer> {
        Method::parse(s).map(Renderer::RayCaster)
    }
}

/// What the ray caster alone takes: how its walk cuts rays and which fast paths cast them.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct RayCasting {
    /// How coherent segments are composited (method `new`).
    pub segments: SegmentMode,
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

impl Default for RayCasting {
    /// Coherent segments by loop, packets, octant leaps and occupancy on, the walk's own runs.
    fn default() -> Self {
        RayCasting {
            segments: SegmentMode::Loop,
            dense_run: None,
            occupancy: true,
            octant_leaps: true,
            packets: true,
            shortest_segment: DEFAULT_SHORTEST_SEGMENT,
        }
    }
}

/// The minimum run where rays are cast in packets: a lane
/// reads its next code a round ahead, so a run of one sample costs a packet no wait, and the
/// samples a longer run takes in empty cells after a speck of material each cost a lane's round.
pub const PACKET_DENSE_RUN: u32 = 1;

/// The minimum run where a ray's samples are batched in the lanes (the opacity corrections the
/// packets do not weigh): half a batch, measured best on the BENCH.md scenes; each interval is
/// planned in turn there, and shorter runs plan more of them.
pub const BATCH_DENSE_RUN: u32 = 8;

/// [`RayCasting::shortest_segment`]'s default.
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
    /// The minimum ordinary run the walk takes: [`RayCasting::dense_run`] where set, else
    /// [`PACKET_DENSE_RUN`] where the opacity correction's exponent (step / reference step) is ½ or
    /// 1, the cases the packets weigh, and [`BATCH_DENSE_RUN`] for any other. The choice follows the
    /// settings only, not the SIMD path nor [`RayCasting::packets`], so that every path renders
    /// the same bytes.
    pub fn minimum_run(&self) -> u32 {
        let packets = march::OpacityCorrection::new(self.step, self.reference_step).lanes_weigh().is_some();
        self.ray.dense_run.unwrap_or(if packets { PACKET_DENSE_RUN } else { BATCH_DENSE_RUN })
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
    /// A piece of a ray's path ([`Piece::new`](super::Piece::new)) that no ray can take.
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
        in_range("the shortest segment (samples)", f64::from(self.ray.shortest_segment), (2.0, 4096.0))?;
        if let Some(run) = self.ray.dense_run {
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
        RenderSettings::with_method(Method::Reference)
    }

    /// The defaults with the ray caster's method `method`.
    pub fn with_method(method: Method) -> RenderSettings {
        RenderSettings { renderer: Renderer::RayCaster(method), ..RenderSettings::default() }
    }

    /// The ray caster's method (every renderer so far is the ray caster).
    pub fn method(&self) -> Method {
        match self.renderer {
            Renderer::RayCaster(m) => m,
        }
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
            simd: Simd::Auto,
            renderer: Renderer::RayCaster(Method::New),
            ray: RayCasting::default(),
        }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    /// The minimum run follows the step (packets at ½ and 1 of the reference step, batches at any
    /// other), a set value wins, and settings stored before it was optional still read.
    #[test]
    fn the_minimum_run_follows_the_step_unless_set() {
        let s = RenderSettings::default();
        assert_eq!(s.minimum_run(), PACKET_DENSE_RUN);
        assert_eq!(RenderSettings { step: 1.0, ..s }.minimum_run(), PACKET_DENSE_RUN);
        assert_eq!(RenderSettings { step: 0.25, ..s }.minimum_run(), BATCH_DENSE_RUN);
        assert_eq!(RenderSettings { step: 0.8, reference_step: 1.6, ..s }.minimum_run(), PACKET_DENSE_RUN);
        assert_eq!(
            RenderSettings { step: 0.25, ray: RayCasting { dense_run: Some(3), ..s.ray }, ..s }.minimum_run(),
            3
        );
        let mut json = serde_json::to_value(s).unwrap();
        assert_eq!(json["dense_run"], serde_json::Value::Null);
        assert_eq!(json["method"], "new", "the renderer is the method in JSON");
        json["dense_run"] = 8.into();
        assert_eq!(serde_json::from_value::<RenderSettings>(json.clone()).unwrap().minimum_run(), 8);
        json.as_object_mut().unwrap().remove("dense_run");
        assert_eq!(serde_json::from_value::<RenderSettings>(json).unwrap().ray.dense_run, None);
    }
}
