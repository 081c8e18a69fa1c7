//! The session as a front end uses it: frames equal to the kernel's, settings that rebuild only
//! what they change, cancellation without a partial frame, and every misconfiguration an error.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::sync::atomic::{AtomicUsize, Ordering};

use voxray::core::camera::{Camera, Placement, Projection};
use voxray::core::filter::Diffusion;
use voxray::core::raycast::{self, Method, RayCasting, RenderError, RenderSettings, Renderer};
use voxray::core::transfer::TransferFunction;
use voxray::core::{accel::Encoder, phantom, transfer};
use voxray::{Cancel, Error, Session};

fn camera(s: &Session) -> Camera {
    let (center, radius) = s.bounds();
    Camera::orbit(center, radius, 30.0, 20.0, 1.5, Projection::Perspective { fov_y_deg: 30.0 })
}

fn settings(method: Method) -> RenderSettings {
    RenderSettings { renderer: Renderer::RayCaster(method), ..RenderSettings::default() }
}

fn bytes(f: &voxray::Frame) -> Vec<u8> {
    f.image.to_rgb8()
}

#[test]
fn a_session_renders_what_the_kernel_renders() {
    let mut s = Session::phantom(40);
    let cam = camera(&s);
    for method in [Method::Reference, Method::Old, Method::New] {
        let frame = s.render(&cam, &settings(method), (48, 40), &Cancel::new()).unwrap();
        // The same frame straight from the kernel.
        let v = phantom::shepp_logan(40);
        let o = transfer::classify(&v, &phantom::default_transfer());
        let coding = s.encoder_for(method).map(|e| voxray::core::accel::Coding::build(&o, e, 0.015));
        let scene = raycast::Scene::new(
            &o,
            coding.as_ref(),
            &v.geometry(),
            &Placement::default(),
            s.lights(),
            &Default::default(),
            settings(method),
        )
        .unwrap();
        assert_eq!(bytes(&frame), bytes(&raycast::render(&scene, &cam, 48, 40)), "{method:?}");
    }
}

#[test]
fn a_new_transfer_function_renders_as_a_fresh_session_would() {
    let tf = TransferFunction::ramp(0.2, 0.6, 0.4);
    let mut s = Session::phantom(32);
    let cam = camera(&s);
    let before = s.render(&cam, &settings(Method::New), (40, 40), &Cancel::new()).unwrap();
    s.set_transfer_function(tf.clone()).unwrap();
    let after = s.render(&cam, &settings(Method::New), (40, 40), &Cancel::new()).unwrap();
    let mut fresh = Session::phantom(32);
    fresh.set_transfer_function(tf).unwrap();
    let expected = fresh.render(&cam, &settings(Method::New), (40, 40), &Cancel::new()).unwrap();
    assert_eq!(bytes(&after), bytes(&expected));
    assert_ne!(bytes(&before), bytes(&after), "the new function changes the image");
    // A new encoder or bound, and a filter, likewise.
    s.set_encoder(Encoder::Brute, 0.02).unwrap();
    s.set_diffusion(Some(Diffusion { iterations: 2, kappa: 0.05, lambda: 0.1 })).unwrap();
    let changed = s.render(&cam, &settings(Method::New), (40, 40), &Cancel::new()).unwrap();
    let mut fresh = Session::phantom(32);
    fresh.set_transfer_function(TransferFunction::ramp(0.2, 0.6, 0.4)).unwrap();
    fresh.set_encoder(Encoder::Brute, 0.02).unwrap();
    fresh.set_diffusion(Some(Diffusion { iterations: 2, kappa: 0.05, lambda: 0.1 })).unwrap();
    assert_eq!(bytes(&changed), bytes(&fresh.render(&cam, &settings(Method::New), (40, 40), &Cancel::new()).unwrap()));
}

#[test]
fn the_cache_gives_the_same_frame() {
    let dir = tempfile::tempdir().unwrap();
    let mut a = Session::phantom(24);
    a.set_cache_dir(Some(dir.path().to_path_buf()));
    let first = a.prepare(Method::New).unwrap();
    assert!(!first.cached);
    let mut b = Session::phantom(24);
    b.set_cache_dir(Some(dir.path().to_path_buf()));
    assert!(b.prepare(Method::New).unwrap().cached, "the second session reads the coding");
    let cam = camera(&a);
    let fa = a.render(&cam, &settings(Method::New), (32, 32), &Cancel::new()).unwrap();
    let fb = b.render(&cam, &settings(Method::New), (32, 32), &Cancel::new()).unwrap();
    assert_eq!(bytes(&fa), bytes(&fb));
}

