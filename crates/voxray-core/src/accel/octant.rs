//! Leap distances for the rays of one octant of directions: how far ahead (not around) a cell is
//! empty.
//!
//! A ray's leap by its cell's code is bounded by the nearest live cell in any direction, behind the
//! ray too: a ray leaving a wall, or passing a speck of noise, leaps one cell, then two, then four,
//! while the space ahead of it may be empty to the far side. A ray whose direction has the signs
//! `s` (each axis + or −) only ever moves into the cube of cells anchored at its cell and
//! extending along `s`. So for those rays a cell may hold, instead of its distance, the side `c` of
//! the largest such anchored cube of empty cells:
//! `c(i) = 0` where cell `i` is live, else `1 + min c(i + e)` over the 7 neighbours `i + e`,
//! `e ∈ {0, s}³ \ {0}` (a cube of side `n` at `i` is cell `i` and the cubes of side `n − 1` at
//! those neighbours), with cells outside the volume empty. The walk leaps by a code `c` as by a
//! distance (`Walker::leap` in [`super::intervals`]): the samples that move each coordinate, along its
//! sign, by less than `c` less the sample's fraction within its cell, whose cells all lie in the
//! cube. An isotropic distance `d` empties the cube too (every cell within `d − 1` of the cell is
//! empty), so `c ≥ d`: the octant's code leaps at least as far.
//!
//! Invariant: an octant's array holds the coding's code at every live cell (so the planning reads
//! the same codes from it) and `min(c, 127)` at every empty one; only rays with the octant's signs
//! may leap by it. Which cells it skips, and so every image, is the same as with the coding's own
//! codes: a walk stops at the first sample of a live cell either way.

use super::minmax::min3;
use super::{Bricks, MAX_DISTANCE, empty_at_distance};

/// The octant of a direction: bit `a` set where its component along axis `a` is negative.
pub fn octant_of(d: [f32; 3]) -> usize {
    (0..3).map(|a| ((d[a] < 0.0) as usize) << a).sum()
}

