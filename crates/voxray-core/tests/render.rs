//! The reference ray caster against analytic answers: a constant slab, a sphere's silhouette, an
//! anisotropic volume against its isotropic resampling, an oblique volume against a rotated camera,
//! and determinism across thread counts.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use glam::DVec3;
use voxray_core::camera::{Camera, Placement, Projection, orbit_direction};
use voxray_core::image::{Image, max_abs_difference};
use voxray_core::phantom;
use voxray_core::raycast::{Frame, RenderSettings, Scene, render};
use voxray_core::shade::{Light, Material};
use voxray_core::transfer::{OPACITY_ONE, OpacityVolume, TransferFunction, VoxelColor, classify};
use voxray_core::volume::{Geometry, IDENTITY_ROWS, Scalars, ValueScaling, Volume};

fn light_for(az: f64, el: f64) -> Light {
    Light::Directional { towards: orbit_direction(az + 30.0, el + 30.0).to_array(), color: [1.0; 3] }
}

fn geometry(dims: [usize; 3]) -> Geometry {
    Volume::from_scalars(dims, Scalars::U8(vec![0; dims.iter().product()])).unwrap().geometry()
}

/// One pixel looking along +x through the middle of a constant slab of `n` voxels.
fn slab_pixel(projection: Projection, alpha_q: u16, settings: RenderSettings) -> [f32; 4] {
    let dims = [33, 5, 5];
    let color = [0.2f32, 0.6, 0.9];
    let opacity =
        OpacityVolume::from_parts(dims, vec![alpha_q; 33 * 25], VoxelColor::ByOpacity { semi: color, opaque: color });
    let material = Material { ambient: 1.0, diffuse: 0.0, specular: 0.0, shininess: 1.0 };
    let scene = Scene::new(&opacity, None, &geometry(dims), &Placement::default(), &[], &material, settings).unwrap();
    // The eye sits a quarter step off the sample grid so no sample falls on the box faces.
    let cam = Camera {
        eye: DVec3::new(-10.25, 2.0, 2.0),
        target: DVec3::new(0.0, 2.0, 2.0),
        up: DVec3::Z,
        projection,
        near: 0.0,
        far: f64::INFINITY,
    };
    render(&scene, &cam, 1, 1).image.get(0, 0)
}

#[test]
fn constant_slab_gives_the_closed_form_for_both_projections() {
    let q = 9000u16;
    let alpha = q as f64 / OPACITY_ONE as f64;
    // Samples at x = 0.25, 0.75, …, 31.75: 64 of them, each with α' = 1 − (1 − α)^0.5.
    let n = 64;
    let corrected = 1.0 - (1.0 - alpha).sqrt();
    let expect = 1.0 - (1.0 - corrected).powi(n);
    let settings = RenderSettings { early_termination: 1.0, ..RenderSettings::reference() };
    for projection in [Projection::Orthographic { height: 1.0 }, Projection::Perspective { fov_y_deg: 30.0 }] {
        let p = slab_pixel(projection, q, settings);
        assert!((p[3] as f64 - expect).abs() < 1e-5, "{projection:?}: alpha {} expected {expect}", p[3]);
        // Ambient-only shading of one colour: C = colour · (1 − T).
        for (c, want) in p[..3].iter().zip([0.2, 0.6, 0.9]) {
            assert!((*c as f64 - want * expect).abs() < 1e-5, "{projection:?}: colour {c}");
        }
    }
}

#[test]
fn early_termination_stops_at_the_threshold() {
    let settings = RenderSettings { early_termination: 0.5, ..RenderSettings::reference() };
    let p = slab_pixel(Projection::Orthographic { height: 1.0 }, 9000, settings);
    let alpha = 9000.0 / OPACITY_ONE as f64;
    let corrected = 1.0 - (1.0 - alpha).sqrt();
    // The first k with 1 − (1 − α')^k ≥ 0.5.
    let k = (0.5f64.ln() / (1.0 - corrected).ln()).ceil() as i32;
    let expect = 1.0 - (1.0 - corrected).powi(k);
    assert!((p[3] as f64 - expect).abs() < 1e-5, "alpha {} expected {expect} after {k} samples", p[3]);
}

