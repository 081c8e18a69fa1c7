//! The ray seam's consumer side: a straight ray cast as a path of 1, 2 and 7 pieces, cut at
//! arbitrary samples, gives the bytes of the render's own ray on the scalar, batch and packet
//! paths (methods `reference` and `old`, whose samples are all exact; `new` takes no coherent
//! segment across a piece's end and stays within a small distance), so the accumulator really
//! crosses the pieces; and a piece's intervals never pass its end.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use proptest::prelude::*;
use voxray_core::accel::intervals::Interval;
use voxray_core::accel::{Coding, Encoder};
use voxray_core::camera::{Camera, Placement, Projection, orbit_direction};
use voxray_core::raycast::{
    Accumulator, Kernel, MarchScratch, Method, Piece, RayCasting, RenderSettings, Renderer, Scene, Simd, Stats, render,
};
use voxray_core::shade::{Light, Material};
use voxray_core::transfer::{OpacityVolume, VoxelColor, classify};
use voxray_core::{Scalars, Volume, phantom};

/// A deterministic hash of `(i, j)` in `0 .. n`.
fn pick(i: usize, j: usize, n: i64) -> i64 {
    let mut x = (i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ (j as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F);
    x ^= x >> 31;
    x = x.wrapping_mul(0xBF58_476D_1CE4_E5B9);
    x ^= x >> 29;
    (x % n.max(1) as u64) as i64
}

/// `piece` cut into (at most) `n` pieces at hashed samples.
fn cut(piece: Piece, n: usize, ray: usize) -> Vec<Piece> {
    let mut pieces = vec![piece];
    for j in 1..n {
        let last = pieces.pop().unwrap();
        let (a, b) = last.samples();
        let at = a + 1 + pick(ray, j, (b - a).max(1));
        match last.split(at) {
            Some((x, y)) => pieces.extend([x, y]),
            None => pieces.push(last),
        }
    }
    pieces
}

/// The paths a scene's settings take: scalar, batches of one ray's samples, packets of rays.
fn paths() -> Vec<(&'static str, Simd, bool)> {
    let mut p = vec![("scalar", Simd::Scalar, false)];
    if Simd::Auto.resolve() != Simd::Scalar {
        p.push(("batch", Simd::Auto, false));
        p.push(("packet", Simd::Auto, true));
    } else {
        eprintln!("skipping the batch and packet paths: this CPU has no SIMD lanes the kernel takes");
    }
    p
}

fn bits(p: [f32; 4]) -> [u32; 4] {
    p.map(f32::to_bits)
}

#[test]
fn a_path_of_pieces_gives_the_bytes_of_the_straight_ray_on_every_path() {
    let v = phantom::shepp_logan(40);
    let opacity = classify(&v, &phantom::default_transfer());
    let coding = Coding::build(&opacity, Encoder::Taylor, 0.015);
    let lights = [
        Light::Directional { towards: orbit_direction(60.0, 50.0).to_array(), color: [1.0, 0.9, 0.8] },
        Light::Point { position: [0.3, -0.8, 1.5], color: [0.5, 0.6, 0.7], reference_distance: 0.0 },
    ];
    let (w, h) = (29, 23);
    let mut crossed = 0;
    for method in Method::ALL {
        for ert in [0.95, 1.0] {
            for (name, simd, packets) in paths() {
                let settings = RenderSettings {
                    renderer: Renderer::RayCaster(method),
                    early_termination: ert,
                    simd,
                    ray: RayCasting { packets, ..RayCasting::default() },
                    ..Default::default()
                };
                let scene = Scene::new(
                    &opacity,
                    Some(&coding),
                    &v.geometry(),
                    &Placement::default(),
                    &lights,
                    &Material::default(),
                    settings,
                )
                .unwrap();
                let kernel = Kernel::new(&scene);
                let case = format!("{} {name} ert {ert}", method.name());
                match name {
                    "scalar" => assert_eq!(kernel.simd(), Simd::Scalar),
                    "batch" => assert!(kernel.simd() != Simd::Scalar && !kernel.casts_packets(), "{case}"),
                    _ => assert_eq!(kernel.casts_packets(), method != Method::Reference, "{case}"),
                }
                let cam = Camera::orbit(
                    scene.center(),
                    scene.radius(),
                    35.0,
                    25.0,
                    1.2,
                    Projection::Perspective { fov_y_deg: 35.0 },
                );
                let frame = render(&scene, &cam, w, h);
                let pixels = cam.pixels(w, h);
                let rays: Vec<_> = (0..h).flat_map(|y| (0..w).map(move |x| (x, y))).collect();
                let straight: Vec<Option<Piece>> =
                    rays.iter().map(|&(x, y)| kernel.straight(&pixels.ray(x, y))).collect();
                let mut scratch = MarchScratch::default();
                let mut whole = Vec::new();
                for n in [1, 2, 7] {
                    let chains: Vec<Vec<Piece>> =
                        straight.iter().enumerate().map(|(i, p)| p.map(|p| cut(p, n, i)).unwrap_or_default()).collect();
                    let chain_refs: Vec<&[Piece]> = chains.iter().map(Vec::as_slice).collect();
                    let mut accs = vec![Accumulator::EMPTY; rays.len()];
                    kernel.march_many(&chain_refs, &mut accs, &mut Stats::default(), &mut scratch).unwrap();
                    let mut largest = 0.0f32;
                    for (i, &(x, y)) in rays.iter().enumerate() {
                        let got = kernel.over_background(&accs[i]);
                        // The scalar loop marches the same chain with the same bytes.
                        let scalar = kernel.march(&chains[i], Accumulator::EMPTY, &mut Stats::default());
                        assert_eq!(
                            bits(got),
                            bits(kernel.over_background(&scalar)),
                            "{case}, {n} pieces, ray ({x}, {y})"
                        );
                        let rendered = frame.image.get(x, y);
                        if n == 1 || method != Method::New {
                            assert_eq!(bits(got), bits(rendered), "{case}, {n} pieces, ray ({x}, {y})");
                        } else {
                            for c in 0..4 {
                                largest = largest.max((got[c] - rendered[c]).abs());
                            }
                        }
                        if n == 1 {
                            whole.push(accs[i]);
                        }
                    }
                    assert!(largest < 0.05, "{case}, {n} pieces: new differs by {largest}");
                    // The pieces after the first alone, from nothing, do not give the whole ray's
                    // colour where the first piece took some: what they are given counts.
                    if n == 7 {
                        for (i, chain) in chains.iter().enumerate() {
                            if chain.len() > 1 {
                                let rest = kernel.march(&chain[1..], Accumulator::EMPTY, &mut Stats::default());
                                crossed += (bits(rest.to_array()) != bits(whole[i].to_array())) as usize;
                            }
                        }
                    }
                }
            }
        }
    }
    assert!(crossed > 1000, "only {crossed} rays took colour in their first piece");
}

/// The chain's accumulator at a piece's start is what the pieces before it left: marching a path
/// in two calls, the second from the first's result, is marching it in one.
#[test]
fn marching_in_two_calls_is_marching_in_one() {
    let v = phantom::shepp_logan(32);
    let opacity = classify(&v, &phantom::default_transfer());
    let coding = Coding::build(&opacity, Encoder::Taylor, 0.015);
    let settings = RenderSettings { renderer: Renderer::RayCaster(Method::Old), ..Default::default() };
    let scene =
        Scene::new(&opacity, Some(&coding), &v.geometry(), &Placement::default(), &[], &Material::default(), settings)
            .unwrap();
    let kernel = Kernel::new(&scene);
    let cam = Camera::orbit(scene.center(), scene.radius(), 10.0, 5.0, 1.0, Projection::Orthographic { height: 1.0 });
    let pixels = cam.pixels(9, 9);
    for y in 0..9 {
        for x in 0..9 {
            let Some(p) = kernel.straight(&pixels.ray(x, y)) else { continue };
            let pieces = cut(p, 4, x * 9 + y);
            let one = kernel.march(&pieces, Accumulator::EMPTY, &mut Stats::default());
            let half = kernel.march(&pieces[..2], Accumulator::EMPTY, &mut Stats::default());
            let two = kernel.march(&pieces[2..], half, &mut Stats::default());
            assert_eq!(bits(one.to_array()), bits(two.to_array()));
        }
    }
}

/// A piece rejects what no ray can take.
#[test]
fn a_piece_checks_its_values() {
    let m = glam::Mat3::IDENTITY;
    let v = glam::Vec3::ONE;
    assert!(Piece::new(v, v, v, v, 0.5, (0, 10), m).is_ok());
    assert!(Piece::new(glam::Vec3::NAN, v, v, v, 0.5, (0, 10), m).is_err());
    assert!(Piece::new(v, v, v, v, 0.0, (0, 10), m).is_err());
    assert!(Piece::new(v, v, v, v, 0.5, (10, 9), m).is_err());
    assert!(Piece::new(v, v, v, v, 0.5, (0, i64::MAX), m).is_err());
    let p = Piece::new(v, v, v, v, 0.5, (0, 10), m).unwrap();
    assert!(p.split(0).is_none() && p.split(11).is_none());
    let (a, b) = p.split(4).unwrap();
    assert_eq!((a.samples(), b.samples()), ((0, 3), (4, 10)));
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]

    /// Every interval of a piece starts where the one before ended, the first at the piece's
    /// first sample, and none passes the piece's end: `Empty` and `Dense` end at most one past its
    /// last sample, `Coherent` at it. Pieces cut from rays through random volumes at random
    /// samples, for methods `old` and `new`.
    #[test]
    fn a_pieces_intervals_never_pass_its_end(
        seed in 0u64..1 << 32,
        fill in 0.0f64..0.3,
        az in 0.0f64..360.0,
        el in -80.0f64..80.0,
        at in 0.0f64..1.0,
        new in any::<bool>(),
    ) {
        let dims = [21, 17, 19];
        let n: usize = dims.iter().product();
        let mut x = seed | 1;
        let cells: Vec<u16> = (0..n)
            .map(|_| {
                x ^= x << 13;
                x ^= x >> 7;
                x ^= x << 17;
                if (x % 1000) as f64 / 1000.0 < fill { (x >> 20) as u16 | 1 } else { 0 }
            })
            .collect();
        let opacity = OpacityVolume::from_parts(dims, cells, VoxelColor::ByOpacity { semi: [1.0; 3], opaque: [1.0; 3] });
        let coding = Coding::build(&opacity, Encoder::Taylor, 0.015);
        let v = Volume::from_scalars(dims, Scalars::U8(vec![0; n])).unwrap();
        let method = if new { Method::New } else { Method::Old };
        let settings = RenderSettings { renderer: Renderer::RayCaster(method), ..Default::default() };
        let scene = Scene::new(&opacity, Some(&coding), &v.geometry(), &Placement::default(), &[], &Material::default(), settings)
            .unwrap();
        let kernel = Kernel::new(&scene);
        let cam = Camera::orbit(scene.center(), scene.radius(), az, el, 1.0, Projection::Perspective { fov_y_deg: 40.0 });
        let pixels = cam.pixels(7, 7);
        for y in 0..7 {
            for x in 0..7 {
                let Some(p) = kernel.straight(&pixels.ray(x, y)) else { continue };
                let (a, b) = p.samples();
                let k = a + ((b - a) as f64 * at) as i64;
                let pieces = match p.split(k) { Some((l, r)) => vec![l, r], None => vec![p] };
                for piece in pieces {
                    let walker = kernel.walker(&piece).unwrap();
                    let (first, last) = piece.samples();
                    let mut next = first;
                    for (k, iv) in walker.over(first, last, |k| piece.at(k).0) {
                        prop_assert_eq!(k, next);
                        match iv {
                            Interval::Empty { end } | Interval::Dense { end } => prop_assert!(end > k && end <= last + 1, "{:?} at {} past {}", iv, k, last),
                            Interval::Coherent { end } => prop_assert!(end > k && end <= last, "{:?} at {} past {}", iv, k, last),
                        }
                        next = iv.end();
                    }
                    prop_assert!(next > last);
                }
            }
        }
    }
}

