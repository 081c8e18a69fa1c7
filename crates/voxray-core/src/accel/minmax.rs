//! The separable min–max transform every coding pass is built from:
//! `g(v) = min_u max(‖u − v‖∞, f(u))` over all voxels `u`, for a byte field `f`.
//!
//! - With `f = 0` on a set and `INF` elsewhere, `g` is the chessboard distance to the set (the
//!   distance coding of §3.2.2 and the "distance to the nearest empty voxel" of §4.4.3). The coding
//!   computes these by [`distance_3d`], the 26-neighbour chamfer's two raster passes, which give the
//!   same distances several times faster (tested against this transform).
//! - With `f = l(u)`, the Taylor radius of each voxel, `g(v)` is the largest `r` such that every voxel
//!   within distance `r − 1` of `v` allows `r` — the flood fill of Fig. 4.25 made sound (a segment
//!   of length `r` from `v` only passes voxels whose bound allows it) and computed exactly in O(N).
//!
//! Invariant: the result is exact. It is separable because `max` distributes over the three axes:
//! `min_u max(|Δx|, |Δy|, |Δz|, f(u))` is three nested 1D transforms. Each 1D transform is O(n):
//! the minimum over the voxels on one side is its predecessor's or one more (or the voxel's own
//! value), and which of the two is decided by the latest position of each value (see
//! [`transform_line`]); the two sides' sweeps are then combined.

use rayon::prelude::*;

/// The largest value the transform works with; also "infinitely far".
pub const INF: u8 = 255;

/// `out[i] = min_j max(|i − j|, f[j])` along one line (255 at most), in two sweeps of O(1) per
/// voxel; `back` is scratch of at least `f.len()`.
pub fn transform_line(f: &[u8], out: &mut [u8], back: &mut [u8]) {
    let n = f.len();
    if n == 0 {
        return;
    }
    // A line with nothing on it stays infinitely far; a line of 0 and INF only (the first pass of a
    // distance transform) is the distance to the nearest 0, two scans.
    let (mut any, mut binary) = (false, true);
    for &v in f {
        any |= v != INF;
        binary &= v == 0 || v == INF;
    }
    if !any {
        out.fill(INF);
        return;
    }
    if binary {
        let mut d = INF;
        for (o, &v) in out.iter_mut().zip(f) {
            d = if v == 0 { 0 } else { d.saturating_add(1) };
            *o = d;
        }
        d = INF;
        for (o, &v) in out.iter_mut().zip(f).rev() {
            d = if v == 0 { 0 } else { d.saturating_add(1) };
            *o = (*o).min(d);
        }
        return;
    }
    // Two sweeps: forward F(i) = min_{j ≤ i} max(i − j, f_j), backward the same from the right, and
    // the answer is their minimum. F(i) is f_i if that is smaller, else F(i − 1) = v or v + 1: every
    // term grows by at most 1 from i − 1 to i, and the minimum stays v exactly when some j < i with
    // f_j = v lies within v of i (its term is still on its flat part) — which the latest index of
    // each value decides.
    // The two sweeps run interleaved (independent chains), the backward one into `back`.
    let back = &mut back[..n];
    let (mut ahead, mut behind) = ([i64::MIN / 2; 256], [i64::MAX / 2; 256]);
    let (mut vf, mut vb) = (f[0], f[n - 1]);
    ahead[vf as usize] = 0;
    behind[vb as usize] = (n - 1) as i64;
    out[0] = vf;
    back[n - 1] = vb;
    for i in 1..n {
        let stay = ahead[vf as usize] + vf as i64 >= i as i64;
        vf = if stay { vf } else { vf.saturating_add(1) }.min(f[i]);
        ahead[f[i] as usize] = i as i64;
        out[i] = vf;
        let r = n - 1 - i;
        let stay = behind[vb as usize] - vb as i64 <= r as i64;
        vb = if stay { vb } else { vb.saturating_add(1) }.min(f[r]);
        behind[f[r] as usize] = r as i64;
        back[r] = vb;
    }
    for (o, &b) in out.iter_mut().zip(back.iter()) {
        *o = (*o).min(b);
    }
}

