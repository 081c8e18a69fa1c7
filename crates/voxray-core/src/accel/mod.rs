//! Acceleration structures (SPEC §4–§5): the one-byte-per-voxel coding array of distance coding and
//! extended distance coding (EDC), and the ray intervals they produce.
//!
//! A code with the `NON_EMPTY` flag clear is an empty voxel whose 7 bits hold the chessboard
//! distance from its cell (the voxel and its +x, +y, +z neighbours: the 8 corners a sample at the
//! voxel reads) to the nearest non-empty voxel; with the flag set, the 7 bits hold the voxel's coherence
//! distance: along any ray through it, opacity stays within the EDC bound of a straight line for that
//! many voxels (chessboard length). A coding without coherence ([`Encoder::None`], space leaping
//! only) holds there the voxel's chessboard distance to the nearest empty voxel instead, by which
//! method `old` takes runs of dense samples per fetch.
//!
//! Invariants: leap distances are exact chessboard distances of cells (capped at 127), so skipping by
//! them is exact (see [`intervals`]); a non-empty voxel's distance never exceeds its distance to the
//! nearest empty voxel (0 means no coherence).

pub mod blocks;
pub mod edc;
pub mod intervals;
pub mod minmax;
pub mod octant;

use std::time::Instant;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::transfer::OpacityVolume;
use blocks::Blocks;
use minmax::{INF, distance_3d};

/// Revision of what a coding array holds: raised whenever an encoder or the meaning of a code
/// changes, so that codings stored by an older build (the encoding cache keys on it) are not used.
pub const CODING_REVISION: u32 = 2;

/// Flag of a non-empty voxel's code.
pub const NON_EMPTY: u8 = 0x80;
/// Largest distance a code holds.
pub const MAX_DISTANCE: u8 = 127;

/// Whether a code is an empty voxel at distance ≥ 1 (1 ..= 127): its cell has no non-empty corner,
/// so a sample there has opacity 0 and a walk leaps from it. Every other code's cell is *live*.
#[inline(always)]
pub fn empty_at_distance(code: u8) -> bool {
    code.wrapping_sub(1) < MAX_DISTANCE
}

/// How coherence distances are found (SPEC §5).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Encoder {
    /// No coherence (space leaping only): every non-empty voxel holds its distance to the nearest
    /// empty voxel, which method `old` runs dense samples by.
    None,
    /// Taylor-expansion EDC (§4.4.3) with a sound flood fill; the default.
    Taylor,
    /// Brute-force EDC (§4.4.2): every direction to the box surface, 6-connected Bresenham lines.
    Brute,
    /// 26-direction EDC: may miss thin structures off the axis and diagonal directions (Fig. 4.23).
    Dir26,
}

impl Encoder {
    /// Name as the command line spells it.
    pub fn name(self) -> &'static str {
        match self {
            Encoder::None => "none",
            Encoder::Taylor => "taylor",
            Encoder::Brute => "brute",
            Encoder::Dir26 => "dir26",
        }
    }
    /// Parses a command-line name.
    pub fn parse(s: &str) -> Option<Encoder> {
        [Encoder::None, Encoder::Taylor, Encoder::Brute, Encoder::Dir26].into_iter().find(|e| e.name() == s)
    }
}

/// What an encoding cost and found.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct EncodeStats {
    /// Distance transforms (leap distances and distance to the nearest empty voxel), ms.
    pub distance_ms: f64,
    /// The EDC encoder itself, ms.
    pub edc_ms: f64,
    /// Non-empty voxels.
    pub non_empty: u64,
    /// Mean coherence distance over non-empty voxels.
    pub avg_coherence: f64,
}

impl EncodeStats {
    /// Total encoding time, ms.
    pub fn total_ms(&self) -> f64 {
        self.distance_ms + self.edc_ms
    }
}

