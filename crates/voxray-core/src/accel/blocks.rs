//! Which blocks of cells can give a sample non-zero opacity: the coarse occupancy from which the
//! render leaves out whole rays (`raycast`'s occupancy footprint), exactly.
//!
//! A sample's opacity is the trilinear interpolant of the 8 corners of its cell (the voxel at its
//! clamped, truncated position). A cell is *live* when one of its corners is non-empty, which its
//! code says exactly: a non-empty voxel's code has [`NON_EMPTY`](super::NON_EMPTY) set, and an
//! empty voxel's code is its cell's chessboard distance to the nearest non-empty voxel, 0 when a
//! corner is non-empty. So a cell is live unless its code is 1 ..= 127
//! ([`empty_at_distance`]). A block is [`BLOCK`]³ cells; it is live when
//! one of its cells is. Invariant: a sample whose cell lies in no live block has opacity 0.

use rayon::prelude::*;

use super::empty_at_distance;

/// Cells along each edge of a block.
pub const BLOCK: usize = 8;

/// The live blocks of a coding array.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Blocks {
    /// Blocks along each axis.
    count: [usize; 3],
    /// Each live block, as its index along each axis, x fastest.
    live: Vec<[u32; 3]>,
    /// The live blocks with a 26-neighbour that is not live or lies outside the volume: where a
    /// ray from outside the volume first meets live blocks (its path from block to block steps to
    /// a 26-neighbour, so the first live block it enters follows one that is not).
    surface: Vec<[u32; 3]>,
}

impl Blocks {
    /// The blocks of `codes` (x fastest) for a volume of `dims` voxels, one slab of blocks per task.
    pub fn from_codes(codes: &[u8], dims: [usize; 3]) -> Blocks {
        debug_assert_eq!(codes.len(), dims.iter().product::<usize>());
        let count = dims.map(|d| d.div_ceil(BLOCK));
        let slab = count[0] * count[1];
        let mut flags = vec![false; slab * count[2]];
        flags.par_chunks_mut(slab.max(1)).enumerate().for_each(|(bz, flags)| {
            for z in bz * BLOCK..(bz * BLOCK + BLOCK).min(dims[2]) {
                for y in 0..dims[1] {
                    let row = &codes[(z * dims[1] + y) * dims[0]..][..dims[0]];
                    let base = (y / BLOCK) * count[0];
                    for (bx, cells) in row.chunks(BLOCK).enumerate() {
                        if !flags[base + bx] && cells.iter().any(|&c| !empty_at_distance(c)) {
                            flags[base + bx] = true;
                        }
                    }
                }
            }
        });
        let at = |b: [i64; 3]| -> bool {
            (0..3).all(|a| (0..count[a] as i64).contains(&b[a]))
                && flags[(b[2] as usize * count[1] + b[1] as usize) * count[0] + b[0] as usize]
        };
        let (mut live, mut surface) = (Vec::new(), Vec::new());
        for bz in 0..count[2] {
            for by in 0..count[1] {
                for bx in 0..count[0] {
                    let c = [bx as i64, by as i64, bz as i64];
                    if !at(c) {
                        continue;
                    }
                    let b = [bx as u32, by as u32, bz as u32];
                    live.push(b);
                    let inner = (0..27).all(|n| {
                        let d = [n % 3 - 1, n / 3 % 3 - 1, n / 9 - 1];
                        at([c[0] + d[0], c[1] + d[1], c[2] + d[2]])
                    });
                    if !inner {
                        surface.push(b);
                    }
                }
            }
        }
        Blocks { count, live, surface }
    }

    /// Blocks along each axis.
    pub fn count(&self) -> [usize; 3] {
        self.count
    }
    /// Every live block (its index along each axis).
    pub fn live(&self) -> &[[u32; 3]] {
        &self.live
    }
    /// The live blocks on the boundary of the live ones ([`Blocks`]' invariant).
    pub fn surface(&self) -> &[[u32; 3]] {
        &self.surface
    }
    /// The index-space box of the positions whose samples read a block's cells: from its first
    /// cell to the far face of its last (the volume's far face, where positions are clamped).
    pub fn bounds(b: [u32; 3], dims: [usize; 3]) -> ([f64; 3], [f64; 3]) {
        let lo = b.map(|v| (v as usize * BLOCK) as f64);
        let hi = std::array::from_fn(|a| ((b[a] as usize + 1) * BLOCK).min(dims[a].saturating_sub(1)) as f64);
        (lo, hi)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::accel::NON_EMPTY;

    #[test]
    fn a_block_is_live_where_a_cell_is() {
        let dims = [20, 9, 17];
        let mut codes = vec![3u8; dims.iter().product()];
        let at = |x: usize, y: usize, z: usize| (z * dims[1] + y) * dims[0] + x;
        // A non-empty voxel in block (2, 0, 1), and an empty cell with a non-empty corner (code 0)
        // in block (0, 1, 2).
        codes[at(17, 3, 9)] = NON_EMPTY | 2;
        codes[at(1, 8, 16)] = 0;
        let b = Blocks::from_codes(&codes, dims);
        assert_eq!(b.count(), [3, 2, 3]);
        assert_eq!(b.live(), &[[2, 0, 1], [0, 1, 2]]);
        // Both touch the volume's edge (or an empty neighbour): surface.
        assert_eq!(b.surface().len(), 2);
        assert_eq!(Blocks::bounds([2, 0, 1], dims), ([16.0, 0.0, 8.0], [19.0, 8.0, 16.0]));
    }

    #[test]
    fn blocks_inside_live_neighbours_are_not_surface() {
        let dims = [40, 40, 40];
        let codes = vec![NON_EMPTY; dims.iter().product()];
        let b = Blocks::from_codes(&codes, dims);
        assert_eq!(b.live().len(), 125);
        // The 3³ interior blocks have every 26-neighbour live and inside.
        assert_eq!(b.surface().len(), 125 - 27);
    }
}
