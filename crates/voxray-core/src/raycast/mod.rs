//! The ray caster (SPEC §1, §3): a prepared [`Scene`] and a [`Camera`] give a [`Frame`].
//!
//! Rays are cast per pixel, grouped in square tiles that `rayon` spreads over threads. Each pixel is
//! computed alone from immutable inputs, so the image is bit-identical for any thread count; the
//! statistics are integer sums and equally deterministic.

mod lanes;
mod march;
pub mod sample;

pub use march::Kernel;

use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use glam::{DMat3, DVec3, Mat3};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::accel::Coding;
pub use crate::accel::intervals::Method;
use crate::camera::{Camera, PixelRays, Placement};
use crate::image::{Image, luminance};
use crate::shade::{Light, Material, Shader};
use crate::transfer::OpacityVolume;
use crate::volume::Geometry;
pub use lanes::Simd;
pub use sample::Interpolation;

/// Settings of one render (SPEC §1).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct RenderSettings {
    /// Sample distance Δs in voxels (default 0.5, the seed's `subSampleNums = 2`).
    pub step: f64,
    /// Reference distance Δs₀ in voxels for which the transfer function's opacity is given (1).
    pub reference_step: f64,
    /// Early ray termination at this accumulated opacity; 1.0 or more disables it (default 0.95).
    pub early_termination: f64,
    /// Background colour, composited behind.
    pub background: [f64; 3],
    /// Gray-scale output (Rec. 709 luminance) instead of RGB.
    pub gray: bool,
    /// Reconstruction filter.
    pub interpolation: Interpolation,
    /// Which samples are taken (SPEC §6).
    pub method: Method,
    /// How coherent segments are composited (method `new`).
    pub segments: SegmentMode,
    /// Which SIMD lanes sample (every path gives the same image bytes).
    #[serde(default)]
    pub simd: Simd,
    /// Ordinary samples the accelerated walk takes, at least, where a code gives an ordinary step
    /// (default 8; 1 is the dissertation's walk, a code read per ordinary sample). Exact samples,
    /// so `old` stays bit-identical to `reference` for any value; `new` takes fewer segments.
    #[serde(default = "default_dense_run")]
    pub dense_run: u32,
}

/// [`RenderSettings::dense_run`]'s default: half a batch of lanes, measured best on the BENCH.md
/// scenes (bench/README.md).
pub const DEFAULT_DENSE_RUN: u32 = 8;

fn default_dense_run() -> u32 {
    DEFAULT_DENSE_RUN
}

/// How a coherent segment is composited (SPEC §6, future direction 1).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SegmentMode {
    /// Loop over the segment's sub-samples with interpolated opacity (Fig. 4.27).
    #[default]
    Loop,
    /// Closed-form transparency and Simpson emission: constant time per segment (eqs. 4.19–4.22).
    Integrate,
}

impl SegmentMode {
    /// Name as the command line spells it.
    pub fn name(self) -> &'static str {
        match self {
            SegmentMode::Loop => "loop",
            SegmentMode::Integrate => "integrate",
        }
    }
}

impl Default for RenderSettings {
    fn default() -> Self {
        RenderSettings {
            step: 0.5,
            reference_step: 1.0,
            early_termination: 0.95,
            background: [0.0; 3],
            gray: false,
            interpolation: Interpolation::Trilinear,
            method: Method::Reference,
            segments: SegmentMode::Loop,
            simd: Simd::Auto,
            dense_run: DEFAULT_DENSE_RUN,
        }
    }
}

/// What a render did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Stats {
    /// Rays cast (one per pixel).
    pub rays: u64,
    /// Rays that met the volume's box.
    pub rays_hit: u64,
    /// Opacity resamplings (SPEC: one trilinear interpolation, with or without a gradient).
    pub samples: u64,
    /// Samples of non-zero opacity, which were shaded.
    pub shaded: u64,
    /// Rays stopped by early termination.
    pub terminated: u64,
    /// Coding-array reads (distance fetches). The SIMD paths walk a batch ahead of compositing, so
    /// after an early termination they count reads the scalar path never makes.
    pub fetches: u64,
    /// Coherent segments composited.
    pub segments: u64,
    /// Samples evaluated, counting those the walk took ahead of an early termination and that were
    /// never composited.
    #[serde(default)]
    pub evaluated: u64,
    /// Points composited: ordinary samples and the sub-samples of coherent segments.
    #[serde(default)]
    pub composited: u64,
    /// Wall-clock time of the render, milliseconds.
    pub time_ms: f64,
}