/// Addressing of the walker's copy of the codes: bricks of 4³ codes, one 64-byte cache line each,
/// x fastest inside a brick and bricks x fastest. A ray's successive fetches then touch a new cache
/// line every 4 voxels along any axis, not at every step in y or z.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Bricks {
    row: usize,
    slice: usize,
    len: usize,
}

impl Bricks {
    /// Bytes after the last brick, so that a 4-byte read at any code stays inside the array.
    pub const PAD: usize = 3;

    /// The layout for a volume of `dims` voxels.
    pub fn new(dims: [usize; 3]) -> Bricks {
        let b = dims.map(|d| d.div_ceil(4));
        Bricks { row: b[0] * 64, slice: b[0] * b[1] * 64, len: b[0] * b[1] * b[2] * 64 }
    }
    /// Bytes from one row of bricks to the next (y), and from one slab to the next (z).
    pub fn strides(&self) -> (usize, usize) {
        (self.row, self.slice)
    }
    /// Offset of voxel `(x, y, z)`.
    #[inline(always)]
    pub fn index(&self, x: usize, y: usize, z: usize) -> usize {
        (x >> 2) * 64 + (y >> 2) * self.row + (z >> 2) * self.slice + ((z & 3) << 4 | (y & 3) << 2 | (x & 3))
    }
    /// Bytes of a bricked array (the padding of partial bricks included).
    pub fn len(&self) -> usize {
        self.len
    }
    /// Whether the array is empty.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
    /// `codes` (x fastest) in this layout, followed by [`Bricks::PAD`] bytes (for 4-byte gathers);
    /// padding holds 0. One slab of bricks per task.
    fn brick(&self, codes: &[u8], dims: [usize; 3]) -> Vec<u8> {
        let mut out = vec![0u8; self.len + Self::PAD];
        out.par_chunks_mut(self.slice.max(1)).enumerate().for_each(|(zb, slab)| {
            for z in zb * 4..(zb * 4 + 4).min(dims[2]) {
                for y in 0..dims[1] {
                    let row = &codes[(z * dims[1] + y) * dims[0]..][..dims[0]];
                    for (x, &c) in row.iter().enumerate() {
                        slab[self.index(x, y, z) - zb * self.slice] = c;
                    }
                }
            }
        });
        out
    }

    /// The inverse of [`Bricks::brick`]: codes x fastest.
    fn unbrick(&self, bricked: &[u8], dims: [usize; 3]) -> Vec<u8> {
        let mut out = vec![0u8; dims.iter().product()];
        out.par_chunks_mut((dims[0] * dims[1]).max(1)).enumerate().for_each(|(z, plane)| {
            for y in 0..dims[1] {
                for x in 0..dims[0] {
                    plane[y * dims[0] + x] = bricked[self.index(x, y, z)];
                }
            }
        });
        out
    }
}

/// The coding array: one byte per voxel, stored in [`Bricks`] for the ray walk.
#[derive(Clone, Debug, PartialEq)]
pub struct Coding {
    dims: [usize; 3],
    bricks: Bricks,
    bricked: Vec<u8>,
    /// The live blocks of cells, from the codes.
    blocks: Blocks,
    encoder: Encoder,
    bound: f64,
    stats: EncodeStats,
    /// Each octant's leap codes ([`octant`]), made when a render first asks.
    octants: Octants,
}

/// The octant arrays made so far, each an octant's codes and its bricks' corner codes: derived
/// from the codes, so two codings with the same codes are equal whichever they have made.
#[derive(Clone, Debug, Default)]
struct Octants([std::sync::OnceLock<(Vec<u8>, Vec<u8>)>; 8]);

impl PartialEq for Octants {
    fn eq(&self, _: &Octants) -> bool {
        true
    }
}

