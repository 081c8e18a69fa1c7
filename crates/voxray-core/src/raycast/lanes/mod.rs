//! Samples in SIMD lanes: up to [`LANES`] samples of one ray (opacity, gradient, Phong shading and
//! colour) computed side by side with AVX2 (8 lanes) or AVX-512 (16 lanes), chosen at run time, so
//! the binary still runs on any x86-64 (scalar path). A batch is evaluated in two vectors at once
//! where it fills them ([`pair::Pair`]: two AVX2 vectors, or with AVX-512 two rays' batches
//! joined), so that the two chains of dependent instructions overlap.
//!
//! Invariant: every lane performs the scalar kernel's IEEE operations in the scalar kernel's order
//! (no fused multiply-add, no approximate reciprocals), so a lane's result is bit-identical to
//! [`super::Kernel`]'s scalar sample, cells at the volume's border included (their gradient takes
//! the six clamped trilinear taps, as the scalar one does).

#[cfg(target_arch = "x86_64")]
mod avx2;
#[cfg(target_arch = "x86_64")]
mod avx512;
mod packet;
#[cfg(target_arch = "x86_64")]
mod pair;
mod stream;

pub(crate) use packet::{Entry, PacketContext, PacketLanes, PacketRay};
pub(crate) use stream::WalkQueue;

use serde::{Deserialize, Serialize};

use crate::accel::intervals::LEAP_MARGIN;
use crate::shade::KernelLight;
use crate::transfer::OPACITY_ONE;

/// Samples evaluated together (AVX-512 width; AVX2 takes them in two halves).
pub(crate) const LANES: usize = 16;

/// Which instruction set the sample lanes use.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Simd {
    /// The widest this CPU has.
    #[default]
    Auto,
    /// One sample at a time.
    Scalar,
    /// 8 lanes (x86-64 AVX2).
    Avx2,
    /// 16 lanes (x86-64 AVX-512F).
    Avx512,
}

impl Simd {
    /// Name as the command line spells it.
    pub fn name(self) -> &'static str {
        match self {
            Simd::Auto => "auto",
            Simd::Scalar => "scalar",
            Simd::Avx2 => "avx2",
            Simd::Avx512 => "avx512",
        }
    }
    /// Parses a command-line name.
    pub fn parse(s: &str) -> Option<Simd> {
        [Simd::Auto, Simd::Scalar, Simd::Avx2, Simd::Avx512].into_iter().find(|m| m.name() == s)
    }
    /// Whether this CPU runs the path (`Auto` and `Scalar` always do).
    pub fn available(self) -> bool {
        match self {
            Simd::Auto | Simd::Scalar => true,
            #[cfg(target_arch = "x86_64")]
            Simd::Avx2 => std::arch::is_x86_feature_detected!("avx2"),
            #[cfg(target_arch = "x86_64")]
            Simd::Avx512 => std::arch::is_x86_feature_detected!("avx512f"),
            #[cfg(not(target_arch = "x86_64"))]
            _ => false,
        }
    }
    /// The path a render asking for `self` takes: `Auto` becomes the widest available one, and a
    /// path this CPU lacks falls back to the next narrower one.
    pub fn resolve(self) -> Simd {
        let order = [Simd::Avx512, Simd::Avx2, Simd::Scalar];
        let start = match self {
            Simd::Auto | Simd::Avx512 => 0,
            Simd::Avx2 => 1,
            Simd::Scalar => 2,
        };
        order[start..].iter().copied().find(|s| s.available()).unwrap_or(Simd::Scalar)
    }
}

/// Where a ray's samples are: sample `k` at `o + d·(k·step)` in index space and at
/// `o_scene + d_scene·(k·step)` in the scene, computed in `f32` in that order by every path.
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct RayLine {
    pub o: glam::Vec3,
    pub d: glam::Vec3,
    pub o_scene: glam::Vec3,
    pub d_scene: glam::Vec3,
    pub step: f32,
}

impl RayLine {
    /// Sample `k`'s position in index space and in the scene.
    #[inline(always)]
    pub fn at(&self, k: i64) -> (glam::Vec3, glam::Vec3) {
        self.at_index(k as f32)
    }

    /// [`RayLine::at`] of the sample index already as `f32` (as a [`Batch`] holds it).
    #[inline(always)]
    pub fn at_index(&self, k: f32) -> (glam::Vec3, glam::Vec3) {
        let t = k * self.step;
        (self.o + self.d * t, self.o_scene + self.d_scene * t)
    }
}

/// Lanes a ray's batch holds when two rays share one evaluation.
pub(crate) const HALF: usize = LANES / 2;

/// Lanes of two rays' batches evaluated together ([`Batch::join`]).
pub(crate) const WIDE: usize = 2 * LANES;

/// The mask of the low `n` lanes (`n ≤ 32`).
#[inline(always)]
fn low_lanes(n: usize) -> u32 {
    if n >= 32 { u32::MAX } else { (1u32 << n) - 1 }
}

/// Samples of one ray or two, by index: the lanes compute their positions. Lanes
/// below `split` lie on `lines[0]`, the others on `lines[1]`: two rays' halves ([`Batch::pair`]) or
/// two rays' batches ([`Batch::join`], up to [`WIDE`] lanes).
#[derive(Clone, Debug)]
pub(crate) struct Batch {
    /// Lanes up to the last sample's (a joined batch's second ray starts at lane `LANES`).
    pub n: usize,
    pub lines: [RayLine; 2],
    pub split: usize,
    /// Each lane's sample index, as `f32` (the value `RayLine::at` multiplies by the step).
    pub k: [f32; WIDE],
    /// The lanes holding a sample (below `n`; a joined batch's first ray may leave a gap).
    pub active: u32,
    /// Sub-samples of the short coherent segment from each lane to the next that [`segments`]
    /// prepares (0: none), and the most of them (0: no segment is marked).
    pub segments: [i32; WIDE],
    pub longest: i32,
}

impl Default for Batch {
    fn default() -> Self {
        Batch {
            n: 0,
            lines: [RayLine::default(); 2],
            split: LANES,
            k: [0.0; WIDE],
            active: 0,
            segments: [0; WIDE],
            longest: 0,
        }
    }
}

impl Batch {
    /// Appends sample `k`; returns its lane.
    #[inline(always)]
    pub fn push(&mut self, k: i64) -> usize {
        let i = self.n;
        self.k[i] = k as f32;
        self.active |= 1 << i;
        self.n += 1;
        i
    }

    /// Appends samples `from .. to` (consecutive indices; at least none).
    #[inline(always)]
    pub fn push_run(&mut self, from: i64, to: i64) {
        // In registers: `push` in a loop stores the count and the active lanes each time.
        let (mut n, mut active) = (self.n, self.active);
        for k in from..to {
            self.k[n] = k as f32;
            active |= 1 << n;
            n += 1;
        }
        (self.n, self.active) = (n, active);
    }

    /// Starts a batch of one ray's samples on `line`.
    #[inline]
    pub fn start(&mut self, line: RayLine) {
        self.n = 0;
        self.active = 0;
        self.lines = [line; 2];
        self.split = LANES;
        if self.longest > 0 {
            self.segments = [0; WIDE];
            self.longest = 0;
        }
    }

    /// Marks a short coherent segment of `n` sub-samples from lane `i` to lane `i + 1`.
    #[inline]
    pub fn mark_segment(&mut self, i: usize, n: i32) {
        debug_assert!(n > 0);
        self.segments[i] = n;
        self.longest = self.longest.max(n);
    }

    /// The line lane `i` lies on.
    #[inline]
    pub fn line(&self, i: usize) -> &RayLine {
        &self.lines[(i >= self.split) as usize]
    }

    /// Lane `i`'s position in index space and in the scene, as the lanes compute it.
    #[inline]
    pub fn at(&self, i: usize) -> (glam::Vec3, glam::Vec3) {
        self.line(i).at_index(self.k[i])
    }

    /// Takes `other`'s samples (at most [`HALF`]) into lanes `HALF ..`, this batch holding at most
    /// `HALF`: the two rays are evaluated together.
    #[inline]
    pub fn pair(&mut self, other: &Batch) {
        debug_assert!(self.n <= HALF && other.n <= HALF && self.split == LANES);
        // Whole halves (a fixed size, copied in registers); lanes past `other.n` are not active.
        self.k[HALF..LANES].copy_from_slice(&other.k[..HALF]);
        if other.longest > 0 {
            self.segments[HALF..LANES].copy_from_slice(&other.segments[..HALF]);
            self.longest = self.longest.max(other.longest);
        }
        self.lines[1] = other.lines[0];
        self.split = HALF;
        self.n = HALF + other.n;
        self.active |= other.active << HALF;
    }

    /// Takes `other`'s samples into lanes `LANES ..`, both batches of one ray each: the two rays
    /// are evaluated together, their vectors' instructions interleaved.
    #[inline]
    pub fn join(&mut self, other: &Batch) {
        debug_assert!(self.n <= LANES && other.n <= LANES && self.split == LANES && other.split == LANES);
        // A whole batch (a fixed size, copied in registers); lanes past `other.n` are not active.
        self.k[LANES..].copy_from_slice(&other.k[..LANES]);
        if other.longest > 0 {
            self.segments[LANES..].copy_from_slice(&other.segments[..LANES]);
            self.longest = self.longest.max(other.longest);
        }
        self.lines[1] = other.lines[0];
        self.n = LANES + other.n;
        self.active |= other.active << LANES;
    }
}

