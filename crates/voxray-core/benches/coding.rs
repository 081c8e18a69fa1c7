//! Criterion micro-benchmarks of the coding rebuild a transfer-function change costs: the min–max
//! transform alone, whole codings (space leaping only, and with Taylor EDC) of the phantom, and an
//! octant's leap codes.
//! Inputs are built outside the timed loops. Run with `cargo bench -p voxray-core --bench coding`.

#![allow(missing_docs, clippy::unwrap_used)]

use criterion::{Criterion, criterion_group, criterion_main};
use std::hint::black_box;
use voxray_core::accel::minmax::{INF, distance_3d, transform_3d};
use voxray_core::accel::octant::octant_codes;
use voxray_core::accel::{Coding, Encoder};
use voxray_core::{phantom, transfer};

fn benches(c: &mut Criterion) {
    let v = phantom::shepp_logan(192);
    let o = transfer::classify(&v, &phantom::default_transfer());
    let dims = o.dims();
    // The distance transform's input: 0 on non-empty voxels, INF elsewhere.
    let binary: Vec<u8> = o.opacity().iter().map(|&q| if q != 0 { 0 } else { INF }).collect();
    let mut g = c.benchmark_group("coding, phantom 192³");
    g.sample_size(10);
    g.bench_function("min–max transform", |b| {
        b.iter(|| {
            let mut f = binary.clone();
            transform_3d(black_box(&mut f), dims);
            f
        })
    });
    g.bench_function("chamfer distance", |b| {
        b.iter(|| {
            let mut f = binary.clone();
            distance_3d(black_box(&mut f), dims);
            f
        })
    });
    g.bench_function("coding, space leaping", |b| b.iter(|| Coding::build(black_box(&o), Encoder::None, 0.015)));
    g.bench_function("coding, Taylor EDC", |b| b.iter(|| Coding::build(black_box(&o), Encoder::Taylor, 0.015)));
    let coding = Coding::build(&o, Encoder::None, 0.015);
    let (bricked, bricks) = coding.bricked();
    g.bench_function("octant leap codes", |b| b.iter(|| octant_codes(black_box(bricked), bricks, dims, 5)));
    g.finish();
}

criterion_group!(group, benches);
criterion_main!(group);
