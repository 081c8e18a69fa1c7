//! Where a frame's rays are cast: the pixels whose rays can meet the volume's box (its outline on
//! the image), and of those the ones that meet a block holding a non-empty voxel.

use glam::DVec3;
use rayon::prelude::*;

use super::{Method, Scene};
use crate::accel::blocks::Blocks;
use crate::camera::PixelRays;

/// The pixels whose rays can meet the volume's box: per image row, the columns `[x0, x1)` where
/// the convex hull of the box's projected corners lies within two pixels of the row, two pixels
/// wider on either side for rounding; every column when a corner is at or behind a perspective
/// eye. A ray outside its row's span misses the box, since every point of the box projects into
/// the corners' convex hull (for a box wholly in front of the eye).
pub(super) fn footprint(scene: &Scene, pixels: &PixelRays, width: usize, height: usize) -> Vec<[usize; 2]> {
    const MARGIN: f64 = 2.0;
    let all = vec![[0, width]; height];
    let mut points = Vec::with_capacity(8);
    for c in &scene.corners {
        match pixels.project(*c) {
            Some(p) if p[0].is_finite() && p[1].is_finite() => points.push(p),
            _ => return all,
        }
    }
    let hull = convex_hull(points);
    let clamp = |v: f64| v.clamp(0.0, width as f64) as usize;
    (0..height)
        .map(|y| {
            // The hull's extent in x over the strip of rows within the margin: at its vertices
            // inside the strip and where its edges cross the strip's two edges.
            let (lo, hi) = (y as f64 - MARGIN, y as f64 + MARGIN);
            let (mut x0, mut x1) = (f64::INFINITY, f64::NEG_INFINITY);
            let mut take = |x: f64| {
                x0 = x0.min(x);
                x1 = x1.max(x);
            };
            for (i, a) in hull.iter().enumerate() {
                if (lo..=hi).contains(&a[1]) {
                    take(a[0]);
                }
                let b = hull[(i + 1) % hull.len()];
                let (ya, yb) = (a[1].min(b[1]), a[1].max(b[1]));
                for edge in [lo, hi] {
                    if ya < edge && edge < yb {
                        take(a[0] + (b[0] - a[0]) * (edge - a[1]) / (b[1] - a[1]));
                    }
                }
            }
            if x0 > x1 { [0, 0] } else { [clamp(x0.floor() - MARGIN), clamp(x1.ceil() + MARGIN + 1.0)] }
        })
        .collect()
}

/// The convex hull of `points`, counter-clockwise (Andrew's monotone chain); a lone point or a
/// segment for degenerate input.
pub(super) fn convex_hull(mut points: Vec<[f64; 2]>) -> Vec<[f64; 2]> {
    points.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
    points.dedup();
    if points.len() < 3 {
        return points;
    }
    let cross = |o: [f64; 2], a: [f64; 2], b: [f64; 2]| (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]);
    let mut hull: Vec<[f64; 2]> = Vec::with_capacity(2 * points.len());
    for pass in [&points[..], &points.iter().rev().copied().collect::<Vec<_>>()[..]] {
        let base = hull.len();
        for &p in pass {
            while hull.len() >= base + 2 && cross(hull[hull.len() - 2], hull[hull.len() - 1], p) <= 0.0 {
                hull.pop();
            }
            hull.push(p);
        }
        hull.pop();
    }
    hull
}

