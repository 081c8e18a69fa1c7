//! The deformed ray caster through the ray seam: unmoved control points give the undeformed
//! render's bytes; control points all moved by one vector give the render of the volume moved by
//! it (the inverse rays are the moved volume's rays, up to the `f32` rounding of each piece's
//! line); a wave renders finite and differs from the undeformed image.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::sync::atomic::AtomicBool;

use glam::DVec3;
use voxray_core::accel::{Coding, Encoder};
use voxray_core::camera::{Camera, Placement, Projection};
use voxray_core::deform::{Division, InverseMethod, InverseRays, Lattice, Motion, PointCache};
use voxray_core::image::error_percent;
use voxray_core::phantom;
use voxray_core::raycast::{Frame, Kernel, Method, Piece, RenderSettings, Scene, render, render_paths};
use voxray_core::shade::{Light, Material};
use voxray_core::transfer::classify;

fn deformed(scene: &Scene, cam: &Camera, size: (usize, usize), rays: &InverseRays) -> Frame {
    let path = |k: &Kernel, r: &voxray_core::camera::Ray, out: &mut Vec<Piece>| rays.path(k, r, out);
    render_paths(scene, cam, size, &path, &|_, _| {}, &AtomicBool::new(false)).unwrap().unwrap()
}

#[test]
fn deformed_rays_follow_the_control_points() {
    let v = phantom::shepp_logan(40);
    let opacity = classify(&v, &phantom::default_transfer());
    let coding = Coding::build(&opacity, Encoder::Taylor, 0.015);
    let lights = [Light::Directional { towards: [0.3, 0.5, 0.8], color: [1.0; 3] }];
    let size = (48, 40);
    for method in [Method::Reference, Method::Old, Method::New] {
        let settings = RenderSettings::with_method(method);
        let scene = |placement: &Placement| {
            Scene::new(&opacity, Some(&coding), &v.geometry(), placement, &lights, &Material::default(), settings)
                .unwrap()
        };
        let at_rest = scene(&Placement::default());
        let cam = Camera::orbit(
            at_rest.center(),
            at_rest.radius(),
            35.0,
            20.0,
            1.3,
            Projection::Perspective { fov_y_deg: 30.0 },
        );
        let straight = render(&at_rest, &cam, size.0, size.1);

        // Unmoved control points: the undeformed bytes.
        let mut lattice = Lattice::new(v.dims(), 8.0).unwrap();
        let rays = InverseRays::new(&lattice, InverseMethod::Exact, Division::Fixed(4.0), None);
        assert!(deformed(&at_rest, &cam, size, &rays).image == straight.image, "{}: unmoved", method.name());

        // Every control point moved by one vector: the moved volume, within the rounding of the
        // pieces' lines (measured: 3e-4 % first-order, 7e-6 % exact; `new` 0.28 %).
        let shift = DVec3::new(2.5, -1.5, 1.0);
        lattice.set_each(|_, _| shift).unwrap();
        let spacing = v.spacing();
        let moved = scene(&Placement {
            translate: [shift.x * spacing[0], shift.y * spacing[1], shift.z * spacing[2]],
            ..Placement::default()
        });
        let truth = render(&moved, &cam, size.0, size.1);
        for inverse in [InverseMethod::FirstOrder, InverseMethod::Exact] {
            let rays = InverseRays::new(&lattice, inverse, Division::Fixed(4.0), None);
            let frame = deformed(&at_rest, &cam, size, &rays);
            let err = error_percent(&truth.image, &frame.image);
            // `new` takes no coherent segment across a piece's end: within its own error.
            let bound = if method == Method::New { 0.5 } else { 0.01 };
            assert!(err < bound, "{} {}: the moved volume differs by {err} %", method.name(), inverse.name());
            assert!(error_percent(&straight.image, &frame.image) > 5.0, "the shift changed nothing");
        }

        // A circle wave: finite pixels, a different image.
        let mut wave = Lattice::new(v.dims(), 8.0).unwrap();
        "circle:amplitude=3".parse::<Motion>().unwrap().apply(&mut wave).unwrap();
        let rays = InverseRays::new(&wave, InverseMethod::FirstOrder, Division::Fixed(2.0), None);
        let frame = deformed(&at_rest, &cam, size, &rays);
        assert!(frame.image.pixels().iter().all(|p| p.iter().all(|c| c.is_finite())));
        assert!(error_percent(&straight.image, &frame.image) > 1.0, "the wave changed nothing");
        // The point cache: the same image within a fraction of the wave's own change.
        let cache = PointCache::build(&wave, InverseMethod::FirstOrder, 2.0).unwrap();
        let cached = InverseRays::new(&wave, InverseMethod::FirstOrder, Division::Fixed(2.0), Some(&cache));
        let err = error_percent(&frame.image, &deformed(&at_rest, &cam, size, &cached).image);
        assert!(err < 0.5, "{}: the cache changes the image by {err} %", method.name());
    }
}

