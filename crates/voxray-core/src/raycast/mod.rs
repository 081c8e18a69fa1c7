//! The ray caster (SPEC §1, §3): a prepared [`Scene`] and a [`Camera`] give a [`Frame`].
//!
//! Rays are cast per pixel, in bands of rows that `rayon` spreads over threads and that are written
//! into the image in place; a band's rays are cast in groups of one tile's columns, and only where
//! they can meet the volume's box (its outline on the image). Each pixel is computed alone from
//! immutable inputs, so the image is bit-identical for any thread count; the
//! statistics are integer sums and equally deterministic.

mod footprint;
mod lanes;
mod march;
mod path;
pub mod sample;
mod settings;

pub use march::{Kernel, MarchScratch, OpacityCorrection};
pub use path::{Accumulator, OPAQUE_BELOW, Piece};
pub use settings::{
    BATCH_DENSE_RUN, DEFAULT_SHORTEST_SEGMENT, FOV_RANGE, MAX_SAMPLES_PER_FRAME, MAX_SAMPLES_PER_RAY, PACKET_DENSE_RUN,
    RayCasting, RenderError, RenderSettings, Renderer, SCALE_RANGE, STEP_RANGE, SegmentMode, validate_camera,
    validate_placement,
};

use footprint::{Occupied, footprint, occupancy};

use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::Instant;

use glam::{DMat3, DVec3, Mat3};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::accel::Coding;
pub use crate::accel::intervals::Method;
use crate::camera::{Camera, PixelRays, Placement, Ray};
use crate::image::{Image, luminance};
use crate::shade::{Light, Material, Shader};
use crate::transfer::OpacityVolume;
use crate::volume::Geometry;
pub use lanes::Simd;
pub use sample::Interpolation;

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
    /// Straight pieces of the rays' paths marched ([`render_paths`]; a straight ray through the
    /// box is one, and [`render`] does not count them).
    #[serde(default)]
    pub pieces: u64,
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
        self.pieces += o.pieces;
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

/// Where a volume's box lies in the scene.
struct BoxInScene {
    /// Linear part and offset of the scene position of an index-space point.
    scene_from_index: DMat3,
    scene_offset_of_index: DVec3,
    center_in_scene: DVec3,
    /// The corners of the box `[0, dims − 1]`.
    corners: [DVec3; 8],
}

impl BoxInScene {
    fn new(geometry: &Geometry, placement: &Placement) -> BoxInScene {
        let world_from_index = geometry.world_from_index;
        let extent =
            DVec3::new((geometry.dims[0] - 1) as f64, (geometry.dims[1] - 1) as f64, (geometry.dims[2] - 1) as f64);
        let center_in_world = geometry.origin + world_from_index * (extent * 0.5);
        let (scene_from_world, scene_offset) = placement.scene_from_world(center_in_world);
        let scene_from_index: DMat3 = scene_from_world * world_from_index;
        let scene_offset_of_index = scene_from_world * geometry.origin + scene_offset;
        let center_in_scene = scene_from_world * center_in_world + scene_offset;
        let corners: [DVec3; 8] = std::array::from_fn(|k| {
            let c = DVec3::new(
                if k & 1 != 0 { extent.x } else { 0.0 },
                if k & 2 != 0 { extent.y } else { 0.0 },
                if k & 4 != 0 { extent.z } else { 0.0 },
            );
            scene_from_index * c + scene_offset_of_index
        });
        BoxInScene { scene_from_index, scene_offset_of_index, center_in_scene, corners }
    }

    fn radius(&self) -> f64 {
        self.corners.iter().map(|c| c.distance(self.center_in_scene)).fold(0.0, f64::max)
    }
}