impl Stats {
    /// Distance fetches per ray that met the volume.
    pub fn fetches_per_ray(&self) -> f64 {
        self.fetches as f64 / self.rays_hit.max(1) as f64
    }
    /// Samples per ray that met the volume.
    pub fn samples_per_ray(&self) -> f64 {
        self.samples as f64 / self.rays_hit.max(1) as f64
    }
    fn add(&mut self, o: &Stats) {
        self.rays += o.rays;
        self.rays_hit += o.rays_hit;
        self.samples += o.samples;
        self.shaded += o.shaded;
        self.terminated += o.terminated;
        self.fetches += o.fetches;
        self.segments += o.segments;
        self.evaluated += o.evaluated;
        self.composited += o.composited;
    }
}

/// A rendered image and its statistics.
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    /// The image.
    pub image: Image,
    /// The statistics.
    pub stats: Stats,
}

/// Everything a render needs besides the camera, prepared once: the classified volume, where it sits
/// in the scene, lights, material and settings. Immutable and shared by all threads.
pub struct Scene<'a> {
    opacity: &'a OpacityVolume,
    coding: Option<&'a Coding>,
    /// Linear part and offset of `index_from_scene`.
    index_from_scene: (DMat3, DVec3),
    /// Transposed linear part: turns an index-space gradient into a scene-space one.
    gradient_to_scene: Mat3,
    /// Scene length of one voxel (the shortest voxel edge, scaled by the placement).
    voxel_length: f64,
    center_in_scene: DVec3,
    radius_in_scene: f64,
    /// The corners of the volume's box in the scene.
    corners: [DVec3; 8],
    shader: Shader,
    settings: RenderSettings,
}

impl<'a> Scene<'a> {
    /// Prepares a scene. `geometry` places `opacity`'s voxels in the world; `placement` places the
    /// world in the scene.
    pub fn new(
        opacity: &'a OpacityVolume,
        geometry: &Geometry,
        placement: &Placement,
        lights: &[Light],
        material: &Material,
        settings: RenderSettings,
    ) -> Scene<'a> {
        assert_eq!(opacity.dims(), geometry.dims, "opacity volume and geometry disagree on dims");
        let world_from_index = geometry.world_from_index;
        let extent =
            DVec3::new((geometry.dims[0] - 1) as f64, (geometry.dims[1] - 1) as f64, (geometry.dims[2] - 1) as f64);
        let center_in_world = geometry.origin + world_from_index * (extent * 0.5);
        let (scene_from_world, scene_offset) = placement.scene_from_world(center_in_world);
        // scene = S·(origin + W·index) + s  ⇒  index = (S·W)⁻¹ · (scene − S·origin − s)
        let scene_from_index: DMat3 = scene_from_world * world_from_index;
        let index_from_scene = scene_from_index.inverse();
        let offset = -(index_from_scene * (scene_from_world * geometry.origin + scene_offset));
        let center_in_scene = scene_from_world * center_in_world + scene_offset;
        let corners: [DVec3; 8] = std::array::from_fn(|k| {
            let c = DVec3::new(
                if k & 1 != 0 { extent.x } else { 0.0 },
                if k & 2 != 0 { extent.y } else { 0.0 },
                if k & 4 != 0 { extent.z } else { 0.0 },
            );
            scene_from_index * c + (scene_from_world * geometry.origin + scene_offset)
        });
        let radius_in_scene = corners.iter().map(|c| c.distance(center_in_scene)).fold(0.0, f64::max);
        let m = index_from_scene.as_mat3();
        Scene {
            opacity,
            coding: None,
            index_from_scene: (index_from_scene, offset),
            gradient_to_scene: m.transpose(),
            voxel_length: geometry.voxel_length() * placement.scale.abs(),
            center_in_scene,
            radius_in_scene,
            corners,
            shader: Shader::new(lights, material, center_in_scene),
            settings,
        }
    }

    /// Attaches the coding array that methods `old` and `new` walk. Panics if its dims differ.
    pub fn with_coding(mut self, coding: &'a Coding) -> Scene<'a> {
        assert_eq!(coding.dims(), self.opacity.dims(), "coding array and opacity volume disagree on dims");
        self.coding = Some(coding);
        self
    }

    /// Centre of the volume's box in the scene.
    pub fn center(&self) -> DVec3 {
        self.center_in_scene
    }
    /// Radius of the sphere around [`Scene::center`] that holds the volume's box.
    pub fn radius(&self) -> f64 {
        self.radius_in_scene
    }
    /// The settings.
    pub fn settings(&self) -> &RenderSettings {
        &self.settings
    }
    /// Scene distance between samples.
    pub fn step_length(&self) -> f64 {
        self.settings.step * self.voxel_length
    }
}

