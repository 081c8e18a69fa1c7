//! Acceleration on the real volumes of ../shared/data (skipped with a message where absent): leaping
//! is bit-identical to the reference, and coherent rendering stays within the error bound's promise.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::Path;

use voxray_core::Volume;
use voxray_core::accel::{Coding, Encoder};
use voxray_core::camera::{Camera, Placement, Projection, orbit_direction};
use voxray_core::image::error_percent;
use voxray_core::raycast::{Method, RenderSettings, Renderer, Scene, render};
use voxray_core::shade::{Light, Material};
use voxray_core::transfer::{OpacityVolume, TransferFunction, classify};
use voxray_io::{ReadOptions, load};

/// The BENCH.md scenes: file and ramp.
const SCENES: [(&str, &str, [f64; 3]); 3] = [
    ("E-semi", "opensciviz/engine.nii.gz", [40.0, 180.0, 0.2]),
    ("A-semi", "ct/CT_AVM.nii.gz", [60.0, 300.0, 0.15]),
    ("E-opaque", "opensciviz/engine.nii.gz", [100.0, 110.0, 0.95]),
];

fn data(rel: &str) -> Option<std::path::PathBuf> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data").join(rel);
    if p.exists() {
        Some(p)
    } else {
        eprintln!("skipping: ../shared/data is absent ({} not found)", p.display());
        None
    }
}

/// A scene's volume, classified by its ramp (`None`, with the message, where the data is absent).
fn classified(file: &str, [lth, hth, high_op]: [f64; 3]) -> Option<(Volume, OpacityVolume)> {
    let (volume, _) = load(&data(file)?, &ReadOptions::default()).unwrap();
    let o = classify(&volume, &TransferFunction::ramp(lth, hth, high_op));
    Some((volume, o))
}

/// The tests' scene of `o`: one directional light, default material, `settings`.
fn scene<'a>(volume: &Volume, o: &'a OpacityVolume, coding: &'a Coding, settings: RenderSettings) -> Scene<'a> {
    let light = Light::Directional { towards: orbit_direction(60.0, 50.0).to_array(), color: [1.0; 3] };
    Scene::new(o, Some(coding), &volume.geometry(), &Placement::default(), &[light], &Material::default(), settings)
        .unwrap()
}

/// The tests' camera: the standard orbit view, perspective.
fn camera(s: &Scene) -> Camera {
    Camera::orbit(s.center(), s.radius(), 30.0, 20.0, 1.3, Projection::Perspective { fov_y_deg: 30.0 })
}

#[test]
fn leaping_is_bit_exact_and_coherence_stays_within_two_percent_on_real_data() {
    for (name, file, ramp) in SCENES {
        let Some((volume, o)) = classified(file, ramp) else { return };
        let leap = Coding::build(&o, Encoder::None, 0.015);
        let edc = Coding::build(&o, Encoder::Taylor, 0.015);
        let mk = |method, coding| {
            scene(
                &volume,
                &o,
                coding,
                RenderSettings { renderer: Renderer::RayCaster(method), ..RenderSettings::default() },
            )
        };
        let (reference, old, new) = (mk(Method::Reference, &leap), mk(Method::Old, &leap), mk(Method::New, &edc));
        let cam = camera(&reference);
        let (r, l, n) = (render(&reference, &cam, 96, 96), render(&old, &cam, 96, 96), render(&new, &cam, 96, 96));
        assert!(r.image == l.image, "{name}: leaping changed the image");
        assert!(l.stats.samples < r.stats.samples, "{name}: leaping skipped nothing");
        let err = error_percent(&r.image, &n.image);
        eprintln!("{name}: new vs reference {err:.3} %, samples {} → {}", l.stats.samples, n.stats.samples);
        assert!(err < 2.0, "{name}: new differs from the reference by {err:.3} % (eq. 4.2) at bound 0.015");
    }
}

/// The SIMD lanes on real data: every path this CPU has gives the scalar image bytes, for every
/// method.
#[test]
fn every_simd_path_gives_the_scalar_bytes_on_real_data() {
    use voxray_core::raycast::Simd;
    for (name, file, ramp) in SCENES {
        let Some((volume, o)) = classified(file, ramp) else { return };
        let edc = Coding::build(&o, Encoder::Taylor, 0.015);
        for method in Method::ALL {
            let mk = |simd| {
                scene(
                    &volume,
                    &o,
                    &edc,
                    RenderSettings { renderer: Renderer::RayCaster(method), simd, ..RenderSettings::default() },
                )
            };
            let scalar = mk(Simd::Scalar);
            let cam = camera(&scalar);
            let want = render(&scalar, &cam, 64, 64);
            for simd in [Simd::Avx2, Simd::Avx512] {
                if !simd.available() {
                    eprintln!("skipping the {} path: this CPU does not have it", simd.name());
                    continue;
                }
                let got = render(&mk(simd), &cam, 64, 64);
                assert!(got.image == want.image, "{name} {}: {} differs from scalar", method.name(), simd.name());
                assert_eq!(got.stats.samples, want.stats.samples);
            }
        }
    }
}
