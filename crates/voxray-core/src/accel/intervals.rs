//! The seam between acceleration structures and the ray kernel (DESIGN.md): a ray is walked as a
//! sequence of intervals of sample indices, each `Empty` (skip, no samples), `Coherent` (sample the
//! ends only) or `Dense` (one ordinary sample).
//!
//! Invariants, tested as properties:
//! - intervals are contiguous: each starts where the previous one ended;
//! - an `Empty` interval contains no sample of non-zero opacity — exactly, not approximately. A
//!   sample at `p` reads the 8 corners of the cell at `⌊p⌋`, and that voxel's code is the cell's
//!   chessboard distance `d` to non-empty voxels: every cell within `d − 1` of it is empty (so is
//!   every cell of the cube of side `d` anchored at it and extending the way the ray goes, which
//!   is all an octant's code `d` says, [`super::octant`]). Along each axis the ray moves the
//!   way it goes, so its later samples stay in empty cells while each coordinate has moved less
//!   than `d − f` from `p`, `f` being `p`'s fraction within its cell counted the way the ray goes;
//!   with `d ≥ 1` the sample at `p` itself is 0 and is not even read. The skip keeps a margin
//!   below that for the rounding of positions;
//! - no interval passes the last sample of the piece it was cut from: an `Empty` one ends at
//!   `last + 1` at the latest, a `Coherent` one at `last` and a `Dense` one at `last + 1` (so a
//!   path of several straight pieces is walked piece by piece, [`Walker::over`]).

use glam::Vec3;

use super::{Bricks, MAX_DISTANCE, NON_EMPTY};

/// One piece of a ray, starting at the current sample index `k`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Interval {
    /// Samples `k .. end` all have opacity 0: skip them.
    Empty {
        /// First sample index after the interval (at most one past the piece's last sample).
        end: i64,
    },
    /// Opacity is linear within the EDC bound from sample `k` to sample `end`: sample both ends and
    /// composite `k .. end` by interpolation.
    Coherent {
        /// Index of the segment's far end sample.
        end: i64,
    },
    /// Ordinary samples at `k .. end` (at least one). Every one is sampled exactly, so a run's
    /// length only saves fetches: method `old` runs through material by a voxel's distance to the
    /// nearest empty one, and either method takes at least the walker's minimum run where a code
    /// gives an ordinary step.
    Dense {
        /// First sample index after the run.
        end: i64,
    },
}

/// Which intervals a ray is cut into (SPEC §6).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    /// Every sample (the exact integral when early termination is off).
    Reference,
    /// Space leaping and early termination; equidistant samples in non-empty space.
    Old,
    /// Space leaping, early termination and coherence: segment ends only.
    New,
}

impl Method {
    /// Name as the command line spells it.
    pub fn name(self) -> &'static str {
        match self {
            Method::Reference => "reference",
            Method::Old => "old",
            Method::New => "new",
        }
    }
    /// Parses a command-line name.
    pub fn parse(s: &str) -> Option<Method> {
        [Method::Reference, Method::Old, Method::New].into_iter().find(|m| m.name() == s)
    }
    /// Every method, in order.
    pub const ALL: [Method; 3] = [Method::Reference, Method::Old, Method::New];
}

/// Margin (in voxels) kept below the exact leap bound for the rounding of sample positions.
pub(crate) const ROUNDING_MARGIN: f64 = 1e-3;

/// [`ROUNDING_MARGIN`] as the leap's `f32` arithmetic takes it.
pub(crate) const LEAP_MARGIN: f32 = 1e-3;

/// Samples per voxel along an axis the ray does not move along (so large that the axis never
/// bounds a leap, yet finite).
pub(crate) const STILL: f32 = 1e30;

/// Fraction bits of the walker's fixed-point samples-per-voxel.
pub(crate) const FIXED: u32 = 16;

/// `x` in the walker's fixed point, rounded down; steps below 2⁻²⁴ voxel count as that.
#[inline(always)]
pub(crate) fn fixed(x: f64) -> i64 {
    // Non-negative (or NaN, giving 0), so truncation is the floor, without a libm call.
    (x.min((1u64 << 24) as f64) * (1u64 << FIXED) as f64) as i64
}

