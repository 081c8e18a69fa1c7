//! The kernel's parts against each other: lanes against the scalar sample and set-up, and the
//! accumulator's floor.

#![allow(clippy::unwrap_used)]
use super::*;
use crate::camera::Placement;
use crate::raycast::lanes::{Batch, HALF};
use crate::raycast::lanes::{LOCATE, Located};
use crate::raycast::path::OPAQUE_BELOW;
use crate::shade::{Light, Material};
use crate::transfer::OpacityVolume;
use glam::Vec3A;

/// The transparency falls to exactly 0, never into the subnormals, and then nothing more is
/// added; above [`OPAQUE_BELOW`] it is the plain product.
#[test]
fn transparency_goes_to_zero_not_into_the_subnormals() {
    let mut acc = Accumulator::EMPTY;
    let mut product = 1.0f32;
    for _ in 0..200 {
        acc.add_shaded(0.5, Vec3A::ONE);
        product *= 0.5;
        let t = acc.transparency;
        assert!(t == 0.0 || t.is_normal(), "{t:e}");
        assert_eq!(t, if product < OPAQUE_BELOW { 0.0 } else { product });
    }
    let before = acc.color;
    acc.add_shaded(0.9, Vec3A::ONE);
    assert_eq!((acc.color, acc.transparency), (before, 0.0));
}

/// The rays' setup in AVX-512 lanes has the scalar setup's bits: sample ranges, lines and
/// walker terms, for rays through, along the faces of, beside and parallel to the axes of a
/// placed volume (rotated, anisotropic), every count of rays a call takes.
#[test]
fn located_in_lanes_as_one_at_a_time() {
    if !Simd::Avx512.available() {
        eprintln!("skipped: this CPU has no AVX-512");
        return;
    }
    let dims = [9, 6, 13];
    let n: usize = dims.iter().product();
    let o = OpacityVolume::from_parts(dims, vec![1000; n], VoxelColor::ByOpacity { semi: [1.0; 3], opaque: [1.0; 3] });
    let v = crate::Volume::from_scalars(dims, crate::Scalars::U8(vec![0; n])).unwrap();
    let mut geometry = v.geometry();
    geometry.world_from_index = glam::DMat3::from_diagonal(glam::DVec3::new(0.7, 1.3, 0.9));
    geometry.origin = glam::DVec3::new(-3.0, 2.0, 1.0);
    let placement = Placement { rotate_deg: [20.0, -35.0, 50.0], ..Placement::default() };
    let mut x = 12345u32;
    let mut rnd = move || {
        x ^= x << 13;
        x ^= x >> 17;
        x ^= x << 5;
        x as f64 / u32::MAX as f64
    };
    for rotated in [false, true] {
        let place = if rotated { placement } else { Placement::default() };
        let settings = super::super::RenderSettings { simd: Simd::Avx512, ..super::super::RenderSettings::reference() };
        let scene = Scene::new(&o, None, &geometry, &place, &[], &Material::default(), settings).unwrap();
        let k = Kernel::new(&scene);
        let c = scene.center();
        let r = scene.radius();
        let mut rays = Vec::new();
        for i in 0..2000 {
            let origin = c + glam::DVec3::new(rnd() - 0.5, rnd() - 0.5, rnd() - 0.5) * (4.0 * r);
            let target = c + glam::DVec3::new(rnd() - 0.5, rnd() - 0.5, rnd() - 0.5) * (1.5 * r);
            let mut dir = (target - origin).normalize();
            // Some directions along the axes and the box's faces.
            match i % 7 {
                0 => dir = glam::DVec3::new(dir.x, 0.0, 0.0).normalize_or(glam::DVec3::X),
                1 => dir = glam::DVec3::new(0.0, dir.y, dir.z).normalize_or(glam::DVec3::Y),
                _ => {}
            }
            rays.push(Ray { origin, dir, t_near: if i % 5 == 0 { rnd() * r } else { 0.0 }, t_far: f64::INFINITY });
        }
        let (mut hits, mut lanes) = (0, [None; LOCATE]);
        for count in 1..=LOCATE {
            for chunk in rays.chunks(count) {
                // SAFETY: AVX-512 is available (checked above).
                let avx512 = k.path.and_then(crate::raycast::lanes::LanePath::avx512).unwrap();
                crate::raycast::lanes::locate_rays(avx512, &k.index_from_scene, k.extent, k.step, chunk, &mut lanes);
                for (ray, got) in chunk.iter().zip(&lanes) {
                    let want = k.locate(ray).map(|(k0, k1, line)| (k0, k1, line, Walker::terms(line.d * line.step)));
                    let bits = |l: &Located| {
                        l.map(|(k0, k1, line, t)| {
                            let f = |v: Vec3| v.to_array().map(f32::to_bits);
                            (
                                k0,
                                k1,
                                [f(line.o), f(line.d), f(line.o_scene), f(line.d_scene)],
                                line.step.to_bits(),
                                t.along.map(f32::to_bits),
                                t.down,
                                t.per_voxel,
                                t.margin,
                            )
                        })
                    };
                    assert_eq!(bits(got), bits(&want), "ray {ray:?}");
                    hits += want.is_some() as usize;
                }
            }
        }
        assert!(hits > 2000 && hits < 2000 * LOCATE, "{hits} rays hit");
    }
}