/// A raw pointer that may be shared between threads writing disjoint elements.
#[derive(Clone, Copy)]
struct Disjoint(*mut u8);
// SAFETY: only used by `transform_3d`, whose parallel tasks write disjoint index sets.
unsafe impl Send for Disjoint {}
unsafe impl Sync for Disjoint {}

/// Transforms every column of a row-major `block` of rows `width` long, in place; `f`, `g` and
/// `back` are scratch of at least the column height.
fn transform_columns(block: &mut [u8], width: usize, f: &mut [u8], g: &mut [u8], back: &mut [u8]) {
    let height = block.len() / width;
    for x in 0..width {
        for r in 0..height {
            f[r] = block[x + r * width];
        }
        transform_line(&f[..height], &mut g[..height], back);
        for r in 0..height {
            block[x + r * width] = g[r];
        }
    }
}

/// The chessboard distance of every voxel to the nearest voxel where `field` is 0, in place, for a
/// `field` of 0 and [`INF`] only (a distance transform's input): what [`transform_3d`] gives on such
/// a field (distances saturate at [`INF`]), by the 26-neighbour chamfer's two raster passes, which
/// are exact for the chessboard distance (a shortest 26-connected path can take all its steps that
/// go forward in raster order first, then all that go back). The pass back is the pass forward over
/// the reversed array. Each pass is sequential over the volume, but its work per voxel is a few
/// byte minima across a row (vectorised) and one scan along it, several times less than the
/// general transform's table-driven sweeps; run two of them side by side for both cores.
pub fn distance_3d(field: &mut [u8], dims: [usize; 3]) {
    let [nx, ny, nz] = dims;
    assert_eq!(field.len(), nx * ny * nz, "field length must match dims");
    debug_assert!(field.iter().all(|&v| v == 0 || v == INF), "a distance transform's input is 0 and INF only");
    if field.is_empty() {
        return;
    }
    chamfer_forward(field, dims);
    field.reverse();
    chamfer_forward(field, dims);
    field.reverse();
}

/// `out[i] = min(a[i], b[i], c[i])` (vectorised).
pub(crate) fn min3(out: &mut [u8], a: &[u8], b: &[u8], c: &[u8]) {
    for (((o, &a), &b), &c) in out.iter_mut().zip(a).zip(b).zip(c) {
        *o = a.min(b).min(c);
    }
}

/// `out[x] = min(row[x − 1], row[x], row[x + 1])`, the neighbours that exist.
fn min3_x(row: &[u8], out: &mut [u8]) {
    let n = row.len();
    if n == 1 {
        out[0] = row[0];
        return;
    }
    out[0] = row[0].min(row[1]);
    out[n - 1] = row[n - 2].min(row[n - 1]);
    min3(&mut out[1..n - 1], &row[..n - 2], &row[1..n - 1], &row[2..]);
}

/// One raster pass of the chamfer (z, then y, then x rising): each voxel becomes at most one more
/// than its 13 neighbours before it in that order — the 9 of the slab below, the 3 of the row
/// before, and the voxel before in its row (a scan).
fn chamfer_forward(field: &mut [u8], [nx, ny, nz]: [usize; 3]) {
    let plane = nx * ny;
    // The previous slab's rows with their x-neighbours, then with their y-neighbours too (INF
    // under the first slab); the row before with its x-neighbours (INF before the first row).
    let (mut rows, mut below) = (vec![INF; plane], vec![INF; plane]);
    let mut before = vec![INF; nx];
    for z in 0..nz {
        let (done, rest) = field.split_at_mut(z * plane);
        let slab = &mut rest[..plane];
        if z > 0 {
            let prev = &done[(z - 1) * plane..];
            for (r, o) in prev.chunks(nx).zip(rows.chunks_mut(nx)) {
                min3_x(r, o);
            }
            for y in 0..ny {
                let (lo, hi) = (y.saturating_sub(1), (y + 1).min(ny - 1));
                min3(&mut below[y * nx..][..nx], &rows[lo * nx..][..nx], &rows[y * nx..][..nx], &rows[hi * nx..][..nx]);
            }
        }
        for y in 0..ny {
            let (prev_rows, cur) = slab.split_at_mut(y * nx);
            let row = &mut cur[..nx];
            if y > 0 {
                min3_x(&prev_rows[(y - 1) * nx..], &mut before);
            } else {
                before.fill(INF);
            }
            // The neighbours in earlier rows: the row before and the slab below.
            for ((v, &a), &b) in row.iter_mut().zip(&before).zip(&below[y * nx..][..nx]) {
                *v = (*v).min(a.min(b).saturating_add(1));
            }
            // The voxel before in the row, in order (a chain along the row); in `u32` so that the
            // chain has no saturation test (a value is at most INF, so the minimum is too).
            let mut d = INF as u32;
            for v in row.iter_mut() {
                d = (*v as u32).min(d + 1);
                *v = d as u8;
            }
        }
    }
}

