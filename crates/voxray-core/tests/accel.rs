//! Acceleration against its contracts: leaping is bit-exact, intervals keep their contract, the EDC
//! encoders agree with the brute force where their bounds say they must, and coherent rendering
//! and segment integration stay close to the exact integral.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use glam::DVec3;
use proptest::prelude::*;
use voxray_core::accel::edc::brute::{self, Directions};
use voxray_core::accel::intervals::Interval;
use voxray_core::accel::{Coding, Encoder, MAX_DISTANCE, NON_EMPTY};
use voxray_core::camera::{Camera, Placement, Projection, Ray, orbit_direction};
use voxray_core::image::error_percent;
use voxray_core::raycast::{
    Kernel, Method, RayCasting, RenderSettings, Renderer, Scene, SegmentMode, Simd, Stats as RenderStats, render,
};
use voxray_core::shade::{Light, Material};
use voxray_core::transfer::{OPACITY_ONE, OpacityVolume, VoxelColor, classify};
use voxray_core::{Volume, phantom};

fn light() -> Light {
    Light::Directional { towards: orbit_direction(60.0, 50.0).to_array(), color: [1.0; 3] }
}

fn color() -> VoxelColor {
    VoxelColor::ByOpacity { semi: [0.85, 0.55, 0.35], opaque: [1.0, 0.97, 0.9] }
}

/// A sparse random opacity volume: blobs of random opacity in empty space.
fn random_volume(dims: [usize; 3], cells: &[u16]) -> OpacityVolume {
    let n = dims.iter().product::<usize>();
    let op = (0..n).map(|i| cells[i % cells.len()]).collect();
    OpacityVolume::from_parts(dims, op, color())
}

fn scene<'a>(o: &'a OpacityVolume, coding: &'a Coding, settings: RenderSettings) -> Scene<'a> {
    let v = Volume::from_scalars(o.dims(), voxray_core::Scalars::U8(vec![0; o.opacity().len()])).unwrap();
    Scene::new(o, Some(coding), &v.geometry(), &Placement::default(), &[light()], &Material::default(), settings)
        .unwrap()
}

fn settings(method: Method, early_termination: f64) -> RenderSettings {
    RenderSettings { renderer: Renderer::RayCaster(method), early_termination, ..RenderSettings::default() }
}

