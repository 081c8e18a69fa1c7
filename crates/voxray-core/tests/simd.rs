//! The SIMD sample lanes against the scalar kernel: every path this CPU has, with rays in packets
//! (a ray a lane) and in batches (a ray's samples in the lanes), gives the same image bytes and the
//! same sample counts as `Simd::Scalar` (which casts rays one sample at a time), for every method,
//! both projections, point and directional lights, colour by opacity and per voxel, and volumes
//! small enough that many samples fall in border cells (whose gradient the lanes take from the six
//! clamped taps, as the scalar sampler does).

#![allow(clippy::unwrap_used, clippy::expect_used)]

use proptest::prelude::*;
use voxray_core::accel::{Coding, Encoder};
use voxray_core::camera::{Camera, Placement, Projection, orbit_direction};
use voxray_core::raycast::{Frame, Kernel, Method, RayCasting, RenderSettings, Renderer, Scene, Simd, render};
use voxray_core::shade::{Light, Material};
use voxray_core::transfer::{OpacityVolume, VoxelColor, classify};
use voxray_core::{Scalars, Volume, phantom};

/// The SIMD paths this CPU runs; the ones it lacks are named once on stderr.
fn simd_paths() -> Vec<Simd> {
    let paths: Vec<Simd> = [Simd::Avx2, Simd::Avx512].into_iter().filter(|s| s.available()).collect();
    for s in [Simd::Avx2, Simd::Avx512] {
        if !s.available() {
            eprintln!("skipping the {} path: this CPU does not have it", s.name());
        }
    }
    paths
}

fn lights(point: bool) -> Vec<Light> {
    let mut l = vec![Light::Directional { towards: orbit_direction(60.0, 50.0).to_array(), color: [1.0, 0.9, 0.8] }];
    if point {
        l.push(Light::Point { position: [0.3, -0.8, 1.5], color: [0.5, 0.6, 0.7], reference_distance: 0.0 });
    }
    l
}

struct Case {
    opacity: OpacityVolume,
    coding: Coding,
    point_light: bool,
    shininess: f64,
}

impl Case {
    fn render(&self, settings: RenderSettings, az: f64, el: f64, perspective: bool, size: (usize, usize)) -> Frame {
        let d = self.opacity.dims();
        let v = Volume::from_scalars(d, Scalars::U8(vec![0; d.iter().product()])).unwrap();
        let material = Material { shininess: self.shininess, ..Material::default() };
        let scene = Scene::new(
            &self.opacity,
            Some(&self.coding),
            &v.geometry(),
            &Placement::default(),
            &lights(self.point_light),
            &material,
            settings,
        )
        .unwrap();
        let p = if perspective {
            Projection::Perspective { fov_y_deg: 35.0 }
        } else {
            Projection::Orthographic { height: 1.0 }
        };
        let cam = Camera::orbit(scene.center(), scene.radius(), az, el, 1.0, p);
        render(&scene, &cam, size.0, size.1)
    }

    /// Renders with every path, rays in packets and in batches; each must equal the scalar frame
    /// exactly.
    fn check(&self, base: RenderSettings, az: f64, el: f64, perspective: bool) -> Result<(), TestCaseError> {
        let size = (23, 19);
        let scalar = self.render(RenderSettings { simd: Simd::Scalar, ..base }, az, el, perspective, size);
        let mut packet_fetches = None;
        for (simd, packets) in simd_paths().into_iter().flat_map(|s| [(s, true), (s, false)]) {
            let f = self.render(
                RenderSettings { simd, ray: RayCasting { packets, ..base.ray }, ..base },
                az,
                el,
                perspective,
                size,
            );
            let name = format!("{}{}", simd.name(), if packets { "" } else { " (batches)" });
            prop_assert!(f.image == scalar.image, "{name} image differs from scalar");
            // Time, and what the batched walk does ahead of an early termination, differ by path;
            // without early termination the batches' walks are the scalar one, fetches too (the
            // lanes leap as far as the scalar walker). The packets' walker lanes leap by the
            // bricks' corner codes where they are set: the same samples, other fetches, the same
            // on every path that casts packets.
            let ert = base.early_termination < 1.0;
            let strip = |mut s: voxray_core::raycast::Stats| {
                s.time_ms = 0.0;
                s.evaluated = 0;
                if ert || packets {
                    s.fetches = 0;
                }
                s
            };
            prop_assert_eq!(strip(f.stats), strip(scalar.stats), "{} statistics differ", name);
            if packets && !ert {
                let (fetches, first) = packet_fetches.get_or_insert((f.stats.fetches, name.clone()));
                prop_assert_eq!(f.stats.fetches, *fetches, "{} fetches differ from {}'s", name, first);
            }
        }
        Ok(())
    }
}