/// The minimum of `field` over each voxel's neighbourhood, clamped at the border, in place: `{0, 1}³`
/// (the corners of the cell at the voxel) or, with `back`, `{−1, 0, 1}³`. Separable: along x within
/// rows and along y within slabs (a slab per task), then along z across slabs; each pass keeps a
/// copy of the lines it has overwritten but still reads.
pub fn neighbour_min(field: &mut [u8], dims: [usize; 3], back: bool) {
    let [nx, ny, nz] = dims;
    assert_eq!(field.len(), nx * ny * nz, "field length must match dims");
    let plane = nx * ny;
    if plane == 0 || nz == 0 {
        return;
    }
    // `out[i] = min(here[i], ahead[i], behind[i] if back)`, where `ahead` and `behind` are the
    // neighbouring lines (or `here` itself at the border).
    let combine = |out: &mut [u8], here: &[u8], ahead: &[u8], behind: &[u8]| {
        if back {
            min3(out, here, ahead, behind);
        } else {
            for ((o, &h), &a) in out.iter_mut().zip(here).zip(ahead) {
                *o = h.min(a);
            }
        }
    };
    field.par_chunks_mut(plane).for_each_init(
        || (vec![0u8; nx], vec![0u8; nx], vec![0u8; nx]),
        |(copy, prev, cur), slab| {
            // Along x: each row from a copy of itself, shifted by one either way.
            for row in slab.chunks_mut(nx) {
                if nx == 1 {
                    continue;
                }
                copy.copy_from_slice(row);
                if back {
                    min3_x(copy, row);
                } else {
                    let n = nx - 1;
                    combine(&mut row[..n], &copy[..n], &copy[1..], &[]);
                }
            }
            // Along y: row y from the original rows y − 1 (kept), y and y + 1 (not yet overwritten).
            prev.copy_from_slice(&slab[..nx]);
            for y in 0..ny {
                cur.copy_from_slice(&slab[y * nx..][..nx]);
                let (head, tail) = slab.split_at_mut((y + 1) * nx);
                let ahead: &[u8] = if y + 1 < ny { &tail[..nx] } else { cur };
                combine(&mut head[y * nx..], cur, ahead, prev);
                std::mem::swap(prev, cur);
            }
        },
    );
    // Along z, slab after slab, likewise.
    let (mut prev, mut cur) = (field[..plane].to_vec(), vec![0u8; plane]);
    for z in 0..nz {
        cur.copy_from_slice(&field[z * plane..][..plane]);
        let (head, tail) = field.split_at_mut((z + 1) * plane);
        let ahead: &[u8] = if z + 1 < nz { &tail[..plane] } else { &cur };
        combine(&mut head[z * plane..], &cur, ahead, &prev);
        std::mem::swap(&mut prev, &mut cur);
    }
}