/// Each lane of each SIMD path equals the scalar sample field by field, at random positions
/// (inside, on and beyond the border) of a random volume.
#[test]
fn lanes_equal_the_scalar_sample() {
    let dims = [6, 5, 7];
    let n: usize = dims.iter().product();
    let mut x = 987654321u32;
    let mut rnd = move || {
        x ^= x << 13;
        x ^= x >> 17;
        x ^= x << 5;
        x
    };
    let op: Vec<u16> = (0..n).map(|_| if rnd() % 3 == 0 { 0 } else { (rnd() % 65536) as u16 }).collect();
    let o =
        OpacityVolume::from_parts(dims, op, VoxelColor::ByOpacity { semi: [0.2, 0.4, 0.6], opaque: [1.0, 0.9, 0.8] });
    let v = crate::Volume::from_scalars(dims, crate::Scalars::U8(vec![0; n])).unwrap();
    let lights = [
        Light::Directional { towards: [0.3, 0.5, 0.8], color: [1.0, 0.9, 0.8] },
        Light::Point { position: [0.3, -0.8, 1.5], color: [0.5, 0.6, 0.7], reference_distance: 0.0 },
    ];
    for simd in [Simd::Avx2, Simd::Avx512] {
        if !simd.available() {
            continue;
        }
        let settings = super::super::RenderSettings { simd, ..super::super::RenderSettings::reference() };
        let scene = Scene::new(&o, None, &v.geometry(), &Placement::default(), &lights, &Material::default(), settings)
            .unwrap();
        let k = Kernel::new(&scene);
        assert_eq!(k.simd(), simd);
        let mut unit = || Vec3::new(rnd() as f32, rnd() as f32, rnd() as f32) / u32::MAX as f32;
        for round in 0..450 {
            // Random lines through and around the volume, their samples scattered along them:
            // one ray's batch, two rays' halves evaluated together (every third round), or
            // two rays' batches joined (AVX-512, every third round from the second: the first
            // of 9 to 16 samples, so that lanes may stay empty below 16, the second a dense run
            // of 1 to 16).
            let mut line = || RayLine {
                o: unit() * 8.0 - 0.5,
                d: unit() - 0.5,
                o_scene: unit(),
                d_scene: (unit() - 0.5).normalize(),
                step: 0.5 + unit().x,
            };
            let mut s = Scratch::default();
            s.batch.start(line());
            // (The kernel joins batches only with AVX-512.)
            let (paired, joined) = (round % 3 == 0, round % 3 == 1 && simd == Simd::Avx512);
            let mut other = Batch::default();
            other.start(line());
            let first = if joined { 9 + ((unit().x * 8.0) as usize).min(7) } else { LANES };
            for i in 0..first {
                let k = (unit().x * 24.0) as i64 - 12;
                if paired && i >= HALF {
                    other.push(k)
                } else {
                    s.batch.push(k)
                };
            }
            let mine = s.batch.clone();
            if paired {
                s.batch.pair(&other);
            }
            let mut lanes: Vec<usize> = (0..first).collect();
            if joined {
                let from = (unit().x * 24.0) as i64 - 12;
                let n = 1 + ((unit().x * LANES as f32) as i64).min(LANES as i64 - 1);
                other.push_run(from, from + n);
                assert_eq!((other.n, other.active), (n as usize, (1u32 << n) - 1));
                assert!((0..n as usize).all(|i| other.k[i] == (from + i as i64) as f32));
                s.batch.join(&other);
                assert_eq!(s.batch.active, ((1u32 << first) - 1) | ((1u32 << n) - 1) << LANES);
                lanes.extend(LANES..LANES + n as usize);
            }
            k.evaluate(&s.batch, &mut s.out);
            for i in lanes {
                // Each lane as its own ray's batch holds it, before they were put together.
                let (batch, j) = match i {
                    _ if paired && i >= HALF => (&other, i - HALF),
                    _ if joined && i >= LANES => (&other, i - LANES),
                    _ => (&mine, i),
                };
                let (p, pos) = batch.at(j);
                let view = -batch.line(j).d_scene;
                let want = k.sample(p, pos, view, &k.gradient_to_scene);
                let got = Sample::get(&s.out, i);
                assert_eq!(got.alpha.to_bits(), want.alpha.to_bits(), "{} alpha at {p}", simd.name());
                assert_eq!(got.shading, want.shading, "{} shading at {p}", simd.name());
                assert_eq!(got.color, want.color, "{} colour at {p}", simd.name());
            }
        }
    }
}
