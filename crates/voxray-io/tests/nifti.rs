//! NIfTI reader: the shared real files, round trips through files the tests write, and bad input.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::io::Write;
use std::path::{Path, PathBuf};

use voxray_core::volume::VolumeError;
use voxray_core::{ScalarType, Scalars, ValueScaling, Volume};
use voxray_io::common::encode_scalars;
use voxray_io::{Endian, ReadError, ReadOptions, nifti};

/// A shared data file, or `None` (with the reason printed) where ../shared/data is absent.
fn shared(rel: &str) -> Option<PathBuf> {
    let p = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../../../shared/data")).join(rel);
    if p.is_file() {
        Some(p)
    } else {
        eprintln!("skipping: ../shared/data absent ({} not found)", p.display());
        None
    }
}

fn read(p: &Path) -> Result<Volume, ReadError> {
    nifti::read(p, &ReadOptions::default())
}

fn assert_close(a: [f64; 3], b: [f64; 3], tol: f64) {
    assert!(a.iter().zip(&b).all(|(x, y)| (x - y).abs() <= tol), "{a:?} != {b:?}");
}

/// Columns of the direction matrix: the world directions of i, j, k.
fn axes(v: &Volume) -> [[f64; 3]; 3] {
    v.direction().to_cols_array_2d()
}

/// A small oblique, scaled volume: 4×3×2 i16, rotated 30° about z, spacing 0.5×2×1.5.
fn oblique() -> Volume {
    let (c, s) = (30f64.to_radians().cos(), 30f64.to_radians().sin());
    let voxels = Scalars::I16((0..24).map(|i| i * 100 - 1000).collect());
    let dir = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]];
    let scaling = ValueScaling { slope: 0.5, intercept: -3.0 };
    Volume::new([4, 3, 2], voxels, [0.5, 2.0, 1.5], [10.0, -20.0, 5.0], dir, scaling).unwrap()
}

fn assert_same(a: &Volume, b: &Volume) {
    assert_eq!(a.dims(), b.dims());
    assert_eq!(a.scalars(), b.scalars());
    assert_eq!(a.scaling(), b.scaling());
    assert_close(a.spacing().to_array(), b.spacing().to_array(), 1e-6);
    assert_close(a.origin().to_array(), b.origin().to_array(), 1e-5);
    for (x, y) in axes(a).iter().zip(&axes(b)) {
        assert_close(*x, *y, 1e-6);
    }
}

/// Hand-built header fields, for the NIfTI-2, big-endian and qform files `write_nii` does not make.
/// Offsets are those of nifti1.h and nifti2.h.
struct Hdr {
    v2: bool,
    endian: Endian,
    magic: [u8; 4],
    dim: [i64; 8],
    datatype: i16,
    pixdim: [f64; 8],
    vox_offset: f64,
    scl: [f64; 2],
    qform_code: i16,
    sform_code: i16,
    quatern: [f64; 6],
    srow: [[f64; 4]; 3],
}

impl Hdr {
    fn new(v2: bool, endian: Endian, dims: [i64; 3], datatype: i16) -> Hdr {
        Hdr {
            v2,
            endian,
            magic: if v2 { *b"n+2\0" } else { *b"n+1\0" },
            dim: [3, dims[0], dims[1], dims[2], 1, 1, 1, 1],
            datatype,
            pixdim: [1.0; 8],
            vox_offset: if v2 { 544.0 } else { 352.0 },
            scl: [0.0, 0.0],
            qform_code: 0,
            sform_code: 0,
            quatern: [0.0; 6],
            srow: [[0.0; 4]; 3],
        }
    }