/// The centre of a volume's box placed in the scene, and the radius of the sphere about it that
/// holds the box: what [`Scene::center`] and [`Scene::radius`] give, without classifying.
pub fn bounds_in_scene(geometry: &Geometry, placement: &Placement) -> (DVec3, f64) {
    let b = BoxInScene::new(geometry, placement);
    (b.center_in_scene, b.radius())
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
    /// Linear part and offset of the scene position of an index-space point.
    scene_from_index: (DMat3, DVec3),
    shader: Shader,
    settings: RenderSettings,
}

impl<'a> Scene<'a> {
    /// Prepares a scene. `geometry` places `opacity`'s voxels in the world; `placement` places the
    /// world in the scene; `coding` is the coding array methods `old` and `new` walk (the
    /// reference takes none).
    ///
    /// Fails where the parts do not fit together — the geometry, the opacity volume and the
    /// coding of different dims, method `old` or `new` without a coding — or the settings are out
    /// of range ([`RenderSettings::validate`]).
    pub fn new(
        opacity: &'a OpacityVolume,
        coding: Option<&'a Coding>,
        geometry: &Geometry,
        placement: &Placement,
        lights: &[Light],
        material: &Material,
        settings: RenderSettings,
    ) -> Result<Scene<'a>, RenderError> {
        settings.validate()?;
        if opacity.dims() != geometry.dims {
            return Err(RenderError::Mismatch { what: "the geometry", dims: geometry.dims, opacity: opacity.dims() });
        }
        match coding {
            Some(c) if c.dims() != opacity.dims() => {
                return Err(RenderError::Mismatch {
                    what: "the coding array",
                    dims: c.dims(),
                    opacity: opacity.dims(),
                });
            }
            None if settings.method() != Method::Reference => {
                return Err(RenderError::Unprepared(settings.method().name()));
            }
            _ => {}
        }
        let placed = BoxInScene::new(geometry, placement);
        let radius_in_scene = placed.radius();
        let BoxInScene { scene_from_index, scene_offset_of_index, center_in_scene, corners } = placed;
        // scene = S·(origin + W·index) + s  ⇒  index = (S·W)⁻¹ · (scene − S·origin − s)
        let index_from_scene = scene_from_index.inverse();
        let offset = -(index_from_scene * scene_offset_of_index);
        let m = index_from_scene.as_mat3();
        Ok(Scene {
            opacity,
            coding,
            index_from_scene: (index_from_scene, offset),
            gradient_to_scene: m.transpose(),
            voxel_length: geometry.voxel_length() * placement.scale.abs(),
            center_in_scene,
            radius_in_scene,
            corners,
            scene_from_index: (scene_from_index, scene_offset_of_index),
            shader: Shader::new(lights, material, center_in_scene),
            settings,
        })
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

    /// Checks that a `width × height` frame of this scene is bounded work: the settings in their
    /// ranges, no ray through the volume's bounding sphere taking more than [`MAX_SAMPLES_PER_RAY`]
    /// samples, and all of them together no more than [`MAX_SAMPLES_PER_FRAME`]. Returns the
    /// samples of the longest ray.
    pub fn check_work(&self, width: usize, height: usize) -> Result<f64, RenderError> {
        self.settings.validate()?;
        if self.radius_in_scene <= 0.0 {
            let [x, y, z] = self.opacity.dims();
            return Err(RenderError::Degenerate(x, y, z));
        }
        let per_ray = (2.0 * self.radius_in_scene / self.step_length()).ceil() + 1.0;
        // NaN (a degenerate scene) counts as too long.
        if per_ray.is_nan() || per_ray > MAX_SAMPLES_PER_RAY {
            let voxels = 2.0 * self.radius_in_scene / self.voxel_length;
            return Err(RenderError::RayTooLong { samples: per_ray, voxels, step: self.settings.step });
        }
        let samples = per_ray * width as f64 * height as f64;
        if samples > MAX_SAMPLES_PER_FRAME {
            return Err(RenderError::FrameTooLarge { samples, width, height, per_ray });
        }
        Ok(per_ray)
    }
}