#[test]
fn a_cancelled_render_stops_within_the_bands_in_flight_and_returns_no_frame() {
    let mut s = Session::phantom(48);
    let cam = camera(&s);
    // Set before: nothing is cast.
    let cancel = Cancel::new();
    cancel.cancel();
    assert!(matches!(s.render(&cam, &settings(Method::Reference), (64, 64), &cancel), Err(Error::Cancelled)));
    // Set when the first band finishes: every band started later returns at once, so no more
    // than the bands in flight (one a worker) report after it.
    let cancel = Cancel::new();
    let reports = AtomicUsize::new(0);
    let flag = cancel.clone();
    let progress = |_: usize, _: usize| {
        reports.fetch_add(1, Ordering::Relaxed);
        flag.cancel();
    };
    let r = s.render_with_progress(&cam, &settings(Method::Reference), (256, 256), &cancel, &progress);
    assert!(matches!(r, Err(Error::Cancelled)), "{:?}", r.map(|f| f.stats));
    let threads = rayon::current_num_threads();
    let done = reports.load(Ordering::Relaxed);
    assert!(done <= 1 + threads, "{done} bands finished after the cancel (of 64, {threads} workers)");
    // The session renders on afterwards.
    assert!(s.render(&cam, &settings(Method::Reference), (16, 16), &Cancel::new()).is_ok());
}

#[test]
fn every_misconfiguration_is_an_error() {
    let mut s = Session::phantom(16);
    let cam = camera(&s);
    assert!(matches!(s.set_encoder(Encoder::None, 0.015), Err(Error::NoEncoder)));
    for bound in [0.0, -1.0, f64::NAN, f64::INFINITY] {
        assert!(matches!(s.set_encoder(Encoder::Taylor, bound), Err(Error::Bound(_))), "{bound}");
    }
    assert!(matches!(s.set_transfer_function(TransferFunction::ramp(1.0, 0.0, 0.5)), Err(Error::Transfer(_))));
    let bad_filter = Diffusion { iterations: 1, kappa: 1.0, lambda: 0.5 };
    assert!(matches!(s.set_diffusion(Some(bad_filter)), Err(Error::Filter(_))));
    let bad_place = Placement { scale: 0.0, ..Placement::default() };
    assert!(matches!(s.set_placement(bad_place), Err(Error::Render(RenderError::OutOfRange { .. }))));
    // Settings, cameras and sizes out of range.
    let bad = [
        RenderSettings { step: 1e-9, ..RenderSettings::default() },
        RenderSettings { reference_step: 0.0, ..RenderSettings::default() },
        RenderSettings { early_termination: 2.0, ..RenderSettings::default() },
        RenderSettings { background: [2.0, 0.0, 0.0], ..RenderSettings::default() },
        RenderSettings {
            ray: RayCasting { shortest_segment: 1, ..RayCasting::default() },
            ..RenderSettings::default()
        },
    ];
    for b in bad {
        assert!(matches!(s.render(&cam, &b, (8, 8), &Cancel::new()), Err(Error::Render(_))), "{b:?}");
    }
    let fov = Camera { projection: Projection::Perspective { fov_y_deg: 360.0 }, ..cam };
    assert!(matches!(s.render(&fov, &RenderSettings::default(), (8, 8), &Cancel::new()), Err(Error::Render(_))));
    let blind = Camera { target: cam.eye, ..cam };
    assert!(matches!(s.render(&blind, &RenderSettings::default(), (8, 8), &Cancel::new()), Err(Error::Render(_))));
    assert!(matches!(s.render(&cam, &RenderSettings::default(), (0, 8), &Cancel::new()), Err(Error::Render(_))));
    // A scene before its method is prepared (once panicked on a missing coding).
    let fresh = Session::phantom(16);
    assert!(matches!(fresh.scene(&settings(Method::New), &[]), Err(Error::Render(RenderError::Unprepared(_)))));
    // A budget the pipeline does not fit.
    let mut small = Session::phantom(16);
    small.set_budget(1000);
    assert!(matches!(
        small.render(&cam, &RenderSettings::default(), (8, 8), &Cancel::new()),
        Err(Error::TooLarge { .. })
    ));
}
