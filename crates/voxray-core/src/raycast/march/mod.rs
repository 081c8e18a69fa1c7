//! The ray kernel: front-to-back emission–absorption along one ray (SPEC §1, §6, Fig. 4.27), one
//! kernel for every method. The coding array's intervals decide what is sampled; this code only
//! samples, shades and composites.
//!
//! Invariant: samples lie at `t_k = k·Δs` from the ray origin, for every integer `k` whose sample
//! falls inside the volume's box and the clipping range; positions are computed from `k` (never
//! accumulated), so any method that visits a subset of the same `k` reads the same positions. With
//! leaping alone (method `old`), every sample taken is computed exactly as `reference` computes it
//! and every skipped one has opacity 0, so the two images are bit-identical.

mod batch;
mod bound;
mod chains;
mod composite;
mod locate;
mod packets;
mod scalar;
#[cfg(test)]
mod tests;

pub(crate) use batch::GroupScratch;
pub(crate) use bound::Scratch;
pub use chains::MarchScratch;
pub use composite::OpacityCorrection;
pub(crate) use packets::PacketScratch;

use self::batch::Slot;
use self::composite::Sample;
use crate::accel::intervals::{Interval, Method, Walker};
use crate::accel::{Bricks, Encoder};
use crate::camera::Ray;
use crate::raycast::lanes::{LANES, LaneContext, LanePath, LeapContext, PacketContext, RayLine, Simd, WALKERS};
use crate::raycast::path::{Accumulator, Piece};
use crate::raycast::sample::{Interpolation, Sampler};
use crate::raycast::{Scene, SegmentMode, Stats};
use crate::shade::{KernelLight, Shader};
use crate::transfer::VoxelColor;
use glam::Vec3;
use rayon::prelude::*;

/// Rays walked side by side by [`Kernel::cast_group`]: one per walker lane.
pub(crate) const GROUP: usize = WALKERS;

/// One ray in flight: its geometry, walk position, accumulated colour and the batch it planned.
struct RayWalk<'a> {
    walker: Option<Walker<'a>>,
    line: RayLine,
    /// Next sample index to walk from, and the last one inside the volume.
    k: i64,
    k1: i64,
    acc: Accumulator,
    /// The far end of the last coherent segment, reused as the next one's start (`sampleBuffered`).
    carried: Option<(i64, Sample)>,
    /// The end of the interval planned last, where the next one may start without a new sample.
    last_end: Option<(i64, Slot)>,
    /// The end of the last dense run: a batch that filled up inside it is continued from there
    /// without a new fetch, so that the runs are the one-at-a-time loop's.
    run_end: i64,
    /// Lanes this ray's next batch may fill: the group's choice for its first, [`LANES`] after.
    cap: usize,
    /// Whether no batch of this ray has been composited yet.
    fresh: bool,
}