/// Renders `scene` seen by `camera` into a `width × height` image.
pub fn render(scene: &Scene, camera: &Camera, width: usize, height: usize) -> Frame {
    render_with_progress(scene, camera, width, height, &|_, _| {})
}

/// Columns of a group of rays.
const TILE: usize = 16;
/// Rows of a band, cast together as groups of rays.
const GROUP_ROWS: usize = march::GROUP / TILE;
const _: () = assert!(GROUP_ROWS * TILE == march::GROUP);

/// The bound a render cannot beat: the same rays and sample positions as the reference method,
/// doing only the voxel reads and interpolation a sample needs (the 8-voxel trilinear gather and,
/// where opacity is non-zero, the gradient taps), in the render's order — the same footprint,
/// bands, groups and threads, a group's rays in rounds of 16 consecutive samples each, as
/// [`render`] walks the reference method — and in the SIMD lanes the scene's settings choose (one
/// ray at a time on the scalar path, as it renders). Returns (samples, milliseconds).
pub fn resample_bound(scene: &Scene, camera: &Camera, width: usize, height: usize) -> (u64, f64) {
    let start = Instant::now();
    let kernel = march::Kernel::new(scene);
    let pixels = camera.pixels(width, height);
    let spans = footprint(scene, &pixels, width, height);
    let (samples, sum) = (0..height.div_ceil(GROUP_ROWS))
        .into_par_iter()
        .map_init(march::Scratch::default, |scratch, band| {
            let (y0, y1) = (band * GROUP_ROWS, (band * GROUP_ROWS + GROUP_ROWS).min(height));
            let (mut n, mut sum) = (0u64, 0.0f32);
            band_groups(&pixels, &spans[y0..y1], None, y0, |rays, _| {
                let (k, s) = if kernel.simd() == Simd::Scalar {
                    rays.iter().map(|r| kernel.resample_ray(r, scratch)).fold((0, 0.0), |a, b| (a.0 + b.0, a.1 + b.1))
                } else {
                    kernel.resample_group(rays, scratch)
                };
                n += k;
                sum += s;
            });
            (n, sum)
        })
        .reduce(|| (0, 0.0), |a, b| (a.0 + b.0, a.1 + b.1));
    std::hint::black_box(sum);
    (samples, start.elapsed().as_secs_f64() * 1e3)
}

thread_local! {
    /// Each thread's group scratch, kept from render to render.
    static SCRATCH: std::cell::RefCell<Box<march::GroupScratch>> = std::cell::RefCell::default();
    /// Each thread's packet scratch and a band's rays, their pixels and results.
    #[allow(clippy::type_complexity)]
    static PACKETS: std::cell::RefCell<(march::PacketScratch, Vec<Ray>, Vec<(usize, usize)>, Vec<[f32; 4]>)> =
        std::cell::RefCell::default();
}

