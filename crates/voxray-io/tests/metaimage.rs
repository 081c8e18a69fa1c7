//! MetaImage reader: the shared real files, round trips through files the tests write, and bad
//! input.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::io::Write;
use std::path::{Path, PathBuf};

use voxray_core::volume::VolumeError;
use voxray_core::{ScalarType, Scalars, ValueScaling, Volume};
use voxray_io::common::encode_scalars;
use voxray_io::{Endian, ReadError, ReadOptions, metaimage};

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
    metaimage::read(p, &ReadOptions::default())
}

/// Columns of the direction matrix: the world directions of i, j, k.
fn axes(v: &Volume) -> [[f64; 3]; 3] {
    v.direction().to_cols_array_2d()
}

/// A small oblique volume: 4×3×2, rotated 30° about z, spacing 0.5×2×1.5.
fn oblique(voxels: Scalars) -> Volume {
    let (c, s) = (30f64.to_radians().cos(), 30f64.to_radians().sin());
    let dir = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]];
    Volume::new([4, 3, 2], voxels, [0.5, 2.0, 1.5], [10.0, -20.0, 5.0], dir, ValueScaling::IDENTITY).unwrap()
}

fn zlib(bytes: &[u8]) -> Vec<u8> {
    let mut e = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::fast());
    e.write_all(bytes).unwrap();
    e.finish().unwrap()
}

/// Writes `header` followed by `data` as `name` in `dir` and reads it back.
fn read_mha(dir: &Path, name: &str, header: &str, data: &[u8]) -> Result<Volume, ReadError> {
    let p = dir.join(name);
    let mut bytes = header.as_bytes().to_vec();
    bytes.extend_from_slice(data);
    std::fs::write(&p, bytes).unwrap();
    read(&p)
}

/// A header for `dims` voxels of `ty`, attached, with `extra` lines before ElementDataFile.
fn header(dims: &str, ty: &str, extra: &str) -> String {
    format!("ObjectType = Image\nNDims = 3\nDimSize = {dims}\nElementType = {ty}\n{extra}ElementDataFile = LOCAL\n")
}

fn u8s(n: u8) -> Vec<u8> {
    (0..n).collect()
}

// ---- The shared real files -------------------------------------------------------------------

#[test]
fn shared_head_mr_volume() {
    let Some(p) = shared("vtk/HeadMRVolume.mhd") else {
        return;
    };
    let v = read(&p).unwrap();
    assert_eq!(v.dims(), [48, 62, 42]);
    assert_eq!(v.scalar_type(), ScalarType::U8);
    assert_eq!(v.spacing().to_array(), [4.0, 4.0, 4.0]);
}

#[test]
fn shared_frogtissue_zlib() {
    let Some(p) = shared("vtk/frogtissue.mhd") else {
        return;
    };
    let v = read(&p).unwrap();
    assert_eq!(v.dims(), [500, 470, 136]);
    assert_eq!(v.scalar_type(), ScalarType::U8);
    assert_eq!(v.spacing().to_array(), [1.0, 1.0, 1.5]);
    // Identity TransformMatrix in LPS: x and y flip in RAS.
    assert_eq!(axes(&v), [[-1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, 1.0]]);
}

// ---- Round trips ------------------------------------------------------------------------------

#[test]
fn round_trip_mha_raw_and_compressed() {
    let dir = tempfile::tempdir().unwrap();
    for voxels in
        [Scalars::I16((0..24).map(|i| i * 100 - 1000).collect()), Scalars::F64((0..24).map(f64::from).collect())]
    {
        let v = oblique(voxels);
        for compressed in [false, true] {
            let p = dir.path().join("r.mha");
            metaimage::write_mha(&p, &v, compressed).unwrap();
            let back = read(&p).unwrap();
            assert_eq!(back.scalars(), v.scalars());
            assert_eq!(back.spacing(), v.spacing());
            assert_eq!(back.origin(), v.origin());
            assert_eq!(back.direction(), v.direction());
        }
    }
}