/// A walker's counts ([`Walker::terms`]).
#[derive(Clone, Copy, Debug)]
pub(crate) struct WalkTerms {
    /// Samples per voxel of movement along each axis ([`STILL`] where the ray does not move
    /// along it), and the axes along which it goes down.
    pub along: [f32; 3],
    pub down: [bool; 3],
    /// Samples per voxel of chessboard length, rounded down, and the rounding margin, rounded up,
    /// in fixed point.
    pub per_voxel: i64,
    pub margin: i64,
}

/// Cuts one ray into intervals from the coding array.
pub struct Walker<'a> {
    codes: &'a [u8],
    bricks: Bricks,
    max: Vec3,
    /// Samples per voxel of chessboard length along this ray (1 / the chessboard length of a step),
    /// in fixed point rounded down, so that every count taken from it is at most the exact one.
    per_voxel: i64,
    /// The rounding margin in the same units, rounded up.
    margin: i64,
    /// Samples per voxel of movement along each axis (`1 / |step|`, [`STILL`] where the ray does
    /// not move along it), and the axes along which it goes down: for leaps through empty cells.
    along: [f32; 3],
    down: [bool; 3],
    /// The fewest samples a `Coherent` interval spans; `None`: none is taken (method `old`).
    segments_from: Option<i64>,
    /// Samples an ordinary step takes at least (the dissertation's walk: 1).
    run: i64,
}

impl<'a> Walker<'a> {
    /// A walker for a ray whose index-space displacement per sample is `step_in_index`.
    /// `segments_from` turns on `Coherent` intervals (method `new`) that span at least that many
    /// samples ([`crate::raycast::RayCasting::shortest_segment`]; 2 at the fewest); `run` (at
    /// least 1) is the fewest ordinary samples a fetch that gives an ordinary step takes
    /// ([`crate::raycast::RayCasting::dense_run`]).
    /// `codes` is the coding array in `bricks` layout ([`super::Coding::bricked`]).
    pub fn new(
        codes: &'a [u8],
        bricks: Bricks,
        dims: [usize; 3],
        step_in_index: Vec3,
        segments_from: Option<u32>,
        run: u32,
    ) -> Walker<'a> {
        let WalkTerms { along, down, per_voxel, margin } = Walker::terms(step_in_index);
        Walker {
            codes,
            bricks,
            max: Vec3::new((dims[0] - 1) as f32, (dims[1] - 1) as f32, (dims[2] - 1) as f32),
            per_voxel,
            margin,
            along,
            down,
            segments_from: segments_from.map(|n| n.max(2) as i64),
            run: run.max(1) as i64,
        }
    }

    /// What a walker counts by for a ray whose index-space displacement per sample is
    /// `step_in_index` (for walkers in SIMD lanes, which count as [`Walker::leap`] and
    /// [`Walker::interval`] do).
    #[inline]
    pub(crate) fn terms(step_in_index: Vec3) -> WalkTerms {
        let longest = step_in_index.abs().max_element() as f64;
        WalkTerms {
            along: step_in_index.abs().to_array().map(|s| if s > 0.0 { (1.0 / s).min(STILL) } else { STILL }),
            down: step_in_index.to_array().map(|s| s < 0.0),
            per_voxel: fixed(1.0 / longest),
            margin: fixed(ROUNDING_MARGIN / longest) + 1,
        }
    }

    /// The samples per voxel along each axis and the axes the ray goes down (for walkers in SIMD
    /// lanes, which leap as [`Walker::leap`] does).
    pub(crate) fn leap_terms(&self) -> ([f32; 3], [bool; 3]) {
        (self.along, self.down)
    }

    /// The interval starting at sample `k`, at index-space position `p`; `last` is the ray's last
    /// sample index inside the volume.
    #[inline]
    pub fn at(&self, p: Vec3, k: i64, last: i64) -> Interval {
        self.interval(self.code_at(p), k, last, || p)
    }

    /// How many samples after the one at `p` (whose cell's code is the empty distance `d`) lie in
    /// empty cells, at least: the most `j` with `j·|step|` below `d − f − margin` along every axis
    /// (`f`: `p`'s fraction within its cell, the way the ray goes), in `f32` operations in this
    /// order (the SIMD walker takes the same).
    #[inline]
    pub(crate) fn leap(&self, d: u8, p: Vec3) -> i64 {
        let p = p.clamp(Vec3::ZERO, self.max).to_array();
        let room = |a: usize| {
            let cell = p[a] as usize as f32;
            let f = if self.down[a] { cell + 1.0 - p[a] } else { p[a] - cell };
            d as f32 * self.along[a] - (f + LEAP_MARGIN) * self.along[a]
        };
        // Truncation is the floor for the non-negative values kept.
        (room(0).min(room(1)).min(room(2)).max(0.0) as i64).min(1 << 24)
    }

    /// The code of the cell holding `p`: its base voxel, `p` clamped and truncated as the sampler
    /// takes it.
    #[inline]
    pub fn code_at(&self, p: Vec3) -> u8 {
        let p = p.clamp(Vec3::ZERO, self.max);
        self.codes[self.bricks.index(p.x as usize, p.y as usize, p.z as usize)]
    }

    /// The interval starting at sample `k` whose cell has code `code` ([`Walker::code_at`]); `p`
    /// gives the sample's index-space position where the code is an empty distance.
    #[inline]
    pub fn interval(&self, code: u8, k: i64, last: i64, p: impl FnOnce() -> Vec3) -> Interval {
        let d = (code & MAX_DISTANCE) as i64;
        if code & NON_EMPTY == 0 {
            if d >= 1 {
                return Interval::Empty { end: (k + self.leap(code, p()) + 1).min(last + 1) };
            }
        } else if d >= 1 {
            let Some(shortest) = self.segments_from else {
                // A dense run: samples k + j with j·step ≤ d − 1 − margin have base voxels within
                // d − 1 of this one, all non-empty (d never exceeds the distance to the nearest
                // empty voxel), so the one-at-a-time walk would take each of them densely too;
                // and at least the minimum run.
                let j = (((d - 1) * self.per_voxel - self.margin) >> FIXED).max(self.run - 1);
                return dense(k, j, last);
            };
            let n = ((d * self.per_voxel) >> FIXED).min(last - k);
            // Fig. 4.27 counts coherence in samples and takes a segment from 2 on, SPEC §6 from a
            // coherence distance of 2 voxels: here from `shortest` samples (4 by default, which at
            // the half-voxel step is SPEC §6's rule).
            if n >= shortest {
                return Interval::Coherent { end: k + n };
            }
        }
        // An ordinary step, and the rest of the minimum run after it without reading the codes:
        // near and in material a fetch costs about what an ordinary sample does, and an ordinary
        // sample is exact (one of opacity 0 adds nothing), so the run only trades code reads for
        // samples; it can only lower `new`'s error, never raise it above the bound.
        dense(k, self.run - 1, last)
    }
}