/// Lanes `at .. at + L::N` of a batch split at `split`: `lo` below it, `hi` from it on.
#[inline(always)]
fn by_ray<L: Lanes>(split: usize, at: usize, lo: f32, hi: f32) -> L::F {
    let below = split.saturating_sub(at).min(L::N);
    if below == L::N {
        L::splat(lo)
    } else if below == 0 {
        L::splat(hi)
    } else {
        let upper = low_lanes(L::N) & !low_lanes(below);
        L::select(L::from_bits(upper), L::splat(hi), L::splat(lo))
    }
}

/// Lanes `at .. at + L::N` of `batch`: their positions along `o + d·t`, `t = k·step`, in index
/// space or (`scene`) in the scene, each on its ray's line.
#[inline(always)]
fn batch_positions<L: Lanes>(batch: &Batch, at: usize, scene: bool) -> [L::F; 3] {
    let ([a, b], s) = (&batch.lines, batch.split);
    let t = L::mul(L::load(&batch.k, at), by_ray::<L>(s, at, a.step, b.step));
    let ((oa, da), (ob, db)) =
        if scene { ((a.o_scene, a.d_scene), (b.o_scene, b.d_scene)) } else { ((a.o, a.d), (b.o, b.d)) };
    // Written out: a closure (`array::from_fn`) is not inlined into the `#[target_feature]` caller.
    [
        L::add(by_ray::<L>(s, at, oa.x, ob.x), L::mul(by_ray::<L>(s, at, da.x, db.x), t)),
        L::add(by_ray::<L>(s, at, oa.y, ob.y), L::mul(by_ray::<L>(s, at, da.y, db.y), t)),
        L::add(by_ray::<L>(s, at, oa.z, ob.z), L::mul(by_ray::<L>(s, at, da.z, db.z), t)),
    ]
}

/// What the lanes computed: opacity, shading terms and material colour per lane (all zero where the
/// opacity is zero), and the compositing weights where [`weigh`] ran.
#[derive(Clone, Debug, Default)]
pub(crate) struct Evaluated {
    pub alpha: [f32; WIDE],
    pub diffuse: [[f32; WIDE]; 3],
    pub specular: [[f32; WIDE]; 3],
    pub color: [[f32; WIDE]; 3],
    /// For compositing, where [`weigh`] ran: the corrected opacity `α'` and the shaded colour
    /// `diffuse·color + specular` (meaningless where the opacity is 0).
    pub weight: [f32; WIDE],
    pub shaded: [[f32; WIDE]; 3],
    /// Where [`segments`] ran: for a coherent segment from lane `i` to lane `i + 1` of at most
    /// [`SEGMENT`] sub-samples, sub-sample `j`'s interpolated opacity, its weight (corrected
    /// opacity) and shaded colour at `[j][i]`.
    pub seg_alpha: [[f32; WIDE]; SEGMENT],
    pub seg_weight: [[f32; WIDE]; SEGMENT],
    pub seg_shaded: [[[f32; WIDE]; 3]; SEGMENT],
}

/// Sub-samples of the coherent segments [`segments`] prepares (longer ones are composited one by
/// one): E's coherent lengths are nearly all two sub-samples.
pub(crate) const SEGMENT: usize = 4;

/// The read-only inputs of the lanes: the opacity volume, the gradient's scene transform and the
/// lighting, prepared by the kernel.
pub(crate) struct LaneContext<'a> {
    pub opacity: &'a [u16],
    pub dims: [i32; 3],
    pub stride_y: i32,
    pub stride_z: i32,
    pub max: [f32; 3],
    /// Columns of the index-to-scene gradient matrix.
    pub to_scene: [[f32; 3]; 3],
    pub lights: &'a [KernelLight],
    pub ka: f32,
    pub kd: f32,
    pub ks: f32,
    /// Whole specular exponent.
    pub power: u32,
    /// [`crate::shade::Shader::specular_floor`].
    pub specular_floor: f32,
    /// Colour by opacity: `semi + (opaque − semi)·α`, as (semi, opaque − semi); `None` when colour is
    /// per voxel.
    pub tint: Option<([f32; 3], [f32; 3])>,
    /// Per-voxel colours (RGBA bytes, a voxel's four at 4 × its index), which the lanes interpolate
    /// as `Sampler::color` does; `None` where colour follows the opacity, or where the volume is too
    /// large for those byte offsets to fit 32 bits (the kernel then fills the colour in after the
    /// lanes).
    pub rgb: Option<&'a [u8]>,
    /// Whether `lights` holds a point light (the lanes then need their scene positions).
    pub point_lights: bool,
}

impl LaneContext<'_> {
    /// Whether the lanes can take this volume: every axis at least 4 voxels (so a safe interior
    /// cell exists) and indices that fit the gathers' 32-bit offsets.
    pub fn supports(dims: [usize; 3]) -> bool {
        dims.iter().all(|&d| d >= 4) && dims.iter().product::<usize>() < (i32::MAX as usize) / 2
    }
}

/// Evaluates `batch` with `simd` (a resolved, available, non-scalar path). Returns false, computing
/// nothing, when the path is not compiled in.
/// Each sample is seen along its line's direction (the view vector is `−d_scene`).
pub(crate) fn evaluate(simd: Simd, ctx: &LaneContext, batch: &Batch, out: &mut Evaluated) -> bool {
    match simd {
        #[cfg(target_arch = "x86_64")]
        Simd::Avx2 => {
            // SAFETY: `simd` was resolved against the running CPU's features.
            unsafe { avx2::evaluate(ctx, batch, out) };
            true
        }
        #[cfg(target_arch = "x86_64")]
        Simd::Avx512 => {
            // SAFETY: as above.
            unsafe { avx512::evaluate(ctx, batch, out) };
            true
        }
        _ => false,
    }
}

/// Casts `rays` with `simd` (a resolved, available, non-scalar path) in packets of rays, one a
/// lane ([`packet`]), into `results`. Returns false, casting nothing, when the path is not compiled
/// in.
///
/// # Safety
/// As [`packet::cast_lanes`].
#[allow(clippy::too_many_arguments)]
pub(crate) unsafe fn cast_packets(
    simd: Simd,
    ctx: &LaneContext,
    leap: &LeapContext,
    pc: &PacketContext,
    rays: &[PacketRay],
    queue: (&[Entry], &mut Vec<Entry>, &mut Vec<Entry>),
    results: &mut [[f32; 4]],
    stats: &mut super::Stats,
    st: (&mut PacketLanes, &mut u32),
    out: &mut Evaluated,
) -> bool {
    match simd {
        #[cfg(target_arch = "x86_64")]
        Simd::Avx2 => {
            // SAFETY: `simd` was resolved against the running CPU's features; the caller vouches
            // for the rest.
            unsafe { avx2::cast_packets(ctx, leap, pc, rays, queue, results, stats, st, out) };
            true
        }
        #[cfg(target_arch = "x86_64")]
        Simd::Avx512 => {
            // SAFETY: as above.
            unsafe { avx512::cast_packets(ctx, leap, pc, rays, queue, results, stats, st, out) };
            true
        }
        _ => false,
    }
}

/// Weighs every lane of `out` for compositing, as `Kernel::composite` does a sample: the opacity
/// corrected to `1 − √(1 − α)` (`half`) or kept (exponent 1), 1 at `α ≥ 1`; and the shaded colour
/// `diffuse·color + specular`. Returns false when the path is not compiled in.
pub(crate) fn weigh(simd: Simd, half: bool, width: usize, out: &mut Evaluated) -> bool {
    match simd {
        #[cfg(target_arch = "x86_64")]
        Simd::Avx2 => {
            // SAFETY: `simd` was resolved against the running CPU's features.
            unsafe { avx2::weigh(half, width, out) };
            true
        }
        #[cfg(target_arch = "x86_64")]
        Simd::Avx512 => {
            // SAFETY: as above.
            unsafe { avx512::weigh(half, width, out) };
            true
        }
        _ => false,
    }
}

/// [`weigh`] for lanes `at .. at + L::N`.
///
/// # Safety
/// Runs with `L`'s instruction set.
#[inline(always)]
pub(crate) unsafe fn weigh_lanes<L: Lanes>(half: bool, out: &mut Evaluated, at: usize) {
    let alpha = L::load(&out.alpha, at);
    L::store(corrected::<L>(half, alpha), &mut out.weight, at);
    for c in 0..3 {
        let d = L::load(&out.diffuse[c], at);
        let m = L::load(&out.color[c], at);
        let s = L::load(&out.specular[c], at);
        L::store(L::add(L::mul(d, m), s), &mut out.shaded[c], at);
    }
}

/// `OpacityCorrection::apply` in the lanes, where it is exact: `1 − √(1 − α)` (`half`: exponent ½)
/// or `α` (exponent 1), and 1 at `α ≥ 1`.
#[inline(always)]
fn corrected<L: Lanes>(half: bool, alpha: L::F) -> L::F {
    let one = L::splat(1.0);
    let c = if half { L::sub(one, L::sqrt(L::sub(one, alpha))) } else { alpha };
    L::select(L::gt(one, alpha), c, one)
}