/// Edge of the square pixel tiles handed to threads.
const TILE: usize = 16;
/// Tile rows cast together as one group of rays.
const GROUP_ROWS: usize = march::GROUP / TILE;
const _: () = assert!(GROUP_ROWS * TILE == march::GROUP);

/// The pixels whose rays can meet the volume's box: the rectangle around its projected corners,
/// two pixels wider on every side for rounding, as `[x0, y0, x1, y1)`; the whole image when a
/// corner is at or behind a perspective eye. A ray outside it misses the box, since every point
/// of the box projects into the corners' convex hull.
fn footprint(scene: &Scene, pixels: &PixelRays, width: usize, height: usize) -> [usize; 4] {
    let all = [0, 0, width, height];
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for c in &scene.corners {
        let Some(p) = pixels.project(*c) else { return all };
        for a in 0..2 {
            lo[a] = lo[a].min(p[a]);
            hi[a] = hi[a].max(p[a]);
        }
    }
    if !(lo[0].is_finite() && lo[1].is_finite() && hi[0].is_finite() && hi[1].is_finite()) {
        return all;
    }
    let clamp = |v: f64, n: usize| v.clamp(0.0, n as f64) as usize;
    [
        clamp(lo[0].floor() - 2.0, width),
        clamp(lo[1].floor() - 2.0, height),
        clamp(hi[0].ceil() + 3.0, width),
        clamp(hi[1].ceil() + 3.0, height),
    ]
}

/// Renders `scene` seen by `camera` into a `width × height` image.
pub fn render(scene: &Scene, camera: &Camera, width: usize, height: usize) -> Frame {
    render_with_progress(scene, camera, width, height, &|_, _| {})
}

/// The bound a render cannot beat: the same rays and sample positions as the reference method,
/// doing only the voxel reads and interpolation a sample needs (the 8-voxel trilinear gather and,
/// where opacity is non-zero, the gradient taps), in the same tiles and threads, and in the SIMD
/// lanes the scene's settings choose (16 consecutive samples of a ray at a time). Returns
/// (samples, milliseconds).
pub fn resample_bound(scene: &Scene, camera: &Camera, width: usize, height: usize) -> (u64, f64) {
    let start = Instant::now();
    let kernel = march::Kernel::new(scene);
    let pixels = camera.pixels(width, height);
    let tiles_x = width.div_ceil(TILE);
    let total = tiles_x * height.div_ceil(TILE);
    let (samples, sum) = (0..total)
        .into_par_iter()
        .map_init(march::Scratch::default, |scratch, t| {
            let (x0, y0) = ((t % tiles_x) * TILE, (t / tiles_x) * TILE);
            let (mut n, mut sum) = (0u64, 0.0f32);
            for y in y0..(y0 + TILE).min(height) {
                for x in x0..(x0 + TILE).min(width) {
                    let (k, s) = kernel.resample_ray(&pixels.ray(x, y), scratch);
                    n += k;
                    sum += s;
                }
            }
            (n, sum)
        })
        .reduce(|| (0, 0.0), |a, b| (a.0 + b.0, a.1 + b.1));
    std::hint::black_box(sum);
    (samples, start.elapsed().as_secs_f64() * 1e3)
}