fn camera(s: &Scene, az: f64, el: f64, perspective: bool) -> Camera {
    let p = if perspective {
        Projection::Perspective { fov_y_deg: 30.0 }
    } else {
        Projection::Orthographic { height: 1.0 }
    };
    Camera::orbit(s.center(), s.radius(), az, el, 1.0, p)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(40))]

    /// Leaping skips only samples of opacity 0, at the positions the reference uses: bit-identical,
    /// for any minimum ordinary run (the extra samples a run takes are exact too).
    #[test]
    fn leaping_is_bit_exact_on_random_volumes(
        dims in (4usize..20, 4usize..20, 4usize..20),
        cells in proptest::collection::vec(prop_oneof![4 => Just(0u16), 1 => 1u16..=65535], 1..200),
        az in 0.0f64..360.0, el in -80.0f64..80.0, perspective in any::<bool>(), ert in prop_oneof![Just(1.0), 0.5f64..0.99],
        dense_run in prop_oneof![Just(1u32), Just(8), 1u32..40],
    ) {
        let o = random_volume([dims.0, dims.1, dims.2], &cells);
        let coding = Coding::build(&o, Encoder::None, 0.015);
        let reference = scene(&o, &coding, settings(Method::Reference, ert));
        let old = scene(&o, &coding, RenderSettings { ray: RayCasting { dense_run: Some(dense_run), ..RayCasting::default() }, ..settings(Method::Old, ert) });
        let cam = camera(&reference, az, el, perspective);
        let (a, b) = (render(&reference, &cam, 24, 20), render(&old, &cam, 24, 20));
        prop_assert!(a.image == b.image, "leaping changed the image");
        prop_assert!(b.stats.samples <= a.stats.samples);
    }

    /// Method `old` runs dense samples through non-empty voxels by their distance to the nearest
    /// empty one, with a fetch per run: with the dissertation's walk (minimum run 1) it takes
    /// exactly the samples of a walk that fetches at every sample in material (the same coding with
    /// every non-empty distance 0), so the same image bytes and sample count, with no more fetches.
    #[test]
    fn dense_runs_take_the_samples_of_a_fetch_per_sample(
        dims in (4usize..20, 4usize..20, 4usize..20),
        cells in proptest::collection::vec(prop_oneof![2 => Just(0u16), 3 => 1u16..=65535], 1..200),
        az in 0.0f64..360.0, el in -80.0f64..80.0, perspective in any::<bool>(), step in prop_oneof![Just(0.5), 0.2f64..1.5],
    ) {
        let o = random_volume([dims.0, dims.1, dims.2], &cells);
        let runs = Coding::build(&o, Encoder::None, 0.015);
        let flat: Vec<u8> = runs.linear_codes().iter().map(|&c| if c & NON_EMPTY != 0 { NON_EMPTY } else { c }).collect();
        let stats = *runs.stats();
        let single = Coding::from_parts(o.dims(), flat, Encoder::None, 0.015, stats).unwrap();
        let settings =
            RenderSettings { renderer: Renderer::RayCaster(Method::Old), early_termination: 1.0, step, ray: RayCasting { dense_run: Some(1), ..RayCasting::default() }, ..RenderSettings::default() };
        let (a, b) = (scene(&o, &runs, settings), scene(&o, &single, settings));
        let cam = camera(&a, az, el, perspective);
        let (a, b) = (render(&a, &cam, 24, 20), render(&b, &cam, 24, 20));
        prop_assert!(a.image == b.image, "dense runs changed the image");
        prop_assert_eq!(a.stats.samples, b.stats.samples);
        prop_assert!(a.stats.fetches <= b.stats.fetches);
    }

    /// On random volumes too, the 26-direction search never finds less coherence than the full one
    /// (its directions are a subset, with the same start rule).
    #[test]
    fn dir26_never_below_brute_on_random_volumes(
        dims in (3usize..9, 3usize..9, 3usize..9),
        cells in proptest::collection::vec(prop_oneof![1 => Just(0u16), 3 => 20000u16..24000], 1..60),
    ) {
        let o = random_volume([dims.0, dims.1, dims.2], &cells);
        let b = coherence(&Coding::build(&o, Encoder::Brute, 0.015));
        let d = coherence(&Coding::build(&o, Encoder::Dir26, 0.015));
        for (i, (bi, di)) in b.iter().zip(&d).enumerate() {
            if let (Some(bi), Some(di)) = (bi, di) {
                prop_assert!(di >= bi, "voxel {}: dir26 {} < brute {}", i, di, bi);
            }
        }
    }

    /// The interval contract, on every ray of a small image (each leaping by its octant's codes):
    /// contiguous, inside the ray's samples, no non-zero sample inside Empty; method `new`'s
    /// ordinary runs no longer than the minimum run (one sample in the dissertation's walk).
    #[test]
    fn intervals_keep_their_contract(
        dims in (3usize..16, 3usize..16, 3usize..16),
        cells in proptest::collection::vec(prop_oneof![3 => Just(0u16), 1 => 1u16..=65535], 1..100),
        az in 0.0f64..360.0, el in -80.0f64..80.0,
        method in prop_oneof![Just(Method::Old), Just(Method::New)],
        dense_run in prop_oneof![Just(1u32), Just(8), 1u32..20],
        shortest_segment in 2u32..7,
    ) {
        let o = random_volume([dims.0, dims.1, dims.2], &cells);
        let coding = Coding::build(&o, Encoder::Taylor, 0.015);
        let s = scene(&o, &coding, RenderSettings { ray: RayCasting { dense_run: Some(dense_run), shortest_segment, ..RayCasting::default() }, ..settings(method, 1.0) });
        let cam = camera(&s, az, el, true);
        let kernel = Kernel::new(&s);
        for (px, py) in (0..9).flat_map(|y| (0..9).map(move |x| (x, y))) {
            let ray: Ray = cam.ray(px, py, 9, 9);
            let Some((k0, k1)) = kernel.range(&ray) else { continue };
            let intervals = kernel.intervals(&ray);
            let mut expect = k0;
            for (k, iv) in &intervals {
                prop_assert_eq!(*k, expect, "intervals must be contiguous");
                match *iv {
                    Interval::Empty { end } => {
                        prop_assert!(end > *k);
                        for j in *k..end.min(k1 + 1) {
                            prop_assert_eq!(kernel.sample_opacity(&ray, j), 0.0, "sample {} inside Empty is not empty", j);
                        }
                        expect = end;
                    }
                    Interval::Coherent { end } => {
                        prop_assert!(method == Method::New);
                        prop_assert!(end >= k + 2 && end <= k1, "coherent segment {}..{} must end inside the volume (last {})", k, end, k1);
                        expect = end;
                    }
                    Interval::Dense { end } => {
                        prop_assert!(end > *k && end <= k1 + 1, "dense run {}..{} must stay inside the volume (last {})", k, end, k1);
                        prop_assert!(
                            method == Method::Old || end - k <= dense_run as i64,
                            "method new's ordinary run {}..{} is longer than the minimum run {}", k, end, dense_run
                        );
                        expect = end;
                    }
                }
            }
            prop_assert!(expect > k1, "intervals stop at {} before the last sample {}", expect, k1);
        }
    }
}