fn random_case(dims: [usize; 3], cells: &[u16], per_voxel: bool, point_light: bool, shininess: f64) -> Case {
    let n: usize = dims.iter().product();
    let op: Vec<u16> = (0..n).map(|i| cells[i % cells.len()]).collect();
    let color = if per_voxel {
        VoxelColor::PerVoxel(
            (0..n).map(|i| [(i * 37 % 256) as u8, (i * 91 % 256) as u8, (i * 13 % 256) as u8, 0]).collect(),
        )
    } else {
        VoxelColor::ByOpacity { semi: [0.85, 0.55, 0.35], opaque: [1.0, 0.97, 0.9] }
    };
    let opacity = OpacityVolume::from_parts(dims, op, color);
    let coding = Coding::build(&opacity, Encoder::Taylor, 0.015);
    Case { opacity, coding, point_light, shininess }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    #[test]
    fn every_simd_path_gives_the_scalar_bytes_on_random_volumes(
        dims in (4usize..18, 4usize..18, 4usize..18),
        cells in proptest::collection::vec(prop_oneof![3 => Just(0u16), 1 => 1u16..=65535], 1..120),
        method in prop_oneof![Just(Method::Reference), Just(Method::Old), Just(Method::New)],
        ert in prop_oneof![Just(1.0), 0.3f64..0.99],
        step in prop_oneof![Just(0.5), 0.2f64..1.5],
        per_voxel in any::<bool>(), point_light in any::<bool>(), perspective in any::<bool>(),
        shininess in prop_oneof![Just(20.0f64), (0u32..64).prop_map(f64::from), 1.0f64..30.0],
        az in 0.0f64..360.0, el in -80.0f64..80.0, dense_run in prop_oneof![Just(1u32), Just(8), 1u32..24],
        shortest_segment in 2u32..7,
    ) {
        let case = random_case([dims.0, dims.1, dims.2], &cells, per_voxel, point_light, shininess);
        let base =
            RenderSettings { renderer: Renderer::RayCaster(method), early_termination: ert, step, ray: RayCasting { dense_run: Some(dense_run), shortest_segment, ..RayCasting::default() }, ..RenderSettings::default() };
        case.check(base, az, el, perspective)?;
    }
}

/// A batch that fills up inside a dense run (method `old` with the dissertation's walk, a minimum
/// run of 1: sparse faint voxels make runs of three samples, and one crosses a batch's end)
/// continues the run in the next batch instead of fetching an interval afresh in its middle, which
/// took an extra sample where the one-at-a-time loop sees an empty interval.
#[test]
fn a_batch_filled_inside_a_dense_run_continues_it() {
    let case = random_case([11, 13, 13], &[0, 0, 0, 0, 0, 0, 0, 1, 0], false, false, 20.0);
    let base = RenderSettings {
        renderer: Renderer::RayCaster(Method::Old),
        early_termination: 1.0,
        step: 0.5,
        ray: RayCasting { dense_run: Some(1), ..RayCasting::default() },
        ..RenderSettings::default()
    };
    case.check(base, 140.05475695632984, 31.78594373375761, false).unwrap();
}

