//! Raw reader: VTK's headsq slice series, round trips through files the tests write, and bad input.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::Path;

use voxray_core::volume::VolumeError;
use voxray_core::{ScalarType, Scalars};
use voxray_io::common::encode_scalars;
use voxray_io::raw::{RawSpec, SlicePattern, read_raw, read_slice_series};
use voxray_io::{Endian, ReadError, ReadOptions};

fn spec(dims: [usize; 3], scalar_type: ScalarType, endian: Endian, header_bytes: u64) -> RawSpec {
    RawSpec { dims, scalar_type, endian, header_bytes, spacing: [0.5, 1.0, 2.0], origin: [1.0, 2.0, 3.0] }
}

fn opts() -> ReadOptions {
    ReadOptions::default()
}

/// Writes `header_bytes` bytes of 0xAB, then `voxels`.
fn write_raw(path: &Path, header_bytes: usize, voxels: &[u8]) {
    std::fs::write(path, [vec![0xAB; header_bytes], voxels.to_vec()].concat()).unwrap();
}

#[test]
fn shared_headsq_series() {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../../../shared/data/vtk/headsq");
    if !Path::new(dir).join("quarter.1").is_file() {
        eprintln!("skipping: ../shared/data absent ({dir}/quarter.1 not found)");
        return;
    }
    let mut s = spec([64, 64, 93], ScalarType::U16, Endian::Little, 0);
    s.spacing = [3.2, 3.2, 1.5];
    let v = read_slice_series(&format!("{dir}/quarter.%d"), 1, 93, &s, &opts()).unwrap();
    assert_eq!(v.dims(), [64, 64, 93]);
    assert_eq!(v.scalar_type(), ScalarType::U16);
    assert_eq!(v.spacing().to_array(), [3.2, 3.2, 1.5]);
    assert_eq!(v.scalars().min_max(), Some((0.0, 3926.0)));
}

#[test]
fn one_file_with_header_both_orders() {
    let dir = tempfile::tempdir().unwrap();
    let voxels = Scalars::I32((0..24).map(|i| i * 1000 - 7).collect());
    for endian in [Endian::Little, Endian::Big] {
        let p = dir.path().join("v.raw");
        write_raw(&p, 10, &encode_scalars(&voxels, endian));
        let v = read_raw(&p, &spec([4, 3, 2], ScalarType::I32, endian, 10), &opts()).unwrap();
        assert_eq!(v.scalars(), &voxels);
        assert_eq!(v.spacing().to_array(), [0.5, 1.0, 2.0]);
        assert_eq!(v.origin().to_array(), [1.0, 2.0, 3.0]);
    }
}

#[test]
fn numbered_series_in_a_tempdir() {
    let dir = tempfile::tempdir().unwrap();
    let voxels = Scalars::U16((0..36).map(|i| i * 300).collect());
    let bytes = encode_scalars(&voxels, Endian::Big);
    // Slices 9, 10, 11 of 4×3 voxels, zero-padded to three digits, with a 4-byte header each.
    for (z, n) in (9..=11).enumerate() {
        write_raw(&dir.path().join(format!("s{n:03}.raw")), 4, &bytes[z * 24..(z + 1) * 24]);
    }
    let pattern = format!("{}/s%03d.raw", dir.path().display());
    let v = read_slice_series(&pattern, 9, 11, &spec([4, 3, 3], ScalarType::U16, Endian::Big, 4), &opts()).unwrap();
    assert_eq!(v.dims(), [4, 3, 3]);
    assert_eq!(v.scalars(), &voxels);
}

// ---- Bad input --------------------------------------------------------------------------------

#[test]
fn wrong_file_sizes() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("v.raw");
    let s = spec([4, 3, 2], ScalarType::U8, Endian::Little, 2);
    // Every length but the right one fails: short is Truncated, long names the expected size.
    for len in 0..40 {
        write_raw(&p, 0, &vec![1; len]);
        let r = read_raw(&p, &s, &opts());
        match len {
            26 => assert!(r.is_ok()),
            0..26 => assert!(matches!(r, Err(ReadError::Truncated { expected: 24, .. })), "{len}: {r:?}"),
            _ => assert!(matches!(&r, Err(ReadError::Header { what, .. }) if what.contains("make 26")), "{len}: {r:?}"),
        }
    }
}

#[test]
fn bad_dims_and_cap() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("v.raw");
    write_raw(&p, 0, &[0; 8]);
    for dims in [[0, 2, 2], [2, 2, 0], [usize::MAX, usize::MAX, 2]] {
        let r = read_raw(&p, &spec(dims, ScalarType::U8, Endian::Little, 0), &opts());
        assert!(matches!(r, Err(ReadError::Header { .. })), "{dims:?}: {r:?}");
    }
    let r = read_raw(&p, &spec([1 << 31, 1 << 31, 1 << 31], ScalarType::F64, Endian::Little, 0), &opts());
    assert!(matches!(r, Err(ReadError::TooLarge { .. })), "{r:?}");
    let r = read_raw(&p, &spec([2, 2, 2], ScalarType::U8, Endian::Little, 0), &ReadOptions::with_budget(127));
    assert!(matches!(r, Err(ReadError::TooLarge { bytes: 128, cap: 127, .. })), "{r:?}");
}

#[test]
fn series_errors() {
    let dir = tempfile::tempdir().unwrap();
    for n in 1..=3 {
        write_raw(&dir.path().join(format!("q.{n}")), 0, &[0; 4]);
    }
    let pattern = format!("{}/q.%d", dir.path().display());
    let s = |z| spec([2, 2, z], ScalarType::U8, Endian::Little, 0);
    assert!(read_slice_series(&pattern, 1, 3, &s(3), &opts()).is_ok());
    // dims[2] must match the range; the range must not be empty.
    for (first, last, z) in [(1, 3, 2), (1, 3, 0), (3, 1, 1), (i64::MIN, i64::MAX, 3)] {
        let r = read_slice_series(&pattern, first, last, &s(z), &opts());
        assert!(matches!(r, Err(ReadError::Header { .. })), "{first}..={last} z {z}: {r:?}");
    }
    // A missing slice names its file.
    let r = read_slice_series(&pattern, 1, 4, &s(4), &opts());
    assert!(matches!(&r, Err(ReadError::Io { path, .. }) if path.ends_with("q.4")), "{r:?}");
    // A slice of the wrong size names its file too.
    write_raw(&dir.path().join("q.2"), 0, &[0; 5]);
    let r = read_slice_series(&pattern, 1, 3, &s(3), &opts());
    assert!(matches!(&r, Err(ReadError::Header { path, .. }) if path.ends_with("q.2")), "{r:?}");
    // Patterns without exactly one integer conversion.
    for bad in [format!("{}/q.1", dir.path().display()), "q.%d.%d".into(), "q.%s".into()] {
        let r = read_slice_series(&bad, 1, 3, &s(3), &opts());
        assert!(matches!(r, Err(ReadError::Header { .. })), "{bad}: {r:?}");
        assert!(SlicePattern::parse(&bad).is_err());
    }
}

#[test]
fn non_finite_voxels_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("f.raw");
    write_raw(&p, 0, &encode_scalars(&Scalars::F32(vec![1.0, f32::NAN]), Endian::Little));
    let r = read_raw(&p, &spec([2, 1, 1], ScalarType::F32, Endian::Little, 0), &opts());
    assert!(matches!(r, Err(ReadError::Volume { source: VolumeError::NonFinite { index: 1, .. }, .. })), "{r:?}");
}