    /// The header, padded with zeros up to `vox_offset` (at least to the header's end).
    fn bytes(&self) -> Vec<u8> {
        let size = if self.v2 { 540 } else { 348 };
        let mut b = vec![0u8; (self.vox_offset as usize).max(size)];
        let big = self.endian == Endian::Big;
        let mut put = |off: usize, le: &[u8]| {
            let mut x = le.to_vec();
            if big {
                x.reverse();
            }
            b[off..off + x.len()].copy_from_slice(&x);
        };
        put(0, &(size as i32).to_le_bytes());
        if self.v2 {
            for i in 0..8 {
                put(16 + 8 * i, &self.dim[i].to_le_bytes());
                put(104 + 8 * i, &self.pixdim[i].to_le_bytes());
            }
            put(12, &self.datatype.to_le_bytes());
            put(168, &(self.vox_offset as i64).to_le_bytes());
            put(176, &self.scl[0].to_le_bytes());
            put(184, &self.scl[1].to_le_bytes());
            put(344, &i32::from(self.qform_code).to_le_bytes());
            put(348, &i32::from(self.sform_code).to_le_bytes());
            for i in 0..6 {
                put(352 + 8 * i, &self.quatern[i].to_le_bytes());
            }
            for r in 0..3 {
                for c in 0..4 {
                    put(400 + 32 * r + 8 * c, &self.srow[r][c].to_le_bytes());
                }
            }
        } else {
            for i in 0..8 {
                put(40 + 2 * i, &(self.dim[i] as i16).to_le_bytes());
                put(76 + 4 * i, &(self.pixdim[i] as f32).to_le_bytes());
            }
            put(70, &self.datatype.to_le_bytes());
            put(108, &(self.vox_offset as f32).to_le_bytes());
            put(112, &(self.scl[0] as f32).to_le_bytes());
            put(116, &(self.scl[1] as f32).to_le_bytes());
            put(252, &self.qform_code.to_le_bytes());
            put(254, &self.sform_code.to_le_bytes());
            for i in 0..6 {
                put(256 + 4 * i, &(self.quatern[i] as f32).to_le_bytes());
            }
            for r in 0..3 {
                for c in 0..4 {
                    put(280 + 16 * r + 4 * c, &(self.srow[r][c] as f32).to_le_bytes());
                }
            }
        }
        // The magic is bytes, not a number: never swapped.
        let at = if self.v2 { 4 } else { 344 };
        b[at..at + 4].copy_from_slice(&self.magic);
        if self.v2 {
            b[8..12].copy_from_slice(b"\r\n\x1a\n");
        }
        b
    }

    /// The header followed by `voxels` in the header's byte order.
    fn file(&self, voxels: &Scalars) -> Vec<u8> {
        let mut b = self.bytes();
        b.extend(encode_scalars(voxels, self.endian));
        b
    }
}

fn gzip(bytes: &[u8]) -> Vec<u8> {
    let mut e = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::fast());
    e.write_all(bytes).unwrap();
    e.finish().unwrap()
}

/// Writes `bytes` as `name` in `dir` and reads it back.
fn read_bytes(dir: &Path, name: &str, bytes: &[u8]) -> Result<Volume, ReadError> {
    let p = dir.join(name);
    std::fs::write(&p, bytes).unwrap();
    read(&p)
}

fn u8s(n: u8) -> Scalars {
    Scalars::U8((0..n).collect())
}

// ---- The shared real files -------------------------------------------------------------------

#[test]
fn shared_engine() {
    let Some(p) = shared("opensciviz/engine.nii.gz") else {
        return;
    };
    let v = read(&p).unwrap();
    assert_eq!(v.dims(), [256, 256, 128]);
    assert_eq!(v.scalar_type(), ScalarType::U8);
    assert_eq!(v.spacing().to_array(), [1.0, 1.0, 1.0]);
}

#[test]
fn shared_fuel() {
    let Some(p) = shared("opensciviz/fuel.nii.gz") else {
        return;
    };
    let v = read(&p).unwrap();
    assert_eq!(v.dims(), [64, 33, 32]);
    assert_eq!(v.scalar_type(), ScalarType::U8);
}

#[test]
fn shared_ct_avm_has_slope() {
    let Some(p) = shared("ct/CT_AVM.nii.gz") else {
        return;
    };
    let v = read(&p).unwrap();
    assert_eq!(v.dims(), [256, 242, 154]);
    assert_eq!(v.scalar_type(), ScalarType::U8);
    assert!((v.scaling().slope - 2.21).abs() < 0.01, "slope {}", v.scaling().slope);
    let (_, max) = v.physical_range();
    assert!((max - 563.0).abs() < 1.0, "physical max {max}");
    assert_close(v.spacing().to_array(), [0.72, 0.72, 1.0], 1e-3);
}