fn opaque_ball(n: usize, r: f64) -> (Volume, OpacityVolume) {
    let v = phantom::ball(n, r);
    let o = classify(&v, &TransferFunction::ramp(100.0, 110.0, 0.95));
    (v, o)
}

/// Width in pixels of the run of opaque pixels on the middle row.
fn silhouette_width(img: &Image) -> usize {
    let y = img.height() / 2;
    (0..img.width()).filter(|&x| img.get(x, y)[3] > 0.5).count()
}

#[test]
fn sphere_silhouette_lands_where_geometry_says() {
    let (v, o) = opaque_ball(64, 20.0);
    // The iso-level of the ramp's half-opacity sits ≈ 0.09 voxel outside r (value ≈ 105 of 255
    // on a one-voxel linear edge centred on r).
    let radius = 20.0 + 0.5 - 105.0 / 255.0;
    let scene = Scene::new(
        &o,
        None,
        &v.geometry(),
        &Placement::default(),
        &[light_for(0.0, 0.0)],
        &Material::default(),
        RenderSettings::reference(),
    )
    .unwrap();
    let c = scene.center();
    let size = 128;

    // Parallel: 64 scene units over 128 pixels.
    let cam = Camera {
        eye: c - DVec3::X * 200.0,
        target: c,
        up: DVec3::Z,
        projection: Projection::Orthographic { height: 64.0 },
        near: 0.0,
        far: f64::INFINITY,
    };
    let w = silhouette_width(&render(&scene, &cam, size, size).image) as f64;
    let expect = 2.0 * radius * size as f64 / 64.0;
    assert!((w - expect).abs() <= 2.0, "parallel silhouette {w} px, expected {expect:.1}");

    // Perspective from distance 100 with a 40° field of view.
    let (dist, fov) = (100.0f64, 40.0f64);
    let cam = Camera { eye: c - DVec3::X * dist, projection: Projection::Perspective { fov_y_deg: fov }, ..cam };
    let w = silhouette_width(&render(&scene, &cam, size, size).image) as f64;
    let half_angle = (radius / dist).asin();
    let expect = half_angle.tan() / (fov.to_radians() / 2.0).tan() * size as f64;
    assert!((w - expect).abs() <= 2.0, "perspective silhouette {w} px, expected {expect:.1}");
}