/// The octant array of `codes` (in `bricks`' layout, for a volume of `dims` voxels) for the ray
/// directions of `octant` ([`octant_of`]), in the same layout with its padding.
///
/// One sweep against the octant's directions, slab by slab and row by row, keeping only the slab
/// before: a row's cells need the three rows ahead of it (`y`, `z` and both), whose 6 neighbours of
/// each cell are a minimum of the rows and one step along `x`, and then the row itself, where
/// `c(x) = min(g(x), c(x + 1) + 1)` with `g = 0` at live cells and `1 + ` the rows' minimum elsewhere:
/// a min-plus scan, `c(x) = min_k g(x + k) + k`, taken in 7 doubling steps (`k < 128`) instead of a
/// chain through the row.
pub fn octant_codes(codes: &[u8], bricks: Bricks, dims: [usize; 3], octant: usize) -> Vec<u8> {
    let [nx, ny, nz] = dims;
    let mut out = vec![0u8; bricks.len() + Bricks::PAD];
    if nx * ny * nz == 0 {
        return out;
    }
    let negative = [octant & 1 != 0, octant & 2 != 0, octant & 4 != 0];
    let far = MAX_DISTANCE;
    // Rows padded to whole bricks (the partial brick's extra cells are never sampled).
    let wx = nx.div_ceil(4) * 4;
    // The slab ahead (cells outside the volume are empty: `far`) and the one being swept.
    let (mut ahead, mut slab) = (vec![far; wx * ny], vec![far; wx * ny]);
    let (mut g, mut c, mut row) = (vec![0u8; wx], vec![0u8; wx], vec![0u8; wx]);
    let far_row = vec![far; wx];
    let sweep = |n: usize, neg: bool| -> Box<dyn Iterator<Item = usize>> {
        if neg { Box::new(0..n) } else { Box::new((0..n).rev()) }
    };
    let next = |i: usize, n: usize, neg: bool| -> Option<usize> {
        if neg { i.checked_sub(1) } else { (i + 1 < n).then_some(i + 1) }
    };
    for z in sweep(nz, negative[2]) {
        let z_ahead = next(z, nz, negative[2]).is_some();
        for y in sweep(ny, negative[1]) {
            let y_next = next(y, ny, negative[1]);
            // The three rows ahead: (y + s, z), (y, z + s), (y + s, z + s).
            let r1 = y_next.map_or(&far_row[..], |y| &slab[y * wx..][..wx]);
            let r2 = if z_ahead { &ahead[y * wx..][..wx] } else { &far_row[..] };
            let r3 = match (y_next, z_ahead) {
                (Some(y), true) => &ahead[y * wx..][..wx],
                _ => &far_row[..],
            };
            min3(&mut c, r1, r2, r3);
            // And one step along x (past the row's end: empty).
            g[..nx].copy_from_slice(&c[..nx]);
            if negative[0] {
                for (g, (&a, &b)) in g[1..nx].iter_mut().zip(c[1..nx].iter().zip(&c[..nx - 1])) {
                    *g = a.min(b);
                }
            } else {
                for (g, (&a, &b)) in g[..nx - 1].iter_mut().zip(c[..nx - 1].iter().zip(&c[1..nx])) {
                    *g = a.min(b);
                }
            }
            // The row's codes (its four cells in a brick are consecutive, its bricks one cache line
            // apart); live cells start at 0.
            let at = bricks.index(0, y, z);
            for (cells, brick) in row.chunks_exact_mut(4).zip(codes[at..].chunks(64)) {
                cells.copy_from_slice(&brick[..4]);
            }
            for (g, &code) in g.iter_mut().zip(&row) {
                *g = if empty_at_distance(code) { g.saturating_add(1) } else { 0 };
            }
            g[nx..].fill(far);
            // c(x) = min_k g(x + k) + k, by doubling; then kept to 127.
            // Each step from one buffer into the other.
            let (mut from, mut to) = (&mut g, &mut c);
            let mut s = 1;
            while s < 128 && s < nx {
                let k = s as u8;
                if negative[0] {
                    to[..s].copy_from_slice(&from[..s]);
                    for (t, (&a, &b)) in to[s..nx].iter_mut().zip(from[s..nx].iter().zip(&from[..nx - s])) {
                        *t = a.min(b.saturating_add(k));
                    }
                } else {
                    to[nx - s..nx].copy_from_slice(&from[nx - s..nx]);
                    for (t, (&a, &b)) in to[..nx - s].iter_mut().zip(from[..nx - s].iter().zip(&from[s..nx])) {
                        *t = a.min(b.saturating_add(k));
                    }
                }
                std::mem::swap(&mut from, &mut to);
                s *= 2;
            }
            let dst = &mut slab[y * wx..][..wx];
            for (d, &v) in dst[..nx].iter_mut().zip(&from[..nx]) {
                *d = v.min(far);
            }
            // Out: live cells keep the coding's code.
            for (r, &d) in row.iter_mut().zip(dst.iter()) {
                *r = if empty_at_distance(*r) { d } else { *r };
            }
            for (cells, brick) in row.chunks_exact(4).zip(out[at..].chunks_mut(64)) {
                brick[..4].copy_from_slice(cells);
            }
        }
        std::mem::swap(&mut ahead, &mut slab);
    }
    out
}

/// The fewest cells a brick's corner code ([`corner_codes`]) spans: enough for its cube to hold
/// every cell of the brick.
pub const CORNER_LEAP_MIN: u8 = 4;