/// A renderer's paths through the whole frame: straight rays cut into pieces give [`render`]'s
/// image bytes (method `old`, every path), and a path function that bends nothing away from the
/// box still gets asked for every pixel.
#[test]
fn rendering_paths_of_pieces_gives_the_render() {
    let v = phantom::shepp_logan(32);
    let opacity = classify(&v, &phantom::default_transfer());
    let coding = Coding::build(&opacity, Encoder::Taylor, 0.015);
    let never = std::sync::atomic::AtomicBool::new(false);
    for (name, simd, packets) in paths() {
        for method in [Method::Reference, Method::Old] {
            let settings = RenderSettings {
                renderer: Renderer::RayCaster(method),
                simd,
                ray: RayCasting { packets, ..RayCasting::default() },
                ..Default::default()
            };
            let scene = Scene::new(
                &opacity,
                Some(&coding),
                &v.geometry(),
                &Placement::default(),
                &[],
                &Material::default(),
                settings,
            )
            .unwrap();
            let cam = Camera::orbit(
                scene.center(),
                scene.radius(),
                120.0,
                -30.0,
                1.0,
                Projection::Perspective { fov_y_deg: 30.0 },
            );
            let (w, h) = (37, 21);
            let frame = render(&scene, &cam, w, h);
            let asked = std::sync::atomic::AtomicUsize::new(0);
            let path = |k: &Kernel, ray: &voxray_core::camera::Ray, out: &mut Vec<Piece>| {
                asked.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                if let Some(p) = k.straight(ray) {
                    let i = (ray.dir.x.to_bits() % 1000) as usize;
                    out.extend(cut(p, 3, i));
                }
            };
            let paths_frame =
                voxray_core::raycast::render_paths(&scene, &cam, (w, h), &path, &|_, _| {}, &never).unwrap().unwrap();
            assert_eq!(asked.into_inner(), w * h);
            assert!(paths_frame.image == frame.image, "{} {name}: the paths' image differs", method.name());
            assert_eq!(paths_frame.stats.rays_hit, frame.stats.rays_hit);
        }
    }
}
