//! Golden image of the built-in phantom, rendered by the reference ray caster.
//!
//! On failure the expected, actual and difference images are written to `target/test-output/`.
//! Regenerate the golden image after an intended change with
//! `VOXRAY_BLESS=1 cargo test -p voxray-cli --test golden`.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};

use voxray_core::camera::{Camera, Placement, Projection, orbit_direction};
use voxray_core::image::{Image, difference};
use voxray_core::raycast::{RenderSettings, Scene, render};
use voxray_core::shade::{Light, Material};
use voxray_core::{phantom, transfer};
use voxray_io::image_out::{read_png, write_png};

/// Largest per-channel difference (in 8-bit steps) any pixel may have.
const MAX_STEP: f32 = 6.0;
/// Largest fraction of pixels that may differ by more than one 8-bit step.
const MAX_DIFFERING: f64 = 0.005;

fn render_phantom() -> Image {
    let v = phantom::shepp_logan(64);
    let o = transfer::classify(&v, &phantom::default_transfer());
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
    render(&scene, &cam, 128, 128).image
}

fn out_dir() -> PathBuf {
    let d = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../target/test-output");
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn phantom_matches_its_golden_image() {
    let golden = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/golden/phantom-64.png");
    let actual = render_phantom();
    if std::env::var_os("VOXRAY_BLESS").is_some() {
        write_png(&golden, &actual, false).unwrap();
        eprintln!("wrote {}", golden.display());
        return;
    }
    let expected = read_png(&golden).expect("golden image missing: run with VOXRAY_BLESS=1 to create it");
    // Compare in 8-bit steps, as the golden image is stored.
    let actual8 = read_back(&actual);
    let (mut worst, mut differing) = (0.0f32, 0usize);
    for (p, q) in expected.pixels().iter().zip(actual8.pixels()) {
        let d = (0..3).map(|c| (p[c] - q[c]).abs() * 255.0).fold(0.0, f32::max);
        worst = worst.max(d);
        differing += (d > 1.5) as usize;
    }
    let frac = differing as f64 / expected.pixels().len() as f64;
    if worst > MAX_STEP || frac > MAX_DIFFERING {
        let dir = out_dir();
        write_png(&dir.join("phantom-expected.png"), &expected, false).unwrap();
        write_png(&dir.join("phantom-actual.png"), &actual, false).unwrap();
        write_png(&dir.join("phantom-difference.png"), &difference(&expected, &actual8, 8.0), false).unwrap();
        panic!(
            "phantom differs from its golden image: worst {worst:.1} steps, {:.2} % of pixels beyond one step; \
             images in {}",
            frac * 100.0,
            dir.display()
        );
    }
}

/// The image as it would read back from an 8-bit PNG.
fn read_back(img: &Image) -> Image {
    let mut out = Image::new(img.width(), img.height());
    for (o, (i, b)) in out.pixels_mut().iter_mut().zip(img.pixels().iter().zip(img.to_rgb8().chunks(3))) {
        *o = [b[0] as f32 / 255.0, b[1] as f32 / 255.0, b[2] as f32 / 255.0, i[3]];
    }
    out
}