/// The 3D min–max transform of `field` (x fastest, `dims`), in place, in parallel.
pub fn transform_3d(field: &mut [u8], dims: [usize; 3]) {
    let [nx, ny, nz] = dims;
    assert_eq!(field.len(), nx * ny * nz, "field length must match dims");
    let longest = nx.max(ny).max(nz);
    let scratch = || (vec![0u8; longest], vec![0u8; longest], vec![0u8; longest]);
    // Pass x: contiguous rows, a z-slab per task.
    field.par_chunks_mut(nx * ny).for_each_init(scratch, |(f, back, _), slab| {
        for row in slab.chunks_mut(nx) {
            f[..nx].copy_from_slice(row);
            transform_line(&f[..nx], row, back);
        }
    });
    // Pass y: within each z-slab, columns of stride nx.
    field.par_chunks_mut(nx * ny).for_each_init(scratch, |(f, g, back), slab| transform_columns(slab, nx, f, g, back));
    // Pass z: one task per y, gathering the (x, z) plane into a block so the columns are local.
    let ptr = Disjoint(field.as_mut_ptr());
    let plane = nx * ny;
    let block = || (vec![0u8; nx * nz], vec![0u8; nz], vec![0u8; nz], vec![0u8; nz]);
    (0..ny).into_par_iter().for_each_init(block, |(b, f, g, back), y| {
        let p = ptr;
        for z in 0..nz {
            // SAFETY: the row y of slab z lies inside the field (length asserted above); task y is
            // the only one touching indices with this y, so no two tasks share an element.
            let row = unsafe { std::slice::from_raw_parts(p.0.add(y * nx + z * plane), nx) };
            b[z * nx..(z + 1) * nx].copy_from_slice(row);
        }
        transform_columns(b, nx, f, g, back);
        for z in 0..nz {
            // SAFETY: as above.
            let row = unsafe { std::slice::from_raw_parts_mut(p.0.add(y * nx + z * plane), nx) };
            row.copy_from_slice(&b[z * nx..(z + 1) * nx]);
        }
    });
}