/// A soft ball in world millimetres: 1 inside radius 14, 0 outside 20, smooth between.
fn soft_ball(p: DVec3, c: DVec3) -> f64 {
    let d = p.distance(c);
    let t = ((20.0 - d) / 6.0).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

fn sampled(dims: [usize; 3], spacing: [f64; 3], direction: [[f64; 3]; 3]) -> Volume {
    let shell = Volume::new(
        dims,
        Scalars::U8(vec![0; dims.iter().product()]),
        spacing,
        [0.0; 3],
        direction,
        ValueScaling::IDENTITY,
    )
    .unwrap();
    let c = shell.center_in_world();
    let mut data = Vec::with_capacity(shell.len());
    for z in 0..dims[2] {
        for y in 0..dims[1] {
            for x in 0..dims[0] {
                let p = shell.world_from_index(DVec3::new(x as f64, y as f64, z as f64));
                data.push((soft_ball(p, c) * 1000.0) as f32);
            }
        }
    }
    Volume::new(dims, Scalars::F32(data), spacing, [0.0; 3], direction, ValueScaling::IDENTITY).unwrap()
}

fn orbit_frame(v: &Volume, az: f64, el: f64, size: usize) -> Frame {
    orbit_frame_tf(v, &TransferFunction::ramp(200.0, 900.0, 0.3), az, el, size)
}

fn orbit_frame_tf(v: &Volume, tf: &TransferFunction, az: f64, el: f64, size: usize) -> Frame {
    let o = classify(v, tf);
    let scene = Scene::new(
        &o,
        None,
        &v.geometry(),
        &Placement::default(),
        &[light_for(az, el)],
        &Material::default(),
        RenderSettings::reference(),
    )
    .unwrap();
    // Both volumes must be seen from the same camera: orbit the world centre at a fixed distance.
    let cam = Camera::orbit(scene.center(), 40.0, az, el, 1.0, Projection::Perspective { fov_y_deg: 30.0 });
    render(&scene, &cam, size, size)
}

fn mean_abs_difference(a: &Image, b: &Image) -> f64 {
    let n = a.pixels().len() * 3;
    a.pixels().iter().zip(b.pixels()).map(|(p, q)| (0..3).map(|c| (p[c] - q[c]).abs() as f64).sum::<f64>()).sum::<f64>()
        / n as f64
}

/// Resamples a volume of z spacing 2 onto z spacing 1 by linear interpolation.
fn isotropic_resampling(v: &Volume) -> Volume {
    let [nx, ny, nz] = v.dims();
    let Scalars::F32(src) = v.scalars() else { panic!("f32 expected") };
    let plane = nx * ny;
    let mut data = Vec::with_capacity(plane * (2 * nz - 1));
    for z in 0..2 * nz - 1 {
        let (z0, odd) = (z / 2, z % 2 == 1);
        for i in 0..plane {
            let a = src[z0 * plane + i];
            data.push(if odd { 0.5 * (a + src[(z0 + 1) * plane + i]) } else { a });
        }
    }
    Volume::new([nx, ny, 2 * nz - 1], Scalars::F32(data), [1.0; 3], [0.0; 3], IDENTITY_ROWS, ValueScaling::IDENTITY)
        .unwrap()
}

#[test]
fn anisotropic_volume_renders_like_its_isotropic_resampling() {
    let aniso = sampled([49, 49, 25], [1.0, 1.0, 2.0], IDENTITY_ROWS);
    let iso = isotropic_resampling(&aniso);
    assert_eq!(aniso.center_in_world(), iso.center_in_world());
    // Classification happens per voxel before interpolation, so only a transfer function linear over
    // the data commutes with the linear resampling; with it the opacity fields are the same and the
    // images may differ only through the gradient taps (±1 voxel is ±2 mm along z in one, ±1 mm in
    // the other).
    let tf = TransferFunction::ramp(0.0, 1000.0, 0.3);
    let frame = |v: &Volume| orbit_frame_tf(v, &tf, 30.0, 20.0, 96);
    let (a, b) = (frame(&aniso), frame(&iso));
    let alpha = a.image.pixels().iter().zip(b.image.pixels()).map(|(p, q)| (p[3] - q[3]).abs()).fold(0.0, f32::max);
    let mean = mean_abs_difference(&a.image, &b.image);
    let max = max_abs_difference(&a.image, &b.image);
    assert!(alpha < 1e-3, "accumulated opacity differs by {alpha}: the geometry is off");
    assert!(mean < 2e-3 && max < 0.08, "shading differs: mean {mean}, max {max}");
    // A stretched volume (spacing ignored) would differ grossly: the test can tell.
    let squashed = sampled([49, 49, 25], [1.0; 3], IDENTITY_ROWS);
    let c = frame(&squashed);
    assert!(mean_abs_difference(&c.image, &b.image) > 10.0 * mean.max(1e-4));
}

#[test]
fn oblique_direction_equals_rotating_the_camera() {
    // Index axes rotated by 90° about z: rendering at az equals the unrotated volume at az − 90°.
    let rot = [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]];
    let dims = [41, 33, 25];
    let rotated = sampled(dims, [1.0, 1.5, 2.0], rot);
    let plain = sampled(dims, [1.0, 1.5, 2.0], IDENTITY_ROWS);
    let a = orbit_frame(&rotated, 30.0, 20.0, 64);
    let b = orbit_frame(&plain, -60.0, 20.0, 64);
    let max = max_abs_difference(&a.image, &b.image);
    assert!(max < 2e-3, "max difference {max}");
}

#[test]
fn image_is_identical_for_any_thread_count() {
    let v = phantom::shepp_logan(48);
    let o = classify(&v, &phantom::default_transfer());
    let scene = Scene::new(
        &o,
        None,
        &v.geometry(),
        &Placement::default(),
        &[light_for(30.0, 20.0)],
        &Material::default(),
        RenderSettings::reference(),
    )
    .unwrap();
    let cam =
        Camera::orbit(scene.center(), scene.radius(), 30.0, 20.0, 1.5, Projection::Perspective { fov_y_deg: 30.0 });
    let frames: Vec<Frame> = [1, 2, 3]
        .iter()
        .map(|&t| {
            rayon::ThreadPoolBuilder::new().num_threads(t).build().unwrap().install(|| render(&scene, &cam, 77, 51))
        })
        .collect();
    for f in &frames[1..] {
        assert_eq!(f.image, frames[0].image);
        assert_eq!(f.stats.samples, frames[0].stats.samples);
    }
    assert!(frames[0].stats.shaded > 0);
}