/// Prepares the sub-samples of the coherent segments between neighbouring lanes of `out`, as
/// `Kernel::composite_segment` composites them: `n[i]` sub-samples (1 ..= [`SEGMENT`]) of the
/// segment from lane `i` to lane `i + 1` (0: none from lane `i`), colour by opacity (`tint`: semi,
/// opaque − semi), the correction exact (`half`: exponent ½, else 1), in the lanes below `width`;
/// sub-samples from `subs` on (the longest segment's count) are not prepared. Each lane's opacity
/// and shading must be in `out` ([`evaluate`]). Returns false, computing nothing, when the path is
/// not compiled in.
pub(crate) fn segments(
    simd: Simd,
    half: bool,
    tint: &([f32; 3], [f32; 3]),
    n: &[i32; WIDE],
    width: usize,
    subs: usize,
    out: &mut Evaluated,
) -> bool {
    match simd {
        #[cfg(target_arch = "x86_64")]
        Simd::Avx2 => {
            // SAFETY: `simd` was resolved against the running CPU's features.
            unsafe { avx2::segments(half, tint, n, width, subs, out) };
            true
        }
        #[cfg(target_arch = "x86_64")]
        Simd::Avx512 => {
            // SAFETY: as above.
            unsafe { avx512::segments(half, tint, n, width, subs, out) };
            true
        }
        _ => false,
    }
}

/// Each lane's upper neighbour in `out` (lane `i + 1` at `i`; the last lane has none, since a
/// segment's far end is a lane of the batch): opacity, diffuse and specular, for [`segment_lanes`].
pub(crate) fn neighbours(out: &Evaluated) -> [[f32; WIDE]; 7] {
    let mut next = [[0.0f32; WIDE]; 7];
    let up = |next: &mut [f32; WIDE], v: &[f32; WIDE]| next[..WIDE - 1].copy_from_slice(&v[1..]);
    up(&mut next[0], &out.alpha);
    for c in 0..3 {
        up(&mut next[1 + c], &out.diffuse[c]);
        up(&mut next[4 + c], &out.specular[c]);
    }
    next
}

/// [`segments`] for lanes `at .. at + L::N`; `next` holds each lane's neighbour above (lane
/// `i + 1` at `i`): opacity, diffuse and specular.
///
/// # Safety
/// Runs with `L`'s instruction set.
#[inline(always)]
pub(crate) unsafe fn segment_lanes<L: Lanes>(
    half: bool,
    (semi, span): &([f32; 3], [f32; 3]),
    n: &[i32; WIDE],
    next: &[[f32; WIDE]; 7],
    subs: usize,
    out: &mut Evaluated,
    at: usize,
) {
    let (zero, one) = (L::splat(0.0), L::splat(1.0));
    let count = L::iload(n, at);
    let (a0, a1) = (L::load(&out.alpha, at), L::load(&next[0], at));
    let (lit0, lit1) = (L::gt(a0, zero), L::gt(a1, zero));
    // `composite_segment`'s shading: the ends' mean where both are lit, else the lit one's.
    let both = L::and(lit0, lit1);
    let only0 = L::and_not(lit0, lit1);
    let mut d = [zero; 3];
    let mut sp = [zero; 3];
    for c in 0..3 {
        d[c] = mean_or_lit::<L>(both, only0, L::load(&out.diffuse[c], at), L::load(&next[1 + c], at));
        sp[c] = mean_or_lit::<L>(both, only0, L::load(&out.specular[c], at), L::load(&next[4 + c], at));
    }
    // Lanes without a segment divide by 1; what they compute is never read.
    let none = L::ilt(count, L::isplat(1));
    let inv = L::div(one, L::to_float(L::iselect(none, L::isplat(1), count)));
    let rise = L::sub(a1, a0);
    for j in 0..subs.min(SEGMENT) {
        let alpha = L::add(a0, L::mul(rise, L::mul(L::splat(j as f32), inv)));
        L::store(alpha, &mut out.seg_alpha[j], at);
        L::store(corrected::<L>(half, alpha), &mut out.seg_weight[j], at);
        for c in 0..3 {
            let material = L::add(L::splat(semi[c]), L::mul(L::splat(span[c]), alpha));
            L::store(L::add(L::mul(d[c], material), sp[c]), &mut out.seg_shaded[j][c], at);
        }
    }
}

/// `(e + f) / 2` in the lanes of `both`, `e` in those of `only_e`, `f` elsewhere. (A function, not
/// a closure: closures are not inlined into the `#[target_feature]` caller.)
#[inline(always)]
fn mean_or_lit<L: Lanes>(both: L::M, only_e: L::M, e: L::F, f: L::F) -> L::F {
    L::select(both, L::mul(L::add(e, f), L::splat(0.5)), L::select(only_e, e, f))
}

/// The resampling work alone (the bound of `voxray bench --bound`): opacity and, where it is
/// non-zero, the index-space gradient (in `out.diffuse`), without shading. Returns false when the
/// path is not compiled in.
pub(crate) fn resample(simd: Simd, ctx: &LaneContext, batch: &Batch, out: &mut Evaluated) -> bool {
    match simd {
        #[cfg(target_arch = "x86_64")]
        Simd::Avx2 => {
            // SAFETY: `simd` was resolved against the running CPU's features.
            unsafe { avx2::resample(ctx, batch, out) };
            true
        }
        #[cfg(target_arch = "x86_64")]
        Simd::Avx512 => {
            // SAFETY: as above.
            unsafe { avx512::resample(ctx, batch, out) };
            true
        }
        _ => false,
    }
}

/// The vector operations the lanes need. Implementations wrap one instruction set's intrinsics; every
/// method is `#[inline(always)]` so that it compiles inside the `#[target_feature]` entry point.
///
/// # Safety
/// Implementations may only be used from code running with their instruction set enabled.
pub(crate) unsafe trait Lanes {
    const N: usize;
    type F: Copy;
    type I: Copy;
    type M: Copy;

    fn splat(x: f32) -> Self::F;
    /// Loads `N` floats from `a[at..]` (panics if there are fewer).
    fn load(a: &[f32], at: usize) -> Self::F;
    fn store(v: Self::F, a: &mut [f32], at: usize);
    fn add(a: Self::F, b: Self::F) -> Self::F;
    fn sub(a: Self::F, b: Self::F) -> Self::F;
    fn mul(a: Self::F, b: Self::F) -> Self::F;
    fn div(a: Self::F, b: Self::F) -> Self::F;
    fn sqrt(a: Self::F) -> Self::F;
    /// `maxps` semantics: `b` where either is NaN.
    fn max(a: Self::F, b: Self::F) -> Self::F;
    fn min(a: Self::F, b: Self::F) -> Self::F;
    fn neg(a: Self::F) -> Self::F;
    fn gt(a: Self::F, b: Self::F) -> Self::M;
    /// `t` where `m`, else `f`.
    fn select(m: Self::M, t: Self::F, f: Self::F) -> Self::F;
    fn and(a: Self::M, b: Self::M) -> Self::M;
    fn and_not(a: Self::M, b: Self::M) -> Self::M;
    fn or(a: Self::M, b: Self::M) -> Self::M;
    fn bits(m: Self::M) -> u32;
    /// The mask with lane `i` set where bit `i` is.
    fn from_bits(bits: u32) -> Self::M;

    fn isplat(x: i32) -> Self::I;
    fn iadd(a: Self::I, b: Self::I) -> Self::I;
    fn imul(a: Self::I, b: Self::I) -> Self::I;
    fn ilt(a: Self::I, b: Self::I) -> Self::M;
    fn iselect(m: Self::M, t: Self::I, f: Self::I) -> Self::I;
    fn iand(a: Self::I, b: Self::I) -> Self::I;
    fn ior(a: Self::I, b: Self::I) -> Self::I;
    fn imax(a: Self::I, b: Self::I) -> Self::I;
    fn imin(a: Self::I, b: Self::I) -> Self::I;
    fn isub(a: Self::I, b: Self::I) -> Self::I;
    /// Shifts left by `n` bits.
    fn shl(a: Self::I, n: u32) -> Self::I;
    /// Shifts right by `n` bits, arithmetically.
    fn sar(a: Self::I, n: u32) -> Self::I;
    fn iload(a: &[i32], at: usize) -> Self::I;
    fn istore(v: Self::I, a: &mut [i32], at: usize);
    /// The 4 bytes at `v[i..]` of each lane of `m`, little-endian (0 in the other lanes, which
    /// read nothing).
    ///
    /// # Safety
    /// `i + 4 ≤ v.len()` in every lane of `m`.
    unsafe fn gather_bytes(v: &[u8], i: Self::I, m: Self::M) -> Self::I;
    /// Truncation towards zero.
    fn to_int(a: Self::F) -> Self::I;
    fn to_float(a: Self::I) -> Self::F;
    /// The voxels `v[i]` and `v[i + 1]` of each lane of `m` as floats, read as one 32-bit gather
    /// (0 in the other lanes, which read nothing).
    ///
    /// # Safety
    /// `i + 1 < v.len()` in every lane of `m`.
    unsafe fn gather_pair(v: &[u16], i: Self::I, m: Self::M) -> (Self::F, Self::F);
    /// A cell's two x corners in the lanes of `active`: `v[i]` and `v[i + 1]` where `m` (the cell
    /// has an x neighbour), `v[i]` twice elsewhere.
    ///
    /// # Safety
    /// In the lanes of `active`: `i + 1 < v.len()` where `m`, `1 ≤ i < v.len()` elsewhere.
    unsafe fn gather_corner(v: &[u16], i: Self::I, m: Self::M, active: Self::M) -> (Self::F, Self::F);
    /// The voxels `v[i] … v[i + 3]` of each lane of `m` as floats, read as one 64-bit gather per
    /// lane (0 in the other lanes, which read nothing).
    ///
    /// # Safety
    /// `i + 3 < v.len()` in every lane of `m`.
    unsafe fn gather_quad(v: &[u16], i: Self::I, m: Self::M) -> [Self::F; 4];
}

