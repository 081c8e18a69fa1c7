//! The ray kernel: front-to-back emission–absorption along one ray (SPEC §1, §6, Fig. 4.27), one
//! kernel for every method. The coding array's intervals decide what is sampled; this code only
//! samples, shades and composites.
//!
//! Invariant: samples lie at `t_k = k·Δs` from the ray origin, for every integer `k` whose sample
//! falls inside the volume's box and the clipping range; positions are computed from `k` (never
//! accumulated), so any method that visits a subset of the same `k` reads the same positions. With
//! leaping alone (method `old`), every sample taken is computed exactly as `reference` computes it
//! and every skipped one has opacity 0, so the two images are bit-identical.

use glam::{Vec3, Vec3A};
use rayon::prelude::*;

use super::lanes::{
    self, AHEAD, Batch, Entry, Evaluated, HALF, LANES, LaneContext, LeapContext, LeapLanes, PacketContext, PacketLanes,
    PacketRay, RayLine, SEGMENT, Simd, WALKERS, WIDE, WalkQueue,
};
use super::path::{Accumulator, OPAQUE_BELOW, Piece};
use super::sample::{Interpolation, Sampler};
use super::{Scene, SegmentMode, Stats};
use crate::accel::intervals::{Interval, Method, ROUNDING_MARGIN, STILL, WalkTerms, Walker, fixed};
use crate::accel::{Bricks, Encoder, empty_at_distance};
use crate::camera::Ray;
use crate::shade::{KernelLight, Shader, Shading};
use crate::transfer::VoxelColor;

/// `α' = 1 − (1 − α)^(Δs/Δs₀)`: opacity of a sample taken over Δs when the transfer function gives it
/// for Δs₀ (SPEC §1, eq. 6.21).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OpacityCorrection {
    exponent: f32,
}

impl OpacityCorrection {
    /// The correction of samples `step` apart when the transfer function's opacity is for
    /// `reference` (both in the same units).
    pub fn new(step: f64, reference: f64) -> Self {
        OpacityCorrection { exponent: (step / reference) as f32 }
    }
    /// Whether the SIMD lanes weigh samples with this correction, the only ones they compute
    /// exactly: `Some(true)` for the exponent ½, `Some(false)` for 1, else `None`.
    pub(crate) fn lanes_weigh(&self) -> Option<bool> {
        match self.exponent {
            0.5 => Some(true),
            1.0 => Some(false),
            _ => None,
        }
    }
    /// The opacity `α'` of a sample whose transfer function gives `alpha`.
    #[inline]
    pub fn apply(&self, alpha: f32) -> f32 {
        if alpha >= 1.0 {
            1.0
        } else if self.exponent == 1.0 {
            alpha
        } else if self.exponent == 0.5 {
            1.0 - (1.0 - alpha).sqrt()
        } else {
            1.0 - (1.0 - alpha).powf(self.exponent)
        }
    }
    /// Optical depth of one step at opacity `alpha`: `−ln(1 − α')`.
    #[inline]
    fn depth(&self, alpha: f32) -> f32 {
        -(1.0 - alpha.min(0.999_999)).ln() * self.exponent
    }
}

/// `x.floor()`, exactly, without the libm call baseline x86-64 makes for it (it has no rounding
/// instruction): truncation where that is exact, adjusted down for negative fractions.
#[inline]
fn floor(x: f64) -> f64 {
    if x.abs() < (1u64 << 52) as f64 {
        let t = x as i64 as f64;
        if t > x { t - 1.0 } else { t }
    } else {
        x.floor()
    }
}

/// One resampled point: opacity, and for non-zero opacity its shading and material colour.
#[derive(Clone, Copy, Debug, Default)]
struct Sample {
    alpha: f32,
    shading: Shading,
    color: Vec3,
}

impl Sample {
    fn put(&self, out: &mut Evaluated, i: usize) {
        out.alpha[i] = self.alpha;
        for c in 0..3 {
            out.diffuse[c][i] = self.shading.diffuse[c];
            out.specular[c][i] = self.shading.specular[c];
            out.color[c][i] = self.color[c];
        }
    }
    fn get(out: &Evaluated, i: usize) -> Sample {
        let v = |a: &[[f32; WIDE]; 3]| Vec3::new(a[0][i], a[1][i], a[2][i]);
        Sample {
            alpha: out.alpha[i],
            shading: Shading { diffuse: v(&out.diffuse), specular: v(&out.specular) },
            color: v(&out.color),
        }
    }
}

/// Where an event's sample is: a lane of this batch met for the first time, a lane already used
/// (the far end of the previous segment), or the sample carried over from the previous batch.
#[derive(Clone, Copy, Debug)]
enum Slot {
    Fresh(u8),
    Reused(u8),
    Carried,
}

/// One compositing step of a batch, in ray order.
#[derive(Clone, Copy, Debug)]
enum Event {
    /// One dense sample.
    Dense(Slot),
    /// Dense samples in the consecutive fresh lanes `from .. to`.
    Run { from: u8, to: u8 },
    /// A coherent segment of `n` sub-samples from `s0` to lane `s1` that the lanes do not prepare
    /// (from the carried sample, or longer than [`SEGMENT`]).
    Segment { s0: Slot, s1: u8, n: i64 },
    /// Prepared coherent segments from each lane `i` of `from .. to` to lane `i + 1`, one after
    /// the other (each starts at the last one's end), of `Batch::segments[i]` sub-samples;
    /// `fresh`: whether lane `from` is met here for the first time.
    Segments { from: u8, to: u8, fresh: bool },
}

/// Rays [`Kernel::locate_many`] takes at once: a vector of `f64` lanes.
pub(crate) const LOCATE: usize = 8;

/// A ray's first and last sample inside the volume, its line and its walker's terms; `None` where
/// it misses the volume.
type Located = Option<(i64, i64, RayLine, WalkTerms)>;

/// Where a ray (or a piece of one) starts: its samples `k.0 ..= k.1` on `line`, its walker's
/// terms, what is accumulated before it, and its gradient map where it is not the scene's.
#[derive(Clone, Copy)]
struct Start {
    k: (i64, i64),
    line: RayLine,
    terms: WalkTerms,
    acc: Accumulator,
    to_scene: Option<glam::Mat3>,
}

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

/// The rays of a group whose bits `mask` sets, lowest first.
#[inline(always)]
fn rays_of(mut mask: u64) -> impl Iterator<Item = usize> {
    std::iter::from_fn(move || {
        (mask != 0).then(|| {
            let g = mask.trailing_zeros() as usize;
            mask &= mask - 1;
            g
        })
    })
}

/// The lanes a batch's lane passes cover: one ray's or two rays' ([`Batch::join`]).
#[inline(always)]
fn width(batch: &Batch) -> usize {
    if batch.n > LANES { WIDE } else { LANES }
}

/// The lane of a coherent segment's start whose sub-samples the lanes prepare
/// ([`lanes::segments`]): a segment from a lane of the batch to the next lane, of at most
/// [`SEGMENT`] sub-samples.
#[inline(always)]
fn prepared(s0: Slot, s1: u8, n: i64) -> Option<u8> {
    match s0 {
        Slot::Fresh(i) | Slot::Reused(i) if s1 == i + 1 && n <= SEGMENT as i64 => Some(i),
        _ => None,
    }
}

/// Lanes of the first batch of each ray in a band's first group. Later groups of the band take
/// [`HALF`] where most rays of the group before (to the left) finished in their first batch
/// (opaque material: they terminate within a few samples), since two batches of at most `HALF`
/// lanes are evaluated together; [`LANES`] otherwise (semi-transparent material, where a half
/// batch only adds a round).
const FIRST_BATCH: usize = LANES;

/// The compositing steps of one batch, in ray order. Every event but a reused or carried start
/// takes a lane of its own: 2·LANES is ample.
struct Events {
    list: [Event; 2 * LANES],
    n: usize,
}

impl Default for Events {
    fn default() -> Self {
        Events { list: [Event::Dense(Slot::Carried); 2 * LANES], n: 0 }
    }
}

impl Events {
    #[inline]
    fn push(&mut self, e: Event) {
        self.list[self.n] = e;
        self.n += 1;
    }

    /// The last event pushed.
    #[inline]
    fn last_mut(&mut self) -> Option<&mut Event> {
        self.n.checked_sub(1).map(|i| &mut self.list[i])
    }
}