#[test]
fn shared_avg152_big_endian() {
    let Some(p) = shared("mri/avg152T1_RL_nifti.nii.gz") else {
        return;
    };
    let v = read(&p).unwrap();
    assert_eq!(v.dims(), [91, 109, 91]);
    assert_eq!(v.scalar_type(), ScalarType::U8);
    assert_close(v.spacing().to_array(), [2.0, 2.0, 2.0], 1e-6);
}

// ---- Round trips ------------------------------------------------------------------------------

#[test]
fn round_trip_nii_and_gz() {
    let dir = tempfile::tempdir().unwrap();
    let v = oblique();
    for (name, gz) in [("a.nii", false), ("a.nii.gz", true)] {
        let p = dir.path().join(name);
        nifti::write_nii(&p, &v, gz).unwrap();
        assert_same(&read(&p).unwrap(), &v);
    }
}

#[test]
fn round_trip_every_type() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("t.nii");
    let all = [
        Scalars::U8(vec![0, 255]),
        Scalars::I8(vec![-128, 127]),
        Scalars::U16(vec![0, 65535]),
        Scalars::I16(vec![-32768, 32767]),
        Scalars::U32(vec![0, u32::MAX]),
        Scalars::I32(vec![i32::MIN, 7]),
        Scalars::U64(vec![0, u64::MAX]),
        Scalars::I64(vec![i64::MIN, 7]),
        Scalars::F32(vec![-1.5, 3.25]),
        Scalars::F64(vec![-1e300, 1e-300]),
    ];
    for s in all {
        let v = Volume::from_scalars([2, 1, 1], s).unwrap();
        nifti::write_nii(&p, &v, false).unwrap();
        assert_same(&read(&p).unwrap(), &v);
    }
}

#[test]
fn hdr_img_pair_by_either_name_and_gzipped() {
    let dir = tempfile::tempdir().unwrap();
    let voxels = Scalars::I16(vec![1, -2, 3, -4, 5, -6, 7, -8]);
    let mut h = Hdr::new(false, Endian::Little, [2, 2, 2], 4);
    h.magic = *b"ni1\0";
    h.vox_offset = 0.0;
    h.pixdim = [1.0, 0.5, 0.25, 2.0, 1.0, 1.0, 1.0, 1.0];
    let header = h.bytes();
    let img = encode_scalars(&voxels, Endian::Little);
    for (hdr_name, img_name, gz) in
        [("p.hdr", "p.img", false), ("q.hdr.gz", "q.img.gz", true), ("r.hdr", "r.img.gz", true)]
    {
        let squeeze = |b: &[u8], yes: bool| if yes { gzip(b) } else { b.to_vec() };
        std::fs::write(dir.path().join(hdr_name), squeeze(&header, gz && hdr_name.ends_with(".gz"))).unwrap();
        std::fs::write(dir.path().join(img_name), squeeze(&img, gz)).unwrap();
        for name in [hdr_name, img_name] {
            let v = read(&dir.path().join(name)).unwrap();
            assert_eq!(v.scalars(), &voxels, "{name}");
            assert_eq!(v.spacing().to_array(), [0.5, 0.25, 2.0]);
            assert_eq!(v.origin().to_array(), [0.0; 3]);
        }
    }
}

#[test]
fn nifti2_and_big_endian_with_sform() {
    let dir = tempfile::tempdir().unwrap();
    let voxels = Scalars::F32((0..24).map(|i| i as f32 * 0.5 - 3.0).collect());
    for (v2, endian) in [(true, Endian::Little), (true, Endian::Big), (false, Endian::Big)] {
        let mut h = Hdr::new(v2, endian, [4, 3, 2], 16);
        // i along −y with 2 mm, j along +x with 3 mm, k along +z with 4 mm.
        h.sform_code = 2;
        h.srow = [[0.0, 3.0, 0.0, 7.0], [-2.0, 0.0, 0.0, 8.0], [0.0, 0.0, 4.0, -9.0]];
        h.scl = [2.0, 1.0];
        let v = read_bytes(dir.path(), "x.nii", &h.file(&voxels)).unwrap();
        assert_eq!(v.scalars(), &voxels, "v2 {v2} {endian:?}");
        assert_eq!(v.spacing().to_array(), [2.0, 3.0, 4.0]);
        assert_eq!(v.origin().to_array(), [7.0, 8.0, -9.0]);
        assert_eq!(axes(&v), [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]);
        assert_eq!(v.scaling(), ValueScaling { slope: 2.0, intercept: 1.0 });
    }
}