#[test]
fn mhd_with_separate_big_endian_file() {
    let dir = tempfile::tempdir().unwrap();
    let voxels = Scalars::U16(vec![1, 256, 65535, 2, 3, 4]);
    std::fs::create_dir(dir.path().join("data")).unwrap();
    std::fs::write(dir.path().join("data/v.raw"), encode_scalars(&voxels, Endian::Big)).unwrap();
    let text = "NDims=3\nDimSize = 3 2 1\nElementSpacing = 0.5 0.25 2\nOffset = 1 2 3\n\
                ElementByteOrderMSB = True\nElementType = MET_USHORT\nElementDataFile = data/v.raw\n";
    std::fs::write(dir.path().join("v.mhd"), text).unwrap();
    let v = read(&dir.path().join("v.mhd")).unwrap();
    assert_eq!(v.scalars(), &voxels);
    assert_eq!(v.spacing().to_array(), [0.5, 0.25, 2.0]);
    // LPS → RAS.
    assert_eq!(v.origin().to_array(), [-1.0, -2.0, 3.0]);
    assert_eq!(axes(&v), [[-1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, 1.0]]);
}

#[test]
fn transform_matrix_triples_are_index_axes() {
    // i points along LPS +y (anterior → RAS −y), j along LPS −x (RAS +x), k along +z.
    let dir = tempfile::tempdir().unwrap();
    let h = header("2 1 1", "MET_UCHAR", "TransformMatrix = 0 1 0 -1 0 0 0 0 1\nPosition = 5 6 7\n");
    let v = read_mha(dir.path(), "t.mha", &h, &[1, 2]).unwrap();
    assert_eq!(axes(&v), [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]);
    assert_eq!(v.origin().to_array(), [-5.0, -6.0, 7.0]);
}

#[test]
fn two_d_element_size_and_aliases() {
    let dir = tempfile::tempdir().unwrap();
    let text = "NDims = 2\nDimSize = 3 2\nElementSize = 0.5 0.75\nOrigin = 1 1\nRotation = 0 1 1 0\n\
                BinaryDataByteOrderMSB = False\nElementType = MET_FLOAT\nElementDataFile = LOCAL\n";
    let data = encode_scalars(&Scalars::F32(vec![0.5; 6]), Endian::Little);
    let v = read_mha(dir.path(), "2d.mha", text, &data).unwrap();
    assert_eq!(v.dims(), [3, 2, 1]);
    assert_eq!(v.spacing().to_array(), [0.5, 0.75, 1.0]);
    assert_eq!(v.origin().to_array(), [-1.0, -1.0, 0.0]);
    assert_eq!(axes(&v), [[0.0, -1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]);
}

#[test]
fn header_size_skips_or_takes_the_last_bytes() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("junk.raw"), [9, 9, 9, 0, 1, 2, 3, 4, 5, 6, 7]).unwrap();
    for hs in ["3", "-1"] {
        let text = format!(
            "NDims = 3\nDimSize = 2 2 2\nHeaderSize = {hs}\nElementType = MET_CHAR\nElementDataFile = junk.raw\n"
        );
        std::fs::write(dir.path().join("h.mhd"), text).unwrap();
        let v = read(&dir.path().join("h.mhd")).unwrap();
        assert_eq!(v.scalars(), &Scalars::I8((0..8).collect()), "HeaderSize {hs}");
    }
}