/// Per brick of `bricks` (in their order: x fastest, one byte each, then [`Bricks::PAD`] bytes of
/// 0), the octant code `codes` holds at the brick's cell the octant's rays enter it by (its
/// corner against the octant's signs, taken inside the volume where the brick is partial), where
/// that code is an empty cube of at least [`CORNER_LEAP_MIN`] cells; else 0.
///
/// A corner code `c` empties the cube of side `c` anchored at the corner, which holds the whole
/// brick; so from a cell at offset `w` from the corner along an axis (counted the octant's way, 0
/// to 3), the ray stays in empty cells while that coordinate moves less than `c − w`, as a cell's
/// own code allows (a corner taken inside a partial brick is nearer the cell than 3 less its
/// offset, so counting from the whole brick's corner leaps less, never more). A walk reads these
/// 64 times fewer bytes where space is empty far ahead, and the brick's cell codes only near
/// material.
pub fn corner_codes(codes: &[u8], bricks: Bricks, dims: [usize; 3], octant: usize) -> Vec<u8> {
    let n = dims.map(|d| d.div_ceil(4));
    let mut out = vec![0u8; n[0] * n[1] * n[2] + Bricks::PAD];
    if dims.contains(&0) {
        return out;
    }
    let corner = |b: usize, a: usize| (4 * b + if octant >> a & 1 == 1 { 3 } else { 0 }).min(dims[a] - 1);
    for bz in 0..n[2] {
        for by in 0..n[1] {
            for bx in 0..n[0] {
                let c = codes[bricks.index(corner(bx, 0), corner(by, 1), corner(bz, 2))];
                out[(bz * n[1] + by) * n[0] + bx] = if empty_at_distance(c) && c >= CORNER_LEAP_MIN { c } else { 0 };
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use proptest::prelude::*;

    /// The definition: the side of the largest cube of empty cells anchored at each cell and
    /// extending along the octant's signs (cells outside the volume empty), at most 127.
    fn brute(codes: &[u8], dims: [usize; 3], octant: usize) -> Vec<u8> {
        let [nx, ny, nz] = dims;
        let live: Vec<[i64; 3]> = (0..nx * ny * nz)
            .filter(|&i| !empty_at_distance(codes[i]))
            .map(|i| [(i % nx) as i64, (i / nx % ny) as i64, (i / (nx * ny)) as i64])
            .collect();
        (0..nx * ny * nz)
            .map(|i| {
                if !empty_at_distance(codes[i]) {
                    return codes[i];
                }
                let p = [(i % nx) as i64, (i / nx % ny) as i64, (i / (nx * ny)) as i64];
                let side = live
                    .iter()
                    .filter_map(|j| {
                        let d: [i64; 3] =
                            std::array::from_fn(|a| if octant >> a & 1 == 1 { p[a] - j[a] } else { j[a] - p[a] });
                        d.iter().all(|&d| d >= 0).then(|| d.into_iter().max().unwrap())
                    })
                    .min()
                    .unwrap_or(127);
                side.min(127) as u8
            })
            .collect()
    }

    /// The coding of a volume of `dims` voxels, each non-empty with probability `live`.
    fn random_coding(dims: [usize; 3], live: f64, seed: u64, encoder: crate::accel::Encoder) -> crate::accel::Coding {
        let mut rng = seed;
        let op: Vec<u16> = (0..dims.iter().product::<usize>())
            .map(|_| {
                rng = rng.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                if ((rng >> 33) as f64 / (1u64 << 31) as f64) < live { 1000 } else { 0 }
            })
            .collect();
        let o = crate::transfer::OpacityVolume::from_parts(
            dims,
            op,
            crate::transfer::VoxelColor::ByOpacity { semi: [1.0; 3], opaque: [1.0; 3] },
        );
        crate::accel::Coding::build(&o, encoder, 0.015)
    }

    fn coding_of(dims: [usize; 3], live: &[[usize; 3]]) -> crate::accel::Coding {
        let mut op = vec![0u16; dims.iter().product()];
        for &[x, y, z] in live {
            op[(z * dims[1] + y) * dims[0] + x] = 1000;
        }
        let o = crate::transfer::OpacityVolume::from_parts(
            dims,
            op,
            crate::transfer::VoxelColor::ByOpacity { semi: [1.0; 3], opaque: [1.0; 3] },
        );
        crate::accel::Coding::build(&o, crate::accel::Encoder::None, 0.015)
    }

    /// Long empty runs: sides up to the cap of 127 along x, in both directions.
    #[test]
    fn octant_codes_reach_the_cap() {
        let dims = [300, 3, 2];
        let coding = coding_of(dims, &[[0, 1, 0], [299, 1, 1], [150, 0, 0]]);
        let (bricked, bricks) = coding.bricked();
        for octant in 0..8 {
            let got = bricks.unbrick(&octant_codes(bricked, bricks, dims, octant), dims);
            assert_eq!(got, brute(&coding.linear_codes(), dims, octant), "octant {octant}");
        }
        // Cell (160, 2, 1): along −x, −y, −z the cell (150, 0, 0) that the voxel there makes live
        // is 10 ahead; along +x, +y, +z no live cell lies ahead (the cap); from cell (200, 1, 1)
        // the cell (298, 1, 1) is 98 ahead.
        let codes = bricks.unbrick(&octant_codes(bricked, bricks, dims, 0b111), dims);
        assert_eq!(codes[(dims[1] + 2) * dims[0] + 160], 10, "−x from 160 meets the cell at 150");
        let codes = bricks.unbrick(&octant_codes(bricked, bricks, dims, 0b000), dims);
        assert_eq!(codes[(dims[1] + 2) * dims[0] + 160], 127);
        assert_eq!(codes[(dims[1] + 1) * dims[0] + 200], 98);
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]

        /// A brick's corner code empties, from each of its cells, every cell the octant's rays can
        /// reach while each coordinate moves less than the code less the cell's offset from the
        /// whole brick's corner; and where every cell is empty, every brick's code is set.
        #[test]
        fn corner_codes_empty_what_their_leaps_cross(
            nx in 1usize..19, ny in 1usize..11, nz in 1usize..11, live in 0.0f64..0.06, seed in any::<u64>(), octant in 0usize..8,
        ) {
            let dims = [nx, ny, nz];
            let coding = random_coding(dims, live, seed, crate::accel::Encoder::None);
            let (bricked, bricks) = coding.bricked();
            let oct = octant_codes(bricked, bricks, dims, octant);
            let corners = corner_codes(&oct, bricks, dims, octant);
            let linear = coding.linear_codes();
            let nb = dims.map(|d| d.div_ceil(4));
            prop_assert_eq!(corners.len(), nb[0] * nb[1] * nb[2] + Bricks::PAD);
            let mut set = 0;
            for z in 0..nz { for y in 0..ny { for x in 0..nx {
                let q = [x, y, z];
                let c = corners[((z / 4) * nb[1] + y / 4) * nb[0] + x / 4];
                if c == 0 {
                    continue;
                }
                set += 1;
                prop_assert!((CORNER_LEAP_MIN..=127).contains(&c));
                // Offsets from the whole brick's corner the octant's way.
                let w: [usize; 3] = std::array::from_fn(|a| if octant >> a & 1 == 1 { 3 - q[a] % 4 } else { q[a] % 4 });
                let reach: [usize; 3] = std::array::from_fn(|a| c as usize - w[a]);
                for ez in 0..reach[2] { for ey in 0..reach[1] { for ex in 0..reach[0] {
                    let e = [ex, ey, ez];
                    let cell: [i64; 3] = std::array::from_fn(|a| if octant >> a & 1 == 1 { q[a] as i64 - e[a] as i64 } else { (q[a] + e[a]) as i64 });
                    if (0..3).all(|a| cell[a] >= 0 && (cell[a] as usize) < dims[a]) {
                        let i = (cell[2] as usize * ny + cell[1] as usize) * nx + cell[0] as usize;
                        prop_assert!(empty_at_distance(linear[i]), "cell {:?} is live, {:?} from {:?} (corner code {})", cell, e, q, c);
                    }
                }}}
            }}}
            // Where every cell is empty, every brick is set (its corner's cube reaches the cap).
            if linear.iter().all(|&c| empty_at_distance(c)) {
                prop_assert_eq!(set, nx * ny * nz);
            }
        }

        /// The sweep gives the definition's cube sides for every octant, live cells keep their
        /// codes, and every empty cell's side is at least its isotropic distance.
        #[test]
        fn octant_codes_are_the_largest_empty_cubes_ahead(
            nx in 1usize..19, ny in 1usize..9, nz in 1usize..9, live in 0.0f64..0.3, seed in any::<u64>(), octant in 0usize..8,
        ) {
            let dims = [nx, ny, nz];
            let coding = random_coding(dims, live, seed, crate::accel::Encoder::Taylor);
            let codes = coding.linear_codes();
            let (bricked, bricks) = coding.bricked();
            let got = octant_codes(bricked, bricks, dims, octant);
            prop_assert_eq!(got.len(), bricked.len());
            let got = bricks.unbrick(&got, dims);
            prop_assert_eq!(&got, &brute(&codes, dims, octant));
            for (&g, &c) in got.iter().zip(&codes) {
                if empty_at_distance(c) {
                    prop_assert!(g >= c, "side {} below the distance {}", g, c);
                }
            }
        }
    }
}