/// The pixels of the footprint whose rays may meet a live block of cells ([`Blocks`]): a bit per
/// pixel, row after row. Every other ray's samples all have opacity 0, so its pixel is the
/// background, as a ray that misses the box gives it; such rays are not cast. Only where a walk by
/// the coding array is asked for (methods `old` and `new`: the reference takes every sample), and
/// only where every block it projects lies in front of the eye (`None` otherwise, as in the inner
/// view). Each block's box of sample positions, half a voxel wider for rounding, projects into the
/// convex hull of its corners' projections, which lies in the rectangle they span; a pixel of
/// margin more. When the whole volume lies beyond the near plane, a ray enters the live blocks
/// from outside them, so the blocks on their boundary suffice ([`Blocks::surface`]).
pub(super) fn occupancy(scene: &Scene, pixels: &PixelRays, width: usize, height: usize) -> Option<Occupied> {
    const PAD: f64 = 0.5;
    const MARGIN: f64 = 1.0;
    let coding =
        scene.coding.filter(|_| scene.settings.method() != Method::Reference && scene.settings.ray.occupancy)?;
    let blocks = coding.blocks();
    let dims = scene.opacity.dims();
    let (m, offset) = scene.scene_from_index;
    let outside = scene.corners.iter().all(|&c| pixels.depth(c) > pixels.near());
    let list = if outside { blocks.surface() } else { blocks.live() };
    let words = width.div_ceil(64);
    let project = pixels.box_projector(m, offset);
    // Blocks in chunks over the threads, each into a mask of its own, OR-ed together.
    let mark = |mut bits: Vec<u64>, blocks: &[[u32; 3]]| -> Option<Vec<u64>> {
        for &b in blocks {
            let (lo, hi) = Blocks::bounds(b, dims);
            let [x0, x1, y0, y1] =
                project.rect(DVec3::from(lo) - DVec3::splat(PAD), DVec3::from(hi) + DVec3::splat(PAD))?;
            // Pixels from ⌊a⌋ − MARGIN to ⌈b⌉ + MARGIN, by truncations one pixel wider (baseline
            // x86-64 has no rounding instruction: `floor` would be a call).
            let span = |a: f64, b: f64, n: usize| {
                let clamp = |v: f64| v.clamp(0.0, n as f64) as usize;
                clamp(a - MARGIN - 1.0)..clamp(b + MARGIN + 2.0)
            };
            let xs = span(x0, x1, width);
            if xs.is_empty() {
                continue;
            }
            // The words of the columns `xs`: the first and last partly, those between wholly.
            let (wa, wb) = (xs.start / 64, (xs.end - 1) / 64);
            let (low, high) = (!0u64 << (xs.start % 64), !0u64 >> (63 - (xs.end - 1) % 64));
            for y in span(y0, y1, height) {
                let row = &mut bits[y * words..][..words];
                if wa == wb {
                    row[wa] |= low & high;
                } else {
                    row[wa] |= low;
                    row[wa + 1..wb].fill(!0);
                    row[wb] |= high;
                }
            }
        }
        Some(bits)
    };
    let chunk = list.len().div_ceil(rayon::current_num_threads()).max(256);
    let bits = list.par_chunks(chunk).map(|blocks| mark(vec![0u64; words * height], blocks)).reduce(
        || Some(vec![0u64; words * height]),
        |a, b| {
            let (mut a, b) = (a?, b?);
            a.iter_mut().zip(&b).for_each(|(x, y)| *x |= y);
            Some(a)
        },
    )?;
    Some(Occupied { words, bits })
}

/// A bit per pixel ([`occupancy`]).
pub(super) struct Occupied {
    words: usize,
    bits: Vec<u64>,
}

impl Occupied {
    /// Whether pixel `(x, y)`'s ray is cast.
    #[inline]
    pub(super) fn has(&self, x: usize, y: usize) -> bool {
        self.bits[y * self.words + x / 64] >> (x % 64) & 1 != 0
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use crate::camera::{Camera, Placement, Projection};
    use crate::raycast::RenderSettings;
    use crate::shade::Material;
    use crate::transfer::OpacityVolume;

    /// Every pixel left out of the footprint has a ray that misses the volume's box, for cameras
    /// near and far, perspective and orthographic, with the box off-centre; and the footprint is
    /// tight.
    #[test]
    fn pixels_outside_the_footprint_miss_the_box() {
        let dims = [9, 6, 13];
        let o = OpacityVolume::from_parts(
            dims,
            vec![1000; 9 * 6 * 13],
            crate::transfer::VoxelColor::ByOpacity { semi: [1.0; 3], opaque: [1.0; 3] },
        );
        let v = crate::Volume::from_scalars(dims, crate::Scalars::U8(vec![0; 9 * 6 * 13])).unwrap();
        let scene = Scene::new(
            &o,
            None,
            &v.geometry(),
            &Placement::default(),
            &[],
            &Material::default(),
            RenderSettings::reference(),
        )
        .unwrap();
        let kernel = crate::raycast::Kernel::new(&scene);
        let (w, h) = (161, 127);
        let (mut culled, mut kept, mut missed_inside) = (0, 0, 0);
        for (az, el, zoom, perspective) in
            [(30.0, 20.0, 1.0, true), (200.0, -60.0, 3.0, true), (90.0, 10.0, 0.4, false), (10.0, 85.0, 2.0, false)]
        {
            let p = if perspective {
                Projection::Perspective { fov_y_deg: 40.0 }
            } else {
                Projection::Orthographic { height: 1.0 }
            };
            let mut cam = Camera::orbit(scene.center(), scene.radius(), az, el, zoom, p);
            cam.target += DVec3::new(0.3, -0.2, 0.1) * scene.radius();
            let pixels = cam.pixels(w, h);
            let spans = footprint(&scene, &pixels, w, h);
            for (y, &[x0, x1]) in spans.iter().enumerate() {
                for x in 0..w {
                    let hit = kernel.range(&pixels.ray(x, y)).is_some();
                    if (x0..x1).contains(&x) {
                        kept += 1;
                        missed_inside += !hit as usize;
                        continue;
                    }
                    culled += 1;
                    assert!(!hit, "pixel ({x}, {y}) outside its row's span {x0}..{x1} meets the box");
                }
            }
        }
        assert!(culled > 1000, "the footprint culled only {culled} pixels");
        // The spans follow the box's outline, not a rectangle around it: few rays in them miss
        // (those within the rounding margin of the outline: 6 % here, 12 % with each row's span
        // widened to the rectangle around them all).
        assert!(missed_inside * 10 < kept, "{missed_inside} of {kept} rays in the spans miss the box");
    }
}