/// A smooth, realistic volume: the classified Shepp–Logan phantom, every method, with and without
/// early termination, for a few views.
#[test]
fn every_simd_path_gives_the_scalar_bytes_on_the_phantom() {
    let v = phantom::shepp_logan(48);
    let opacity = classify(&v, &phantom::default_transfer());
    let coding = Coding::build(&opacity, Encoder::Taylor, 0.015);
    let case = Case { opacity, coding, point_light: true, shininess: 20.0 };
    for method in Method::ALL {
        for ert in [0.95, 1.0] {
            for (az, el) in [(30.0, 20.0), (200.0, -45.0)] {
                let base = RenderSettings {
                    renderer: Renderer::RayCaster(method),
                    early_termination: ert,
                    ..RenderSettings::default()
                };
                case.check(base, az, el, az > 100.0).unwrap();
            }
        }
    }
}

/// The comparisons above are not vacuous: where the CPU has a path, the kernel takes it.
#[test]
fn the_kernel_takes_the_path_it_is_given() {
    let case = random_case([8, 8, 8], &[0, 30000], false, false, 20.0);
    let v = Volume::from_scalars([8, 8, 8], Scalars::U8(vec![0; 512])).unwrap();
    for simd in [Simd::Scalar, Simd::Avx2, Simd::Avx512] {
        let settings = RenderSettings { simd, renderer: Renderer::RayCaster(Method::Old), ..RenderSettings::default() };
        let scene = Scene::new(
            &case.opacity,
            Some(&case.coding),
            &v.geometry(),
            &Placement::default(),
            &lights(false),
            &Material::default(),
            settings,
        )
        .unwrap();
        let k = Kernel::new(&scene);
        if simd.available() {
            assert_eq!(k.simd(), simd);
        } else {
            assert_ne!(k.simd(), simd);
        }
    }
    // Auto takes the widest available path; a fractional specular exponent has no lanes.
    assert!(Simd::Auto.resolve() != Simd::Auto);
    let frac = Material { shininess: 20.5, ..Material::default() };
    let scene = Scene::new(
        &case.opacity,
        None,
        &v.geometry(),
        &Placement::default(),
        &lights(false),
        &frac,
        RenderSettings::reference(),
    )
    .unwrap();
    assert_eq!(Kernel::new(&scene).simd(), Simd::Scalar);
}

/// Rays that terminate within a few samples (opaque material) make later groups of a tile plan
/// half batches, two of which share one evaluation: those paths give the scalar bytes too, for
/// every method, and are really taken (8.8 samples evaluated per ray here; 12.8 with whole first
/// batches).
#[test]
fn rays_that_terminate_at_once_share_evaluations() {
    let dims = [20, 18, 22];
    let n: usize = dims.iter().product();
    // Opaque everywhere but a few empty cells, so that the walkers leap a little too.
    let cells: Vec<u16> = (0..n).map(|i| if i % 7 == 0 { 0 } else { 60000 }).collect();
    let case = random_case(dims, &cells, false, true, 20.0);
    for method in Method::ALL {
        for perspective in [false, true] {
            let base = RenderSettings {
                renderer: Renderer::RayCaster(method),
                early_termination: 0.5,
                ..RenderSettings::default()
            };
            case.check(base, 30.0, 20.0, perspective).unwrap();
            for simd in simd_paths() {
                let f = case.render(RenderSettings { simd, ..base }, 30.0, 20.0, perspective, (48, 48));
                let per_ray = f.stats.evaluated as f64 / f.stats.rays_hit as f64;
                assert!(per_ray < 10.5, "{} {}: {per_ray:.1} samples evaluated per ray", simd.name(), method.name());
            }
        }
    }
}