/// Rays [`leap`] walks at once: four vectors of 16 lanes, whose independent chains of code reads
/// overlap (each step of a walk waits for its read).
pub(crate) const WALKERS: usize = 4 * LANES;

/// Rays of a group in lanes for [`leap`]: where each one is and how its walker counts.
#[derive(Clone, Debug)]
pub(crate) struct LeapLanes {
    pub k: [i32; WALKERS],
    pub k1: [i32; WALKERS],
    pub o: [[f32; WALKERS]; 3],
    pub d: [[f32; WALKERS]; 3],
    /// Samples per voxel along each axis, and −1 where the ray goes down it (else 0):
    /// [`Walker::leap`](crate::accel::intervals::Walker)'s terms.
    pub along: [[f32; WALKERS]; 3],
    pub down: [[i32; WALKERS]; 3],
    /// The code each lane last read.
    pub code: [i32; WALKERS],
}

impl Default for LeapLanes {
    fn default() -> Self {
        LeapLanes {
            k: [0; WALKERS],
            k1: [0; WALKERS],
            o: [[0.0; WALKERS]; 3],
            d: [[0.0; WALKERS]; 3],
            along: [[0.0; WALKERS]; 3],
            down: [[0; WALKERS]; 3],
            code: [0; WALKERS],
        }
    }
}

impl LeapLanes {
    /// Puts a ray into lane `g`: at sample `k`, its last one `k1`, on `line`, with its walker's
    /// samples per voxel `along` each axis and the axes it goes `down`.
    #[inline]
    pub fn set(&mut self, g: usize, (k, k1): (i32, i32), line: &RayLine, along: [f32; 3], down: [bool; 3]) {
        self.k[g] = k;
        self.k1[g] = k1;
        for a in 0..3 {
            self.o[a][g] = line.o[a];
            self.d[a][g] = line.d[a];
            self.along[a][g] = along[a];
            self.down[a][g] = -(down[a] as i32);
        }
    }
}

/// The coding array as [`leap`] reads it.
#[derive(Clone, Copy)]
pub(crate) struct LeapContext<'a> {
    /// Bricked codes, followed by at least 3 bytes of padding.
    pub codes: &'a [u8],
    /// The bricks' corner codes for the octant the rays share ([`crate::accel::octant::corner_codes`],
    /// padded by 3 bytes), by which [`walk_step`] leaps where they are set; empty where the walk
    /// takes the cells' codes only.
    pub corners: &'a [u8],
    pub brick_row: i32,
    pub brick_slice: i32,
    pub max: [f32; 3],
    pub step: f32,
}

/// Advances the rays of `live` (bit per lane, [`WALKERS`] lanes) through empty intervals, all at
/// once, exactly as the scalar walker would (same positions, cells and leap lengths), but for the
/// leaps by corner codes where `ctx` has them ([`walk_step`]: the packets'). A lane that
/// meets a sample not at the start of an empty interval hands it and its code to
/// `stop(lane, k, Some(code))`, which walks what follows there and returns where the lane goes on
/// and whether to call it again, or `None` when its ray stops walking. Once every lane that stopped
/// in a step has been handed its code, those that asked are called again, `stop(lane, k, None)`
/// (what the first call started, such as reads, is then in flight for all of them together), and
/// return where they go on. A lane past its last sample stops. Returns false, doing nothing, when
/// the path is not compiled in. Adds the empty intervals taken to `fetches`.
pub(crate) fn leap(
    simd: Simd,
    ctx: &LeapContext,
    lanes: &mut LeapLanes,
    live: u64,
    fetches: &mut u64,
    stop: &mut dyn FnMut(usize, i32, Option<u8>) -> Option<(i32, bool)>,
) -> bool {
    match simd {
        #[cfg(target_arch = "x86_64")]
        Simd::Avx2 => {
            // SAFETY: `simd` was resolved against the running CPU's features.
            unsafe { avx2::leap(ctx, lanes, live, fetches, stop) };
            true
        }
        #[cfg(target_arch = "x86_64")]
        Simd::Avx512 => {
            // SAFETY: as above.
            unsafe { avx512::leap(ctx, lanes, live, fetches, stop) };
            true
        }
        _ => false,
    }
}

/// Whether the path walks rays as a stream ([`walk_stream`]).
pub(crate) fn streams(simd: Simd) -> bool {
    simd == Simd::Avx512
}

/// Walks every ray of `queue` through empty cells from its sample, as [`leap`] walks its lanes
/// (the same positions, cells and leap lengths), a lane taking the next ray waiting as soon as its
/// ray stops ([`stream`]), and sets [`WalkQueue::met`]. Adds the empty intervals taken to
/// `fetches`. Returns false, doing nothing, on a path without the stream (AVX-512 only).
pub(crate) fn walk_stream(simd: Simd, ctx: &LeapContext, queue: &mut WalkQueue, fetches: &mut u64) -> bool {
    match simd {
        #[cfg(target_arch = "x86_64")]
        Simd::Avx512 => {
            // SAFETY: `simd` was resolved against the running CPU's features; the caller's
            // context is a kernel's, whose codes are padded.
            unsafe { stream::walk(ctx, queue, fetches) };
            true
        }
        _ => false,
    }
}

/// [`leap`] for the `V` vectors of lanes from `at` (`at .. at + L::N`, …), stepped in turn so that
/// their code reads are in flight together.
///
/// # Safety
/// Runs with `L`'s instruction set; `ctx.codes` is padded by 3 bytes.
#[inline(always)]
pub(crate) unsafe fn leap_lanes<L: Lanes, const V: usize>(
    ctx: &LeapContext,
    lanes: &mut LeapLanes,
    at: usize,
    live: u64,
    fetches: &mut u64,
    stop: &mut dyn FnMut(usize, i32, Option<u8>) -> Option<(i32, bool)>,
) {
    let one = L::isplat(1);
    let lane_bits = (1u64 << L::N) - 1;
    let first: [usize; V] = std::array::from_fn(|v| at + v * L::N);
    let o: [[L::F; 3]; V] = std::array::from_fn(|v| std::array::from_fn(|a| L::load(&lanes.o[a], first[v])));
    let d: [[L::F; 3]; V] = std::array::from_fn(|v| std::array::from_fn(|a| L::load(&lanes.d[a], first[v])));
    let end: [L::I; V] = std::array::from_fn(|v| L::iadd(L::iload(&lanes.k1, first[v]), one));
    let along: [[L::F; 3]; V] = std::array::from_fn(|v| std::array::from_fn(|a| L::load(&lanes.along[a], first[v])));
    let down: [[L::M; 3]; V] =
        std::array::from_fn(|v| std::array::from_fn(|a| L::ilt(L::iload(&lanes.down[a], first[v]), L::isplat(0))));
    let mut k: [L::I; V] = std::array::from_fn(|v| L::iload(&lanes.k, first[v]));
    let mut live: [L::M; V] = std::array::from_fn(|v| L::from_bits(((live >> first[v]) & lane_bits) as u32));
    loop {
        let mut code = [L::isplat(0); V];
        let mut stopped = [0u32; V];
        let mut any = false;
        for v in 0..V {
            // Lanes still inside their ray.
            live[v] = L::and(live[v], L::ilt(k[v], end[v]));
            if L::bits(live[v]) == 0 {
                continue;
            }
            any = true;
            // SAFETY: the caller pads the codes.
            let (c, empty, j) = unsafe { walk_step::<L>(ctx, &o[v], &d[v], k[v], live[v], &along[v], &down[v]) };
            // Next k = k + j + 1.
            stopped[v] = L::bits(L::and_not(live[v], empty));
            live[v] = L::and(live[v], empty);
            k[v] = L::iselect(live[v], L::iadd(k[v], L::iadd(j, one)), k[v]);
            // The scalar walker counts a fetch per interval: here the empty ones; the fetch a lane
            // stops at is `stop`'s.
            *fetches += L::bits(live[v]).count_ones() as u64;
            code[v] = c;
        }
        if !any {
            break;
        }
        let mut keep: [u32; V] = std::array::from_fn(|v| L::bits(live[v]));
        let mut ahead_lanes = [0u32; V];
        for v in 0..V {
            if stopped[v] == 0 {
                continue;
            }
            let at = first[v];
            L::istore(k[v], &mut lanes.k, at);
            L::istore(code[v], &mut lanes.code, at);
            let mut left = stopped[v];
            while left != 0 {
                let b = left.trailing_zeros() as usize;
                if let Some((next, ahead)) = stop(at + b, lanes.k[at + b], Some(lanes.code[at + b] as u8)) {
                    lanes.k[at + b] = next;
                    keep[v] |= 1 << b;
                    ahead_lanes[v] |= (ahead as u32) << b;
                }
                left &= left - 1;
            }
        }
        for v in 0..V {
            if stopped[v] == 0 {
                continue;
            }
            let at = first[v];
            let mut left = ahead_lanes[v];
            while left != 0 {
                let b = left.trailing_zeros() as usize;
                match stop(at + b, lanes.k[at + b], None) {
                    Some((next, _)) => lanes.k[at + b] = next,
                    None => keep[v] &= !(1 << b),
                }
                left &= left - 1;
            }
            k[v] = L::iload(&lanes.k, at);
            live[v] = L::from_bits(keep[v]);
        }
    }
    for v in 0..V {
        L::istore(k[v], &mut lanes.k, first[v]);
    }
}