/// Three small blobs far apart in a 70 × 62 × 52 volume, so that most blocks of cells are empty.
fn sparse_blobs() -> OpacityVolume {
    let dims = [70, 62, 52];
    let blobs =
        [(DVec3::new(9.0, 10.0, 8.0), 3.5), (DVec3::new(58.0, 50.0, 41.0), 4.0), (DVec3::new(52.0, 12.0, 40.0), 2.5)];
    let mut op = Vec::with_capacity(dims.iter().product());
    for z in 0..dims[2] {
        for y in 0..dims[1] {
            for x in 0..dims[0] {
                let p = DVec3::new(x as f64, y as f64, z as f64);
                let a = blobs.iter().map(|&(c, r)| (1.0 - p.distance(c) / r).max(0.0)).fold(0.0, f64::max);
                op.push((a * 0.6 * OPACITY_ONE as f64) as u16);
            }
        }
    }
    OpacityVolume::from_parts(dims, op, color())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    /// The rays the occupancy footprint leaves out meet only opacity 0: with it on, methods `old`
    /// and `new` give the bytes and samples they give with it off, for any view — the eye far,
    /// near, or inside the volume (where there is no footprint to take) — and cast no more rays.
    #[test]
    fn the_occupancy_footprint_changes_no_pixel(
        az in 0.0f64..360.0, el in -80.0f64..80.0, perspective in any::<bool>(), zoom in 0.5f64..6.0,
        new in any::<bool>(), ert in prop_oneof![Just(1.0), 0.3f64..0.99],
    ) {
        let o = sparse_blobs();
        let coding = Coding::build(&o, Encoder::Taylor, 0.015);
        let method = if new { Method::New } else { Method::Old };
        let on = scene(&o, &coding, settings(method, ert));
        let off = scene(&o, &coding, RenderSettings { ray: RayCasting { occupancy: false, ..RayCasting::default() }, ..settings(method, ert) });
        let p = if perspective { Projection::Perspective { fov_y_deg: 30.0 } } else { Projection::Orthographic { height: 1.0 } };
        let cam = Camera::orbit(on.center(), on.radius(), az, el, zoom, p);
        let (a, b) = (render(&on, &cam, 120, 100), render(&off, &cam, 120, 100));
        prop_assert!(a.image == b.image, "the occupancy footprint changed the image");
        prop_assert_eq!(a.stats.samples, b.stats.samples);
        prop_assert!(a.stats.rays_hit <= b.stats.rays_hit);
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    /// Leaping by the octant's codes (how far ahead of a cell space is empty) takes the samples of
    /// leaping by the distance to material, so the same bytes and statistics but the fetches, for
    /// any view (inside the volume too, where groups of rays straddle octants) and either method,
    /// on random volumes and the blobs; the SIMD paths and the scalar one alike.
    #[test]
    fn octant_leaps_change_no_pixel(
        az in 0.0f64..360.0, el in -80.0f64..80.0, perspective in any::<bool>(), zoom in 0.3f64..6.0,
        new in any::<bool>(), ert in prop_oneof![Just(1.0), 0.3f64..0.99], blobs in any::<bool>(),
        dims in (4usize..24, 4usize..24, 4usize..24),
        cells in proptest::collection::vec(prop_oneof![6 => Just(0u16), 1 => 1u16..=65535], 1..300),
        simd in prop_oneof![Just(Simd::Auto), Just(Simd::Scalar), Just(Simd::Avx2)],
    ) {
        let o = if blobs { sparse_blobs() } else { random_volume([dims.0, dims.1, dims.2], &cells) };
        let coding = Coding::build(&o, Encoder::Taylor, 0.015);
        let method = if new { Method::New } else { Method::Old };
        let on = scene(&o, &coding, RenderSettings { simd, ..settings(method, ert) });
        let off = scene(&o, &coding, RenderSettings { simd, ray: RayCasting { octant_leaps: false, ..RayCasting::default() }, ..settings(method, ert) });
        let p = if perspective { Projection::Perspective { fov_y_deg: 50.0 } } else { Projection::Orthographic { height: 1.0 } };
        let cam = Camera::orbit(on.center(), on.radius(), az, el, zoom, p);
        let (a, b) = (render(&on, &cam, 60, 50), render(&off, &cam, 60, 50));
        prop_assert!(a.image == b.image, "octant leaps changed the image");
        prop_assert_eq!(
            RenderStats { fetches: 0, time_ms: 0.0, ..a.stats },
            RenderStats { fetches: 0, time_ms: 0.0, ..b.stats }
        );
    }
}

/// And they leap further: from outside, across the blobs' empty space, in fewer fetches; the walk
/// uses the octant of each group's rays only (a view from every octant).
#[test]
fn octant_leaps_take_fewer_fetches() {
    let o = sparse_blobs();
    let coding = Coding::build(&o, Encoder::Taylor, 0.015);
    for method in [Method::Old, Method::New] {
        for (az, el) in [(30.0, 20.0), (120.0, 35.0), (210.0, -25.0), (300.0, -40.0)] {
            let on = scene(&o, &coding, settings(method, 0.95));
            let off = scene(
                &o,
                &coding,
                RenderSettings {
                    ray: RayCasting { octant_leaps: false, ..RayCasting::default() },
                    ..settings(method, 0.95)
                },
            );
            let cam = camera(&on, az, el, true);
            let (a, b) = (render(&on, &cam, 64, 64), render(&off, &cam, 64, 64));
            assert_eq!(a.image, b.image);
            assert!(
                a.stats.fetches * 10 < b.stats.fetches * 8,
                "{} at ({az}, {el}): {} fetches with octant leaps, {} without",
                method.name(),
                a.stats.fetches,
                b.stats.fetches
            );
        }
    }
    assert!(coding.octants_made() == 4, "{} octants made", coding.octants_made());
}

/// And it does leave rays out: from outside, most of the box's rays pass between the blobs.
#[test]
fn the_occupancy_footprint_leaves_out_rays_that_meet_nothing() {
    let o = sparse_blobs();
    let coding = Coding::build(&o, Encoder::Taylor, 0.015);
    for method in [Method::Old, Method::New] {
        let on = scene(&o, &coding, settings(method, 0.95));
        let off = scene(
            &o,
            &coding,
            RenderSettings { ray: RayCasting { occupancy: false, ..RayCasting::default() }, ..settings(method, 0.95) },
        );
        let cam = camera(&on, 30.0, 20.0, true);
        let (a, b) = (render(&on, &cam, 64, 64), render(&off, &cam, 64, 64));
        assert_eq!(a.image, b.image);
        assert!(
            a.stats.rays_hit * 2 < b.stats.rays_hit,
            "{}: {} rays cast of the {} that meet the box",
            method.name(),
            a.stats.rays_hit,
            b.stats.rays_hit
        );
        // The reference takes every sample of every ray: no footprint.
        let r = scene(&o, &coding, settings(Method::Reference, 0.95));
        assert_eq!(render(&r, &cam, 64, 64).stats.rays_hit, b.stats.rays_hit);
    }
}

#[test]
fn leaping_is_bit_exact_on_the_phantom() {
    let v = phantom::shepp_logan(64);
    let o = classify(&v, &phantom::default_transfer());
    let coding = Coding::build(&o, Encoder::None, 0.015);
    for ert in [0.95, 1.0] {
        let r = scene(&o, &coding, settings(Method::Reference, ert));
        let l = scene(&o, &coding, settings(Method::Old, ert));
        let cam = camera(&r, 30.0, 20.0, true);
        let (a, b) = (render(&r, &cam, 64, 64), render(&l, &cam, 64, 64));
        assert_eq!(a.image, b.image);
        assert!(b.stats.samples < a.stats.samples / 2, "leaping should skip most samples");
    }
}

/// A smooth opacity field: a soft ball with a quadratic edge, plus a linear ramp.
fn smooth_volume(n: usize) -> OpacityVolume {
    let c = (n as f64 - 1.0) / 2.0;
    let op = (0..n * n * n)
        .map(|i| {
            let p = DVec3::new((i % n) as f64, ((i / n) % n) as f64, (i / (n * n)) as f64);
            let d = p.distance(DVec3::splat(c)) / c;
            let a = if d < 0.9 { 0.05 + 0.25 * (1.0 - d * d) + 0.02 * p.x / n as f64 } else { 0.0 };
            (a * OPACITY_ONE as f64) as u16
        })
        .collect();
    OpacityVolume::from_parts([n, n, n], op, color())
}

fn coherence(c: &Coding) -> Vec<Option<u8>> {
    c.linear_codes().iter().map(|&k| (k & NON_EMPTY != 0).then_some(k & MAX_DISTANCE)).collect()
}

/// Trilinear opacity of a voxel field at an index-space point (clamped).
fn trilinear(o: &OpacityVolume, p: DVec3) -> f64 {
    let d = o.dims();
    let at = |x: i64, y: i64, z: i64| {
        let c = |v: i64, n: usize| v.clamp(0, n as i64 - 1) as usize;
        o.opacity()[c(x, d[0]) + d[0] * (c(y, d[1]) + d[1] * c(z, d[2]))] as f64 / OPACITY_ONE as f64
    };
    let b = p.floor();
    let f = p - b;
    let (x, y, z) = (b.x as i64, b.y as i64, b.z as i64);
    let mut s = 0.0;
    for k in 0..8 {
        let (dx, dy, dz) = (k & 1, (k >> 1) & 1, (k >> 2) & 1);
        let w = (if dx == 1 { f.x } else { 1.0 - f.x })
            * (if dy == 1 { f.y } else { 1.0 - f.y })
            * (if dz == 1 { f.z } else { 1.0 - f.z });
        s += w * at(x + dx as i64, y + dy as i64, z + dz as i64);
    }
    s
}

/// The Taylor bound's measure along a straight line: ∫|f − chord| over `d` voxels of chessboard
/// travel, by the midpoint rule at 0.25-voxel steps.
fn line_error(o: &OpacityVolume, a: DVec3, u: DVec3, d: f64) -> f64 {
    let (f0, f1) = (trilinear(o, a), trilinear(o, a + u * d));
    let steps = (d / 0.25).round() as usize;
    (0..steps)
        .map(|i| {
            let s = (i as f64 + 0.5) * 0.25;
            (trilinear(o, a + u * s) - (f0 + (f1 - f0) * s / d)).abs() * 0.25
        })
        .sum()
}

#[test]
fn taylor_linearisation_error_along_random_rays_stays_under_the_bound() {
    let bound = 0.015;
    let o = smooth_volume(24);
    let c = Coding::build(&o, Encoder::Taylor, bound);
    let dims = o.dims();
    let mut rng = 0x2545F4914F6CDD1Du64;
    let mut next = || {
        rng ^= rng << 13;
        rng ^= rng >> 7;
        rng ^= rng << 17;
        (rng >> 11) as f64 / (1u64 << 53) as f64
    };
    let (mut checked, mut worst) = (0, 0.0f64);
    for (i, d) in coherence(&c).iter().enumerate() {
        let Some(d) = *d else { continue };
        if d < 1 {
            continue;
        }
        let a = DVec3::new((i % dims[0]) as f64, ((i / dims[0]) % dims[1]) as f64, (i / (dims[0] * dims[1])) as f64);
        for _ in 0..4 {
            let u = DVec3::new(next() * 2.0 - 1.0, next() * 2.0 - 1.0, next() * 2.0 - 1.0);
            let u = u / u.abs().max_element();
            let err = line_error(&o, a, u, d as f64);
            worst = worst.max(err);
            checked += 1;
            assert!(err <= bound, "voxel {i}: distance {d} along {u:?} errs {err:.5} > {bound}");
        }
    }
    assert!(checked > 1000, "only {checked} rays checked");
    assert!(worst > 0.0);
    assert!(c.stats().avg_coherence > 0.5, "the ball should be coherent: {}", c.stats().avg_coherence);
}

#[test]
fn dir26_is_never_shorter_than_the_brute_force_and_taylor_exceeds_it_only_for_the_staircase() {
    let bound = 0.015;
    let o = smooth_volume(14);
    let dims = o.dims();
    let b = coherence(&Coding::build(&o, Encoder::Brute, bound));
    let d26 = coherence(&Coding::build(&o, Encoder::Dir26, bound));
    let t = coherence(&Coding::build(&o, Encoder::Taylor, bound));
    let (mut exceed, mut total) = (0, 0);
    for i in 0..b.len() {
        let (Some(bi), Some(di), Some(ti)) = (b[i], d26[i], t[i]) else { continue };
        total += 1;
        assert!(di >= bi, "voxel {i}: dir26 {di} < brute {bi}");
        if ti > bi {
            exceed += 1;
            // The bound guarantees straight lines of the trilinear field; the brute force measures
            // a 6-connected staircase that also feels the gradient. Along every box direction the
            // straight line must pass at Taylor's distance.
            let a =
                DVec3::new((i % dims[0]) as f64, ((i / dims[0]) % dims[1]) as f64, (i / (dims[0] * dims[1])) as f64);
            let d = ti as i64;
            for dz in -d..=d {
                for dy in -d..=d {
                    for dx in -d..=d {
                        if dx.abs().max(dy.abs()).max(dz.abs()) != d {
                            continue;
                        }
                        let u = DVec3::new(dx as f64, dy as f64, dz as f64) / d as f64;
                        let err = line_error(&o, a, u, d as f64);
                        assert!(
                            err <= bound,
                            "voxel {i}: Taylor {ti} > brute {bi} and the line ({dx},{dy},{dz}) errs {err}"
                        );
                    }
                }
            }
        }
    }
    assert!(total > 500);
    eprintln!("Taylor exceeds brute at {exceed} of {total} voxels, each explained by the staircase");
}

#[test]
fn brute_force_sees_a_thin_structure_that_dir26_misses() {
    // Fig. 4.23: a homogeneous block with one small bright speck at (5, 2, 0) from the centre voxel:
    // on the surface of the cube of half-edge 5, but on none of the 26 axis and diagonal directions.
    let n = 15;
    let c = 7usize;
    let op: Vec<u16> = (0..n * n * n)
        .map(|i| if (i % n, (i / n) % n, i / (n * n)) == (c + 5, c + 2, c) { 60000 } else { 20000 })
        .collect();
    let o = OpacityVolume::from_parts([n, n, n], op, color());
    assert!(!brute::passes(&o, [c, c, c], 5, 0.015, Directions::All), "every direction must see the speck");
    assert!(brute::passes(&o, [c, c, c], 5, 0.015, Directions::Axes26), "26 directions miss it");
    assert!(brute::passes(&o, [c, c, c], 4, 0.015, Directions::All), "nothing within distance 4");
}

#[test]
fn coherent_rendering_error_vanishes_with_the_bound_and_grows_with_it() {
    let v = phantom::shepp_logan(64);
    let o = classify(&v, &phantom::default_transfer());
    let probe = Coding::build(&o, Encoder::None, 0.0);
    let exact = scene(&o, &probe, settings(Method::Reference, 1.0));
    let cam = camera(&exact, 30.0, 20.0, true);
    let reference = render(&exact, &cam, 64, 64);
    let mut last = -1.0;
    for bound in [1e-7, 0.005, 0.015] {
        let coding = Coding::build(&o, Encoder::Taylor, bound);
        for segments in [SegmentMode::Loop, SegmentMode::Integrate] {
            let s = scene(
                &o,
                &coding,
                RenderSettings { ray: RayCasting { segments, ..RayCasting::default() }, ..settings(Method::New, 1.0) },
            );
            let f = render(&s, &cam, 64, 64);
            let err = error_percent(&reference.image, &f.image);
            if bound < 1e-6 {
                // Only exactly homogeneous voxels stay coherent.
                assert!(err < 0.05, "{segments:?} at a vanishing bound: error {err:.4} %");
            } else {
                assert!(err < 5.0, "{segments:?} at bound {bound}: error {err:.3} % against the exact integral");
                assert!(f.stats.segments > 0 && f.stats.samples < reference.stats.samples);
            }
            if segments == SegmentMode::Loop {
                assert!(err >= last, "error must not shrink as the bound grows: {err} after {last}");
                last = err;
            }
        }
    }
}

/// Method `new` takes the segments `shortest_segment` asks for: fewer the more samples they must
/// span, none shorter (every coherent interval not trimmed at the volume's exit spans at least
/// that many samples), with colour by opacity and per voxel alike.
#[test]
fn segments_span_the_fewest_samples_asked_for() {
    let by_opacity = smooth_volume(28);
    let n = by_opacity.opacity().len();
    let rgb = VoxelColor::PerVoxel((0..n).map(|i| [(i * 37 % 256) as u8, (i * 91 % 256) as u8, 90, 0]).collect());
    let per_voxel = OpacityVolume::from_parts(by_opacity.dims(), by_opacity.opacity().to_vec(), rgb);
    for o in [&by_opacity, &per_voxel] {
        let coding = Coding::build(o, Encoder::Taylor, 0.05);
        let mut segments = Vec::new();
        for m in [2, 4, 6] {
            let s = scene(
                o,
                &coding,
                RenderSettings {
                    ray: RayCasting { shortest_segment: m, ..RayCasting::default() },
                    ..settings(Method::New, 1.0)
                },
            );
            let cam = camera(&s, 30.0, 20.0, true);
            segments.push(render(&s, &cam, 40, 40).stats.segments);
            let kernel = Kernel::new(&s);
            for (px, py) in (0..12).flat_map(|y| (0..12).map(move |x| (x, y))) {
                let ray: Ray = cam.ray(px, py, 12, 12);
                let Some((_, k1)) = kernel.range(&ray) else { continue };
                for (k, iv) in kernel.intervals(&ray) {
                    if let Interval::Coherent { end } = iv
                        && end < k1
                    {
                        assert!(end - k >= m as i64, "a segment {k}..{end} where {m} samples were asked for");
                    }
                }
            }
        }
        assert!(segments[2] > 0, "no segment of 6 samples on the smooth volume");
        assert!(segments.windows(2).all(|w| w[0] > w[1]), "segments by the fewest samples: {segments:?}");
    }
}

#[test]
fn segment_integration_matches_the_sub_sample_loop() {
    // Closed form and loop composite the same linear segments; they differ by the quadrature
    // (Simpson on 4 panels vs a left Riemann sum of sub-samples): stated tolerance 1.5 % (eq. 4.2).
    let v = phantom::shepp_logan(64);
    let o = classify(&v, &phantom::default_transfer());
    let coding = Coding::build(&o, Encoder::Taylor, 0.015);
    let mk = |segments| {
        scene(
            &o,
            &coding,
            RenderSettings { ray: RayCasting { segments, ..RayCasting::default() }, ..settings(Method::New, 0.95) },
        )
    };
    let (l, i) = (mk(SegmentMode::Loop), mk(SegmentMode::Integrate));
    let cam = camera(&l, 30.0, 20.0, true);
    let (a, b) = (render(&l, &cam, 64, 64), render(&i, &cam, 64, 64));
    let err = error_percent(&a.image, &b.image);
    assert!(err < 1.5, "integrate vs loop: {err:.3} %");
    assert_eq!(a.stats.samples, b.stats.samples, "both take the same samples");
}