impl Coding {
    /// Builds the coding array of `opacity`: leap distances, then coherence distances by `encoder`
    /// with EDC error bound `bound` (eq. 4.1's `allowedErr`, opacity per voxel).
    pub fn build(opacity: &OpacityVolume, encoder: Encoder, bound: f64) -> Coding {
        let dims = opacity.dims();
        let op = opacity.opacity();
        let t = Instant::now();
        // The chessboard distance of every voxel to the nearest one of a kind: non-empty voxels
        // (§3.2.2's leap distances) or empty ones (§4.4.2's start, §4.4.3's wavefront). Each is a
        // sequential transform; the two run side by side.
        let distance_to = |non_empty: bool| {
            let mut d: Vec<u8> = op.par_iter().map(|&q| if (q != 0) == non_empty { 0 } else { INF }).collect();
            distance_3d(&mut d, dims);
            d
        };
        let (leap, start) = rayon::join(
            // A sample reads the 8 corners of the cell at its base voxel, so an empty voxel's code
            // holds the distance of its whole cell: the smallest distance among the corners.
            || {
                let mut leap = distance_to(true);
                minmax::neighbour_min(&mut leap, dims, false);
                leap
            },
            // The distance of every non-empty voxel to the nearest empty one (the Taylor encoder
            // folds it into its own transform).
            || if encoder == Encoder::Taylor { Vec::new() } else { distance_to(false) },
        );
        let distance_ms = t.elapsed().as_secs_f64() * 1e3;

        let t = Instant::now();
        let coherence = match encoder {
            Encoder::Taylor => edc::taylor::encode(opacity, bound),
            Encoder::Brute => edc::brute::encode(opacity, &start, bound, edc::brute::Directions::All),
            Encoder::Dir26 => edc::brute::encode(opacity, &start, bound, edc::brute::Directions::Axes26),
            Encoder::None => start,
        };
        // Every encoder's distances are capped at the volume's longest edge (no ray segment inside it
        // is longer), so that they compare alike.
        let cap = edc::brute::coherence_cap(dims);
        // Written over the leap distances (a fresh volume costs its page faults).
        let mut codes = leap;
        codes.par_iter_mut().zip(op.par_iter()).zip(coherence.par_iter()).for_each(|((c, &q), &d)| {
            *c = if q == 0 { (*c).min(MAX_DISTANCE) } else { NON_EMPTY | d.min(cap).min(MAX_DISTANCE) };
        });
        let edc_ms = t.elapsed().as_secs_f64() * 1e3;
        let (non_empty, sum) = codes
            .par_iter()
            .filter(|&&c| c & NON_EMPTY != 0)
            .map(|&c| (1u64, (c & MAX_DISTANCE) as u64))
            .reduce(|| (0, 0), |a, b| (a.0 + b.0, a.1 + b.1));
        let stats = EncodeStats {
            distance_ms,
            edc_ms,
            non_empty,
            avg_coherence: if non_empty > 0 && encoder != Encoder::None { sum as f64 / non_empty as f64 } else { 0.0 },
        };
        Coding::assemble(dims, codes, encoder, bound, stats)
    }

    fn assemble(dims: [usize; 3], codes: Vec<u8>, encoder: Encoder, bound: f64, stats: EncodeStats) -> Coding {
        let bricks = Bricks::new(dims);
        let bricked = bricks.brick(&codes, dims);
        let blocks = Blocks::from_codes(&codes, dims);
        Coding { dims, bricks, bricked, blocks, encoder, bound, stats, octants: Octants::default() }
    }

    /// Reassembles a coding array from stored parts (the encoding cache), checking sizes.
    pub fn from_parts(
        dims: [usize; 3],
        codes: Vec<u8>,
        encoder: Encoder,
        bound: f64,
        stats: EncodeStats,
    ) -> Option<Coding> {
        (dims.iter().product::<usize>() == codes.len()).then(|| Coding::assemble(dims, codes, encoder, bound, stats))
    }