/// One step of the walker lanes `live` at samples `k` of the lines `(o, d)` (with their walkers'
/// `along` and `down`): each lane's code, whether its cell is empty at a distance (codes 1 ..=
/// 127), and how many samples after this one an empty cell's lane leaps over, as
/// [`leap_samples`] counts them. Where `ctx` has corner codes, a lane in a brick whose corner
/// code is set leaps by it, the distance along each axis being the code less the cell's offset
/// from the brick's corner the ray's way ([`crate::accel::octant::corner_codes`]), and reads no
/// cell code (its code is returned as 0; it is empty): the corner codes are 64 times smaller,
/// so a walk far from material reads them from cache where the cells' codes are mostly read from
/// memory.
///
/// # Safety
/// Runs with `L`'s instruction set; `ctx.codes` and `ctx.corners` are padded by 3 bytes.
#[inline(always)]
unsafe fn walk_step<L: Lanes>(
    ctx: &LeapContext,
    o: &[L::F; 3],
    d: &[L::F; 3],
    k: L::I,
    live: L::M,
    along: &[L::F; 3],
    down: &[L::M; 3],
) -> (L::I, L::M, L::I) {
    let (izero, three) = (L::isplat(0), L::isplat(3));
    let (index, [p, cell], brick, i) = cell_index::<L>(ctx, o, d, k);
    // The lanes that leap by their brick's corner code, and by how much.
    let (mut far, mut by_corner) = (L::from_bits(0), izero);
    if !ctx.corners.is_empty() {
        // Bricks are 64 bytes, so a brick's number is its offset / 64.
        // SAFETY: clamped cells lie in the bricks; the caller pads the corner codes.
        let corner = unsafe { code_bytes::<L>(ctx.corners, L::sar(brick, 6), live) };
        far = L::and(live, L::ilt(izero, corner));
        if L::bits(far) != 0 {
            let mut dist = [L::splat(0.0); 3];
            for a in 0..3 {
                let w = L::iand(i[a], three);
                dist[a] = L::to_float(L::isub(corner, L::iselect(down[a], L::isub(three, w), w)));
            }
            by_corner = leap_by::<L>(&dist, &p, &cell, along, down);
        }
    }
    // SAFETY: as above; the caller pads the codes.
    let c = unsafe { code_bytes::<L>(ctx.codes, index, L::and_not(live, far)) };
    let empty = L::or(far, empty_codes::<L>(c));
    (c, empty, L::iselect(far, by_corner, leap_samples::<L>(c, &p, &cell, along, down)))
}

/// The code bytes `codes[i]` in the lanes of `m` (0 in the others, which read nothing).
///
/// # Safety
/// Runs with `L`'s instruction set; `i + 4 ≤ codes.len()` in every lane of `m` (codes padded by 3
/// bytes).
#[inline(always)]
unsafe fn code_bytes<L: Lanes>(codes: &[u8], i: L::I, m: L::M) -> L::I {
    // SAFETY: the caller's contract.
    L::iand(unsafe { L::gather_bytes(codes, i, m) }, L::isplat(0xff))
}

/// The lanes whose codes `c` are an empty voxel's distance (1 ..= `MAX_DISTANCE`): those a walk
/// leaps from.
#[inline(always)]
pub(crate) fn empty_codes<L: Lanes>(c: L::I) -> L::M {
    L::and(L::ilt(L::isplat(0), c), L::ilt(c, L::isplat(i32::from(crate::accel::NON_EMPTY))))
}

/// `Walker::leap` in the lanes: how many samples after the one at the clamped position `p` (in
/// cells `cell`), whose code `c` is an empty distance, lie in empty cells at least: `max(min over
/// the axes of d·along − (f + margin)·along, 0)`, `f` the position's fraction in its cell the way
/// the ray goes (`along`: samples per voxel, `down`: the axes it goes down), in the scalar
/// walker's `f32` operations. Written out: a closure is not inlined into the
/// `#[target_feature]` caller.
#[inline(always)]
fn leap_samples<L: Lanes>(c: L::I, p: &[L::F; 3], cell: &[L::F; 3], along: &[L::F; 3], down: &[L::M; 3]) -> L::I {
    let dist = L::to_float(c);
    leap_by::<L>(&[dist; 3], p, cell, along, down)
}

/// [`leap_samples`] with a distance of its own along each axis.
#[inline(always)]
fn leap_by<L: Lanes>(dist: &[L::F; 3], p: &[L::F; 3], cell: &[L::F; 3], along: &[L::F; 3], down: &[L::M; 3]) -> L::I {
    let mut room = *dist;
    for a in 0..3 {
        let f = L::select(down[a], L::sub(L::add(cell[a], L::splat(1.0)), p[a]), L::sub(p[a], cell[a]));
        room[a] = L::sub(L::mul(dist[a], along[a]), L::mul(L::add(f, L::splat(LEAP_MARGIN)), along[a]));
    }
    L::imax(L::to_int(L::min(L::min(room[0], room[1]), room[2])), L::isplat(0))
}

/// The codes of the cells holding samples `k` of the lines `(o, d)`, in the lanes of `live` (the
/// others read nothing and hold 0): each position as `RayWalk::at` computes it, clamped and
/// truncated as `Walker::code_at` takes it, its byte read from the bricks.
///
/// # Safety
/// Runs with `L`'s instruction set; `ctx.codes` is padded by 3 bytes.
#[inline(always)]
unsafe fn cell_codes<L: Lanes>(
    ctx: &LeapContext,
    o: &[L::F; 3],
    d: &[L::F; 3],
    k: L::I,
    live: L::M,
) -> (L::I, [[L::F; 3]; 2]) {
    let (index, clamped, _, _) = cell_index::<L>(ctx, o, d, k);
    // SAFETY: clamped cells index inside the bricks; the caller pads them by 3 bytes.
    (unsafe { code_bytes::<L>(ctx.codes, index, live) }, clamped)
}

/// Where [`cell_index`] finds samples: each one's offset in the bricks, its position clamped and
/// its cell (as floats), its brick's offset, and its cell.
type CellIndex<L> = (<L as Lanes>::I, [[<L as Lanes>::F; 3]; 2], <L as Lanes>::I, [<L as Lanes>::I; 3]);

/// The cells of samples `k` of the lines `(o, d)` as [`cell_codes`] takes them.
#[inline(always)]
fn cell_index<L: Lanes>(ctx: &LeapContext, o: &[L::F; 3], d: &[L::F; 3], k: L::I) -> CellIndex<L> {
    let three = L::isplat(3);
    let t = L::mul(L::to_float(k), L::splat(ctx.step));
    let mut i = [L::isplat(0); 3];
    let (mut clamped, mut cell) = ([L::splat(0.0); 3], [L::splat(0.0); 3]);
    for a in 0..3 {
        let p = L::add(o[a], L::mul(d[a], t));
        clamped[a] = L::min(L::max(p, L::splat(0.0)), L::splat(ctx.max[a]));
        i[a] = L::to_int(clamped[a]);
        cell[a] = L::to_float(i[a]);
    }
    // `Bricks::index`.
    let bricks = L::iadd(
        L::iadd(L::shl(L::sar(i[0], 2), 6), L::imul(L::sar(i[1], 2), L::isplat(ctx.brick_row))),
        L::imul(L::sar(i[2], 2), L::isplat(ctx.brick_slice)),
    );
    let within = L::ior(L::ior(L::shl(L::iand(i[2], three), 4), L::shl(L::iand(i[1], three), 2)), L::iand(i[0], three));
    (L::iadd(bricks, within), [clamped, cell], bricks, i)
}

/// Samples whose codes [`codes_ahead`] reads at once.
pub(crate) const AHEAD: usize = 2 * LANES;

/// The codes of the cells of one ray's samples `k .. k + AHEAD`, as [`leap`] reads them, into
/// `out`: so that a ray in material can plan interval after interval without waiting for each
/// code in turn. Returns false, reading nothing, when the path is not compiled in.
pub(crate) fn codes_ahead(simd: Simd, ctx: &LeapContext, line: &RayLine, k: i32, out: &mut [i32; AHEAD]) -> bool {
    match simd {
        #[cfg(target_arch = "x86_64")]
        Simd::Avx2 => {
            // SAFETY: `simd` was resolved against the running CPU's features.
            unsafe { avx2::codes_ahead(ctx, line, k, out) };
            true
        }
        #[cfg(target_arch = "x86_64")]
        Simd::Avx512 => {
            // SAFETY: as above.
            unsafe { avx512::codes_ahead(ctx, line, k, out) };
            true
        }
        _ => false,
    }
}