#[test]
fn qform_only_with_qfac() {
    let dir = tempfile::tempdir().unwrap();
    let mut h = Hdr::new(false, Endian::Little, [2, 2, 2], 2);
    // 90° about z: (a, b, c, d) = (cos 45°, 0, 0, sin 45°); qfac −1 flips k.
    h.qform_code = 1;
    h.quatern = [0.0, 0.0, std::f64::consts::FRAC_1_SQRT_2, 1.0, 2.0, 3.0];
    h.pixdim = [-1.0, 2.0, 3.0, 4.0, 1.0, 1.0, 1.0, 1.0];
    let v = read_bytes(dir.path(), "q.nii", &h.file(&u8s(8))).unwrap();
    assert_close(v.spacing().to_array(), [2.0, 3.0, 4.0], 1e-6);
    assert_close(v.origin().to_array(), [1.0, 2.0, 3.0], 1e-6);
    let [i, j, k] = axes(&v);
    assert_close(i, [0.0, 1.0, 0.0], 1e-6);
    assert_close(j, [-1.0, 0.0, 0.0], 1e-6);
    assert_close(k, [0.0, 0.0, -1.0], 1e-6);
}

#[test]
fn sform_preferred_over_qform() {
    let dir = tempfile::tempdir().unwrap();
    let mut h = Hdr::new(false, Endian::Little, [2, 2, 2], 2);
    h.qform_code = 1;
    h.quatern = [0.0, 0.0, std::f64::consts::FRAC_1_SQRT_2, 1.0, 2.0, 3.0];
    h.sform_code = 1;
    h.srow = [[5.0, 0.0, 0.0, -1.0], [0.0, 6.0, 0.0, -2.0], [0.0, 0.0, 7.0, -3.0]];
    let v = read_bytes(dir.path(), "s.nii", &h.file(&u8s(8))).unwrap();
    assert_eq!(v.spacing().to_array(), [5.0, 6.0, 7.0]);
    assert_eq!(v.origin().to_array(), [-1.0, -2.0, -3.0]);
    assert_eq!(axes(&v), [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]);
}

#[test]
fn neither_form_uses_pixdim_and_zero_slope_is_identity() {
    let dir = tempfile::tempdir().unwrap();
    let mut h = Hdr::new(false, Endian::Little, [2, 2, 2], 2);
    h.pixdim = [0.0, 1.5, 2.5, 3.5, 1.0, 1.0, 1.0, 1.0];
    h.scl = [0.0, 100.0];
    let v = read_bytes(dir.path(), "d.nii", &h.file(&u8s(8))).unwrap();
    assert_eq!(v.spacing().to_array(), [1.5, 2.5, 3.5]);
    assert_eq!(v.origin().to_array(), [0.0; 3]);
    assert_eq!(v.scaling(), ValueScaling::IDENTITY);
}

#[test]
fn four_d_reads_the_first_volume() {
    let dir = tempfile::tempdir().unwrap();
    let mut h = Hdr::new(true, Endian::Little, [2, 2, 2], 2);
    h.dim = [4, 2, 2, 2, 3, 1, 1, 1];
    let v = read_bytes(dir.path(), "t.nii", &h.file(&u8s(24))).unwrap();
    assert_eq!(v.dims(), [2, 2, 2]);
    assert_eq!(v.scalars(), &u8s(8));
    // The same gzipped: only the first volume is decompressed.
    let v = read_bytes(dir.path(), "t.nii.gz", &gzip(&h.file(&u8s(24)))).unwrap();
    assert_eq!(v.scalars(), &u8s(8));
}