/// A case whose opacity at voxel `(x, y, z)` is `f(x, y, z)` (0 ..= 1), coloured by opacity, coded by
/// the Taylor encoder at the EDC bound `bound` (BENCH.md's is 0.015).
fn field_case(dims: [usize; 3], point_light: bool, bound: f64, f: impl Fn(f64, f64, f64) -> f64) -> Case {
    let mut op = Vec::with_capacity(dims.iter().product());
    for z in 0..dims[2] {
        for y in 0..dims[1] {
            for x in 0..dims[0] {
                op.push((f(x as f64, y as f64, z as f64) * 65535.0) as u16);
            }
        }
    }
    let opacity = OpacityVolume::from_parts(
        dims,
        op,
        VoxelColor::ByOpacity { semi: [0.85, 0.55, 0.35], opaque: [1.0, 0.97, 0.9] },
    );
    let coding = Coding::build(&opacity, Encoder::Taylor, bound);
    Case { opacity, coding, point_light, shininess: 20.0 }
}

/// Short coherent segments, whose sub-samples the lanes prepare (opacity, correction and shaded
/// colour of each, between neighbouring lanes), composite as the scalar path's segment loop does:
/// a smooth semi-transparent blob, method `new` at the half-voxel step, colour by opacity, with and
/// without early termination, segments from two samples on at the BENCH.md bound and from four at a
/// looser one; and segments are really taken.
#[test]
fn prepared_segments_give_the_scalar_bytes() {
    for (shortest, bound) in [(2, 0.015), (4, 0.1)] {
        let case = field_case([26, 22, 24], false, bound, |x, y, z| {
            let r = ((x - 12.5).powi(2) + (y - 10.0).powi(2) + (z - 11.0).powi(2)).sqrt();
            (1.0 - r / 10.0).max(0.0) * 0.35
        });
        let mut segments = 0;
        for (ert, az, el, perspective) in
            [(1.0, 30.0, 20.0, true), (0.95, 200.0, -35.0, false), (0.5, 95.0, 60.0, true)]
        {
            let base = RenderSettings {
                renderer: Renderer::RayCaster(Method::New),
                early_termination: ert,
                ray: RayCasting { shortest_segment: shortest, ..RayCasting::default() },
                ..RenderSettings::default()
            };
            case.check(base, az, el, perspective).unwrap();
            segments += case.render(base, az, el, perspective, (23, 19)).stats.segments;
        }
        assert!(segments > 300, "only {segments} coherent segments of {shortest} samples or more were taken");
    }
}

/// Rays in material under method `new` plan segment after segment from the codes of the samples
/// ahead, read at once, instead of returning to the walker's lanes for each one: where coherence
/// changes from voxel to voxel (a smooth blob with ripples of a few voxels and empty holes, so that
/// segments, ordinary steps and leaps alternate along each ray), the bytes are the scalar path's,
/// and segments are taken (from two samples on, where this field has most of them).
#[test]
fn codes_read_ahead_give_the_scalar_bytes() {
    let case = field_case([30, 26, 28], true, 0.015, |x, y, z| {
        let r = ((x - 14.5).powi(2) + (y - 12.0).powi(2) + (z - 13.0).powi(2)).sqrt();
        let ripple = 0.5 + 0.5 * (x * 1.3).sin() * (y * 0.9).cos() * (z * 1.7).sin();
        let hole = (x as usize / 3 + y as usize / 5 + z as usize / 4).is_multiple_of(7);
        if hole { 0.0 } else { (1.0 - r / 13.0).max(0.0) * ripple * 0.3 }
    });
    let mut segments = 0;
    for (az, el, perspective) in [(30.0, 20.0, true), (200.0, -35.0, false), (95.0, 60.0, true), (0.0, 0.0, false)] {
        let base = RenderSettings {
            renderer: Renderer::RayCaster(Method::New),
            early_termination: 1.0,
            ray: RayCasting { shortest_segment: 2, ..RayCasting::default() },
            ..RenderSettings::default()
        };
        case.check(base, az, el, perspective).unwrap();
        segments += case.render(base, az, el, perspective, (23, 19)).stats.segments;
    }
    assert!(segments > 500, "only {segments} coherent segments were taken");
}