impl Walker<'_> {
    /// The intervals of one straight piece of a ray, samples `first ..= last`, sample `k` lying at
    /// index-space position `at(k)`: contiguous, the first starting at `first`, none passing
    /// `last`. Each item is `(k, interval)`, the interval starting at sample `k`; every item read
    /// one code (a fetch).
    pub fn over<F: Fn(i64) -> Vec3>(&self, first: i64, last: i64, at: F) -> Intervals<'_, F> {
        Intervals { walker: self, k: first, last, at }
    }
}

/// The intervals of one piece ([`Walker::over`]).
pub struct Intervals<'w, F> {
    walker: &'w Walker<'w>,
    k: i64,
    last: i64,
    at: F,
}

impl<F: Fn(i64) -> Vec3> Iterator for Intervals<'_, F> {
    type Item = (i64, Interval);

    #[inline]
    fn next(&mut self) -> Option<(i64, Interval)> {
        let k = self.k;
        if k > self.last {
            return None;
        }
        let interval = self.walker.at((self.at)(k), k, self.last);
        self.k = interval.end();
        Some((k, interval))
    }
}

impl Interval {
    /// The sample the next interval starts at: `end` of `Empty` and `Dense`, and of `Coherent`
    /// too (its far end sample is the next interval's first, buffered, not taken twice).
    #[inline]
    pub fn end(self) -> i64 {
        match self {
            Interval::Empty { end } | Interval::Coherent { end } | Interval::Dense { end } => end,
        }
    }
}

/// Ordinary samples `k ..= k + j`, trimmed at the ray's last sample `last`.
#[inline]
fn dense(k: i64, j: i64, last: i64) -> Interval {
    Interval::Dense { end: k + j.min(last - k).max(0) + 1 }
}