/// One render's kernel state, shared read-only by all threads. Public so that tests can walk single
/// rays ([`Kernel::intervals`], [`Kernel::sample_opacity`]).
pub struct Kernel<'a> {
    sampler: Sampler<'a>,
    shader: &'a Shader,
    codes: Option<(&'a [u8], Bricks)>,
    /// The coding whose octants' leap codes groups of rays leap by ([`crate::accel::octant`]),
    /// where the method walks and [`RayCasting::octant_leaps`](super::RayCasting::octant_leaps) has it do so.
    octants: Option<&'a crate::accel::Coding>,
    dims: [usize; 3],
    method: Method,
    /// Whether walkers cut coherent segments, and the fewest samples one spans: method `new` on a
    /// coding with coherence distances ([`RayCasting::shortest_segment`](super::RayCasting::shortest_segment)).
    segments_from: Option<u32>,
    /// The walkers' minimum ordinary run.
    dense_run: u32,
    segments: SegmentMode,
    by_opacity: bool,
    index_from_scene: (glam::DMat3, glam::DVec3),
    gradient_to_scene: glam::Mat3,
    extent: [f64; 3],
    step: f64,
    correction: OpacityCorrection,
    /// Accumulated opacity at which a ray stops; above 1 means never.
    termination: f32,
    background: Vec3,
    /// The lane path taken: scalar unless the CPU has the asked one (or a narrower one) and the
    /// lanes can take this scene; the proof that the CPU runs it, and its inputs.
    simd: Simd,
    path: Option<LanePath>,
    /// Whether two rays' batches are joined into one evaluation ([`Batch::join`](crate::raycast::lanes::Batch::join)): with AVX-512,
    /// whose one vector holds a batch (AVX2 already interleaves a batch's two vectors).
    join: bool,
    lanes: Option<LaneContext<'a>>,
    /// The coding array for walkers in SIMD lanes, where the lane path has them.
    leap: Option<LeapContext<'a>>,
    /// Whether the lanes also weigh each sample for compositing (its corrected opacity and shaded
    /// colour), with the correction's exponent ½ (`Some(true)`) or 1: where the lanes compute the
    /// correction exactly.
    weigh: Option<bool>,
    /// The lanes also prepare the sub-samples of short coherent segments between neighbouring
    /// lanes ([`segments`](crate::raycast::lanes::segments)), with this colour by opacity (semi, opaque − semi): method `new`,
    /// segments composited by loop, weighed lanes, colour by opacity.
    seg_tint: Option<([f32; 3], [f32; 3])>,
    /// The packets' settings, where methods `old` and `new` cast rays in packets, one a lane
    /// ([`Kernel::cast_packet`]): a lane path that weighs its samples and colours them, and
    /// [`RayCasting::packets`](super::RayCasting::packets).
    packet: Option<PacketContext>,
}