/// [`codes_ahead`] in vectors of `L`.
///
/// # Safety
/// Runs with `L`'s instruction set; `ctx.codes` is padded by 3 bytes.
#[inline(always)]
pub(crate) unsafe fn codes_ahead_lanes<L: Lanes>(ctx: &LeapContext, line: &RayLine, k: i32, out: &mut [i32; AHEAD]) {
    const STEPS: [i32; AHEAD] = {
        let mut s = [0; AHEAD];
        let mut j = 0;
        while j < AHEAD {
            s[j] = j as i32;
            j += 1;
        }
        s
    };
    let o = [L::splat(line.o.x), L::splat(line.o.y), L::splat(line.o.z)];
    let d = [L::splat(line.d.x), L::splat(line.d.y), L::splat(line.d.z)];
    let all = L::from_bits(low_lanes(L::N));
    for at in (0..AHEAD).step_by(L::N) {
        let kv = L::iadd(L::isplat(k), L::iload(&STEPS, at));
        // SAFETY: as the caller vouches.
        L::istore(unsafe { cell_codes::<L>(ctx, &o, &d, kv, all) }.0, out, at);
    }
}

/// A cell as `Sampler::cell` takes it and the trilinear interpolant in it (before scaling).
struct Trilinear<L: Lanes> {
    i: [L::I; 3],
    f: [L::F; 3],
    base: L::I,
    /// The first voxels of the cell's rows `(dy, dz)` = (0, 0), (1, 0), (0, 1), (1, 1), and the
    /// step to each one's second voxel (0 on the far x face): `Sampler::cell`'s steps.
    rows: [L::I; 4],
    dx: L::I,
    /// The x pairs of those rows.
    corners: [(L::F, L::F); 4],
    raw: L::F,
}

/// `Sampler::trilinear(Sampler::cell(q))` in the lanes of `active` (the others read nothing).
///
/// # Safety
/// Runs with `L`'s instruction set; `ctx` satisfies [`LaneContext::supports`] and its `opacity` has
/// `dims` voxels.
#[inline(always)]
unsafe fn trilinear<L: Lanes>(ctx: &LaneContext, q: [L::F; 3], active: L::M) -> Trilinear<L> {
    let cell = locate_cell::<L>(ctx, q);
    let v = ctx.opacity;
    let (rows, next_x) = (cell.rows, cell.has_next[0]);
    // SAFETY: the rows are clamped cell corners; see `locate_cell`.
    let corners = unsafe {
        [
            L::gather_corner(v, rows[0], next_x, active),
            L::gather_corner(v, rows[1], next_x, active),
            L::gather_corner(v, rows[2], next_x, active),
            L::gather_corner(v, rows[3], next_x, active),
        ]
    };
    interpolate::<L>(cell, corners)
}

/// [`trilinear`] reading each of the cell's four rows whole, `V(−1 … 2, dy, dz)` (one 64-bit
/// gather a lane), in the lanes of interior cells: the rows' inner voxels are the corners and
/// their outer ones the gradient's x layers −1 and 2, returned beside the cell. Lanes in border
/// cells read their corners as `trilinear` does (their outer voxels are 0 and unused). Eight
/// gathers a vector where the corners and the x layers took four of 32 bits and eight of 64; for
/// the packets, whose samples lie in material, where an unlit vector (which stops before the
/// gradient and reads only its corners otherwise) is rare.
///
/// # Safety
/// As [`trilinear`].
#[inline(always)]
unsafe fn trilinear_by_rows<L: Lanes>(ctx: &LaneContext, q: [L::F; 3], active: L::M) -> (Trilinear<L>, OuterVoxels<L>) {
    let cell = locate_cell::<L>(ctx, q);
    let v = ctx.opacity;
    let inner = L::and(active, interior_cells::<L>(ctx, &cell.i));
    let back = L::isplat(-1);
    // SAFETY: an interior cell's rows lie a voxel inside the x faces, so V(−1 … 2) is in the volume.
    let quads = cell.rows.map(|row| unsafe { L::gather_quad(v, L::iadd(row, back), inner) });
    let mut corners = quads.map(|[_, a, b, _]| (a, b));
    let edge = L::and_not(active, inner);
    if L::bits(edge) != 0 {
        for (c, &row) in corners.iter_mut().zip(&cell.rows) {
            // SAFETY: as in `trilinear`.
            let (a, b) = unsafe { L::gather_corner(v, row, cell.has_next[0], edge) };
            *c = (L::select(edge, a, c.0), L::select(edge, b, c.1));
        }
    }
    (interpolate::<L>(cell, corners), quads.map(|[m, _, _, p]| (m, p)))
}

/// The voxels `V(−1, dy, dz)` and `V(2, dy, dz)` of a cell's four rows, in `rows` order.
type OuterVoxels<L> = [(<L as Lanes>::F, <L as Lanes>::F); 4];

/// The lanes whose cells `i` are interior (`0 < i < dims − 2` along every axis), where the
/// gradient's taps one voxel below and two above lie inside the volume.
#[inline(always)]
fn interior_cells<L: Lanes>(ctx: &LaneContext, i: &[L::I; 3]) -> L::M {
    let mut inside = L::from_bits(u32::MAX);
    for (&i, &n) in i.iter().zip(&ctx.dims) {
        inside = L::and(inside, L::and(L::ilt(L::isplat(0), i), L::ilt(L::iadd(i, L::isplat(2)), L::isplat(n))));
    }
    inside
}

/// Where a sample's cell lies ([`trilinear`] before its reads).
struct Cell<L: Lanes> {
    i: [L::I; 3],
    f: [L::F; 3],
    has_next: [L::M; 3],
    base: L::I,
    rows: [L::I; 4],
}

/// The cell of positions `q`, as `Sampler::cell` takes it: clamped, its first voxel, and its rows.
/// A lane without an x neighbour sits on the far x face, so its row index is at least 1 (dims ≥ 4)
/// and the pair ending there exists.
#[inline(always)]
fn locate_cell<L: Lanes>(ctx: &LaneContext, q: [L::F; 3]) -> Cell<L> {
    let zero = L::splat(0.0);
    let mut p = [zero; 3];
    let mut f = [zero; 3];
    let mut i = [L::isplat(0); 3];
    let mut has_next = [L::gt(zero, zero); 3];
    for a in 0..3 {
        // `Vec3::clamp`: max with 0, then min with the far face.
        p[a] = L::min(L::max(q[a], zero), L::splat(ctx.max[a]));
        i[a] = L::to_int(p[a]);
        f[a] = L::sub(p[a], L::to_float(i[a]));
        has_next[a] = L::ilt(L::iadd(i[a], L::isplat(1)), L::isplat(ctx.dims[a]));
    }
    let (sy, sz) = (L::isplat(ctx.stride_y), L::isplat(ctx.stride_z));
    let base = L::iadd(L::iadd(i[0], L::imul(i[1], sy)), L::imul(i[2], sz));
    let zi = L::isplat(0);
    let dy = L::iselect(has_next[1], sy, zi);
    let dz = L::iselect(has_next[2], sz, zi);
    let rows = [base, L::iadd(base, dy), L::iadd(base, dz), L::iadd(L::iadd(base, dz), dy)];
    Cell { i, f, has_next, base, rows }
}

/// [`trilinear`] from the cell's corners.
#[inline(always)]
fn interpolate<L: Lanes>(cell: Cell<L>, corners: [(L::F, L::F); 4]) -> Trilinear<L> {
    let Cell { i, f, has_next, base, rows } = cell;
    let zi = L::isplat(0);
    let [c00, c10, c01, c11] = corners;
    let x00 = lerp::<L>(c00.0, c00.1, f[0]);
    let x10 = lerp::<L>(c10.0, c10.1, f[0]);
    let x01 = lerp::<L>(c01.0, c01.1, f[0]);
    let x11 = lerp::<L>(c11.0, c11.1, f[0]);
    let y0 = lerp::<L>(x00, x10, f[1]);
    let y1 = lerp::<L>(x01, x11, f[1]);
    let dx = L::iselect(has_next[0], L::isplat(1), zi);
    Trilinear { i, f, base, rows, dx, corners, raw: lerp::<L>(y0, y1, f[2]) }
}

#[inline(always)]
fn lerp<L: Lanes>(a: L::F, b: L::F, t: L::F) -> L::F {
    L::add(a, L::mul(t, L::sub(b, a)))
}

#[inline(always)]
fn dot<L: Lanes>(a: [L::F; 3], b: [L::F; 3]) -> L::F {
    L::add(L::add(L::mul(a[0], b[0]), L::mul(a[1], b[1])), L::mul(a[2], b[2]))
}