#[test]
fn extensions_before_vox_offset_are_skipped() {
    let dir = tempfile::tempdir().unwrap();
    let mut h = Hdr::new(false, Endian::Little, [2, 2, 2], 2);
    h.vox_offset = 2000.0;
    for (name, bytes) in [("e.nii", h.file(&u8s(8))), ("e.nii.gz", gzip(&h.file(&u8s(8))))] {
        assert_eq!(read_bytes(dir.path(), name, &bytes).unwrap().scalars(), &u8s(8));
    }
}

// ---- Bad input --------------------------------------------------------------------------------

#[test]
fn truncated_files_always_fail() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("full.nii");
    nifti::write_nii(&p, &oblique(), false).unwrap();
    let full = std::fs::read(&p).unwrap();
    let gz = gzip(&full);
    for (name, bytes) in [("cut.nii", &full), ("cut.nii.gz", &gz)] {
        for len in 0..bytes.len() {
            let r = read_bytes(dir.path(), name, &bytes[..len]);
            assert!(r.is_err(), "{name} cut at {len} of {} read", bytes.len());
        }
    }
    // Cut inside the voxels: the shortfall is reported as such.
    let r = read_bytes(dir.path(), "cut.nii", &full[..full.len() - 10]);
    assert!(matches!(r, Err(ReadError::Truncated { expected: 48, found: 38, .. })), "{r:?}");
}

#[test]
fn wrong_magic_and_sizeof_hdr() {
    let dir = tempfile::tempdir().unwrap();
    let mut h = Hdr::new(false, Endian::Little, [2, 2, 2], 2);
    h.magic = *b"xyz\0";
    let r = read_bytes(dir.path(), "m.nii", &h.file(&u8s(8)));
    assert!(matches!(r, Err(ReadError::Magic { .. })), "{r:?}");
    let mut bytes = Hdr::new(false, Endian::Little, [2, 2, 2], 2).file(&u8s(8));
    bytes[..4].copy_from_slice(&349i32.to_le_bytes());
    let r = read_bytes(dir.path(), "s.nii", &bytes);
    assert!(matches!(r, Err(ReadError::Magic { .. })), "{r:?}");
    let r = read_bytes(dir.path(), "png.nii", b"\x89PNG\r\n\x1a\n");
    assert!(matches!(r, Err(ReadError::Magic { .. })), "{r:?}");
}

#[test]
fn header_promising_more_data_than_there_is() {
    let dir = tempfile::tempdir().unwrap();
    let h = Hdr::new(true, Endian::Big, [10, 10, 10], 4);
    let r = read_bytes(dir.path(), "short.nii", &h.file(&u8s(8)));
    assert!(matches!(r, Err(ReadError::Truncated { expected: 2000, found: 8, .. })), "{r:?}");
    let r = read_bytes(dir.path(), "short.nii.gz", &gzip(&h.file(&u8s(8))));
    assert!(matches!(r, Err(ReadError::Truncated { expected: 2000, found: 8, .. })), "{r:?}");
}

#[test]
fn absurd_dims_fail_before_allocating() {
    let dir = tempfile::tempdir().unwrap();
    let cases: [(bool, [i64; 8], &str); 8] = [
        (true, [3, 1 << 31, 1 << 31, 1 << 31, 1, 1, 1, 1], "too large"),
        (true, [3, i64::MAX, i64::MAX, i64::MAX, 1, 1, 1, 1], "header"),
        (true, [3, 4, -4, 4, 1, 1, 1, 1], "header"),
        (false, [3, 4, 4, 0, 1, 1, 1, 1], "header"),
        (false, [3, 32767, 32767, 32767, 1, 1, 1, 1], "too large"),
        (false, [0, 4, 4, 4, 1, 1, 1, 1], "header"),
        (false, [8, 4, 4, 4, 1, 1, 1, 1], "header"),
        (false, [4, 4, 4, 4, -1, 1, 1, 1], "header"),
    ];
    for (v2, dim, want) in cases {
        let mut h = Hdr::new(v2, Endian::Little, [1, 1, 1], 64);
        h.dim = dim;
        let r = read_bytes(dir.path(), "big.nii", &h.bytes());
        let ok = match want {
            "too large" => matches!(r, Err(ReadError::TooLarge { .. })),
            _ => matches!(r, Err(ReadError::Header { .. })),
        };
        assert!(ok, "{dim:?}: {r:?}");
    }
}

