//! Which instruction set the lanes use, and the entry points the kernel calls: each runs the AVX2
//! or AVX-512 implementation of a [`LanePath`], a token that only detection makes, so holding one
//! proves that the running CPU has the instructions.

use serde::{Deserialize, Serialize};

use super::batch::{Batch, Evaluated, LaneContext, RayLine, WIDE};
use super::packet::{Entry, PacketContext, PacketLanes, PacketRay};
use super::stream::WalkQueue;
use super::walk::{AHEAD, LeapContext, LeapLanes};
#[cfg(target_arch = "x86_64")]
use super::{avx2, avx512, stream};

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

/// Proof that the running CPU has an instruction set: made only here, by detection.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct Detected(());

/// A SIMD path the running CPU runs, made only by [`LanePath::detect`] (on a CPU without any, or
/// off x86-64, there is none).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum LanePath {
    /// 8 lanes.
    #[cfg(target_arch = "x86_64")]
    Avx2(Detected),
    /// 16 lanes.
    #[cfg(target_arch = "x86_64")]
    Avx512(Detected),
}

/// Proof that the running CPU has AVX-512F ([`LanePath::avx512`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct Avx512(#[allow(dead_code)] Detected);

impl LanePath {
    /// The lanes a render asking for `simd` takes ([`Simd::resolve`]); `None` for the scalar path.
    pub fn detect(simd: Simd) -> Option<LanePath> {
        match simd.resolve() {
            #[cfg(target_arch = "x86_64")]
            Simd::Avx2 if Simd::Avx2.available() => Some(LanePath::Avx2(Detected(()))),
            #[cfg(target_arch = "x86_64")]
            Simd::Avx512 if Simd::Avx512.available() => Some(LanePath::Avx512(Detected(()))),
            _ => None,
        }
    }

    /// The path as settings name it.
    pub fn simd(self) -> Simd {
        match self {
            #[cfg(target_arch = "x86_64")]
            LanePath::Avx2(_) => Simd::Avx2,
            #[cfg(target_arch = "x86_64")]
            LanePath::Avx512(_) => Simd::Avx512,
        }
    }

    /// The proof of AVX-512F, where this is its path.
    pub fn avx512(self) -> Option<Avx512> {
        match self {
            #[cfg(target_arch = "x86_64")]
            LanePath::Avx512(d) => Some(Avx512(d)),
            #[cfg(target_arch = "x86_64")]
            LanePath::Avx2(_) => None,
        }
    }
}

/// Evaluates `batch` with the lanes of `path`.
/// Each sample is seen along its line's direction (the view vector is `−d_scene`).
pub(crate) fn evaluate(path: LanePath, ctx: &LaneContext, batch: &Batch, out: &mut Evaluated) {
    match path {
        #[cfg(target_arch = "x86_64")]
        LanePath::Avx2(_) => {
            // SAFETY: `path` proves the running CPU has the instructions.
            unsafe { avx2::evaluate(ctx, batch, out) };
        }
        #[cfg(target_arch = "x86_64")]
        LanePath::Avx512(_) => {
            // SAFETY: as above.
            unsafe { avx512::evaluate(ctx, batch, out) };
        }
    }
}

/// Casts `rays` with the lanes of `path` in packets of rays, one a lane ([`super::packet`]), into
/// `results`.
///
/// # Safety
/// As [`super::packet::cast_lanes`].
#[allow(clippy::too_many_arguments)]
pub(crate) unsafe fn cast_packets(
    path: LanePath,
    ctx: &LaneContext,
    leap: &LeapContext,
    pc: &PacketContext,
    rays: &[PacketRay],
    queue: (&[Entry], &mut Vec<Entry>, &mut Vec<Entry>),
    results: &mut [[f32; 4]],
    stats: &mut crate::raycast::Stats,
    st: (&mut PacketLanes, &mut u32),
    out: &mut Evaluated,
) {
    match path {
        #[cfg(target_arch = "x86_64")]
        LanePath::Avx2(_) => {
            // SAFETY: `path` proves the running CPU has the instructions; the caller vouches for
            // the rest.
            unsafe { avx2::cast_packets(ctx, leap, pc, rays, queue, results, stats, st, out) };
        }
        #[cfg(target_arch = "x86_64")]
        LanePath::Avx512(_) => {
            // SAFETY: as above.
            unsafe { avx512::cast_packets(ctx, leap, pc, rays, queue, results, stats, st, out) };
        }
    }
}

/// Weighs every lane of `out` for compositing, as `Kernel::composite` does a sample: the opacity
/// corrected to `1 − √(1 − α)` (`half`) or kept (exponent 1), 1 at `α ≥ 1`; and the shaded colour
/// `diffuse·color + specular`.
pub(crate) fn weigh(path: LanePath, half: bool, width: usize, out: &mut Evaluated) {
    match path {
        #[cfg(target_arch = "x86_64")]
        LanePath::Avx2(_) => {
            // SAFETY: `path` proves the running CPU has the instructions.
            unsafe { avx2::weigh(half, width, out) };
        }
        #[cfg(target_arch = "x86_64")]
        LanePath::Avx512(_) => {
            // SAFETY: as above.
            unsafe { avx512::weigh(half, width, out) };
        }
    }
}