impl RayWalk<'_> {
    /// Sample `k`'s position in index space and in the scene.
    #[inline]
    fn at(&self, k: i64) -> (Vec3, Vec3) {
        self.line.at(k)
    }

    /// The code of sample `k`'s cell, from the codes read ahead (the next [`AHEAD`] read where
    /// `k` lies past them). Only for a ray whose walk the lanes take (`k` fits their 32 bits).
    #[inline]
    fn code_ahead(&self, ahead: &mut Ahead, simd: Simd, ctx: &LeapContext) -> u8 {
        let j = self.k.wrapping_sub(ahead.k) as u64;
        if j < AHEAD as u64 {
            return ahead.codes[j as usize] as u8;
        }
        self.read_ahead(ahead, simd, ctx);
        ahead.codes[0] as u8
    }

    /// Reads the codes of samples `k .. k + AHEAD` (one at a time where `simd` has no lanes).
    #[inline]
    fn read_ahead(&self, ahead: &mut Ahead, simd: Simd, ctx: &LeapContext) {
        if !lanes::codes_ahead(simd, ctx, &self.line, self.k as i32, &mut ahead.codes)
            && let Some(w) = &self.walker
        {
            for (j, c) in ahead.codes.iter_mut().enumerate() {
                *c = w.code_at(self.at(self.k + j as i64).0) as i32;
            }
        }
        ahead.k = self.k;
    }

    fn start_batch(&mut self, batch: &mut Batch, events: &mut Events) {
        batch.start(self.line);
        events.n = 0;
        self.last_end = self.carried.as_ref().map(|&(bk, _)| (bk, Slot::Carried));
    }

    /// Walks one interval into the batch (`code`: the code at sample `k` where a SIMD walker has
    /// read it already); returns whether there is room and ray left for another.
    #[inline]
    fn plan_step(&mut self, batch: &mut Batch, events: &mut Events, stats: &mut Stats, code: Option<u8>) -> bool {
        let k = self.k;
        if k > self.k1 || batch.n + 2 > self.cap {
            return false;
        }
        let interval = match &self.walker {
            _ if k < self.run_end => Interval::Dense { end: self.run_end },
            Some(w) => {
                stats.fetches += 1;
                w.interval(code.unwrap_or_else(|| w.code_at(self.at(k).0)), k, self.k1, || self.at(k).0)
            }
            None => Interval::Dense { end: self.k1 + 1 },
        };
        let start = |batch: &mut Batch, last_end: Option<(i64, Slot)>| match last_end {
            Some((bk, Slot::Fresh(i) | Slot::Reused(i))) if bk == k => Slot::Reused(i),
            Some((bk, Slot::Carried)) if bk == k => Slot::Carried,
            _ => Slot::Fresh(batch.push(k) as u8),
        };
        match interval {
            Interval::Empty { end } => {
                self.last_end = None;
                self.k = end;
            }
            Interval::Dense { end } => {
                let first = start(batch, self.last_end);
                // The rest of the run, as far as the batch holds (the walk refetches after).
                let stop = end.min(k + 1 + (self.cap - batch.n) as i64);
                let from = batch.n as u8;
                batch.push_run(k + 1, stop);
                let to = batch.n as u8;
                match first {
                    // A fresh first sample is the lane before the rest: one run.
                    Slot::Fresh(i) => events.push(Event::Run { from: i, to }),
                    _ => {
                        events.push(Event::Dense(first));
                        if to > from {
                            events.push(Event::Run { from, to });
                        }
                    }
                }
                self.last_end = None;
                self.run_end = end;
                self.k = stop;
            }
            Interval::Coherent { end } => {
                let s0 = start(batch, self.last_end);
                let s1 = batch.push(end) as u8;
                // Marked for the lanes, which prepare it where the kernel has them do so; a run of
                // them, each from the last one's end, is one event.
                match prepared(s0, s1, end - k) {
                    Some(i) => {
                        batch.mark_segment(i as usize, (end - k) as i32);
                        match events.last_mut() {
                            Some(Event::Segments { to, .. }) if *to == i => *to = s1,
                            _ => events.push(Event::Segments { from: i, to: s1, fresh: matches!(s0, Slot::Fresh(_)) }),
                        }
                    }
                    None => events.push(Event::Segment { s0, s1, n: end - k }),
                }
                self.last_end = Some((end, Slot::Fresh(s1)));
                self.k = end;
            }
        }
        self.k <= self.k1 && batch.n + 2 <= self.cap
    }
}

/// Per-thread scratch of [`Kernel::cast_group`]: what each ray of a group planned, the group's
/// walker lanes, and one [`Evaluated`] (each batch is composited as soon as it is evaluated, so the
/// rays share it and the group's scratch stays small for the cache). Made once per thread.
pub(crate) struct GroupScratch {
    rays: [Planned; GROUP],
    leap: LeapLanes,
    out: Evaluated,
    /// Lanes of each ray's first batch in the next group.
    first: usize,
}

impl GroupScratch {
    /// Starts a band of rows: its first group's rays take [`FIRST_BATCH`] lanes first (so that a
    /// band's batches, and the statistics that count them, do not depend on the bands a thread did
    /// before).
    pub(crate) fn start_band(&mut self) {
        self.first = FIRST_BATCH;
    }
}

impl Default for GroupScratch {
    fn default() -> Self {
        GroupScratch {
            rays: std::array::from_fn(|_| Planned::default()),
            leap: LeapLanes::default(),
            out: Evaluated::default(),
            first: FIRST_BATCH,
        }
    }
}

/// One ray's planned batch: its sample indices and compositing steps, and the codes it read ahead.
#[derive(Default)]
struct Planned {
    batch: Batch,
    events: Events,
    ahead: Ahead,
}

/// The codes of a ray's samples `k .. k + AHEAD` ([`lanes::codes_ahead`]).
struct Ahead {
    k: i64,
    codes: [i32; AHEAD],
}

impl Ahead {
    /// None read.
    const NONE: Ahead = Ahead { k: i64::MIN / 2, codes: [0; AHEAD] };
}

impl Default for Ahead {
    fn default() -> Self {
        Ahead::NONE
    }
}

/// A thread's scratch for [`Kernel::cast_packet`].
#[derive(Default)]
pub(crate) struct PacketScratch {
    rays: Vec<PacketRay>,
    index: Vec<usize>,
    /// Each ray's accumulator at its start.
    started: Vec<[f32; 4]>,
    /// Each ray's colour and transparency.
    results: Vec<[f32; 4]>,
    lanes: Box<PacketLanes>,
    out: Box<Evaluated>,
    walk: Box<LeapLanes>,
    stream: WalkQueue,
    queue: Vec<Entry>,
    parked: Vec<Entry>,
    handoff: Vec<Entry>,
}

/// A thread's scratch for [`Kernel::march_many`]: made once, kept from call to call.
#[derive(Default)]
pub struct MarchScratch {
    group: Box<GroupScratch>,
    packets: PacketScratch,
    /// A round's pieces: their octants and paths.
    round: Vec<(usize, usize)>,
    out: Vec<[f32; 4]>,
}

/// Scratch of [`Kernel::resample_ray`]: a batch (and a second ray's, joined to it as the render
/// joins them) and what the lanes made of it.
#[derive(Default)]
pub(crate) struct Scratch {
    batch: Batch,
    second: Batch,
    out: Evaluated,
}

/// One render's kernel state, shared read-only by all threads. Public so that tests can walk single
/// rays ([`Kernel::intervals`], [`Kernel::sample_opacity`]).
pub struct Kernel<'a> {
    sampler: Sampler<'a>,
    shader: &'a Shader,
    codes: Option<(&'a [u8], Bricks)>,
    /// The coding whose octants' leap codes groups of rays leap by ([`crate::accel::octant`]),
    /// where the method walks and [`RenderSettings::octant_leaps`](super::RenderSettings::octant_leaps) has it do so.
    octants: Option<&'a crate::accel::Coding>,
    dims: [usize; 3],
    method: Method,
    /// Whether walkers cut coherent segments, and the fewest samples one spans: method `new` on a
    /// coding with coherence distances ([`RenderSettings::shortest_segment`](super::RenderSettings::shortest_segment)).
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
    /// lanes can take this scene; its inputs.
    simd: Simd,
    /// Whether two rays' batches are joined into one evaluation ([`Batch::join`]): with AVX-512,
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
    /// lanes ([`lanes::segments`]), with this colour by opacity (semi, opaque − semi): method `new`,
    /// segments composited by loop, weighed lanes, colour by opacity.
    seg_tint: Option<([f32; 3], [f32; 3])>,
    /// The packets' settings, where methods `old` and `new` cast rays in packets, one a lane
    /// ([`Kernel::cast_packet`]): a lane path that weighs its samples and colours them, and
    /// [`RenderSettings::packets`](super::RenderSettings::packets).
    packet: Option<PacketContext>,
}

