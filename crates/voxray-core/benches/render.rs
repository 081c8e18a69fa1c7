//! Criterion micro-benchmarks: classification and a full reference render of the phantom.
//! Inputs are built outside the timed loops. Run with `cargo bench -p voxray-core`.

#![allow(missing_docs, clippy::unwrap_used)]

use criterion::{Criterion, criterion_group, criterion_main};
use std::hint::black_box;
use voxray_core::camera::{Camera, Placement, Projection, orbit_direction};
use voxray_core::raycast::{RenderSettings, Scene, render};
use voxray_core::shade::{Light, Material};
use voxray_core::{phantom, transfer};

fn benches(c: &mut Criterion) {
    let v = phantom::shepp_logan(128);
    let tf = phantom::default_transfer();
    c.bench_function("classify phantom 128³", |b| b.iter(|| transfer::classify(black_box(&v), &tf)));

    let o = transfer::classify(&v, &tf);
    let light = Light::Directional { towards: orbit_direction(60.0, 50.0).to_array(), color: [1.0; 3] };
    let scene = Scene::new(
        &o,
        None,
        &v.geometry(),
        &Placement::default(),
        &[light],
        &Material::default(),
        RenderSettings::reference(),
    )
    .unwrap();
    let cam =
        Camera::orbit(scene.center(), scene.radius(), 30.0, 20.0, 1.5, Projection::Perspective { fov_y_deg: 30.0 });
    let mut g = c.benchmark_group("reference render");
    g.sample_size(10);
    g.bench_function("phantom 128³ at 128²", |b| b.iter(|| render(&scene, black_box(&cam), 128, 128)));
    g.finish();
}

criterion_group!(group, benches);
criterion_main!(group);
