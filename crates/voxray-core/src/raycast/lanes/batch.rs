//! What the lanes take and give: a ray's line, the batch of its planned samples (one ray's, or two
//! rays' side by side), the read-only context of the volume and the lighting, and what the lanes
//! computed for each sample.

// The lanes' kernels are `unsafe fn`s whose every vector operation is an `unsafe` `Lanes`
// method (it needs the instruction set): their bodies are the unsafe context, and each function
// says what its caller guarantees. An `unsafe` block around each of the operations would say
// nothing more.
#![allow(unsafe_op_in_unsafe_fn)]

use super::ops::{Lanes, low_lanes};
use super::segment::SEGMENT;
use crate::shade::KernelLight;

/// Samples evaluated together (AVX-512 width; AVX2 takes them in two halves).
pub(crate) const LANES: usize = 16;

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
    /// Sub-samples of the short coherent segment from each lane to the next that
    /// [`super::segments`] prepares (0: none), and the most of them (0: no segment is marked).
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
pub(super) unsafe fn by_ray<L: Lanes>(split: usize, at: usize, lo: f32, hi: f32) -> L::F {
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
pub(super) unsafe fn batch_positions<L: Lanes>(batch: &Batch, at: usize, scene: bool) -> [L::F; 3] {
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
/// opacity is zero), and the compositing weights where [`super::weigh`] ran.
#[derive(Clone, Debug, Default)]
pub(crate) struct Evaluated {
    pub alpha: [f32; WIDE],
    pub diffuse: [[f32; WIDE]; 3],
    pub specular: [[f32; WIDE]; 3],
    pub color: [[f32; WIDE]; 3],
    /// For compositing, where [`super::weigh`] ran: the corrected opacity `α'` and the shaded
    /// colour `diffuse·color + specular` (meaningless where the opacity is 0).
    pub weight: [f32; WIDE],
    pub shaded: [[f32; WIDE]; 3],
    /// Where [`super::segments`] ran: for a coherent segment from lane `i` to lane `i + 1` of at
    /// most [`SEGMENT`] sub-samples, sub-sample `j`'s interpolated opacity, its weight (corrected
    /// opacity) and shaded colour at `[j][i]`.
    pub seg_alpha: [[f32; WIDE]; SEGMENT],
    pub seg_weight: [[f32; WIDE]; SEGMENT],
    pub seg_shaded: [[[f32; WIDE]; 3]; SEGMENT],
}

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