#[test]
fn compressed_without_size_and_gzip() {
    let dir = tempfile::tempdir().unwrap();
    let h = header("2 2 2", "MET_UCHAR", "CompressedData = True\n");
    assert_eq!(read_mha(dir.path(), "z.mha", &h, &zlib(&u8s(8))).unwrap().scalars(), &Scalars::U8(u8s(8)));
    // A CompressedDataSize that undercounts (as vtk-data's frogtissue.mhd does) is not trusted.
    let under = header("2 2 2", "MET_UCHAR", "CompressedData = True\nCompressedDataSize = 3\n");
    assert_eq!(read_mha(dir.path(), "u.mha", &under, &zlib(&u8s(8))).unwrap().scalars(), &Scalars::U8(u8s(8)));
    let mut gz = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::fast());
    gz.write_all(&u8s(8)).unwrap();
    let gz = gz.finish().unwrap();
    assert_eq!(read_mha(dir.path(), "g.mha", &h, &gz).unwrap().scalars(), &Scalars::U8(u8s(8)));
}

// ---- Bad input --------------------------------------------------------------------------------

#[test]
fn truncated_files_always_fail() {
    let dir = tempfile::tempdir().unwrap();
    let v = oblique(Scalars::I16((0..24).collect()));
    for compressed in [false, true] {
        let p = dir.path().join("full.mha");
        metaimage::write_mha(&p, &v, compressed).unwrap();
        let full = std::fs::read(&p).unwrap();
        let cut = dir.path().join("cut.mha");
        for len in 0..full.len() {
            std::fs::write(&cut, &full[..len]).unwrap();
            assert!(read(&cut).is_err(), "compressed {compressed}: cut at {len} of {} read", full.len());
        }
    }
}

#[test]
fn data_shorter_than_promised() {
    let dir = tempfile::tempdir().unwrap();
    let r = read_mha(dir.path(), "s.mha", &header("4 4 4", "MET_SHORT", ""), &[0; 100]);
    assert!(matches!(r, Err(ReadError::Truncated { expected: 128, found: 100, .. })), "{r:?}");
    let h = header("4 4 4", "MET_UCHAR", "CompressedData = True\n");
    let r = read_mha(dir.path(), "z.mha", &h, &zlib(&u8s(8)));
    assert!(matches!(r, Err(ReadError::Truncated { expected: 64, found: 8, .. })), "{r:?}");
}

#[test]
fn compressed_data_expanding_past_the_promise() {
    let dir = tempfile::tempdir().unwrap();
    let h = header("2 2 2", "MET_UCHAR", "CompressedData = True\n");
    let r = read_mha(dir.path(), "bomb.mha", &h, &zlib(&vec![0; 1 << 20]));
    assert!(matches!(r, Err(ReadError::Corrupt { .. })), "{r:?}");
}

#[test]
fn not_a_metaimage() {
    let dir = tempfile::tempdir().unwrap();
    let r = read_mha(dir.path(), "b.mha", "", &[0x89, b'P', b'N', b'G', b'\n', 0, 0]);
    assert!(matches!(r, Err(ReadError::Magic { .. })), "{r:?}");
    let r = read_mha(dir.path(), "e.mha", "NDims = 3\nDimSize = 1 1 1\n", &[]);
    assert!(matches!(r, Err(ReadError::Header { .. })), "{r:?}");
}

#[test]
fn bad_dims() {
    let dir = tempfile::tempdir().unwrap();
    for (dims, want_too_large) in [
        ("2147483648 2147483648 2147483648", true),
        ("4 -4 4", false),
        ("4 0 4", false),
        ("4 4", false),
        ("4 4 x", false),
        ("99999999999999999999 1 1", false),
        ("9223372036854775807 9223372036854775807 9223372036854775807", false),
    ] {
        let r = read_mha(dir.path(), "d.mha", &header(dims, "MET_DOUBLE", ""), &[]);
        let ok = if want_too_large {
            matches!(r, Err(ReadError::TooLarge { .. }))
        } else {
            matches!(r, Err(ReadError::Header { .. }))
        };
        assert!(ok, "{dims}: {r:?}");
    }
    let r = read_mha(dir.path(), "n.mha", &header("4 4 4", "MET_UCHAR", "").replace("NDims = 3", "NDims = 4"), &[]);
    assert!(matches!(r, Err(ReadError::Unsupported { .. })), "{r:?}");
}