/// Casts the rays of the band of rows from `y0` whose pixels are `px`, each row at the columns of
/// its span that `occupied` (where there is one) keeps, into `px`.
#[allow(clippy::too_many_arguments)]
fn cast_band(
    kernel: &march::Kernel,
    pixels: &PixelRays,
    spans: &[[usize; 2]],
    occupied: Option<&Occupied>,
    y0: usize,
    width: usize,
    px: &mut [[f32; 4]],
    stats: &mut Stats,
) {
    if kernel.simd() == Simd::Scalar {
        band_groups(pixels, spans, occupied, y0, |rays, at| {
            let leap_codes = kernel.octant_codes(rays);
            for (ray, &(y, x)) in rays.iter().zip(at) {
                px[(y - y0) * width + x] = kernel.cast_one(ray, stats, leap_codes);
            }
        });
        return;
    }
    if kernel.casts_packets() {
        PACKETS.with_borrow_mut(|(scratch, rays, at, out)| {
            // The band's groups, cast together while they leap by the same codes (a group's
            // octant's where its rays share one, as in `cast_group`).
            let mut cast = |codes: Option<&[u8]>, rays: &mut Vec<Ray>, at: &mut Vec<(usize, usize)>| {
                out.resize(rays.len(), [0.0; 4]);
                kernel.cast_packet(rays, codes, stats, scratch, out);
                for (&(y, x), p) in at.iter().zip(out.iter()) {
                    px[(y - y0) * width + x] = *p;
                }
                rays.clear();
                at.clear();
            };
            rays.clear();
            at.clear();
            let mut codes = None;
            band_groups(pixels, spans, occupied, y0, |r, a| {
                let these = kernel.octant_codes(r);
                if !rays.is_empty() && these.map(<[u8]>::as_ptr) != codes.map(<[u8]>::as_ptr) {
                    cast(codes, rays, at);
                }
                codes = these;
                rays.extend_from_slice(r);
                at.extend_from_slice(a);
            });
            if !rays.is_empty() {
                cast(codes, rays, at);
            }
        });
        return;
    }
    SCRATCH.with_borrow_mut(|scratch| {
        scratch.start_band();
        let mut out = [[0.0f32; 4]; march::GROUP];
        band_groups(pixels, spans, occupied, y0, |rays, at| {
            kernel.cast_group(rays, stats, scratch, &mut out[..rays.len()]);
            for (&(y, x), p) in at.iter().zip(&out) {
                px[(y - y0) * width + x] = *p;
            }
        });
    });
}

/// The groups of rays of the band of rows from `y0` (each row at the columns of its span that
/// `occupied`, where there is one, keeps): the band's rows at one `TILE`-wide range of columns,
/// left to right. Calls `each(rays, at)` with a group's rays, row after row, and each ray's pixel
/// `(y, x)`.
fn band_groups(
    pixels: &PixelRays,
    spans: &[[usize; 2]],
    occupied: Option<&Occupied>,
    y0: usize,
    mut each: impl FnMut(&[Ray], &[(usize, usize)]),
) {
    // The rows that have rays to cast, each with its span of columns.
    let rows = || spans.iter().enumerate().filter(|(_, [a, b])| a < b).map(|(r, &s)| (y0 + r, s));
    let (Some(first), Some(last)) = (rows().map(|(_, [a, _])| a).min(), rows().map(|(_, [_, b])| b).max()) else {
        return;
    };
    let mut rays = Vec::with_capacity(march::GROUP);
    let mut at = Vec::with_capacity(march::GROUP);
    let mut xs = Vec::with_capacity(TILE);
    let mut x = first;
    while x < last {
        let end = (x - x % TILE + TILE).min(last);
        rays.clear();
        at.clear();
        for (y, [a, b]) in rows() {
            xs.clear();
            xs.extend((a.max(x)..b.min(end)).filter(|&x| occupied.is_none_or(|o| o.has(x, y))));
            pixels.rays_of_row(y, &xs, &mut rays);
            at.extend(xs.iter().map(|&x| (y, x)));
        }
        if !rays.is_empty() {
            each(&rays, &at);
        }
        x = end;
    }
}