impl<'a> Kernel<'a> {
    /// The kernel of a prepared scene.
    pub fn new(scene: &'a Scene<'a>) -> Kernel<'a> {
        let d = scene.opacity.dims();
        let s = &scene.settings;
        let codes = scene.coding.map(|c| c.bricked());
        // `Scene::new` refuses a walking method without a coding (a typed error).
        debug_assert!(codes.is_some() || s.method() == Method::Reference);
        // The lanes where the CPU and the scene allow them; the scalar path otherwise.
        let detected = LanePath::detect(s.simd);
        let lanes = detected.and_then(|_| Self::lane_context(scene));
        let path = detected.filter(|_| lanes.is_some());
        let simd = path.map_or(Simd::Scalar, LanePath::simd);
        // Walkers in lanes for the accelerated methods, where the codes fit 32-bit offsets.
        let leap = match (s.method(), codes, &lanes) {
            (Method::Old | Method::New, Some((codes, bricks)), Some(_)) if codes.len() < i32::MAX as usize / 2 => {
                let (row, slice) = bricks.strides();
                Some(LeapContext {
                    codes,
                    corners: &[],
                    brick_row: row as i32,
                    brick_slice: slice as i32,
                    max: [(d[0] - 1) as f32, (d[1] - 1) as f32, (d[2] - 1) as f32],
                    step: scene.step_length() as f32,
                })
            }
            _ => None,
        };
        let correction = OpacityCorrection::new(s.step, s.reference_step);
        let coherent = s.method() == Method::New && scene.coding.is_some_and(|c| c.encoder() != Encoder::None);
        let mut kernel = Kernel {
            sampler: Sampler::new(scene.opacity, s.interpolation),
            shader: &scene.shader,
            codes,
            octants: scene.coding.filter(|_| s.ray.octant_leaps && matches!(s.method(), Method::Old | Method::New)),
            dims: d,
            method: s.method(),
            segments_from: coherent.then_some(s.ray.shortest_segment),
            dense_run: s.minimum_run(),
            segments: s.ray.segments,
            by_opacity: matches!(scene.opacity.color(), crate::transfer::VoxelColor::ByOpacity { .. }),
            index_from_scene: scene.index_from_scene,
            gradient_to_scene: scene.gradient_to_scene,
            extent: [(d[0] - 1) as f64, (d[1] - 1) as f64, (d[2] - 1) as f64],
            step: scene.step_length(),
            correction,
            termination: if s.early_termination >= 1.0 { f32::INFINITY } else { s.early_termination as f32 },
            background: Vec3::new(s.background[0] as f32, s.background[1] as f32, s.background[2] as f32),
            simd,
            path,
            join: lanes.is_some() && simd == Simd::Avx512,
            weigh: lanes.as_ref().and(correction.lanes_weigh()),
            seg_tint: match (&lanes, correction.lanes_weigh()) {
                (Some(ctx), Some(_)) if s.ray.segments == SegmentMode::Loop && s.method() == Method::New => ctx.tint,
                _ => None,
            },
            lanes,
            leap,
            packet: None,
        };
        kernel.packet = kernel.packet_context().filter(|_| s.ray.packets);
        kernel
    }

    /// The lanes' inputs, or `None` where they do not apply: nearest-voxel reconstruction, a
    /// fractional specular exponent, or a volume [`LaneContext::supports`] rejects.
    fn lane_context(scene: &'a Scene<'a>) -> Option<LaneContext<'a>> {
        let d = scene.opacity.dims();
        let sh = &scene.shader;
        let power = sh.whole_power()?;
        if scene.settings.interpolation != Interpolation::Trilinear || !LaneContext::supports(d) {
            return None;
        }
        let m = scene.gradient_to_scene;
        Some(LaneContext {
            opacity: scene.opacity.opacity(),
            dims: [d[0] as i32, d[1] as i32, d[2] as i32],
            stride_y: d[0] as i32,
            stride_z: (d[0] * d[1]) as i32,
            max: [(d[0] - 1) as f32, (d[1] - 1) as f32, (d[2] - 1) as f32],
            to_scene: [m.x_axis.to_array(), m.y_axis.to_array(), m.z_axis.to_array()],
            lights: &sh.lights,
            ka: sh.ka,
            kd: sh.kd,
            ks: sh.ks,
            power,
            specular_floor: sh.specular_floor,
            tint: match scene.opacity.color() {
                VoxelColor::ByOpacity { semi, opaque } => {
                    let s = Vec3::from_array(*semi);
                    Some((*semi, (Vec3::from_array(*opaque) - s).to_array()))
                }
                VoxelColor::PerVoxel(_) => None,
            },
            rgb: match scene.opacity.color() {
                // Byte offsets of 4 a voxel must fit the gathers' 32 bits.
                VoxelColor::PerVoxel(rgb) if rgb.len() < i32::MAX as usize / 4 => Some(rgb.as_flattened()),
                _ => None,
            },
            point_lights: sh.lights.iter().any(|l| matches!(l, KernelLight::Point { .. })),
        })
    }

    /// The lane path this kernel takes.
    pub fn simd(&self) -> Simd {
        self.simd
    }

    /// The pixel of a ray that misses the volume.
    #[inline]
    pub(crate) fn miss(&self) -> [f32; 4] {
        [self.background.x, self.background.y, self.background.z, 0.0]
    }

    /// The pixel of a finished ray: RGB over the background, and the accumulated opacity.
    #[inline]
    fn pixel(&self, acc: &Accumulator) -> [f32; 4] {
        let c = Vec3::from(acc.color) + self.background * acc.transparency;
        [c.x, c.y, c.z, 1.0 - acc.transparency]
    }

    /// The pixel of what a ray accumulated: its colour over the background, and its opacity.
    pub fn over_background(&self, acc: &Accumulator) -> [f32; 4] {
        self.pixel(acc)
    }

    /// The map from a gradient in index space to the scene's normal for an undeformed volume.
    pub fn gradient_to_scene(&self) -> glam::Mat3 {
        self.gradient_to_scene
    }

    /// The ray in the volume's index space: its origin, and its displacement per unit of scene
    /// distance (sample `k` lies at `origin + direction·(k·step)`).
    pub fn index_ray(&self, ray: &Ray) -> (glam::DVec3, glam::DVec3) {
        let (m, b) = self.index_from_scene;
        (m * ray.origin + b, m * ray.dir)
    }

    /// The scene distance between samples.
    pub fn step(&self) -> f64 {
        self.step
    }

    /// The volume's voxels along each axis.
    pub fn dims(&self) -> [usize; 3] {
        self.dims
    }

    /// The leap codes of the octant every ray of `rays` lies in (their index-space directions'
    /// signs agree), for the accelerated methods; `None` where they do not agree or no walk reads
    /// codes (the coding's own codes then serve).
    pub(crate) fn octant_codes(&self, rays: &[Ray]) -> Option<&'a [u8]> {
        let coding = self.octants?;
        let mut octants = rays.iter().map(|r| self.octant(r));
        let first = octants.next()?;
        octants.all(|o| o == first).then(|| coding.octant_bricked(first))
    }

    /// The octant of `ray`'s index-space direction, as its line holds it.
    #[inline]
    fn octant(&self, ray: &Ray) -> usize {
        crate::accel::octant::octant_of((self.index_from_scene.0 * ray.dir).as_vec3().into())
    }

    /// Makes the leap codes of the octants of `rays` (side by side) where the walk uses them.
    pub(crate) fn prepare_octants(&self, rays: &[Ray]) {
        if let Some(coding) = self.octants {
            let mut octants: Vec<usize> = rays.iter().map(|r| self.octant(r)).collect();
            octants.sort_unstable();
            octants.dedup();
            octants.par_iter().for_each(|&o| {
                coding.octant_bricked(o);
            });
        }
    }

    /// Starts a ray: `None` if it misses the volume.
    #[inline(always)]
    fn begin(&self, ray: &Ray, stats: &mut Stats, leap_codes: Option<&'a [u8]>) -> Option<RayWalk<'a>> {
        stats.rays += 1;
        let (k0, k1, line) = self.locate(ray)?;
        stats.rays_hit += 1;
        Some(self.walk_of((k0, k1), line, leap_codes))
    }

    /// A ray's walk from its first sample, `k0 ..= k1` on `line`.
    #[inline(always)]
    fn walk_of(&self, (k0, k1): (i64, i64), line: RayLine, leap_codes: Option<&'a [u8]>) -> RayWalk<'a> {
        let walker = match (self.method, self.codes) {
            (Method::Reference, _) | (_, None) => None,
            (_, Some((codes, bricks))) => Some(Walker::new(
                leap_codes.unwrap_or(codes),
                bricks,
                self.dims,
                line.d * line.step,
                self.segments_from,
                self.dense_run,
            )),
        };
        RayWalk {
            walker,
            line,
            k: k0,
            k1,
            acc: Accumulator::EMPTY,
            carried: None,
            last_end: None,
            run_end: k0,
            cap: LANES,
            fresh: true,
        }
    }

    /// The leap codes of a piece's octant, where the kernel leaps by octants.
    fn piece_codes(&self, piece: &Piece) -> Option<&'a [u8]> {
        self.octants.map(|c| c.octant_bricked(crate::accel::octant::octant_of(piece.line.d.into())))
    }

    /// The walker that cuts `piece` into intervals, as [`Kernel::march`] walks it (its octant's
    /// leap codes where the kernel leaps by octants); `None` for method `reference`, which takes
    /// every sample.
    pub fn walker(&self, piece: &Piece) -> Option<Walker<'a>> {
        self.walk_of((piece.first, piece.last), piece.line, self.piece_codes(piece)).walker
    }

    /// The intervals one ray is cut into, from its first sample to its last (no early termination),
    /// leaping by its octant's codes where the settings have it do so: for testing the interval
    /// contract.
    pub fn intervals(&self, ray: &Ray) -> Vec<(i64, Interval)> {
        let (Some((k0, k1, line)), Some((codes, bricks))) = (self.locate(ray), self.codes) else {
            return Vec::new();
        };
        let codes = self.octant_codes(std::slice::from_ref(ray)).unwrap_or(codes);
        let w = Walker::new(codes, bricks, self.dims, line.d * line.step, self.segments_from, self.dense_run);
        let mut out = Vec::new();
        let mut k = k0;
        while k <= k1 {
            let iv = w.at(line.at(k).0, k, k1);
            out.push((k, iv));
            k = match iv {
                Interval::Empty { end } | Interval::Coherent { end } => end,
                Interval::Dense { end } => end,
            };
        }
        out
    }

    /// Opacity of sample `k` of a ray (for testing the interval contract).
    pub fn sample_opacity(&self, ray: &Ray, k: i64) -> f32 {
        self.sampler.opacity(self.line(ray).2.at(k).0)
    }

    /// The ray's first and last sample index inside the volume.
    pub fn range(&self, ray: &Ray) -> Option<(i64, i64)> {
        self.locate(ray).map(|(k0, k1, _)| (k0, k1))
    }
}