#[test]
fn placing_the_volume_in_the_scene_moves_what_the_camera_sees() {
    let v = sampled([41, 33, 25], [1.0, 1.5, 2.0], IDENTITY_ROWS);
    let o = classify(&v, &TransferFunction::ramp(200.0, 900.0, 0.3));
    let frame = |placement: &Placement, az: f64| {
        let scene = Scene::new(
            &o,
            None,
            &v.geometry(),
            placement,
            &[light_for(az, 20.0)],
            &Material::default(),
            RenderSettings::reference(),
        )
        .unwrap();
        let cam = Camera::orbit(scene.center(), 40.0, az, 20.0, 1.0, Projection::Perspective { fov_y_deg: 30.0 });
        render(&scene, &cam, 64, 64).image
    };
    // A volume turned 90° about z, seen from az 30°, is the unturned volume seen from az −60°.
    let turned = Placement { rotate_deg: [0.0, 0.0, 90.0], ..Placement::default() };
    let max = max_abs_difference(&frame(&turned, 30.0), &frame(&Placement::default(), -60.0));
    assert!(max < 2e-3, "rotation: max difference {max}");
    // Scaling by 2 about the centre doubles the silhouette; translating moves the centre.
    let big = Placement { scale: 2.0, ..Placement::default() };
    let scene =
        Scene::new(&o, None, &v.geometry(), &big, &[], &Material::default(), RenderSettings::reference()).unwrap();
    let plain = Scene::new(
        &o,
        None,
        &v.geometry(),
        &Placement::default(),
        &[],
        &Material::default(),
        RenderSettings::reference(),
    )
    .unwrap();
    assert!((scene.radius() - 2.0 * plain.radius()).abs() < 1e-9);
    let moved = Placement { translate: [5.0, -3.0, 1.0], ..Placement::default() };
    let scene =
        Scene::new(&o, None, &v.geometry(), &moved, &[], &Material::default(), RenderSettings::reference()).unwrap();
    assert!((scene.center() - plain.center() - DVec3::new(5.0, -3.0, 1.0)).length() < 1e-9);
}

#[test]
fn scenes_whose_parts_disagree_are_errors_not_panics() {
    use voxray_core::accel::{Coding, Encoder};
    use voxray_core::raycast::{Method, RenderError, Renderer};
    let v = phantom::shepp_logan(8);
    let o = classify(&v, &phantom::default_transfer());
    let other = phantom::shepp_logan(9);
    let (place, mat) = (Placement::default(), Material::default());
    // A geometry of other dims (once an assert in Scene::new).
    let e = Scene::new(&o, None, &other.geometry(), &place, &[], &mat, RenderSettings::reference());
    assert!(matches!(e, Err(RenderError::Mismatch { what: "the geometry", .. })), "{:?}", e.err());
    // A coding of other dims (once an assert in Scene::with_coding).
    let wrong = Coding::build(&classify(&other, &phantom::default_transfer()), Encoder::None, 0.015);
    let old = RenderSettings { renderer: Renderer::RayCaster(Method::Old), ..RenderSettings::reference() };
    let e = Scene::new(&o, Some(&wrong), &v.geometry(), &place, &[], &mat, old);
    assert!(matches!(e, Err(RenderError::Mismatch { what: "the coding array", .. })), "{:?}", e.err());
    // Method old or new without a coding (once an assert in Kernel::new, at render time).
    for method in [Method::Old, Method::New] {
        let s = RenderSettings { renderer: Renderer::RayCaster(method), ..RenderSettings::reference() };
        let e = Scene::new(&o, None, &v.geometry(), &place, &[], &mat, s);
        assert!(matches!(e, Err(RenderError::Unprepared(_))), "{method:?}: {:?}", e.err());
    }
    // Settings out of range.
    let s = RenderSettings { step: 0.0, ..RenderSettings::reference() };
    assert!(matches!(Scene::new(&o, None, &v.geometry(), &place, &[], &mat, s), Err(RenderError::OutOfRange { .. })));
}