/// [`render`], calling `progress(bands_done, bands_total)` as bands of rows finish (from any thread).
pub fn render_with_progress(
    scene: &Scene,
    camera: &Camera,
    width: usize,
    height: usize,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Frame {
    let never = AtomicBool::new(false);
    render_cancellable(scene, camera, width, height, progress, &never)
        .unwrap_or_else(|| Frame { image: Image::new(width, height), stats: Stats::default() })
}

/// [`render_with_progress`] that stops when `cancel` is set: each band checks it before its rays
/// are cast, so a render stops within a band's time of the flag; a cancelled render returns
/// `None` (no partial frame). The frame of a render that was not cancelled is the same as
/// [`render`]'s.
pub fn render_cancellable(
    scene: &Scene,
    camera: &Camera,
    width: usize,
    height: usize,
    progress: &(dyn Fn(usize, usize) + Sync),
    cancel: &AtomicBool,
) -> Option<Frame> {
    let start = Instant::now();
    let kernel = march::Kernel::new(scene);
    let pixels = camera.pixels(width, height);
    let spans = footprint(scene, &pixels, width, height);
    let occupied = occupancy(scene, &pixels, width, height);
    // The octants' leap codes the frame's corner rays need, side by side (others are made when a
    // group first asks).
    if width > 0 && height > 0 {
        let corners = [(0, 0), (width - 1, 0), (0, height - 1), (width - 1, height - 1)];
        kernel.prepare_octants(&corners.map(|(x, y)| pixels.ray(x, y)));
    }
    // Pixels outside the footprint miss the volume, and those outside the occupied blocks' meet
    // only opacity 0: background, without a ray.
    let mut image = Image::filled(width, height, kernel.miss());
    let bands = height.div_ceil(GROUP_ROWS);
    let done = AtomicUsize::new(0);
    // Bands of `GROUP_ROWS` rows, written in place; a band's groups are its `TILE`-wide columns,
    // cast from left to right with one scratch (reset per band, so that a band's batches, and the
    // statistics that count them, do not depend on the bands a thread did before).
    let stats = image
        .pixels_mut()
        .par_chunks_mut(width * GROUP_ROWS)
        .enumerate()
        .map(|(band, px)| {
            let (y0, y1) = (band * GROUP_ROWS, (band * GROUP_ROWS + GROUP_ROWS).min(height));
            let mut stats = Stats::default();
            if cancel.load(Ordering::Relaxed) {
                return stats;
            }
            cast_band(&kernel, &pixels, &spans[y0..y1], occupied.as_ref(), y0, width, px, &mut stats);
            // Every pixel is a ray cast (`begin` counted those in the spans).
            stats.rays = px.len() as u64;
            progress(done.fetch_add(1, Ordering::Relaxed) + 1, bands);
            stats
        })
        .reduce(Stats::default, |mut a, b| {
            a.add(&b);
            a
        });
    finish(scene, image, stats, start, cancel)
}

/// A frame from a render's image and statistics: gray where the settings say, timed; `None` where
/// the render was cancelled.
fn finish(scene: &Scene, mut image: Image, mut stats: Stats, start: Instant, cancel: &AtomicBool) -> Option<Frame> {
    if cancel.load(Ordering::Relaxed) {
        return None;
    }
    if scene.settings.gray {
        for p in image.pixels_mut() {
            let l = luminance(p);
            *p = [l, l, l, p[3]];
        }
    }
    stats.time_ms = start.elapsed().as_secs_f64() * 1e3;
    Some(Frame { image, stats })
}

/// A ray's path as a renderer that bends or cuts rays makes it: `path(kernel, ray, pieces)` pushes
/// the pieces of pixel ray `ray`'s path onto `pieces`, in order from the eye (none where the ray
/// meets nothing). [`Kernel::straight`] gives the straight ray's one piece.
pub type PathOf<'p> = dyn Fn(&Kernel, &Ray, &mut Vec<Piece>) + Sync + 'p;

/// Renders `scene` seen by `camera` with every pixel's ray marched along the path `path` makes
/// of it (a deformed volume's polylines, for instance): bands of rows over threads as [`render`]
/// does, each band's paths cast together on the kernel's fastest path ([`Kernel::march_many`]),
/// each pixel its path's colour over the background. Every pixel's path is asked for (a bent
/// ray may meet the volume where its straight ray does not). With straight paths it gives
/// [`render`]'s image bytes. Cancelled as [`render_cancellable`] is, between bands.
pub fn render_paths(
    scene: &Scene,
    camera: &Camera,
    (width, height): (usize, usize),
    path: &PathOf,
    progress: &(dyn Fn(usize, usize) + Sync),
    cancel: &AtomicBool,
) -> Result<Option<Frame>, RenderError> {
    let start = Instant::now();
    let kernel = march::Kernel::new(scene);
    let pixels = camera.pixels(width, height);
    let mut image = Image::new(width, height);
    let bands = height.div_ceil(GROUP_ROWS);
    let done = AtomicUsize::new(0);
    let stats = image
        .pixels_mut()
        .par_chunks_mut(width.max(1) * GROUP_ROWS)
        .enumerate()
        .map_init(
            || (MarchScratch::default(), Vec::new(), Vec::new(), Vec::new()),
            |(scratch, pieces, ends, accs), (band, px)| {
                let mut stats = Stats::default();
                if cancel.load(Ordering::Relaxed) {
                    return Ok(stats);
                }
                pieces.clear();
                ends.clear();
                for (i, _) in px.iter().enumerate() {
                    let (x, y) = (i % width, band * GROUP_ROWS + i / width);
                    path(&kernel, &pixels.ray(x, y), pieces);
                    ends.push(pieces.len());
                }
                let paths: Vec<&[Piece]> =
                    (0..ends.len()).map(|i| &pieces[if i == 0 { 0 } else { ends[i - 1] }..ends[i]]).collect();
                accs.clear();
                accs.resize(px.len(), Accumulator::EMPTY);
                kernel.march_many(&paths, accs, &mut stats, scratch)?;
                for (p, acc) in px.iter_mut().zip(accs.iter()) {
                    *p = kernel.over_background(acc);
                }
                stats.rays = px.len() as u64;
                stats.rays_hit = paths.iter().filter(|p| !p.is_empty()).count() as u64;
                stats.pieces = pieces.len() as u64;
                progress(done.fetch_add(1, Ordering::Relaxed) + 1, bands);
                Ok(stats)
            },
        )
        .try_reduce(Stats::default, |mut a, b| {
            a.add(&b);
            Ok(a)
        })?;
    Ok(finish(scene, image, stats, start, cancel))
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use crate::camera::Projection;

    /// The resampling bound takes exactly the reference method's samples (no early termination),
    /// on every SIMD path: the same rays, bands and groups, each ray's samples all taken once.
    #[test]
    fn the_bound_resamples_the_reference_samples() {
        let dims = [23, 17, 29];
        let n: usize = dims.iter().product();
        // Some voxels empty, so that some batches have no lit lane.
        let op: Vec<u16> = (0..n).map(|i| if i % 7 < 3 { 0 } else { (i * 977 % 60000) as u16 }).collect();
        let o = OpacityVolume::from_parts(
            dims,
            op,
            crate::transfer::VoxelColor::ByOpacity { semi: [0.2, 0.4, 0.6], opaque: [1.0; 3] },
        );
        let v = crate::Volume::from_scalars(dims, crate::Scalars::U8(vec![0; n])).unwrap();
        let lights = [Light::Directional { towards: [0.3, 0.5, 0.8], color: [1.0; 3] }];
        for simd in [Simd::Scalar, Simd::Avx2, Simd::Avx512] {
            let settings = RenderSettings {
                renderer: Renderer::RayCaster(Method::Reference),
                early_termination: 1.0,
                simd,
                ..Default::default()
            };
            let scene =
                Scene::new(&o, None, &v.geometry(), &Placement::default(), &lights, &Material::default(), settings)
                    .unwrap();
            let cam = Camera::orbit(
                scene.center(),
                scene.radius(),
                40.0,
                25.0,
                1.3,
                Projection::Perspective { fov_y_deg: 30.0 },
            );
            let (w, h) = (70, 45);
            let frame = render(&scene, &cam, w, h);
            let (samples, _) = resample_bound(&scene, &cam, w, h);
            assert!(frame.stats.samples > 10_000, "{} samples", frame.stats.samples);
            assert_eq!(samples, frame.stats.samples, "{}: the bound's samples", simd.name());
        }
    }
}