#[test]
fn memory_cap_is_honoured() {
    // 1024 voxels in a file of about 150 bytes: the budget for the pipeline's 16 bytes a u8 voxel
    // is what bites.
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("cap.mha");
    let h = header("32 32 1", "MET_UCHAR", "CompressedData = True\n");
    std::fs::write(&p, [h.as_bytes(), &zlib(&[7; 1024])].concat()).unwrap();
    assert!(metaimage::read(&p, &ReadOptions::with_budget(16 * 1024)).is_ok());
    let r = metaimage::read(&p, &ReadOptions::with_budget(16 * 1024 - 1));
    assert!(matches!(r, Err(ReadError::TooLarge { bytes: 16384, cap: 16383, .. })), "{r:?}");
}

#[test]
fn unknown_and_unsupported_features() {
    let dir = tempfile::tempdir().unwrap();
    let r = read_mha(dir.path(), "t.mha", &header("2 1 1", "MET_FLOAT16", ""), &[0; 4]);
    assert!(matches!(r, Err(ReadError::Header { .. })), "{r:?}");
    let unsupported = [
        header("2 1 1", "MET_UCHAR_ARRAY", ""),
        header("2 1 1", "MET_UCHAR", "ElementNumberOfChannels = 3\n"),
        header("2 1 1", "MET_UCHAR", "BinaryData = False\n"),
        header("2 1 1", "MET_UCHAR", "").replace("Image", "Tube"),
        header("2 1 1", "MET_UCHAR", "").replace("LOCAL", "LIST"),
        header("2 1 1", "MET_UCHAR", "").replace("LOCAL", "slice%03d.raw 1 2 1"),
    ];
    for h in unsupported {
        let r = read_mha(dir.path(), "u.mha", &h, &[0; 6]);
        assert!(matches!(r, Err(ReadError::Unsupported { .. })), "{h}: {r:?}");
    }
    let r = read_mha(dir.path(), "m.mha", &header("2 1 1", "MET_UCHAR", "ElementByteOrderMSB = maybe\n"), &[0; 2]);
    assert!(matches!(r, Err(ReadError::Header { .. })), "{r:?}");
}

#[test]
fn missing_data_file_names_it() {
    let dir = tempfile::tempdir().unwrap();
    let text = "NDims = 3\nDimSize = 1 1 1\nElementType = MET_UCHAR\nElementDataFile = gone.raw\n";
    std::fs::write(dir.path().join("g.mhd"), text).unwrap();
    let r = read(&dir.path().join("g.mhd"));
    let is_missing = |e: &ReadError| matches!(e, ReadError::Io { path, .. } if path.ends_with("gone.raw"));
    assert!(
        matches!(&r, Err(ReadError::DataFile { header, source }) if header.ends_with("g.mhd") && is_missing(source)),
        "{r:?}"
    );
}

#[test]
fn non_finite_voxels_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let data = encode_scalars(&Scalars::F32(vec![0.0, f32::INFINITY]), Endian::Big);
    let r = read_mha(dir.path(), "n.mha", &header("2 1 1", "MET_FLOAT", "ElementByteOrderMSB = True\n"), &data);
    assert!(matches!(r, Err(ReadError::Volume { source: VolumeError::NonFinite { index: 1, .. }, .. })), "{r:?}");
}

#[test]
fn write_refuses_value_scaling() {
    let dir = tempfile::tempdir().unwrap();
    let v = Volume::new(
        [1, 1, 1],
        Scalars::U8(vec![1]),
        [1.0; 3],
        [0.0; 3],
        voxray_core::volume::IDENTITY_ROWS,
        ValueScaling { slope: 2.0, intercept: 0.0 },
    )
    .unwrap();
    assert!(metaimage::write_mha(&dir.path().join("s.mha"), &v, false).is_err());
}