impl<'a> Kernel<'a> {
    /// The kernel of a prepared scene.
    pub fn new(scene: &'a Scene<'a>) -> Kernel<'a> {
        let d = scene.opacity.dims();
        let s = &scene.settings;
        let codes = scene.coding.map(|c| c.bricked());
        assert!(
            codes.is_some() || s.method == Method::Reference,
            "method {} needs a coding array (Scene::new checks it)",
            s.method.name()
        );
        // The lanes where the CPU and the scene allow them; the scalar path otherwise.
        let lanes = match s.simd.resolve() {
            Simd::Scalar => None,
            _ => Self::lane_context(scene),
        };
        let simd = if lanes.is_some() { s.simd.resolve() } else { Simd::Scalar };
        // Walkers in lanes for the accelerated methods, where the codes fit 32-bit offsets.
        let leap = match (s.method, codes, &lanes) {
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
        let coherent = s.method == Method::New && scene.coding.is_some_and(|c| c.encoder() != Encoder::None);
        let mut kernel = Kernel {
            sampler: Sampler::new(scene.opacity, s.interpolation),
            shader: &scene.shader,
            codes,
            octants: scene.coding.filter(|_| s.octant_leaps && matches!(s.method, Method::Old | Method::New)),
            dims: d,
            method: s.method,
            segments_from: coherent.then_some(s.shortest_segment),
            dense_run: s.minimum_run(),
            segments: s.segments,
            by_opacity: matches!(scene.opacity.color(), crate::transfer::VoxelColor::ByOpacity { .. }),
            index_from_scene: scene.index_from_scene,
            gradient_to_scene: scene.gradient_to_scene,
            extent: [(d[0] - 1) as f64, (d[1] - 1) as f64, (d[2] - 1) as f64],
            step: scene.step_length(),
            correction,
            termination: if s.early_termination >= 1.0 { f32::INFINITY } else { s.early_termination as f32 },
            background: Vec3::new(s.background[0] as f32, s.background[1] as f32, s.background[2] as f32),
            simd,
            join: lanes.is_some() && simd == Simd::Avx512,
            weigh: lanes.as_ref().and(correction.lanes_weigh()),
            seg_tint: match (&lanes, correction.lanes_weigh()) {
                (Some(ctx), Some(_)) if s.segments == SegmentMode::Loop && s.method == Method::New => ctx.tint,
                _ => None,
            },
            lanes,
            leap,
            packet: None,
        };
        kernel.packet = kernel.packet_context().filter(|_| s.packets);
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

    /// The range of sample indices `k` whose samples lie in the box `[0, dims − 1]` (in index space)
    /// and in the ray's clipping range, or `None` if the ray misses.
    #[allow(clippy::neg_cmp_op_on_partial_ord)] // `!(a <= b)` also rejects NaN
    fn sample_range(&self, origin: glam::DVec3, dir: glam::DVec3, ray: &Ray) -> Option<(i64, i64)> {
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

    /// Resamples at `p` (scene position `pos`), shading only where the opacity is non-zero, the
    /// gradient mapped to the scene by `to_scene`.
    #[inline]
    fn sample(&self, p: Vec3, pos: Vec3, view: Vec3, to_scene: &glam::Mat3) -> Sample {
        let alpha = self.sampler.opacity(p);
        if alpha <= 0.0 {
            return Sample::default();
        }
        let gradient = *to_scene * self.sampler.gradient(p);
        Sample { alpha, shading: self.shader.shade(gradient, pos, view), color: self.sampler.color(p, alpha) }
    }

    /// Composites one sample; returns whether the ray is terminated.
    #[inline]
    fn composite(&self, acc: &mut Accumulator, alpha: f32, shading: &Shading, color: Vec3) -> bool {
        acc.add(self.correction.apply(alpha), shading, color);
        self.terminated(acc)
    }

    /// §3.2.3: early ray termination, once the accumulated opacity reaches the threshold.
    #[inline(always)]
    fn terminated(&self, acc: &Accumulator) -> bool {
        1.0 - acc.transparency >= self.termination
    }

    /// Material colour of a sub-sample of opacity `alpha` at fraction `f` between two ends.
    #[inline]
    fn segment_color(&self, s0: &Sample, s1: &Sample, alpha: f32, f: f32) -> Vec3 {
        if self.by_opacity { self.sampler.color_by_opacity(alpha) } else { s0.color.lerp(s1.color, f) }
    }

    /// §6, Fig. 4.27: composites the `n` sub-samples of a coherent segment from `s0` to `s1` with
    /// opacity interpolated linearly and the two ends' shading averaged. Returns whether the ray is
    /// terminated.
    #[inline(always)]
    fn composite_segment(&self, acc: &mut Accumulator, s0: &Sample, s1: &Sample, n: i64) -> bool {
        if s0.alpha <= 0.0 && s1.alpha <= 0.0 {
            return false;
        }
        // An end of opacity 0 has no shading (no normal): use the other end's.
        let shading = match (s0.alpha > 0.0, s1.alpha > 0.0) {
            (true, true) => Shading {
                diffuse: (s0.shading.diffuse + s1.shading.diffuse) * 0.5,
                specular: (s0.shading.specular + s1.shading.specular) * 0.5,
            },
            (true, false) => s0.shading,
            _ => s1.shading,
        };
        match self.segments {
            SegmentMode::Loop => {
                let inv = 1.0 / n as f32;
                // A local copy, so that the recurrence stays in registers.
                let mut local = *acc;
                for j in 0..n {
                    let f = j as f32 * inv;
                    let alpha = s0.alpha + (s1.alpha - s0.alpha) * f;
                    if alpha > 0.0 && self.composite(&mut local, alpha, &shading, self.segment_color(s0, s1, alpha, f))
                    {
                        *acc = local;
                        return true;
                    }
                }
                *acc = local;
                false
            }
            SegmentMode::Integrate => self.integrate_segment(acc, s0, s1, &shading, n),
        }
    }

    /// Future direction 1 (§4.7, eqs. 4.19–4.22): the segment in constant time. The loop composites
    /// sub-samples `j = 0 … n − 1`; here their optical depths `σⱼ = −ln(1 − α'ⱼ)` are taken linear in
    /// `j` between the ends, so the transparency before sub-sample `j` has the closed form
    /// `Tⱼ = exp(−jσ₀ − (σ₁ − σ₀)·j(j − 1)/2n)` (eq. 4.20, discrete), the segment's transparency is
    /// exactly `T_n`, and the emission `Σⱼ Tⱼ·(1 − e^(−σⱼ))·cⱼ` is the integral of that summand over
    /// `[−½, n − ½]` by Simpson's rule on 4 panels (eq. 4.22).
    fn integrate_segment(&self, acc: &mut Accumulator, s0: &Sample, s1: &Sample, shading: &Shading, n: i64) -> bool {
        let nf = n as f32;
        let (d0, d1) = (self.correction.depth(s0.alpha), self.correction.depth(s1.alpha));
        let slope = (d1 - d0) / nf;
        let depth_before = |u: f32| u * d0 + slope * u * (u - 1.0) * 0.5;
        let term = |u: f32| {
            let f = u / nf;
            let alpha = (s0.alpha + (s1.alpha - s0.alpha) * f).max(0.0);
            let c = shading.diffuse * self.segment_color(s0, s1, alpha, f) + shading.specular;
            let a = 1.0 - (-(d0 + slope * u).max(0.0)).exp();
            c * (a * (-depth_before(u)).exp())
        };
        const PANELS: usize = 4;
        let (lo, h) = (-0.5f32, nf / PANELS as f32);
        let mut sum = term(lo) + term(lo + nf);
        for i in 1..PANELS {
            sum += term(lo + i as f32 * h) * if i % 2 == 1 { 4.0 } else { 2.0 };
        }
        acc.color += Vec3A::from(sum * (h / 3.0 * acc.transparency));
        acc.attenuate((-depth_before(nf)).exp());
        self.terminated(acc)
    }

    /// Fills `out` with the samples at `batch`'s positions, each seen along its line: in SIMD lanes
    /// where the kernel has them (per-voxel colours too, unless the volume is too large for their
    /// byte offsets), with their compositing weights and the
    /// sub-samples of the short segments the walk marked where the kernel prepares them; all scalar
    /// otherwise.
    fn evaluate(&self, batch: &Batch, out: &mut Evaluated) {
        let at = |i: usize| batch.at(i);
        if let Some(ctx) = &self.lanes
            && lanes::evaluate(self.simd, ctx, batch, out)
        {
            if ctx.tint.is_none() && ctx.rgb.is_none() {
                for i in 0..batch.n {
                    if out.alpha[i] > 0.0 {
                        let c = self.sampler.color(at(i).0, out.alpha[i]);
                        for (ch, o) in out.color.iter_mut().enumerate() {
                            o[i] = c[ch];
                        }
                    }
                }
            }
            if let Some(half) = self.weigh {
                lanes::weigh(self.simd, half, width(batch), out);
            }
            self.prepare_segments(batch, out);
            return;
        }
        debug_assert!(self.weigh.is_none(), "weighing needs the lanes");
        for i in 0..batch.n {
            let (p, pos) = at(i);
            self.sample(p, pos, -batch.line(i).d_scene, &self.gradient_to_scene).put(out, i);
        }
    }

    /// The ray in index space (`f64`, for its sample range) and the line its samples lie on.
    #[inline(always)]
    fn line(&self, ray: &Ray) -> (glam::DVec3, glam::DVec3, RayLine) {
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
    fn locate(&self, ray: &Ray) -> Option<(i64, i64, RayLine)> {
        let (origin, dir, line) = self.line(ray);
        let (k0, k1) = self.sample_range(origin, dir, ray)?;
        Some((k0, k1, line))
    }

    /// [`Kernel::locate`] and the walker's terms ([`Walker::terms`]) of each ray of `rays` (at most
    /// [`LOCATE`]) into `located`: in AVX-512 lanes where the kernel's path has them, else one ray
    /// at a time, with the same bits either way.
    fn locate_many(&self, rays: &[Ray], located: &mut [Located; LOCATE]) {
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
    fn locate_lanes(&self, rays: &[Ray], located: &mut [Located; LOCATE]) {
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

    /// Prepares in the lanes the sub-samples of the short coherent segments the walk marked in
    /// `batch` ([`Batch::mark_segment`]), where the kernel does.
    #[inline]
    fn prepare_segments(&self, batch: &Batch, out: &mut Evaluated) {
        if let (Some(tint), Some(half), true) = (&self.seg_tint, self.weigh, batch.longest > 0) {
            lanes::segments(self.simd, half, tint, &batch.segments, width(batch), batch.longest as usize, out);
        }
    }

    /// Composites a coherent segment whose sub-samples the lanes prepared from lane `i` of `out`
    /// (as [`Kernel::composite_segment`] would); returns whether the ray is terminated.
    #[inline(always)]
    fn composite_prepared(&self, acc: &mut Accumulator, out: &Evaluated, i: usize, n: i64) -> bool {
        if out.alpha[i] <= 0.0 && out.alpha[i + 1] <= 0.0 {
            return false;
        }
        let mut local = *acc;
        for j in 0..n as usize {
            if out.seg_alpha[j][i] > 0.0 && self.add_weighed(&mut local, &out.seg_weight[j], &out.seg_shaded[j], i) {
                *acc = local;
                return true;
            }
        }
        *acc = local;
        false
    }

    /// Composites the batch `walk` planned, from `out`, whose lanes start at `off` (its events count
    /// from 0); returns whether the ray is finished (terminated early or past its last sample).
    fn composite_batch(
        &self,
        walk: &mut RayWalk,
        (events, segments): (&Events, &[i32; WIDE]),
        out: &Evaluated,
        off: usize,
        stats: &mut Stats,
    ) -> bool {
        let carried = walk.carried;
        // A lane met for the first time is a sample taken.
        let count = |slot: Slot, alpha: f32, stats: &mut Stats| {
            if let Slot::Fresh(_) = slot {
                stats.samples += 1;
                stats.shaded += (alpha > 0.0) as u64;
            }
        };
        let take = |slot: Slot, stats: &mut Stats| {
            let s = match slot {
                Slot::Fresh(i) | Slot::Reused(i) => Sample::get(out, i as usize + off),
                Slot::Carried => carried.map(|(_, s)| s).unwrap_or_default(),
            };
            count(slot, s.alpha, stats);
            s
        };
        for &event in &events.list[..events.n] {
            let done = match event {
                Event::Dense(slot) => {
                    stats.composited += 1;
                    match slot {
                        // The lanes weighed the batch's samples: opacity corrected, colour shaded.
                        Slot::Fresh(i) | Slot::Reused(i) if self.weigh.is_some() => {
                            let i = i as usize + off;
                            count(slot, out.alpha[i], stats);
                            out.alpha[i] > 0.0 && self.add_weighed(&mut walk.acc, &out.weight, &out.shaded, i)
                        }
                        _ => {
                            let s = take(slot, stats);
                            s.alpha > 0.0 && self.composite(&mut walk.acc, s.alpha, &s.shading, s.color)
                        }
                    }
                }
                Event::Run { from, to } => {
                    self.composite_run(&mut walk.acc, out, from as usize + off..to as usize + off, stats)
                }
                Event::Segment { s0, s1, n } => {
                    stats.segments += 1;
                    stats.composited += n as u64;
                    let (a, b) = (take(s0, stats), take(Slot::Fresh(s1), stats));
                    self.composite_segment(&mut walk.acc, &a, &b, n)
                }
                Event::Segments { from, to, fresh } => {
                    let mut done = false;
                    for i in from..to {
                        let s0 = if i == from && fresh { Slot::Fresh(i) } else { Slot::Reused(i) };
                        let n = segments[i as usize] as i64;
                        stats.segments += 1;
                        stats.composited += n as u64;
                        done = if self.seg_tint.is_some() {
                            let l = i as usize + off;
                            count(s0, out.alpha[l], stats);
                            count(Slot::Fresh(i + 1), out.alpha[l + 1], stats);
                            self.composite_prepared(&mut walk.acc, out, l, n)
                        } else {
                            let (a, b) = (take(s0, stats), take(Slot::Fresh(i + 1), stats));
                            self.composite_segment(&mut walk.acc, &a, &b, n)
                        };
                        if done {
                            break;
                        }
                    }
                    done
                }
            };
            if done {
                stats.terminated += 1;
                return true;
            }
        }
        walk.carried = match walk.last_end {
            Some((bk, Slot::Fresh(i) | Slot::Reused(i))) => Some((bk, Sample::get(out, i as usize + off))),
            Some((_, Slot::Carried)) => walk.carried,
            None => None,
        };
        walk.k > walk.k1
    }

    /// Composites a ray's evaluated batch (from lane `off` of `out`); a finished ray writes its
    /// pixel and leaves the group. For a ray's first batch, returns whether the ray finished.
    #[inline]
    fn finish_batch(
        &self,
        walk: &mut Option<RayWalk<'a>>,
        planned: &Planned,
        out: &Evaluated,
        off: usize,
        stats: &mut Stats,
        pixel: &mut [f32; 4],
    ) -> Option<bool> {
        let w = walk.as_mut()?;
        let first = std::mem::replace(&mut w.fresh, false);
        w.cap = LANES;
        let finished = self.composite_batch(w, (&planned.events, &planned.batch.segments), out, off, stats);
        if finished {
            *pixel = w.acc.to_array();
            *walk = None;
        }
        first.then_some(finished)
    }

    /// Composites lane `i` of a point the lanes weighed (its corrected opacity `weight` and shaded
    /// colour `shaded`: a sample, or a prepared segment's sub-sample); returns whether the ray is
    /// terminated.
    #[inline(always)]
    fn add_weighed(&self, acc: &mut Accumulator, weight: &[f32; WIDE], shaded: &[[f32; WIDE]; 3], i: usize) -> bool {
        acc.add_shaded(weight[i], Vec3A::new(shaded[0][i], shaded[1][i], shaded[2][i]));
        self.terminated(acc)
    }

    /// Composites the fresh dense samples in `lanes` of `out`, in order; returns whether the ray
    /// is terminated (the samples after the one that terminated it are not taken).
    #[inline(always)]
    fn composite_run(
        &self,
        acc: &mut Accumulator,
        out: &Evaluated,
        lanes: std::ops::Range<usize>,
        stats: &mut Stats,
    ) -> bool {
        let (mut lit, mut taken) = (0, lanes.len());
        let mut done = false;
        for i in lanes.clone() {
            let alpha = out.alpha[i];
            if alpha > 0.0 {
                lit += 1;
                done = match self.weigh {
                    Some(_) => self.add_weighed(acc, &out.weight, &out.shaded, i),
                    None => {
                        let s = Sample::get(out, i);
                        self.composite(acc, s.alpha, &s.shading, s.color)
                    }
                };
                if done {
                    taken = i + 1 - lanes.start;
                    break;
                }
            }
        }
        stats.samples += taken as u64;
        stats.composited += taken as u64;
        stats.shaded += lit;
        done
    }

    /// The pixel of a ray that misses the volume.
    pub(crate) fn miss(&self) -> [f32; 4] {
        [self.background.x, self.background.y, self.background.z, 0.0]
    }

    /// The pixel of a finished ray: RGB over the background, and the accumulated opacity.
    fn pixel(&self, acc: &Accumulator) -> [f32; 4] {
        let c = Vec3::from(acc.color) + self.background * acc.transparency;
        [c.x, c.y, c.z, 1.0 - acc.transparency]
    }

    /// One sample, counted (the scalar path evaluates exactly what it composites).
    #[inline]
    fn sample_counted(&self, line: &RayLine, k: i64, to_scene: &glam::Mat3, stats: &mut Stats) -> Sample {
        let (p, pos) = line.at(k);
        let s = self.sample(p, pos, -line.d_scene, to_scene);
        stats.samples += 1;
        stats.evaluated += 1;
        stats.shaded += (s.alpha > 0.0) as u64;
        s
    }

    /// Casts one ray one sample at a time: the scalar path, without batches (the same samples,
    /// composited in the same order, as [`Kernel::cast_group`]); returns its pixel.
    pub(crate) fn cast_one(&self, ray: &Ray, stats: &mut Stats, leap_codes: Option<&'a [u8]>) -> [f32; 4] {
        match self.begin(ray, stats, leap_codes) {
            Some(w) => self.pixel(&self.walk_from(&w, w.k, Accumulator::EMPTY, &self.gradient_to_scene, stats)),
            None => self.miss(),
        }
    }

    /// The straight ray `ray` as a path of one piece, where it meets the volume: its samples
    /// inside the volume's box and its clipping range, mapping gradients as the scene does.
    pub fn straight(&self, ray: &Ray) -> Option<Piece> {
        let (first, last, line) = self.locate(ray)?;
        Some(Piece { line, first, last, gradient_to_scene: self.gradient_to_scene })
    }

    /// The map from a gradient in index space to the scene's normal for an undeformed volume.
    pub fn gradient_to_scene(&self) -> glam::Mat3 {
        self.gradient_to_scene
    }

    /// Marches one ray's path, its pieces in order, from `acc` (what the pieces before them
    /// accumulated; [`Accumulator::EMPTY`] at the eye): cuts each piece into intervals
    /// ([`Walker::over`]: the coding's leaps, coherent segments and dense runs, none past the
    /// piece's end), samples, shades (each piece's gradient map) and composites them, and stops
    /// at early termination. The scalar path, one sample at a time; [`Kernel::march_many`] casts
    /// many paths on the kernel's fastest path with the same bytes.
    pub fn march(&self, pieces: &[Piece], mut acc: Accumulator, stats: &mut Stats) -> Accumulator {
        for piece in pieces {
            if self.terminated(&acc) {
                break;
            }
            let walk = self.walk_of((piece.first, piece.last), piece.line, self.piece_codes(piece));
            acc = self.walk_from(&walk, piece.first, acc, &piece.gradient_to_scene, stats);
        }
        acc
    }

    /// [`Kernel::march`] of many paths, `paths[i]` from `accs[i]` into `accs[i]`, on the kernel's
    /// fastest path: a round per piece index, the round's pieces (of the paths not terminated yet)
    /// grouped by the octant of their direction and cast in packets (methods `old` and `new` where
    /// the lanes weigh and colour) or in batches (SIMD lanes), the accumulators passed in and out
    /// of each cast. The same bytes as [`Kernel::march`] on every path. A piece whose gradient map
    /// is not the scene's ([`Kernel::gradient_to_scene`]) is marched by the scalar loop.
    pub fn march_many(
        &self,
        paths: &[&[Piece]],
        accs: &mut [Accumulator],
        stats: &mut Stats,
        scratch: &mut MarchScratch,
    ) -> Result<(), super::RenderError> {
        if paths.len() != accs.len() {
            return Err(super::RenderError::BadPiece(format!(
                "{} paths but {} accumulators: give each path its own",
                paths.len(),
                accs.len()
            )));
        }
        if self.simd == Simd::Scalar {
            for (path, acc) in paths.iter().zip(accs.iter_mut()) {
                *acc = self.march(path, *acc, stats);
            }
            return Ok(());
        }
        let MarchScratch { group, packets, round, out } = scratch;
        let longest = paths.iter().map(|p| p.len()).max().unwrap_or(0);
        for j in 0..longest {
            round.clear();
            for (c, path) in paths.iter().enumerate() {
                let Some(piece) = path.get(j) else { continue };
                if self.terminated(&accs[c]) {
                    continue;
                }
                if piece.gradient_to_scene != self.gradient_to_scene {
                    accs[c] = self.march(std::slice::from_ref(piece), accs[c], stats);
                    continue;
                }
                round.push((crate::accel::octant::octant_of(piece.line.d.into()), c));
            }
            round.sort_by_key(|&(o, _)| o);
            for same in round.chunk_by(|a, b| a.0 == b.0) {
                let octant = same[0].0;
                let codes = self.octants.map(|c| c.octant_bricked(octant));
                let piece = |i: usize| &paths[same[i].1][j];
                let chunk = if self.packet.is_some() { same.len() } else { GROUP };
                for (at, part) in same.chunks(chunk).enumerate() {
                    let at = at * chunk;
                    out.clear();
                    out.resize(part.len(), [0.0; 4]);
                    if self.packet.is_some() {
                        let start = |i: usize, _: &mut Stats| {
                            let p = piece(at + i);
                            let terms = Walker::terms(p.line.d * p.line.step);
                            Some(Start {
                                k: (p.first, p.last),
                                line: p.line,
                                terms,
                                acc: accs[part[i].1],
                                to_scene: None,
                            })
                        };
                        self.cast_packet_from(part.len(), start, (codes, Some(octant)), stats, packets, out);
                    } else {
                        group.start_band();
                        let start = |i: usize, _: &mut Stats| {
                            let p = piece(at + i);
                            Some(RayWalk { acc: accs[part[i].1], ..self.walk_of((p.first, p.last), p.line, codes) })
                        };
                        self.cast_group_from(part.len(), start, codes, stats, group, out);
                    }
                    for (&(_, c), &acc) in part.iter().zip(out.iter()) {
                        accs[c] = Accumulator::raw(acc);
                    }
                }
            }
        }
        Ok(())
    }

    /// The walker that cuts `piece` into intervals, as [`Kernel::march`] walks it (its octant's
    /// leap codes where the kernel leaps by octants); `None` for method `reference`, which takes
    /// every sample.
    pub fn walker(&self, piece: &Piece) -> Option<Walker<'a>> {
        self.walk_of((piece.first, piece.last), piece.line, self.piece_codes(piece)).walker
    }

    /// The pixel of what a ray accumulated: its colour over the background, and its opacity.
    pub fn over_background(&self, acc: &Accumulator) -> [f32; 4] {
        self.pixel(acc)
    }

    /// The leap codes of a piece's octant, where the kernel leaps by octants.
    fn piece_codes(&self, piece: &Piece) -> Option<&'a [u8]> {
        self.octants.map(|c| c.octant_bricked(crate::accel::octant::octant_of(piece.line.d.into())))
    }

    /// [`Kernel::cast_one`] of a ray (or piece) begun, from its sample `k` (before that sample's
    /// fetch, and with no coherent segment's end buffered) with `acc` accumulated; returns what is
    /// accumulated at its end (or at early termination).
    fn walk_from(
        &self,
        w: &RayWalk,
        k: i64,
        mut acc: Accumulator,
        to_scene: &glam::Mat3,
        stats: &mut Stats,
    ) -> Accumulator {
        // The far end of the last coherent segment, reused as the next one's start (`sampleBuffered`).
        let mut buffered: Option<(i64, Sample)> = None;
        let sample = |j: i64, stats: &mut Stats| self.sample_counted(&w.line, j, to_scene, stats);
        let every = [(k, Interval::Dense { end: w.k1 + 1 })];
        let mut reference;
        let mut walked;
        let intervals: &mut dyn Iterator<Item = (i64, Interval)> = match &w.walker {
            Some(walker) => {
                walked = walker.over(k, w.k1, |j| w.at(j).0);
                &mut walked
            }
            None => {
                reference = every.into_iter().filter(|_| k <= w.k1);
                &mut reference
            }
        };
        let counted = w.walker.is_some() as u64;
        for (k, interval) in intervals {
            stats.fetches += counted;
            let start = match buffered.take() {
                Some((bk, s)) if bk == k => Some(s),
                _ => None,
            };
            match interval {
                Interval::Empty { .. } => {}
                Interval::Dense { end } => {
                    for j in k..end {
                        let s = match (j == k, start) {
                            (true, Some(s)) => s,
                            _ => sample(j, stats),
                        };
                        stats.composited += 1;
                        if s.alpha > 0.0 && self.composite(&mut acc, s.alpha, &s.shading, s.color) {
                            stats.terminated += 1;
                            return acc;
                        }
                    }
                }
                Interval::Coherent { end } => {
                    let s0 = start.unwrap_or_else(|| sample(k, stats));
                    let s1 = sample(end, stats);
                    stats.segments += 1;
                    stats.composited += (end - k) as u64;
                    if self.composite_segment(&mut acc, &s0, &s1, end - k) {
                        stats.terminated += 1;
                        return acc;
                    }
                    buffered = Some((end, s1));
                }
            }
        }
        acc
    }

    /// The packets' settings, where this kernel can cast rays in packets ([`lanes::cast_packets`]):
    /// methods `old` and `new` on a lane path that weighs its samples and colours them.
    fn packet_context(&self) -> Option<PacketContext> {
        let half = self.weigh?;
        let ctx = self.lanes.as_ref()?;
        (matches!(self.method, Method::Old | Method::New)
            && self.leap.is_some()
            && (ctx.tint.is_some() || ctx.rgb.is_some()))
        .then_some(PacketContext {
            run: self.dense_run as i32,
            termination: self.termination,
            half,
            opaque_below: OPAQUE_BELOW,
            scene: ctx.point_lights,
            segments_from: self.segments_from.map_or(0, |n| n.max(2) as i32),
            segment_lanes: self.segments == SegmentMode::Loop,
            tint: ctx.tint,
        })
    }

    /// Whether this kernel casts the rays of methods `old` and `new` in packets, a ray a SIMD lane
    /// (else in batches of one ray's samples where it has lanes, one sample at a time where not).
    pub fn casts_packets(&self) -> bool {
        self.packet.is_some()
    }

    /// Casts `rays` (a band's groups that leap by `leap_codes`, in order) in packets of rays, one a
    /// lane ([`lanes::cast_packets`]), into `pixels`: the scalar path's pixels and statistics but
    /// for the fetches. A ray whose walk the lanes cannot take (or whose coherent segments are
    /// integrated in closed form, from its first) is cast by [`Kernel::cast_one`]'s loop.
    pub(crate) fn cast_packet(
        &self,
        rays: &[Ray],
        leap_codes: Option<&'a [u8]>,
        stats: &mut Stats,
        scratch: &mut PacketScratch,
        pixels: &mut [[f32; 4]],
    ) {
        // The rays share an octant where they leap by its codes.
        let octant = leap_codes.and(rays.first()).map(|ray| self.octant(ray));
        let mut located = [None; LOCATE];
        let start = |g: usize, stats: &mut Stats| {
            stats.rays += 1;
            if g.is_multiple_of(LOCATE) {
                self.locate_many(&rays[g..(g + LOCATE).min(rays.len())], &mut located);
            }
            let (k0, k1, line, terms) = located[g % LOCATE]?;
            stats.rays_hit += 1;
            Some(Start { k: (k0, k1), line, terms, acc: Accumulator::EMPTY, to_scene: None })
        };
        self.cast_packet_from(rays.len(), start, (leap_codes, octant), stats, scratch, pixels);
        for p in pixels.iter_mut() {
            *p = self.pixel(&Accumulator::raw(*p));
        }
    }

    /// [`Kernel::cast_packet`] of `n` rays or pieces, `start(g, stats)` giving each one's start
    /// (`None`: it misses), into `accs`: what each one accumulated, `[r, g, b, T]`
    /// ([`Accumulator::to_array`]; a miss, its start's or nothing). `leap_codes` are the codes of
    /// the octant `octant` that every one's direction lies in, where they leap by one.
    fn cast_packet_from(
        &self,
        n: usize,
        mut start: impl FnMut(usize, &mut Stats) -> Option<Start>,
        (leap_codes, octant): (Option<&'a [u8]>, Option<usize>),
        stats: &mut Stats,
        scratch: &mut PacketScratch,
        accs: &mut [[f32; 4]],
    ) {
        let (Some(pc), Some(ctx), Some(leap)) = (&self.packet, &self.lanes, &self.leap) else {
            unreachable!("cast_packet without packets");
        };
        // The rays share an octant where they leap by its codes: its corner codes too.
        let corners = match (leap_codes, self.octants, octant) {
            (Some(_), Some(coding), Some(o)) => coding.octant_corners(o),
            _ => &[],
        };
        let leap = LeapContext { codes: leap_codes.unwrap_or(leap.codes), corners, ..*leap };
        let PacketScratch {
            rays: taken,
            index,
            started,
            results,
            lanes: st,
            out,
            walk,
            stream,
            queue,
            parked,
            handoff,
        } = scratch;
        let mut walk_k = [0i32; WALKERS];
        taken.clear();
        index.clear();
        started.clear();
        for (g, out) in accs.iter_mut().enumerate().take(n) {
            let Some(Start { k: (k0, k1), line, terms, acc, to_scene }) = start(g, stats) else {
                *out = Accumulator::EMPTY.to_array();
                continue;
            };
            let WalkTerms { along, down, per_voxel, margin } = terms;
            // Lane arithmetic is 32-bit (as for the walker lanes of `cast_group`), and so are the
            // dense runs' fixed-point counts; the scalar loop takes any other ray, and any piece
            // whose gradients map to the scene otherwise than the lanes' (the scene's) do.
            if along.iter().any(|&s| s < 128.0)
                && k0 >= 0
                && k1 < 1 << 30
                && per_voxel < (1 << 31) / 128
                && to_scene.is_none()
            {
                taken.push(PacketRay {
                    line,
                    k0: k0 as i32,
                    k1: k1 as i32,
                    along,
                    down,
                    per_voxel: per_voxel as i32,
                    margin: margin as i32,
                });
                index.push(g);
                started.push(acc.to_array());
            } else {
                let w = self.walk_of((k0, k1), line, leap_codes);
                let to_scene = to_scene.unwrap_or(self.gradient_to_scene);
                *out = self.walk_from(&w, k0, acc, &to_scene, stats).to_array();
            }
        }
        results.clear();
        results.resize(taken.len(), [0.0, 0.0, 0.0, 1.0]);
        // Rays walk empty cells in the walker lanes (AVX-512: a stream, a lane taking the next ray
        // as soon as its own stops; AVX2: chunks of rays, their reads in flight together), and
        // sample in the packets' lanes: each ray first walks to its first
        // material, and a ray a packet parks in a gap walks across it. A ray that walks out of
        // the volume keeps what it accumulated; the others queue for a lane.
        parked.clear();
        handoff.clear();
        parked.extend((0..taken.len()).map(|i| Entry { ray: i as u32, k: taken[i].k0, acc: started[i] }));
        let mut live = 0u32;
        loop {
            queue.clear();
            if lanes::streams(self.simd) {
                // The walk as a stream of lanes; its rays queue in the order they were parked, as
                // the chunks' do.
                stream.clear();
                for e in parked.iter() {
                    let r = &taken[e.ray as usize];
                    stream.push((e.k, r.k1), &r.line, r.along, r.down);
                }
                let mut fetches = 0;
                assert!(lanes::walk_stream(self.simd, &leap, stream, &mut fetches), "a lane path without the stream");
                stats.fetches += fetches;
                for (e, &k) in parked.iter().zip(&stream.met) {
                    if k == WalkQueue::LEFT {
                        results[e.ray as usize] = e.acc;
                    } else {
                        queue.push(Entry { k, ..*e });
                    }
                }
            } else {
                for chunk in parked.chunks(WALKERS) {
                    let mut on = 0u64;
                    for (g, e) in chunk.iter().enumerate() {
                        let r = &taken[e.ray as usize];
                        walk.set(g, (e.k, r.k1), &r.line, r.along, r.down);
                        on |= 1 << g;
                    }
                    let mut met = 0u64;
                    let mut fetches = 0;
                    let mut stop = |g: usize, k: i32, _: Option<u8>| {
                        walk_k[g] = k;
                        met |= 1 << g;
                        None
                    };
                    assert!(
                        lanes::leap(self.simd, &leap, walk, on, &mut fetches, &mut stop),
                        "a lane path without walkers"
                    );
                    stats.fetches += fetches;
                    for (g, e) in chunk.iter().enumerate() {
                        if met >> g & 1 == 1 {
                            queue.push(Entry { k: walk_k[g], ..*e });
                        } else {
                            results[e.ray as usize] = e.acc;
                        }
                    }
                }
            }
            parked.clear();
            if queue.is_empty() && live == 0 {
                break;
            }
            // SAFETY: the lanes' context is this kernel's (checked by `LaneContext::supports`),
            // the codes are the coding's padded bricks, and the rays were checked above.
            let cast = unsafe {
                lanes::cast_packets(
                    self.simd,
                    ctx,
                    &leap,
                    pc,
                    taken,
                    (queue, parked, handoff),
                    results,
                    stats,
                    (st, &mut live),
                    out,
                )
            };
            assert!(cast, "a lane path without packets");
            if parked.is_empty() && live == 0 {
                break;
            }
        }
        for (&g, &acc) in index.iter().zip(results.iter()) {
            accs[g] = acc;
        }
        // Rays handed over at a coherent segment go on one sample at a time, from there.
        for e in handoff.iter() {
            let r = &taken[e.ray as usize];
            let w = self.walk_of((r.k0 as i64, r.k1 as i64), r.line, leap_codes);
            let acc = self.walk_from(&w, e.k as i64, Accumulator::raw(e.acc), &self.gradient_to_scene, stats);
            accs[index[e.ray as usize]] = acc.to_array();
        }
    }

    /// Casts up to [`GROUP`] rays side by side; writes each one's RGB (background composited) and
    /// accumulated opacity to `pixels`.
    ///
    /// Per ray, the walk runs ahead of compositing: it cuts the ray into intervals until a batch of
    /// [`LANES`] samples is full (or [`HALF`], for a first batch where rays terminate at once; two
    /// such halves are evaluated together), the batch is evaluated at once, and its samples are then
    /// composited in ray order. The walk does not depend on compositing, so the samples composited
    /// are exactly those the one-at-a-time loop would take; after early termination, the rest of
    /// the last batch is discarded. Statistics count composited samples only (fetches count the
    /// walk). The rays of a group are walked in lockstep, one interval each in turn, so that their
    /// independent chains of fetches overlap in the processor; each ray's result is its own.
    pub(crate) fn cast_group(
        &self,
        rays: &[Ray],
        stats: &mut Stats,
        group: &mut GroupScratch,
        pixels: &mut [[f32; 4]],
    ) {
        // The group's rays leap by their octant's codes where they share one.
        let leap_codes = self.octant_codes(rays);
        let start = |g: usize, stats: &mut Stats| self.begin(&rays[g], stats, leap_codes);
        self.cast_group_from(rays.len(), start, leap_codes, stats, group, pixels);
        for p in pixels.iter_mut() {
            *p = self.pixel(&Accumulator::raw(*p));
        }
    }

    /// [`Kernel::cast_group`] of `n` rays or pieces, `start(g, stats)` beginning each one's walk
    /// (`None`: it misses) by `leap_codes` (the codes of the octant all share, where they leap by
    /// one), into `accs`: what each one accumulated, `[r, g, b, T]` ([`Accumulator::to_array`];
    /// for a miss, nothing).
    fn cast_group_from(
        &self,
        n: usize,
        mut start: impl FnMut(usize, &mut Stats) -> Option<RayWalk<'a>>,
        leap_codes: Option<&'a [u8]>,
        stats: &mut Stats,
        group: &mut GroupScratch,
        pixels: &mut [[f32; 4]],
    ) {
        debug_assert!(n <= GROUP && pixels.len() == n);
        let GroupScratch { rays: scratch, leap, out, first } = group;
        // Rays that finished with their first batch, and rays that went on.
        let mut firsts = [0u32; 2];
        let mut walks: [Option<RayWalk<'a>>; GROUP] = std::array::from_fn(|_| None);
        // The rays whose empty intervals SIMD lanes take (their lanes of `leap` are set here;
        // the others are never live, so what they hold does not matter).
        let mut vector = 0u64;
        let group_leap = self.leap.as_ref().map(|ctx| LeapContext { codes: leap_codes.unwrap_or(ctx.codes), ..*ctx });
        for g in 0..n {
            walks[g] = start(g, stats);
            if let Some(w) = &mut walks[g] {
                w.cap = *first;
                scratch[g].ahead.k = Ahead::NONE.k;
            }
            match &walks[g] {
                None => pixels[g] = Accumulator::EMPTY.to_array(),
                Some(w) => {
                    if let (Some(_), Some(walker)) = (&self.leap, &w.walker) {
                        let (along, down) = walker.leap_terms();
                        // Lane arithmetic is 32-bit: a leap of d < 128 voxels along the axis the
                        // ray moves most along is under 2¹⁴ samples, and k.
                        if along.iter().any(|&s| s < 128.0) && w.k >= 0 && w.k1 < 1 << 30 {
                            leap.set(g, (w.k as i32, w.k1 as i32), &w.line, along, down);
                            vector |= 1u64 << g;
                        }
                    }
                }
            }
        }
        loop {
            // The rays with a batch to plan this round, as bits (rays in order, lowest first).
            let mut planning = 0u64;
            for g in 0..GROUP {
                if let Some(w) = &mut walks[g] {
                    let sc = &mut scratch[g];
                    w.start_batch(&mut sc.batch, &mut sc.events);
                    planning |= 1 << g;
                }
            }
            if planning == 0 {
                break;
            }
            let started = planning;
            // A ray whose last batch filled up inside a dense run finishes the run first (the lanes
            // would read its code afresh).
            for g in rays_of(planning) {
                if let Some(w) = &mut walks[g]
                    && w.k < w.run_end
                {
                    let sc = &mut scratch[g];
                    if !w.plan_step(&mut sc.batch, &mut sc.events, stats, None) {
                        planning &= !(1 << g);
                    }
                }
            }
            // Rays in SIMD lanes walk their whole batch inside `leap`; the others step in turn.
            if let Some(ctx) = &group_leap {
                let live = planning & vector;
                for g in rays_of(live) {
                    if let Some(w) = &walks[g] {
                        leap.k[g] = w.k as i32;
                    }
                }
                let mut fetches = 0;
                let simd = self.simd;
                // A lane that stops hands its ray's interval to `stop`, which plans it. Where that
                // is a coherent segment (method `new` in material, whose segments are short), the
                // codes of the samples ahead are read at once, for every lane that stopped in this
                // step, and the lanes call `stop` again without a code: it plans on from them,
                // interval after interval, until one is empty and the lanes leap it (reading its
                // code afresh). So the ray does not wait for each segment's code in turn.
                let mut stop = |g: usize, k: i32, code: Option<u8>| {
                    let w = walks[g].as_mut()?;
                    w.k = k as i64;
                    let sc = &mut scratch[g];
                    let Some(code) = code else {
                        let mut more = true;
                        while more {
                            let c = w.code_ahead(&mut sc.ahead, simd, ctx);
                            if empty_at_distance(c) {
                                break;
                            }
                            more = w.plan_step(&mut sc.batch, &mut sc.events, stats, Some(c));
                        }
                        return more.then_some((w.k as i32, false));
                    };
                    let more = w.plan_step(&mut sc.batch, &mut sc.events, stats, Some(code));
                    let ahead = more && w.last_end.is_some();
                    if ahead {
                        w.read_ahead(&mut sc.ahead, simd, ctx);
                    }
                    more.then_some((w.k as i32, ahead))
                };
                if live != 0 && lanes::leap(self.simd, ctx, leap, live, &mut fetches, &mut stop) {
                    for g in rays_of(live) {
                        if let Some(w) = &mut walks[g] {
                            // A lane that ran past its ray's end stopped without `stop`.
                            w.k = w.k.max(leap.k[g] as i64);
                        }
                    }
                    planning &= !live;
                }
                stats.fetches += fetches;
            }
            while planning != 0 {
                for g in rays_of(planning) {
                    if let Some(w) = &mut walks[g] {
                        let sc = &mut scratch[g];
                        if !w.plan_step(&mut sc.batch, &mut sc.events, stats, None) {
                            planning &= !(1 << g);
                        }
                    }
                }
            }
            // Evaluate and composite each planned batch. Two of at most `HALF` samples share one
            // evaluation (the first ray's in the lanes below `HALF`, the second's from it on); with
            // AVX-512, two larger ones are joined into one evaluation of two vectors whose
            // instructions interleave.
            let (mut halves, mut wholes): (Option<usize>, Option<usize>) = (None, None);
            for g in rays_of(started) {
                let Some(w) = &walks[g] else { continue };
                let n = scratch[g].batch.n;
                if scratch[g].events.n == 0 {
                    pixels[g] = w.acc.to_array();
                    walks[g] = None;
                    continue;
                }
                stats.evaluated += n as u64;
                let (waiting, off) = match n {
                    ..=HALF => (&mut halves, HALF),
                    _ if self.join => (&mut wholes, LANES),
                    _ => {
                        self.evaluate_and_finish((g, None, 0), &mut walks, scratch, out, stats, pixels, &mut firsts);
                        continue;
                    }
                };
                match waiting.take() {
                    Some(first) => self.evaluate_and_finish(
                        (first, Some(g), off),
                        &mut walks,
                        scratch,
                        out,
                        stats,
                        pixels,
                        &mut firsts,
                    ),
                    None => *waiting = Some(g),
                }
            }
            // The last of each kind: together where there are both (a half fits a whole's second
            // vector).
            let last = match (wholes, halves) {
                (Some(a), Some(b)) => Some((a, Some(b), LANES)),
                (Some(g), None) | (None, Some(g)) => Some((g, None, 0)),
                (None, None) => None,
            };
            if let Some(last) = last {
                self.evaluate_and_finish(last, &mut walks, scratch, out, stats, pixels, &mut firsts);
            }
        }
        let [quick, slow] = firsts;
        if quick + slow > 0 {
            *first = if quick > slow { HALF } else { LANES };
        }
    }

    /// Evaluates the batch of ray `first`, with ray `second`'s put into it from lane `off` where
    /// there is one ([`Batch::pair`] at `HALF`, [`Batch::join`] at `LANES`), and composites each
    /// ray's part; counts first batches by whether they finished their ray.
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    fn evaluate_and_finish(
        &self,
        (first, second, off): (usize, Option<usize>, usize),
        walks: &mut [Option<RayWalk<'a>>; GROUP],
        scratch: &mut [Planned],
        out: &mut Evaluated,
        stats: &mut Stats,
        pixels: &mut [[f32; 4]],
        firsts: &mut [u32; 2],
    ) {
        if let Some(b) = second {
            let (into, from) = if first < b {
                let (lo, hi) = scratch.split_at_mut(b);
                (&mut lo[first].batch, &hi[0].batch)
            } else {
                let (lo, hi) = scratch.split_at_mut(first);
                (&mut hi[0].batch, &lo[b].batch)
            };
            if off == HALF { into.pair(from) } else { into.join(from) }
        }
        self.evaluate(&scratch[first].batch, out);
        for (r, off) in [Some((first, 0)), second.map(|b| (b, off))].into_iter().flatten() {
            if let Some(done) = self.finish_batch(&mut walks[r], &scratch[r], out, off, stats, &mut pixels[r]) {
                firsts[!done as usize] += 1;
            }
        }
    }

    /// The bare resampling work of one ray: every sample's opacity and, where it is non-zero, its
    /// gradient — the reads and interpolations the reference method does, without shading,
    /// compositing or early termination. Returns (samples, a checksum that keeps the work alive).
    pub fn resample_only(&self, ray: &Ray) -> (u64, f32) {
        self.resample_ray(ray, &mut Scratch::default())
    }

    /// [`Kernel::resample_only`] with the kernel's lane path: 16 samples at a time in SIMD lanes
    /// where the kernel has them.
    pub(crate) fn resample_ray(&self, ray: &Ray, scratch: &mut Scratch) -> (u64, f32) {
        if self.lanes.is_some() {
            return self.resample_group(std::slice::from_ref(ray), scratch);
        }
        let Some((k0, k1, line)) = self.locate(ray) else { return (0, 0.0) };
        let mut sum = 0.0f32;
        for k in k0..=k1 {
            sum += self.resample_point(line.at(k).0);
        }
        ((k1 - k0 + 1) as u64, sum)
    }

    /// [`Kernel::resample_ray`] for up to [`GROUP`] rays walked as [`Kernel::cast_group`] walks the
    /// reference method's: in rounds of [`LANES`] consecutive samples of each ray in turn, so that
    /// the group's reads meet the caches as its casts do.
    pub(crate) fn resample_group(&self, rays: &[Ray], scratch: &mut Scratch) -> (u64, f32) {
        debug_assert!(rays.len() <= GROUP);
        let mut walks: [Option<(i64, i64, RayLine)>; GROUP] = [None; GROUP];
        let (mut samples, mut sum) = (0u64, 0.0f32);
        for (w, ray) in walks.iter_mut().zip(rays) {
            *w = self.locate(ray);
        }
        // Each round takes 16 samples of every ray left, two rays' batches in one evaluation
        // where the render joins them.
        let mut left = true;
        while left {
            left = false;
            let mut waiting = false;
            for w in walks.iter_mut() {
                let Some((k, k1, line)) = w.as_mut() else { continue };
                let batch = if waiting { &mut scratch.second } else { &mut scratch.batch };
                batch.start(*line);
                let stop = (*k1 + 1).min(*k + LANES as i64);
                batch.push_run(*k, stop);
                *k = stop;
                samples += batch.n as u64;
                if *k > *k1 {
                    *w = None;
                } else {
                    left = true;
                }
                if self.join && !waiting && batch.n > HALF {
                    waiting = true;
                    continue;
                }
                if waiting {
                    scratch.batch.join(&scratch.second);
                    waiting = false;
                }
                sum += self.resample_batch(scratch);
            }
            if waiting {
                sum += self.resample_batch(scratch);
            }
        }
        (samples, sum)
    }

    /// The resampling work of the samples in `scratch`'s batch (at least one): in the lanes where
    /// the kernel has them, scalar otherwise. Returns a checksum: from the lanes, their last
    /// sample's values only (the lanes' call cannot be elided, and a sum over every lane would add
    /// a chain of dependent additions the kernel does not have).
    fn resample_batch(&self, scratch: &mut Scratch) -> f32 {
        let Scratch { batch, out, .. } = scratch;
        if let Some(ctx) = &self.lanes
            && lanes::resample(self.simd, ctx, batch, out)
        {
            let last = batch.n - 1;
            return out.alpha[last] + out.diffuse[0][last];
        }
        (0..batch.n).map(|i| self.resample_point(batch.at(i).0)).sum()
    }

    /// The resampling work of one sample, scalar: opacity and, where it is non-zero, the gradient.
    #[inline]
    fn resample_point(&self, p: Vec3) -> f32 {
        let alpha = self.sampler.opacity(p);
        if alpha > 0.0 { alpha + self.sampler.gradient(p).x } else { 0.0 }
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

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use crate::camera::Placement;
    use crate::shade::{Light, Material};
    use crate::transfer::OpacityVolume;

    /// The transparency falls to exactly 0, never into the subnormals, and then nothing more is
    /// added; above [`OPAQUE_BELOW`] it is the plain product.
    #[test]
    fn transparency_goes_to_zero_not_into_the_subnormals() {
        let mut acc = Accumulator::EMPTY;
        let mut product = 1.0f32;
        for _ in 0..200 {
            acc.add_shaded(0.5, Vec3A::ONE);
            product *= 0.5;
            let t = acc.transparency;
            assert!(t == 0.0 || t.is_normal(), "{t:e}");
            assert_eq!(t, if product < OPAQUE_BELOW { 0.0 } else { product });
        }
        let before = acc.color;
        acc.add_shaded(0.9, Vec3A::ONE);
        assert_eq!((acc.color, acc.transparency), (before, 0.0));
    }

    /// The rays' setup in AVX-512 lanes has the scalar setup's bits: sample ranges, lines and
    /// walker terms, for rays through, along the faces of, beside and parallel to the axes of a
    /// placed volume (rotated, anisotropic), every count of rays a call takes.
    #[test]
    fn located_in_lanes_as_one_at_a_time() {
        if !Simd::Avx512.available() {
            eprintln!("skipped: this CPU has no AVX-512");
            return;
        }
        let dims = [9, 6, 13];
        let n: usize = dims.iter().product();
        let o =
            OpacityVolume::from_parts(dims, vec![1000; n], VoxelColor::ByOpacity { semi: [1.0; 3], opaque: [1.0; 3] });
        let v = crate::Volume::from_scalars(dims, crate::Scalars::U8(vec![0; n])).unwrap();
        let mut geometry = v.geometry();
        geometry.world_from_index = glam::DMat3::from_diagonal(glam::DVec3::new(0.7, 1.3, 0.9));
        geometry.origin = glam::DVec3::new(-3.0, 2.0, 1.0);
        let placement = Placement { rotate_deg: [20.0, -35.0, 50.0], ..Placement::default() };
        let mut x = 12345u32;
        let mut rnd = move || {
            x ^= x << 13;
            x ^= x >> 17;
            x ^= x << 5;
            x as f64 / u32::MAX as f64
        };
        for rotated in [false, true] {
            let place = if rotated { placement } else { Placement::default() };
            let settings =
                super::super::RenderSettings { simd: Simd::Avx512, ..super::super::RenderSettings::reference() };
            let scene = Scene::new(&o, None, &geometry, &place, &[], &Material::default(), settings).unwrap();
            let k = Kernel::new(&scene);
            let c = scene.center();
            let r = scene.radius();
            let mut rays = Vec::new();
            for i in 0..2000 {
                let origin = c + glam::DVec3::new(rnd() - 0.5, rnd() - 0.5, rnd() - 0.5) * (4.0 * r);
                let target = c + glam::DVec3::new(rnd() - 0.5, rnd() - 0.5, rnd() - 0.5) * (1.5 * r);
                let mut dir = (target - origin).normalize();
                // Some directions along the axes and the box's faces.
                match i % 7 {
                    0 => dir = glam::DVec3::new(dir.x, 0.0, 0.0).normalize_or(glam::DVec3::X),
                    1 => dir = glam::DVec3::new(0.0, dir.y, dir.z).normalize_or(glam::DVec3::Y),
                    _ => {}
                }
                rays.push(Ray { origin, dir, t_near: if i % 5 == 0 { rnd() * r } else { 0.0 }, t_far: f64::INFINITY });
            }
            let (mut hits, mut lanes) = (0, [None; LOCATE]);
            for count in 1..=LOCATE {
                for chunk in rays.chunks(count) {
                    // SAFETY: AVX-512 is available (checked above).
                    unsafe { k.locate_lanes(chunk, &mut lanes) };
                    for (ray, got) in chunk.iter().zip(&lanes) {
                        let want =
                            k.locate(ray).map(|(k0, k1, line)| (k0, k1, line, Walker::terms(line.d * line.step)));
                        let bits = |l: &Located| {
                            l.map(|(k0, k1, line, t)| {
                                let f = |v: Vec3| v.to_array().map(f32::to_bits);
                                (
                                    k0,
                                    k1,
                                    [f(line.o), f(line.d), f(line.o_scene), f(line.d_scene)],
                                    line.step.to_bits(),
                                    t.along.map(f32::to_bits),
                                    t.down,
                                    t.per_voxel,
                                    t.margin,
                                )
                            })
                        };
                        assert_eq!(bits(got), bits(&want), "ray {ray:?}");
                        hits += want.is_some() as usize;
                    }
                }
            }
            assert!(hits > 2000 && hits < 2000 * LOCATE, "{hits} rays hit");
        }
    }

    /// Each lane of each SIMD path equals the scalar sample field by field, at random positions
    /// (inside, on and beyond the border) of a random volume.
    #[test]
    fn lanes_equal_the_scalar_sample() {
        let dims = [6, 5, 7];
        let n: usize = dims.iter().product();
        let mut x = 987654321u32;
        let mut rnd = move || {
            x ^= x << 13;
            x ^= x >> 17;
            x ^= x << 5;
            x
        };
        let op: Vec<u16> = (0..n).map(|_| if rnd() % 3 == 0 { 0 } else { (rnd() % 65536) as u16 }).collect();
        let o = OpacityVolume::from_parts(
            dims,
            op,
            VoxelColor::ByOpacity { semi: [0.2, 0.4, 0.6], opaque: [1.0, 0.9, 0.8] },
        );
        let v = crate::Volume::from_scalars(dims, crate::Scalars::U8(vec![0; n])).unwrap();
        let lights = [
            Light::Directional { towards: [0.3, 0.5, 0.8], color: [1.0, 0.9, 0.8] },
            Light::Point { position: [0.3, -0.8, 1.5], color: [0.5, 0.6, 0.7], reference_distance: 0.0 },
        ];
        for simd in [Simd::Avx2, Simd::Avx512] {
            if !simd.available() {
                continue;
            }
            let settings = super::super::RenderSettings { simd, ..super::super::RenderSettings::reference() };
            let scene =
                Scene::new(&o, None, &v.geometry(), &Placement::default(), &lights, &Material::default(), settings)
                    .unwrap();
            let k = Kernel::new(&scene);
            assert_eq!(k.simd(), simd);
            let mut unit = || Vec3::new(rnd() as f32, rnd() as f32, rnd() as f32) / u32::MAX as f32;
            for round in 0..450 {
                // Random lines through and around the volume, their samples scattered along them:
                // one ray's batch, two rays' halves evaluated together (every third round), or
                // two rays' batches joined (AVX-512, every third round from the second: the first
                // of 9 to 16 samples, so that lanes may stay empty below 16, the second a dense run
                // of 1 to 16).
                let mut line = || RayLine {
                    o: unit() * 8.0 - 0.5,
                    d: unit() - 0.5,
                    o_scene: unit(),
                    d_scene: (unit() - 0.5).normalize(),
                    step: 0.5 + unit().x,
                };
                let mut s = Scratch::default();
                s.batch.start(line());
                // (The kernel joins batches only with AVX-512.)
                let (paired, joined) = (round % 3 == 0, round % 3 == 1 && simd == Simd::Avx512);
                let mut other = Batch::default();
                other.start(line());
                let first = if joined { 9 + ((unit().x * 8.0) as usize).min(7) } else { LANES };
                for i in 0..first {
                    let k = (unit().x * 24.0) as i64 - 12;
                    if paired && i >= HALF {
                        other.push(k)
                    } else {
                        s.batch.push(k)
                    };
                }
                let mine = s.batch.clone();
                if paired {
                    s.batch.pair(&other);
                }
                let mut lanes: Vec<usize> = (0..first).collect();
                if joined {
                    let from = (unit().x * 24.0) as i64 - 12;
                    let n = 1 + ((unit().x * LANES as f32) as i64).min(LANES as i64 - 1);
                    other.push_run(from, from + n);
                    assert_eq!((other.n, other.active), (n as usize, (1u32 << n) - 1));
                    assert!((0..n as usize).all(|i| other.k[i] == (from + i as i64) as f32));
                    s.batch.join(&other);
                    assert_eq!(s.batch.active, ((1u32 << first) - 1) | ((1u32 << n) - 1) << LANES);
                    lanes.extend(LANES..LANES + n as usize);
                }
                k.evaluate(&s.batch, &mut s.out);
                for i in lanes {
                    // Each lane as its own ray's batch holds it, before they were put together.
                    let (batch, j) = match i {
                        _ if paired && i >= HALF => (&other, i - HALF),
                        _ if joined && i >= LANES => (&other, i - LANES),
                        _ => (&mine, i),
                    };
                    let (p, pos) = batch.at(j);
                    let view = -batch.line(j).d_scene;
                    let want = k.sample(p, pos, view, &k.gradient_to_scene);
                    let got = Sample::get(&s.out, i);
                    assert_eq!(got.alpha.to_bits(), want.alpha.to_bits(), "{} alpha at {p}", simd.name());
                    assert_eq!(got.shading, want.shading, "{} shading at {p}", simd.name());
                    assert_eq!(got.color, want.color, "{} colour at {p}", simd.name());
                }
            }
        }
    }
}