    /// Dimensions.
    pub fn dims(&self) -> [usize; 3] {
        self.dims
    }
    /// The codes, x fastest (a copy out of the bricks).
    pub fn linear_codes(&self) -> Vec<u8> {
        self.bricks.unbrick(&self.bricked, self.dims)
    }
    /// The code of voxel `(x, y, z)`.
    pub fn code(&self, x: usize, y: usize, z: usize) -> u8 {
        self.bricked[self.bricks.index(x, y, z)]
    }
    /// The codes in [`Bricks`] layout (with [`Bricks::PAD`] bytes after them), and the layout.
    pub fn bricked(&self) -> (&[u8], Bricks) {
        (&self.bricked, self.bricks)
    }
    /// The leap codes for rays of `octant` ([`octant::octant_of`] of their index-space direction),
    /// in [`Coding::bricked`]'s layout: made on the first call for that octant (about a byte per
    /// voxel, kept with the coding).
    pub fn octant_bricked(&self, octant: usize) -> &[u8] {
        &self.octant(octant).0
    }
    /// The corner codes of the bricks for rays of `octant` ([`octant::corner_codes`]), made with
    /// [`Coding::octant_bricked`]'s (a byte per 64 voxels).
    pub fn octant_corners(&self, octant: usize) -> &[u8] {
        &self.octant(octant).1
    }
    fn octant(&self, octant: usize) -> &(Vec<u8>, Vec<u8>) {
        self.octants.0[octant & 7].get_or_init(|| {
            let codes = octant::octant_codes(&self.bricked, self.bricks, self.dims, octant & 7);
            let corners = octant::corner_codes(&codes, self.bricks, self.dims, octant & 7);
            (codes, corners)
        })
    }
    /// The octants whose leap codes have been made.
    pub fn octants_made(&self) -> usize {
        self.octants.0.iter().filter(|o| o.get().is_some()).count()
    }
    /// Which blocks of cells can give a sample non-zero opacity.
    pub fn blocks(&self) -> &Blocks {
        &self.blocks
    }
    /// The encoder that made the coherence distances.
    pub fn encoder(&self) -> Encoder {
        self.encoder
    }
    /// The EDC bound.
    pub fn bound(&self) -> f64 {
        self.bound
    }
    /// Encoding statistics.
    pub fn stats(&self) -> &EncodeStats {
        &self.stats
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::transfer::VoxelColor;

    #[test]
    fn codes_hold_leap_and_coherence_distances() {
        // A single non-empty voxel in the middle of 9³.
        let dims = [9, 9, 9];
        let mut op = vec![0u16; 729];
        op[4 + 9 * 4 + 81 * 4] = 1000;
        let v = OpacityVolume::from_parts(dims, op, VoxelColor::ByOpacity { semi: [1.0; 3], opaque: [1.0; 3] });
        let c = Coding::build(&v, Encoder::Taylor, 0.015);
        // Its only neighbours are empty: no coherence.
        assert!(c.code(4, 4, 4) & MAX_DISTANCE <= 1);
        // Codes are cell distances: the cell at (0,0,0) reaches (1,1,1), 3 from the centre.
        assert_eq!(c.code(0, 0, 0), 3);
        // The cell at (3,4,4) has the centre as a corner; the one at (5,4,4) is 1 away.
        assert_eq!(c.code(3, 4, 4), 0);
        assert_eq!(c.code(5, 4, 4), 1);
        assert_eq!(c.stats().non_empty, 1);
    }

    #[test]
    fn bricks_hold_every_code_once_and_give_them_back() {
        for dims in [[1, 1, 1], [5, 3, 9], [8, 4, 4], [13, 7, 2]] {
            let n: usize = dims.iter().product();
            let codes: Vec<u8> = (0..n).map(|i| (i * 31 % 251) as u8).collect();
            let b = Bricks::new(dims);
            let mut seen = vec![false; b.len()];
            for z in 0..dims[2] {
                for y in 0..dims[1] {
                    for x in 0..dims[0] {
                        let i = b.index(x, y, z);
                        assert!(!seen[i], "{dims:?}: two voxels share offset {i}");
                        seen[i] = true;
                    }
                }
            }
            assert_eq!(b.unbrick(&b.brick(&codes, dims), dims), codes, "{dims:?}");
        }
    }
}