/// The voxels `V(ox, oy, oz)` and `V(ox + 1, oy, oz)` around base voxels `b`.
///
/// # Safety
/// Both lie inside `v` in every lane.
#[inline(always)]
unsafe fn pair<L: Lanes>(v: &[u16], b: L::I, m: L::M, sy: L::I, sz: L::I, [ox, oy, oz]: [i32; 3]) -> (L::F, L::F) {
    let r = L::iadd(L::iadd(b, L::isplat(ox)), L::iadd(L::imul(L::isplat(oy), sy), L::imul(L::isplat(oz), sz)));
    // SAFETY: the caller's contract.
    unsafe { L::gather_pair(v, r, m) }
}

#[inline(always)]
fn lerp2<L: Lanes>(a: L::F, b: L::F, c: L::F, d: L::F, s: L::F, t: L::F) -> L::F {
    lerp::<L>(lerp::<L>(a, b, s), lerp::<L>(c, d, s), t)
}

/// One axis of `Sampler::gradient_interior` from its four layers.
#[inline(always)]
fn axis<L: Lanes>(m1: L::F, c0: L::F, c1: L::F, c2: L::F, t: L::F) -> L::F {
    let one_t = L::sub(L::splat(1.0), t);
    L::mul(L::add(L::mul(one_t, L::sub(c1, m1)), L::mul(t, L::sub(c2, c0))), L::splat(0.5))
}

/// Evaluates `batch` (at most `2 · L::N` lanes) into `out`: in one vector of `L`, or in a
/// [`pair::Pair`] of them, whose instructions interleave, where it holds more.
///
/// # Safety
/// As [`evaluate_lanes`].
#[cfg(target_arch = "x86_64")]
#[inline(always)]
pub(crate) unsafe fn evaluate_batch<L: Lanes, const SHADE: bool>(
    ctx: &LaneContext,
    batch: &Batch,
    out: &mut Evaluated,
) {
    debug_assert!(batch.n <= 2 * L::N);
    if batch.n > L::N {
        // SAFETY: the caller's contract.
        unsafe { evaluate_lanes::<pair::Pair<L>, SHADE>(ctx, batch, 0, out) };
    } else {
        // SAFETY: as above.
        unsafe { evaluate_lanes::<L, SHADE>(ctx, batch, 0, out) };
    }
}

/// [`weigh`] over the lanes below `width`, `L::N` at a time.
///
/// # Safety
/// Runs with `L`'s instruction set.
#[inline(always)]
pub(crate) unsafe fn weigh_passes<L: Lanes>(half: bool, width: usize, out: &mut Evaluated) {
    for at in (0..width).step_by(L::N) {
        // SAFETY: the caller's contract.
        unsafe { weigh_lanes::<L>(half, out, at) };
    }
}

/// [`segments`] over the lanes below `width`, `L::N` at a time.
///
/// # Safety
/// Runs with `L`'s instruction set.
#[inline(always)]
pub(crate) unsafe fn segment_passes<L: Lanes>(
    half: bool,
    tint: &([f32; 3], [f32; 3]),
    n: &[i32; WIDE],
    width: usize,
    subs: usize,
    out: &mut Evaluated,
) {
    let next = neighbours(out);
    for at in (0..width).step_by(L::N) {
        // SAFETY: the caller's contract.
        unsafe { segment_lanes::<L>(half, tint, n, &next, subs, out, at) };
    }
}

/// Evaluates lanes `at .. at + L::N` of `batch` into `out` (lanes past `batch.n` hold stale but
/// finite positions and are ignored by the caller).
///
/// # Safety
/// Runs with `L`'s instruction set; `ctx` satisfies [`LaneContext::supports`] and its `opacity` has
/// `dims` voxels.
#[inline(always)]
pub(crate) unsafe fn evaluate_lanes<L: Lanes, const SHADE: bool>(
    ctx: &LaneContext,
    batch: &Batch,
    at: usize,
    out: &mut Evaluated,
) {
    // Towards the eye: each line's −d_scene.
    let ([a, b], s) = (&batch.lines, batch.split);
    let points = Points::<L> {
        whole_rows: false,
        // Lanes holding a sample of the batch.
        active: L::from_bits((batch.active >> at) & low_lanes(L::N)),
        index: batch_positions::<L>(batch, at, false),
        view: [
            L::neg(by_ray::<L>(s, at, a.d_scene.x, b.d_scene.x)),
            L::neg(by_ray::<L>(s, at, a.d_scene.y, b.d_scene.y)),
            L::neg(by_ray::<L>(s, at, a.d_scene.z, b.d_scene.z)),
        ],
        scene: if ctx.point_lights { Some(batch_positions::<L>(batch, at, true)) } else { None },
    };
    // SAFETY: the caller's contract.
    unsafe { evaluate_points::<L, SHADE>(ctx, &points, out, at) }
}

/// Where lanes sample: the lanes holding a point, each one's index-space position, its view
/// vector (towards the eye) and, where the lights include a point light, its scene position.
pub(crate) struct Points<L: Lanes> {
    /// Whether the cell's four rows are read whole at once (their inner voxels the corners).
    pub whole_rows: bool,
    pub active: L::M,
    pub index: [L::F; 3],
    pub view: [L::F; 3],
    pub scene: Option<[L::F; 3]>,
}