/// Prepares the sub-samples of the coherent segments between neighbouring lanes of `out`, as
/// `Kernel::composite_segment` composites them: `n[i]` sub-samples (1 ..= [`super::SEGMENT`]) of
/// the segment from lane `i` to lane `i + 1` (0: none from lane `i`), colour by opacity (`tint`:
/// semi, opaque − semi), the correction exact (`half`: exponent ½, else 1), in the lanes below
/// `width`; sub-samples from `subs` on (the longest segment's count) are not prepared. Each lane's
/// opacity and shading must be in `out` ([`evaluate`]).
pub(crate) fn segments(
    path: LanePath,
    half: bool,
    tint: &([f32; 3], [f32; 3]),
    n: &[i32; WIDE],
    width: usize,
    subs: usize,
    out: &mut Evaluated,
) {
    match path {
        #[cfg(target_arch = "x86_64")]
        LanePath::Avx2(_) => {
            // SAFETY: `path` proves the running CPU has the instructions.
            unsafe { avx2::segments(half, tint, n, width, subs, out) };
        }
        #[cfg(target_arch = "x86_64")]
        LanePath::Avx512(_) => {
            // SAFETY: as above.
            unsafe { avx512::segments(half, tint, n, width, subs, out) };
        }
    }
}

/// The resampling work alone (the bound of `voxray bench --bound`): opacity and, where it is
/// non-zero, the index-space gradient (in `out.diffuse`), without shading.
pub(crate) fn resample(path: LanePath, ctx: &LaneContext, batch: &Batch, out: &mut Evaluated) {
    match path {
        #[cfg(target_arch = "x86_64")]
        LanePath::Avx2(_) => {
            // SAFETY: `path` proves the running CPU has the instructions.
            unsafe { avx2::resample(ctx, batch, out) };
        }
        #[cfg(target_arch = "x86_64")]
        LanePath::Avx512(_) => {
            // SAFETY: as above.
            unsafe { avx512::resample(ctx, batch, out) };
        }
    }
}

/// Advances the rays of `live` (bit per lane, [`super::WALKERS`] lanes) through empty intervals,
/// all at once, exactly as the scalar walker would (same positions, cells and leap lengths), but
/// for the leaps by corner codes where `ctx` has them ([`super::walk::walk_step`]: the packets'). A
/// lane that meets a sample not at the start of an empty interval hands it and its code to
/// `stop(lane, k, Some(code))`, which walks what follows there and returns where the lane goes on
/// and whether to call it again, or `None` when its ray stops walking. Once every lane that stopped
/// in a step has been handed its code, those that asked are called again, `stop(lane, k, None)`
/// (what the first call started, such as reads, is then in flight for all of them together), and
/// return where they go on. A lane past its last sample stops.  Adds the empty intervals taken to `fetches`.
pub(crate) fn leap(
    path: LanePath,
    ctx: &LeapContext,
    lanes: &mut LeapLanes,
    live: u64,
    fetches: &mut u64,
    stop: &mut dyn FnMut(usize, i32, Option<u8>) -> Option<(i32, bool)>,
) {
    match path {
        #[cfg(target_arch = "x86_64")]
        LanePath::Avx2(_) => {
            // SAFETY: `path` proves the running CPU has the instructions.
            unsafe { avx2::leap(ctx, lanes, live, fetches, stop) };
        }
        #[cfg(target_arch = "x86_64")]
        LanePath::Avx512(_) => {
            // SAFETY: as above.
            unsafe { avx512::leap(ctx, lanes, live, fetches, stop) };
        }
    }
}

/// The proof of AVX-512F where `path` walks rays as a stream ([`walk_stream`]).
pub(crate) fn streams(path: LanePath) -> Option<Avx512> {
    path.avx512()
}

/// Walks every ray of `queue` through empty cells from its sample, as [`leap`] walks its lanes
/// (the same positions, cells and leap lengths), a lane taking the next ray waiting as soon as its
/// ray stops ([`super::stream`]), and sets [`WalkQueue::met`]. Adds the empty intervals taken to
/// `fetches`. AVX-512 only: `_avx512` proves the CPU has it.
#[cfg(target_arch = "x86_64")]
pub(crate) fn walk_stream(_avx512: Avx512, ctx: &LeapContext, queue: &mut WalkQueue, fetches: &mut u64) {
    // SAFETY: the proof says the running CPU has AVX-512F; the caller's context is a kernel's,
    // whose codes are padded.
    unsafe { stream::walk(ctx, queue, fetches) };
}

/// The codes of the cells of one ray's samples `k .. k + AHEAD`, as [`leap`] reads them, into
/// `out`: so that a ray in material can plan interval after interval without waiting for each
/// code in turn.
pub(crate) fn codes_ahead(path: LanePath, ctx: &LeapContext, line: &RayLine, k: i32, out: &mut [i32; AHEAD]) {
    match path {
        #[cfg(target_arch = "x86_64")]
        LanePath::Avx2(_) => {
            // SAFETY: `path` proves the running CPU has the instructions.
            unsafe { avx2::codes_ahead(ctx, line, k, out) };
        }
        #[cfg(target_arch = "x86_64")]
        LanePath::Avx512(_) => {
            // SAFETY: as above.
            unsafe { avx512::codes_ahead(ctx, line, k, out) };
        }
    }
}