/// Shading adjustment: control points moved by a rotation about the volume's centre (an affine
/// motion the B-spline reproduces exactly) render as the rotated volume with the adjustment on,
/// normals turned by the inverse transpose of the Jacobian; with it off the normals stay unturned
/// and the shading differs (the test shows the adjustment matters). The exact inverse, since the
/// first-order one does not undo a rotation.
#[test]
fn shading_adjustment_turns_the_normals_with_the_volume() {
    let v = phantom::shepp_logan(40);
    let opacity = classify(&v, &phantom::default_transfer());
    let coding = Coding::build(&opacity, Encoder::Taylor, 0.015);
    let lights = [Light::Directional { towards: [0.9, 0.1, 0.4], color: [1.0; 3] }];
    let size = (40, 36);
    let angle = 25.0f64;
    let settings = RenderSettings::with_method(Method::Old);
    let scene = |placement: &Placement| {
        Scene::new(&opacity, Some(&coding), &v.geometry(), placement, &lights, &Material::default(), settings).unwrap()
    };
    let at_rest = scene(&Placement::default());
    let turned = scene(&Placement { rotate_deg: [0.0, 0.0, angle], ..Placement::default() });
    let cam =
        Camera::orbit(at_rest.center(), at_rest.radius(), 20.0, 35.0, 1.3, Projection::Perspective { fov_y_deg: 30.0 });
    let truth = render(&turned, &cam, size.0, size.1);
    let d = v.dims();
    let c = DVec3::new((d[0] - 1) as f64, (d[1] - 1) as f64, (d[2] - 1) as f64) * 0.5;
    let r = glam::DMat3::from_rotation_z(angle.to_radians());
    let mut lattice = Lattice::new(d, 8.0).unwrap();
    lattice.set_each(|_, x| r * (x - c) + c - x).unwrap();
    let rays = InverseRays::new(&lattice, InverseMethod::Exact, Division::Fixed(2.0), None);
    let on = error_percent(&truth.image, &deformed(&at_rest, &cam, size, &rays.adjusting_shading(true)).image);
    let off = error_percent(&truth.image, &deformed(&at_rest, &cam, size, &rays).image);
    // Measured: 3e-7 % adjusted, 7.3 % not.
    assert!(on < 0.01, "adjusted: {on} % from the rotated volume");
    assert!(off > 2.0 * on && off > 1.0, "unadjusted {off} % against adjusted {on} %: the adjustment does not matter");
}

/// The largest distance, over every sample of every pixel ray, between the polyline the division
/// makes and the mapped-back curve sampled at every sample (the first-order inverse).
fn polyline_gap(lattice: &Lattice, division: Division) -> f64 {
    let v = phantom::shepp_logan(64);
    let opacity = classify(&v, &phantom::default_transfer());
    let settings = RenderSettings::reference();
    let scene =
        Scene::new(&opacity, None, &v.geometry(), &Placement::default(), &[], &Material::default(), settings).unwrap();
    let kernel = Kernel::new(&scene);
    let cam =
        Camera::orbit(scene.center(), scene.radius(), 30.0, 20.0, 1.0, Projection::Perspective { fov_y_deg: 30.0 });
    let pixels = cam.pixels(24, 24);
    let rays = InverseRays::new(lattice, InverseMethod::FirstOrder, division, None);
    let mut worst = 0.0f64;
    let mut pieces = Vec::new();
    for y in 0..24 {
        for x in 0..24 {
            let ray = pixels.ray(x, y);
            pieces.clear();
            rays.path(&kernel, &ray, &mut pieces);
            let (o, d) = kernel.index_ray(&ray);
            for p in &pieces {
                let (a, b) = p.samples();
                for k in a..=b {
                    let curve = voxray_core::deform::inverse::first_order(lattice, o + d * (k as f64 * kernel.step()));
                    worst = worst.max(p.at(k).0.as_dvec3().distance(curve));
                }
            }
        }
    }
    worst
}

/// Adaptive division keeps the polyline within half a voxel of the curve (as eq. 6.8 asks); fixed
/// division at 4 voxels does not on a strong wave.
#[test]
fn adaptive_division_follows_the_curve() {
    let mut wave = Lattice::new([64, 64, 64], 8.0).unwrap();
    "circle:amplitude=8,frequency=3".parse::<Motion>().unwrap().apply(&mut wave).unwrap();
    let adaptive = polyline_gap(&wave, Division::Adaptive(0.5));
    let fixed = polyline_gap(&wave, Division::Fixed(4.0));
    // Measured: adaptive 0.4995 voxel, fixed 0.61.
    assert!(adaptive <= 0.5, "adaptive division strays {adaptive} voxels from the curve");
    assert!(fixed > 0.5, "fixed division at 4 voxels stays within {fixed} voxels: the wave is too weak for the test");
}