/// Evaluates the lanes of `points` into lanes `at .. at + L::N` of `out`: opacity, and where it is
/// non-zero the gradient, Phong shading and material colour, as the scalar sampler and shader do.
///
/// # Safety
/// As [`evaluate_lanes`].
#[inline(always)]
pub(crate) unsafe fn evaluate_points<L: Lanes, const SHADE: bool>(
    ctx: &LaneContext,
    points: &Points<L>,
    out: &mut Evaluated,
    at: usize,
) {
    let v = ctx.opacity;
    let zero = L::splat(0.0);
    let (active, position) = (points.active, points.index);
    // SAFETY (both): the caller's contract.
    let (cell, rows_read) = if points.whole_rows {
        let (cell, outer) = unsafe { trilinear_by_rows::<L>(ctx, position, active) };
        (cell, Some(outer))
    } else {
        (unsafe { trilinear::<L>(ctx, position, active) }, None)
    };
    let Trilinear { i, f, base, rows, dx, corners: [c00, c10, c01, c11], raw } = cell;
    let (sy, sz) = (L::isplat(ctx.stride_y), L::isplat(ctx.stride_z));
    let alpha = L::mul(raw, L::splat(1.0 / OPACITY_ONE));
    let lit = L::gt(alpha, zero);
    L::store(L::select(lit, alpha, zero), &mut out.alpha, at);
    let lit_bits = L::bits(lit);
    if lit_bits == 0 {
        for c in 0..3 {
            L::store(zero, &mut out.diffuse[c], at);
            L::store(zero, &mut out.specular[c], at);
            L::store(zero, &mut out.color[c], at);
        }
        return;
    }
    let inside = interior_cells::<L>(ctx, &i);
    let border = L::and_not(lit, inside);

    // Gradient, as `Sampler::gradient_interior`, on interior cells; other lanes read a safe
    // interior cell and are discarded. Every read below lies within one voxel below and two above
    // an interior cell, so inside the volume. The reads do not wait for the opacity: unlit lanes
    // read too (their gradient is discarded), so the gathers issue alongside the corners'.
    let gmask = L::and(inside, active);
    let safe = L::iadd(L::iadd(L::isplat(1), sy), sz);
    let b = L::iselect(gmask, base, safe);
    let (fx, fy, fz) = (f[0], f[1], f[2]);
    // SAFETY (all `pair` calls): see above.
    // The cell's own four rows V(0|1, dy, dz), dy, dz ∈ {0, 1}, are the opacity's corners: in an
    // interior cell every corner has its neighbour.
    // x layers −1 and 2: each of the four rows V(−1 … 2, dy, dz) read whole, one 64-bit gather a
    // lane where the pairs at x − 1 and x + 1 took two 32-bit ones, for its outer two voxels (the
    // inner two are the corners, read already here; reading whole rows for the corners too would
    // make an unlit batch, which stops before the gradient, read more; the packets do, in
    // `trilinear_by_rows`). In the lanes of `gmask` the cell's `rows` are an interior cell's; the
    // others read nothing.
    let back = L::isplat(-1);
    let mut outer = [(zero, zero); 4];
    if let Some(read) = rows_read {
        outer = read;
    } else {
        for (o, &row) in outer.iter_mut().zip(&rows) {
            // SAFETY: see above.
            let [m, _, _, p] = unsafe { L::gather_quad(v, L::iadd(row, back), gmask) };
            *o = (m, p);
        }
    }
    let [(m00, p00), (m10, p10), (m01, p01), (m11, p11)] = outer;
    // x layers: lerp(lerp(V(k,0,0), V(k,1,0), fy), lerp(V(k,0,1), V(k,1,1), fy), fz).
    let gx = axis::<L>(
        lerp2::<L>(m00, m10, m01, m11, fy, fz),
        lerp2::<L>(c00.0, c10.0, c01.0, c11.0, fy, fz),
        lerp2::<L>(c00.1, c10.1, c01.1, c11.1, fy, fz),
        lerp2::<L>(p00, p10, p01, p11, fy, fz),
        fx,
    );
    // y layers: lerp(lerp(V(0,k,0), V(0,k,1), fz), lerp(V(1,k,0), V(1,k,1), fz), fx).
    let (ym0, ym1, yp0, yp1) = unsafe {
        (
            pair::<L>(v, b, gmask, sy, sz, [0, -1, 0]),
            pair::<L>(v, b, gmask, sy, sz, [0, -1, 1]),
            pair::<L>(v, b, gmask, sy, sz, [0, 2, 0]),
            pair::<L>(v, b, gmask, sy, sz, [0, 2, 1]),
        )
    };
    let gy = axis::<L>(
        lerp2::<L>(ym0.0, ym1.0, ym0.1, ym1.1, fz, fx),
        lerp2::<L>(c00.0, c01.0, c00.1, c01.1, fz, fx),
        lerp2::<L>(c10.0, c11.0, c10.1, c11.1, fz, fx),
        lerp2::<L>(yp0.0, yp1.0, yp0.1, yp1.1, fz, fx),
        fy,
    );
    // z layers: lerp(lerp(V(0,0,k), V(1,0,k), fx), lerp(V(0,1,k), V(1,1,k), fx), fy).
    let (zm0, zm1, zp0, zp1) = unsafe {
        (
            pair::<L>(v, b, gmask, sy, sz, [0, 0, -1]),
            pair::<L>(v, b, gmask, sy, sz, [0, 1, -1]),
            pair::<L>(v, b, gmask, sy, sz, [0, 0, 2]),
            pair::<L>(v, b, gmask, sy, sz, [0, 1, 2]),
        )
    };
    let gz = axis::<L>(
        lerp2::<L>(zm0.0, zm0.1, zm1.0, zm1.1, fx, fy),
        lerp2::<L>(c00.0, c00.1, c10.0, c10.1, fx, fy),
        lerp2::<L>(c01.0, c01.1, c11.0, c11.1, fx, fy),
        lerp2::<L>(zp0.0, zp0.1, zp1.0, zp1.1, fx, fy),
        fz,
    );
    let inv = L::splat(1.0 / OPACITY_ONE);
    let mut g = [L::mul(gx, inv), L::mul(gy, inv), L::mul(gz, inv)];
    if L::bits(border) != 0 {
        // At the border, as `Sampler::gradient`: `(f(p + e) − f(p − e)) / 2` per axis, with the
        // sample's own (unclamped) position and each tap a clamped trilinear sample.
        let (one, half) = (L::splat(1.0), L::splat(0.5));
        for a in 0..3 {
            let (mut ahead, mut behind) = (position, position);
            ahead[a] = L::add(position[a], one);
            behind[a] = L::sub(position[a], one);
            // SAFETY: the caller's contract.
            let (plus, minus) =
                unsafe { (trilinear::<L>(ctx, ahead, border).raw, trilinear::<L>(ctx, behind, border).raw) };
            let d = L::sub(L::mul(plus, inv), L::mul(minus, inv));
            g[a] = L::select(border, L::mul(d, half), g[a]);
        }
    }
    if !SHADE {
        // The resampling bound: the index-space gradient, unshaded.
        for (c, g) in g.iter().enumerate() {
            L::store(*g, &mut out.diffuse[c], at);
        }
        return;
    }
    // Scene space, as `Mat3 * Vec3`: x_axis·gx + y_axis·gy + z_axis·gz.
    let m = &ctx.to_scene;
    let mut gs = [zero; 3];
    for (c, out) in gs.iter_mut().enumerate() {
        let t = L::add(L::mul(L::splat(m[0][c]), g[0]), L::mul(L::splat(m[1][c]), g[1]));
        *out = L::add(t, L::mul(L::splat(m[2][c]), g[2]));
    }

    // Phong, as `Shader::shade`.
    let len2 = dot::<L>(gs, gs);
    let shaded = L::gt(len2, L::splat(1e-20));
    let r = L::div(L::splat(1.0), L::sqrt(len2));
    let n = [L::mul(L::neg(gs[0]), r), L::mul(L::neg(gs[1]), r), L::mul(L::neg(gs[2]), r)];
    let ambient = L::splat(ctx.ka);
    let mut diffuse = [ambient; 3];
    let mut specular = [zero; 3];
    let view = points.view;
    for light in ctx.lights {
        let (to_light, intensity) = match *light {
            KernelLight::Directional { towards, color } => (
                [L::splat(towards.x), L::splat(towards.y), L::splat(towards.z)],
                [L::splat(color.x), L::splat(color.y), L::splat(color.z)],
            ),
            KernelLight::Point { position, color, ref_dist2 } => {
                let pos = points.scene.unwrap_or([zero; 3]);
                let d = [
                    L::sub(L::splat(position.x), pos[0]),
                    L::sub(L::splat(position.y), pos[1]),
                    L::sub(L::splat(position.z), pos[2]),
                ];
                let dist2 = L::max(dot::<L>(d, d), L::splat(1e-12));
                let k = L::div(L::splat(1.0), L::sqrt(dist2));
                let fall = L::div(L::splat(ref_dist2), dist2);
                (
                    [L::mul(d[0], k), L::mul(d[1], k), L::mul(d[2], k)],
                    [L::mul(L::splat(color.x), fall), L::mul(L::splat(color.y), fall), L::mul(L::splat(color.z), fall)],
                )
            }
        };
        let ndl = dot::<L>(n, to_light);
        let facing = L::gt(ndl, zero);
        if L::bits(facing) == 0 {
            continue;
        }
        let kd = L::mul(L::splat(ctx.kd), ndl);
        let two = L::mul(L::splat(2.0), ndl);
        let refl = [
            L::sub(L::mul(n[0], two), to_light[0]),
            L::sub(L::mul(n[1], two), to_light[1]),
            L::sub(L::mul(n[2], two), to_light[2]),
        ];
        let vdr = dot::<L>(view, refl);
        let shine = L::and(facing, L::gt(vdr, L::splat(ctx.specular_floor)));
        // `Shader::specular_power`: repeated squaring, of 1 in the lanes without a specular term
        // (so that no lane's powers fall into the subnormals, which slow the whole vector).
        let (mut e, mut base, mut pw) = (ctx.power, L::select(shine, vdr, L::splat(1.0)), L::splat(1.0));
        while e > 0 {
            if e & 1 == 1 {
                pw = L::mul(pw, base);
            }
            e >>= 1;
            if e > 0 {
                base = L::mul(base, base);
            }
        }
        let ks = L::mul(L::splat(ctx.ks), pw);
        for c in 0..3 {
            diffuse[c] = L::select(facing, L::add(diffuse[c], L::mul(intensity[c], kd)), diffuse[c]);
            specular[c] = L::select(shine, L::add(specular[c], L::mul(intensity[c], ks)), specular[c]);
        }
    }
    let ok = L::and(shaded, lit);
    let voxel = match ctx.rgb {
        // SAFETY: the rows are clamped cells of the volume, whose colours `rgb` holds.
        Some(rgb) => Some(unsafe { voxel_colour::<L>(rgb, &rows, dx, &f, lit) }),
        None => None,
    };
    for c in 0..3 {
        let d = L::select(shaded, diffuse[c], ambient);
        L::store(L::select(lit, d, zero), &mut out.diffuse[c], at);
        L::store(L::select(ok, specular[c], zero), &mut out.specular[c], at);
        let col = match (ctx.tint, &voxel) {
            (Some((semi, span)), _) => L::add(L::splat(semi[c]), L::mul(L::splat(span[c]), alpha)),
            (None, Some(voxel)) => voxel[c],
            (None, None) => zero,
        };
        L::store(L::select(lit, col, zero), &mut out.color[c], at);
    }
}

/// `Sampler::color` with per-voxel colours, in the lanes of `m`: each channel trilinear from the
/// cell's eight corners (the [`Trilinear`] cell's `rows` and their step `dx`), in the scalar
/// sampler's order, then scaled by 1/255.
///
/// # Safety
/// Runs with `L`'s instruction set; `rows` and `dx` are a [`Trilinear`] cell's, whose voxels'
/// colours `rgb` holds at 4 bytes a voxel with byte offsets below 2³¹.
#[inline(always)]
unsafe fn voxel_colour<L: Lanes>(rgb: &[u8], rows: &[L::I; 4], dx: L::I, f: &[L::F; 3], m: L::M) -> [L::F; 3] {
    let mut words = [L::isplat(0); 8];
    for (r, &row) in rows.iter().enumerate() {
        // SAFETY: the caller's contract; every corner is a voxel of the volume.
        unsafe {
            words[2 * r] = L::gather_bytes(rgb, L::shl(row, 2), m);
            words[2 * r + 1] = L::gather_bytes(rgb, L::shl(L::iadd(row, dx), 2), m);
        }
    }
    let mut out = [L::splat(0.0); 3];
    for (c, out) in out.iter_mut().enumerate() {
        let mut v = [L::splat(0.0); 8];
        for (v, &w) in v.iter_mut().zip(&words) {
            *v = L::to_float(L::iand(L::sar(w, 8 * c as u32), L::isplat(0xff)));
        }
        let x00 = lerp::<L>(v[0], v[1], f[0]);
        let x10 = lerp::<L>(v[2], v[3], f[0]);
        let x01 = lerp::<L>(v[4], v[5], f[0]);
        let x11 = lerp::<L>(v[6], v[7], f[0]);
        let y = lerp::<L>(lerp::<L>(x00, x10, f[1]), lerp::<L>(x01, x11, f[1]), f[2]);
        *out = L::mul(y, L::splat(1.0 / 255.0));
    }
    out
}