#[cfg(test)]
#[allow(clippy::needless_range_loop)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn brute_3d(f: &[u8], dims: [usize; 3]) -> Vec<u8> {
        let [nx, ny, _] = dims;
        let mut out = vec![0u8; f.len()];
        for v in 0..f.len() {
            let (vx, vy, vz) = ((v % nx) as i64, ((v / nx) % ny) as i64, (v / (nx * ny)) as i64);
            let mut best = INF as i64;
            for u in 0..f.len() {
                let (ux, uy, uz) = ((u % nx) as i64, ((u / nx) % ny) as i64, (u / (nx * ny)) as i64);
                let d = (ux - vx).abs().max((uy - vy).abs()).max((uz - vz).abs());
                best = best.min(d.max(f[u] as i64));
            }
            out[v] = best.min(INF as i64) as u8;
        }
        out
    }

    proptest! {
        #[test]
        fn matches_the_definition(
            dims in (1usize..7, 1usize..7, 1usize..7),
            seed in proptest::collection::vec(0u8..=255, 343),
            sparse in any::<bool>(),
        ) {
            let dims = [dims.0, dims.1, dims.2];
            let n = dims[0] * dims[1] * dims[2];
            // Either a binary field (a distance transform) or arbitrary radii.
            let f: Vec<u8> = seed[..n].iter().map(|&s| if sparse { if s < 20 { 0 } else { INF } } else { s % 12 }).collect();
            let mut g = f.clone();
            transform_3d(&mut g, dims);
            prop_assert_eq!(g, brute_3d(&f, dims));
        }
    }

    proptest! {
        #[test]
        fn long_lines_match_the_definition(f in proptest::collection::vec(0u8..=255, 1..200), small in any::<bool>()) {
            let f: Vec<u8> = f.iter().map(|&v| if small { v % 40 } else { v }).collect();
            let mut g = vec![0; f.len()];
            transform_line(&f, &mut g, &mut vec![0; f.len()]);
            for i in 0..f.len() {
                let want = (0..f.len()).map(|j| (i.abs_diff(j)).max(f[j] as usize)).min().unwrap().min(255);
                prop_assert_eq!(g[i] as usize, want, "at {}", i);
            }
        }
    }

    proptest! {
        /// The chamfer's two passes give the min–max transform's distances on every distance
        /// transform's input, thin volumes and empty ones included.
        #[test]
        fn chamfer_distances_are_the_transforms(
            dims in (1usize..12, 1usize..12, 1usize..12),
            seed in proptest::collection::vec(any::<u8>(), 1331),
            density in 0u8..40,
        ) {
            let dims = [dims.0, dims.1, dims.2];
            let n = dims[0] * dims[1] * dims[2];
            let f: Vec<u8> = seed[..n].iter().map(|&s| if s < density { 0 } else { INF }).collect();
            let (mut a, mut b) = (f.clone(), f.clone());
            transform_3d(&mut a, dims);
            distance_3d(&mut b, dims);
            prop_assert_eq!(b, a);
        }
    }

    /// Past the saturation: 300 voxels along one axis with one feature at either end (each pass
    /// carries the distances one way), and a volume without any.
    #[test]
    fn chamfer_distances_saturate() {
        for (dims, at) in
            [([300, 2, 3], 0), ([3, 300, 2], 1799), ([2, 3, 300], 0), ([300, 2, 3], 1799), ([5, 4, 3], 60)]
        {
            let n: usize = dims.iter().product();
            let mut f = vec![INF; n];
            if at < n {
                f[at] = 0;
            }
            let (mut a, mut b) = (f.clone(), f.clone());
            transform_3d(&mut a, dims);
            distance_3d(&mut b, dims);
            assert_eq!(b, a, "{dims:?}");
        }
    }

    proptest! {
        /// The neighbourhood minimum, in place, is the minimum over the clamped neighbourhood's
        /// voxels, both neighbourhoods, thin volumes included.
        #[test]
        fn neighbour_min_matches_the_definition(
            dims in (1usize..9, 1usize..9, 1usize..9),
            seed in proptest::collection::vec(any::<u8>(), 512),
            back in any::<bool>(),
        ) {
            let [nx, ny, nz] = [dims.0, dims.1, dims.2];
            let f = &seed[..nx * ny * nz];
            let mut g = f.to_vec();
            neighbour_min(&mut g, [nx, ny, nz], back);
            let lo = if back { -1 } else { 0 };
            for z in 0..nz {
                for y in 0..ny {
                    for x in 0..nx {
                        let mut want = u8::MAX;
                        for dz in lo..=1i64 {
                            for dy in lo..=1i64 {
                                for dx in lo..=1i64 {
                                    let c = |v: usize, d: i64, n: usize| (v as i64 + d).clamp(0, n as i64 - 1) as usize;
                                    want = want.min(f[c(x, dx, nx) + nx * (c(y, dy, ny) + ny * c(z, dz, nz))]);
                                }
                            }
                        }
                        prop_assert_eq!(g[x + nx * (y + ny * z)], want, "at {:?}", (x, y, z));
                    }
                }
            }
        }
    }

    /// Lines longer than the largest value (255): distances saturate there.
    #[test]
    fn lines_longer_than_the_value_range() {
        for (n, at) in [(700usize, 3usize), (700, 650), (300, 150)] {
            let mut f = vec![INF; n];
            f[at] = 0;
            f[n / 2] = f[n / 2].min(40);
            let mut g = vec![0; n];
            transform_line(&f, &mut g, &mut vec![0; f.len()]);
            for i in 0..n {
                let want = (0..n).map(|j| i.abs_diff(j).max(f[j] as usize)).min().unwrap().min(255);
                assert_eq!(g[i] as usize, want, "n {n}, at {i}");
            }
        }
    }

    #[test]
    fn longer_lines_in_every_pass() {
        let dims = [17, 11, 9];
        let n = dims.iter().product::<usize>();
        let f: Vec<u8> = (0..n).map(|i| if (i * 2654435761) % 97 < 7 { (i % 5) as u8 } else { INF }).collect();
        let mut g = f.clone();
        transform_3d(&mut g, dims);
        assert_eq!(g, brute_3d(&f, dims));
    }

    #[test]
    fn line_distance_to_a_point() {
        let mut f = vec![INF; 9];
        f[3] = 0;
        let mut g = vec![0; 9];
        transform_line(&f, &mut g, &mut vec![0; f.len()]);
        assert_eq!(g, vec![3, 2, 1, 0, 1, 2, 3, 4, 5]);
    }
}