#[test]
fn memory_cap_is_honoured() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("cap.nii.gz");
    let v = oblique();
    nifti::write_nii(&p, &v, true).unwrap();
    // The budget counts the pipeline's bytes: the voxels as loaded and 15 more a voxel.
    let need = voxray_core::volume::pipeline_bytes(v.len() as u128, v.scalar_type()) as u64;
    assert!(nifti::read(&p, &ReadOptions::with_budget(need)).is_ok());
    let r = nifti::read(&p, &ReadOptions::with_budget(need - 1));
    assert!(
        matches!(r, Err(ReadError::TooLarge { bytes, cap, .. }) if bytes == need as u128 && cap == need - 1),
        "{r:?}"
    );
}

#[test]
fn gzip_past_the_promised_size_is_not_decompressed() {
    // 2×2×2 voxels followed by 16 MB more: the reader stops at the 8 bytes the header promises.
    let dir = tempfile::tempdir().unwrap();
    let mut bytes = Hdr::new(false, Endian::Little, [2, 2, 2], 2).file(&u8s(8));
    bytes.resize(bytes.len() + (16 << 20), 0);
    let v = read_bytes(dir.path(), "bomb.nii.gz", &gzip(&bytes)).unwrap();
    assert_eq!(v.scalars(), &u8s(8));
}

#[test]
fn unknown_and_unsupported_datatypes() {
    let dir = tempfile::tempdir().unwrap();
    let r = read_bytes(dir.path(), "u.nii", &Hdr::new(false, Endian::Little, [2, 2, 2], 17).file(&u8s(8)));
    assert!(matches!(r, Err(ReadError::Header { .. })), "{r:?}");
    for code in [128, 32, 2304] {
        let r = read_bytes(dir.path(), "rgb.nii", &Hdr::new(true, Endian::Little, [2, 2, 2], code).file(&u8s(255)));
        assert!(matches!(r, Err(ReadError::Unsupported { .. })), "{code}: {r:?}");
    }
}

#[test]
fn non_finite_voxels_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let nan = Scalars::F32(vec![0.0, 1.0, f32::NAN, 3.0, 4.0, 5.0, 6.0, 7.0]);
    let r = read_bytes(dir.path(), "nan.nii", &Hdr::new(false, Endian::Little, [2, 2, 2], 16).file(&nan));
    assert!(
        matches!(r, Err(ReadError::Volume { source: VolumeError::NonFinite { index: 2, x: 0, y: 1, z: 0 }, .. })),
        "{r:?}"
    );
    let inf = Scalars::F64(vec![0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, f64::NEG_INFINITY]);
    let r = read_bytes(dir.path(), "inf.nii", &Hdr::new(true, Endian::Big, [2, 2, 2], 64).file(&inf));
    assert!(matches!(r, Err(ReadError::Volume { source: VolumeError::NonFinite { index: 7, .. }, .. })), "{r:?}");
}

#[test]
fn bad_vox_offset_and_missing_companion() {
    let dir = tempfile::tempdir().unwrap();
    for off in [100.0, 352.5] {
        let mut h = Hdr::new(false, Endian::Little, [2, 2, 2], 2);
        h.vox_offset = off;
        let mut bytes = h.file(&u8s(8));
        bytes.resize(400, 0);
        let r = read_bytes(dir.path(), "o.nii", &bytes);
        assert!(matches!(r, Err(ReadError::Header { .. })), "{off}: {r:?}");
    }
    let mut h = Hdr::new(false, Endian::Little, [2, 2, 2], 2);
    h.magic = *b"ni1\0";
    let r = read_bytes(dir.path(), "lonely.hdr", &h.bytes());
    assert!(matches!(&r, Err(ReadError::Io { path, .. }) if path.ends_with("lonely.img")), "{r:?}");
    let r = read(&dir.path().join("nothing.img"));
    assert!(matches!(r, Err(ReadError::Io { .. })), "{r:?}");
}