/// [`render`], calling `progress(tiles_done, tiles_total)` as tiles finish (from any thread).
pub fn render_with_progress(
    scene: &Scene,
    camera: &Camera,
    width: usize,
    height: usize,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Frame {
    let start = Instant::now();
    let tiles_x = width.div_ceil(TILE);
    let tiles_y = height.div_ceil(TILE);
    let total = tiles_x * tiles_y;
    let done = AtomicUsize::new(0);
    let kernel = march::Kernel::new(scene);
    let pixels = camera.pixels(width, height);
    let [fx0, fy0, fx1, fy1] = footprint(scene, &pixels, width, height);
    let tiles: Vec<(Vec<[f32; 4]>, Stats)> = (0..total)
        .into_par_iter()
        .map_init(Box::<march::GroupScratch>::default, |scratch, t| {
            let (x0, y0) = ((t % tiles_x) * TILE, (t / tiles_x) * TILE);
            let (x1, y1) = ((x0 + TILE).min(width), (y0 + TILE).min(height));
            let mut stats = Stats::default();
            // Pixels outside the footprint miss the volume: background, without a ray.
            let mut px = vec![kernel.miss(); (x1 - x0) * (y1 - y0)];
            let (cx0, cx1) = (x0.max(fx0), x1.min(fx1));
            let mut rays = Vec::with_capacity(march::GROUP);
            let rows = if cx0 < cx1 { y0.max(fy0)..y1.min(fy1) } else { 0..0 };
            let (stride, span) = (x1 - x0, cx1.saturating_sub(cx0));
            if kernel.simd() == Simd::Scalar {
                for y in rows {
                    for x in cx0..cx1 {
                        px[(y - y0) * stride + x - x0] = kernel.cast_one(&pixels.ray(x, y), &mut stats);
                    }
                }
            } else {
                // A group: `GROUP_ROWS` rows of the tile's pixels inside the footprint.
                let mut out = [[0.0f32; 4]; march::GROUP];
                scratch.start_tile();
                for y in rows.clone().step_by(GROUP_ROWS) {
                    let ys = y..(y + GROUP_ROWS).min(rows.end);
                    rays.clear();
                    rays.extend(
                        ys.clone().flat_map(|y| (cx0..cx1).map(move |x| (x, y))).map(|(x, y)| pixels.ray(x, y)),
                    );
                    kernel.cast_group(&rays, &mut stats, scratch, &mut out[..rays.len()]);
                    for (r, y) in ys.enumerate() {
                        px[(y - y0) * stride + cx0 - x0..][..span].copy_from_slice(&out[r * span..][..span]);
                    }
                }
            }
            // Every pixel is a ray cast (`begin` counted those inside again).
            stats.rays = px.len() as u64;
            progress(done.fetch_add(1, Ordering::Relaxed) + 1, total);
            (px, stats)
        })
        .collect();

    // Assemble tiles in order.
    let mut image = Image::new(width, height);
    let mut stats = Stats::default();
    for (t, (px, s)) in tiles.iter().enumerate() {
        let (x0, y0) = ((t % tiles_x) * TILE, (t / tiles_x) * TILE);
        let w = (x0 + TILE).min(width) - x0;
        for (r, row) in px.chunks(w).enumerate() {
            let off = (y0 + r) * width + x0;
            image.pixels_mut()[off..off + w].copy_from_slice(row);
        }
        stats.add(s);
    }
    if scene.settings.gray {
        for p in image.pixels_mut() {
            let l = luminance(p);
            *p = [l, l, l, p[3]];
        }
    }
    stats.time_ms = start.elapsed().as_secs_f64() * 1e3;
    Frame { image, stats }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use crate::camera::Projection;

    /// Every pixel left out of the footprint has a ray that misses the volume's box, for cameras
    /// near and far, perspective and orthographic, with the box off-centre.
    #[test]
    fn pixels_outside_the_footprint_miss_the_box() {
        let dims = [9, 6, 13];
        let o = OpacityVolume::from_parts(
            dims,
            vec![1000; 9 * 6 * 13],
            crate::transfer::VoxelColor::ByOpacity { semi: [1.0; 3], opaque: [1.0; 3] },
        );
        let v = crate::Volume::from_scalars(dims, crate::Scalars::U8(vec![0; 9 * 6 * 13])).unwrap();
        let scene =
            Scene::new(&o, &v.geometry(), &Placement::default(), &[], &Material::default(), RenderSettings::default());
        let kernel = march::Kernel::new(&scene);
        let (w, h) = (61, 47);
        let mut culled = 0;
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
            let [x0, y0, x1, y1] = footprint(&scene, &pixels, w, h);
            for y in 0..h {
                for x in 0..w {
                    if (x0..x1).contains(&x) && (y0..y1).contains(&y) {
                        continue;
                    }
                    culled += 1;
                    assert!(
                        kernel.range(&pixels.ray(x, y)).is_none(),
                        "pixel ({x}, {y}) outside {x0}..{x1} × {y0}..{y1} meets the box"
                    );
                }
            }
        }
        assert!(culled > 1000, "the footprint culled only {culled} pixels");
    }
}
