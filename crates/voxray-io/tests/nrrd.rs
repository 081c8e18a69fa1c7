//! NRRD reader: the shared FLAIR scan, round trips through files the tests write, and bad input.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::excessive_precision)]

use std::io::Write;
use std::path::{Path, PathBuf};

use voxray_core::Volume;
use voxray_core::volume::{ScalarType, Scalars, ValueScaling, VolumeError};
use voxray_io::common::{Endian, encode_scalars};
use voxray_io::nrrd::{read, write_nrrd};
use voxray_io::{ReadError, ReadOptions};

const FLAIR: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../../shared/data/mri/FLAIR.nrrd");

fn opts() -> ReadOptions {
    ReadOptions::default()
}

/// Writes `bytes` to `name` in a fresh temp dir.
fn file(dir: &tempfile::TempDir, name: &str, bytes: &[u8]) -> PathBuf {
    let p = dir.path().join(name);
    std::fs::write(&p, bytes).unwrap();
    p
}

/// An attached NRRD with the given header fields (one per line) and data.
fn nrrd(fields: &str, data: &[u8]) -> Vec<u8> {
    let mut v = format!("NRRD0004\n{fields}\n\n").into_bytes();
    v.extend_from_slice(data);
    v
}

fn gzip(data: &[u8]) -> Vec<u8> {
    let mut e = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::fast());
    e.write_all(data).unwrap();
    e.finish().unwrap()
}

fn oblique(scalars: Scalars, dims: [usize; 3]) -> Volume {
    let (c, s) = (0.4f64.cos(), 0.4f64.sin());
    Volume::new(
        dims,
        scalars,
        [0.5, 1.25, 2.0],
        [-3.0, 7.5, 11.0],
        [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]],
        ValueScaling::IDENTITY,
    )
    .unwrap()
}

fn assert_same_geometry(a: &Volume, b: &Volume) {
    assert_eq!(a.dims(), b.dims());
    assert!((a.spacing() - b.spacing()).length() < 1e-9, "{} vs {}", a.spacing(), b.spacing());
    assert!((a.origin() - b.origin()).length() < 1e-9, "{} vs {}", a.origin(), b.origin());
    assert!(a.direction().abs_diff_eq(b.direction(), 1e-9), "{} vs {}", a.direction(), b.direction());
}

#[test]
fn flair_oblique_lps() {
    if !Path::new(FLAIR).exists() {
        eprintln!("skipping: {FLAIR} is absent");
        return;
    }
    let v = read(Path::new(FLAIR), &opts()).unwrap();
    assert_eq!(v.dims(), [124, 160, 140]);
    assert_eq!(v.scalar_type(), ScalarType::U8);
    // The file's LPS space directions; in RAS their x and y are negated.
    let dirs = [
        [-0.99359200921208746, 0.04970492721885441, -0.10151029228632795],
        [-0.016005020190061219, -0.95093665139041228, -0.30897139733494045],
        [-0.11188725988575336, -0.30536684015686016, 0.94563858529983524],
    ];
    let close = |a: [f64; 3], b: [f64; 3]| a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-9);
    for (a, d) in dirs.iter().enumerate() {
        let norm: f64 = d.iter().map(|x| x * x).sum::<f64>().sqrt();
        assert!((v.spacing()[a] - norm).abs() < 1e-12);
        let col = v.direction().col(a).to_array();
        let want = [-d[0] / norm, -d[1] / norm, d[2] / norm];
        assert!(close(col, want), "axis {a}: {col:?} vs {want:?}");
    }
    assert!(close(v.origin().to_array(), [-64.898239135742202, -110.4311447143555, -27.92553901672364]));
    let (lo, hi) = v.scalars().min_max().unwrap();
    assert!(lo >= 0.0 && hi > 0.0);
}

#[test]
fn round_trips_raw_and_gzip_several_types() {
    let dir = tempfile::tempdir().unwrap();
    let dims = [5, 4, 3];
    let n = 60;
    let all = [
        Scalars::U8((0..n).map(|i| i as u8).collect()),
        Scalars::I8((0..n).map(|i| i as i8 - 30).collect()),
        Scalars::U16((0..n).map(|i| i as u16 * 1000).collect()),
        Scalars::I16((0..n).map(|i| i as i16 * -500).collect()),
        Scalars::U32((0..n).map(|i| i as u32 * 70_000).collect()),
        Scalars::I32((0..n).map(|i| i * -70_000).collect()),
        Scalars::U64((0..n).map(|i| i as u64 * (1 << 40)).collect()),
        Scalars::I64((0..n).map(|i| -(i as i64) * (1 << 40)).collect()),
        Scalars::F32((0..n).map(|i| i as f32 * 0.25 - 3.0).collect()),
        Scalars::F64((0..n).map(|i| i as f64 * 1e-3).collect()),
    ];
    for s in all {
        let v = oblique(s, dims);
        for gz in [false, true] {
            let p = dir.path().join(format!("{}-{gz}.nrrd", v.scalar_type()));
            write_nrrd(&p, &v, gz).unwrap();
            let back = read(&p, &opts()).unwrap();
            assert_same_geometry(&back, &v);
            assert_eq!(back.scalars(), v.scalars());
        }
    }
}

#[test]
fn detached_big_endian_lps_with_skips() {
    let dir = tempfile::tempdir().unwrap();
    let s = Scalars::I16((0..24).map(|i| i * 100 - 1000).collect());
    // Two lines and 3 bytes to skip before the big-endian data.
    let mut data = b"junk line\nmore junk\nabc".to_vec();
    data.extend(encode_scalars(&s, Endian::Big));
    file(&dir, "vol.raw", &data);
    let header = "NRRD0005\ntype: short\ndimension: 3\nspace: LPS\nsizes: 2 3 4\n\
                  space directions: (2,0,0) (0,3,0) (0,0,4)\nspace origin: (10,20,30)\n\
                  endian: big\nencoding: raw\nline skip: 2\nbyte skip: 3\ndatafile: vol.raw\n";
    let p = file(&dir, "vol.nhdr", header.as_bytes());
    let v = read(&p, &opts()).unwrap();
    assert_eq!(v.scalars(), &s);
    assert_eq!(v.spacing().to_array(), [2.0, 3.0, 4.0]);
    assert_eq!(v.origin().to_array(), [-10.0, -20.0, 30.0]);
    assert_eq!(v.direction().col(0).to_array(), [-1.0, 0.0, 0.0]);
    assert_eq!(v.direction().col(1).to_array(), [0.0, -1.0, 0.0]);
    assert_eq!(v.direction().col(2).to_array(), [0.0, 0.0, 1.0]);

    // The same data gzip-compressed in a detached file named with `data file:`.
    file(&dir, "vol.raw.gz", &gzip(&encode_scalars(&s, Endian::Big)));
    let header =
        "NRRD0004\ntype: int16\ndimension: 3\nsizes: 2 3 4\nendian: big\nencoding: gz\ndata file: vol.raw.gz\n";
    let v = read(&file(&dir, "gz.nhdr", header.as_bytes()), &opts()).unwrap();
    assert_eq!(v.scalars(), &s);
    assert_eq!(v.spacing().to_array(), [1.0; 3]);
}

#[test]
fn byte_skip_minus_one_reads_the_end() {
    let dir = tempfile::tempdir().unwrap();
    let mut data = vec![0xee; 17];
    data.extend((0..8u8).collect::<Vec<_>>());
    let p = file(&dir, "a.nrrd", &nrrd("type: uchar\ndimension: 3\nsizes: 2 2 2\nencoding: raw\nbyte skip: -1", &data));
    assert_eq!(read(&p, &opts()).unwrap().scalars(), &Scalars::U8((0..8).collect()));
}

#[test]
fn two_d_four_d_spacings_ascii_and_ras() {
    let dir = tempfile::tempdir().unwrap();
    // 2D: z = 1, the third axis is the normal.
    let p = file(
        &dir,
        "2d.nrrd",
        &nrrd(
            "type: uint8\ndimension: 2\nsizes: 3 2\nspace: RAS\nspace directions: (0,2,0) (-1,0,0)\nencoding: raw",
            &[1, 2, 3, 4, 5, 6],
        ),
    );
    let v = read(&p, &opts()).unwrap();
    assert_eq!(v.dims(), [3, 2, 1]);
    assert_eq!(v.spacing().to_array(), [2.0, 1.0, 1.0]);
    assert_eq!(v.direction().col(2).to_array(), [0.0, 0.0, 1.0]);
    // 4D with a leading size-1 axis marked `none`; keys and `space dimension` fields are ignored/used.
    let p = file(
        &dir,
        "4d.nrrd",
        &nrrd(
            "type: float\ndimension: 4\nsizes: 1 2 1 2\nspace dimension: 3\nspace directions: none (1,0,0) (0,1,0) (0,0,5)\nkinds: list domain domain domain\nmy key:=value: with colon\nendian: little\nencoding: raw",
            &encode_scalars(&Scalars::F32(vec![1.0, 2.0, 3.0, 4.0]), Endian::Little),
        ),
    );
    let v = read(&p, &opts()).unwrap();
    assert_eq!(v.dims(), [2, 1, 2]);
    assert_eq!(v.spacing().to_array(), [1.0, 1.0, 5.0]);
    // Spacings without space directions (a negative one flips its axis), ascii data.
    let p = file(
        &dir,
        "sp.nrrd",
        &nrrd("type: double\ndimension: 3\nsizes: 2 1 2\nspacings: 0.5 2 -3\nencoding: ascii", b"1.5 2\n-3 4e2\n"),
    );
    let v = read(&p, &opts()).unwrap();
    assert_eq!(v.scalars(), &Scalars::F64(vec![1.5, 2.0, -3.0, 400.0]));
    assert_eq!(v.spacing().to_array(), [0.5, 2.0, 3.0]);
    assert_eq!(v.direction().col(2).to_array(), [0.0, 0.0, -1.0]);
}

#[test]
fn every_type_spelling() {
    let dir = tempfile::tempdir().unwrap();
    let spellings: [(&[&str], ScalarType); 10] = [
        (&["signed char", "int8", "int8_t"], ScalarType::I8),
        (&["uchar", "unsigned char", "uint8", "uint8_t"], ScalarType::U8),
        (&["short", "short int", "signed short", "signed short int", "int16", "int16_t"], ScalarType::I16),
        (&["ushort", "unsigned short", "unsigned short int", "uint16", "uint16_t"], ScalarType::U16),
        (&["int", "signed int", "int32", "int32_t"], ScalarType::I32),
        (&["uint", "unsigned int", "uint32", "uint32_t"], ScalarType::U32),
        (
            &["longlong", "long long", "long long int", "signed long long", "signed long long int", "int64", "int64_t"],
            ScalarType::I64,
        ),
        (&["ulonglong", "unsigned long long", "unsigned long long int", "uint64", "uint64_t"], ScalarType::U64),
        (&["float"], ScalarType::F32),
        (&["double"], ScalarType::F64),
    ];
    for (names, ty) in spellings {
        for name in names {
            let data = vec![0u8; ty.size() * 2];
            let p = file(
                &dir,
                "t.nrrd",
                &nrrd(&format!("type: {name}\ndimension: 3\nsizes: 2 1 1\nendian: little\nencoding: raw"), &data),
            );
            assert_eq!(read(&p, &opts()).unwrap().scalar_type(), ty, "{name}");
        }
    }
}

#[test]
fn truncation_at_every_length_is_an_error() {
    let dir = tempfile::tempdir().unwrap();
    let v = oblique(Scalars::U16((0..60).collect()), [5, 4, 3]);
    for gz in [false, true] {
        let p = dir.path().join("full.nrrd");
        write_nrrd(&p, &v, gz).unwrap();
        let full = std::fs::read(&p).unwrap();
        for len in 0..full.len() {
            let q = file(&dir, "cut.nrrd", &full[..len]);
            assert!(read(&q, &opts()).is_err(), "gzip {gz}, cut at {len} of {}", full.len());
        }
    }
}

#[test]
fn bad_input_gets_the_right_error() {
    let dir = tempfile::tempdir().unwrap();
    let base = "dimension: 3\nencoding: raw\nendian: little";
    let read_bytes = |name: &str, bytes: &[u8], o: &ReadOptions| read(&file(&dir, name, bytes), o);

    let e = read_bytes("m.nrrd", b"NRRX0004\ntype: uchar\n\n", &opts());
    assert!(matches!(e, Err(ReadError::Magic { .. })), "{e:?}");
    let e = read_bytes("short.nrrd", &nrrd(&format!("type: uchar\nsizes: 4 4 4\n{base}"), &[0; 63]), &opts());
    assert!(matches!(e, Err(ReadError::Truncated { expected: 64, found: 63, .. })), "{e:?}");
    let e = read_bytes(
        "huge.nrrd",
        &nrrd(&format!("type: double\nsizes: 2147483648 2147483648 2147483648\n{base}"), &[]),
        &opts(),
    );
    assert!(matches!(e, Err(ReadError::TooLarge { .. })), "{e:?}");
    for sizes in ["-2 3 4", "0 3 4", "3 4", "2 3 x", "18446744073709551616 1 1", "1099511627776 1 1"] {
        let e = read_bytes("bad.nrrd", &nrrd(&format!("type: uchar\nsizes: {sizes}\n{base}"), &[0; 64]), &opts());
        assert!(matches!(e, Err(ReadError::Header { .. })), "{sizes}: {e:?}");
    }
    let small = ReadOptions::with_budget(100);
    let e = read_bytes("cap.nrrd", &nrrd(&format!("type: ushort\nsizes: 8 8 1\n{base}"), &[0; 128]), &small);
    assert!(matches!(e, Err(ReadError::TooLarge { .. })), "{e:?}");
    let bomb = gzip(&vec![0u8; 100_000]);
    let e = read_bytes("bomb.nrrd", &nrrd("type: uchar\nsizes: 4 4 4\ndimension: 3\nencoding: gzip", &bomb), &opts());
    assert!(matches!(e, Err(ReadError::Corrupt { .. })), "{e:?}");
    let e = read_bytes("ty.nrrd", &nrrd(&format!("type: quaternion\nsizes: 1 1 1\n{base}"), &[0; 8]), &opts());
    assert!(matches!(e, Err(ReadError::Header { .. })), "{e:?}");
    let e = read_bytes("enc.nrrd", &nrrd("type: uchar\nsizes: 1 1 1\ndimension: 3\nencoding: bzip2", &[0; 8]), &opts());
    assert!(matches!(e, Err(ReadError::Unsupported { .. })), "{e:?}");
    let e = read_bytes(
        "list.nhdr",
        b"NRRD0004\ntype: uchar\nsizes: 1 1 1\ndimension: 3\ndata file: LIST\na.raw\n",
        &opts(),
    );
    assert!(matches!(e, Err(ReadError::Unsupported { .. })), "{e:?}");
    let e = read_bytes(
        "fmt.nhdr",
        b"NRRD0004\ntype: uchar\nsizes: 1 1 2\ndimension: 3\ndata file: s%03d.raw 1 2 1\n",
        &opts(),
    );
    assert!(matches!(e, Err(ReadError::Unsupported { .. })), "{e:?}");
    let e =
        read_bytes("noend.nrrd", &nrrd("type: ushort\nsizes: 1 1 1\ndimension: 3\nencoding: raw", &[0; 2]), &opts());
    assert!(matches!(e, Err(ReadError::Header { .. })), "missing endian: {e:?}");
    let e = read_bytes(
        "dir.nrrd",
        &nrrd(
            &format!("type: uchar\nsizes: 1 1 1\nspace: LPS\nspace directions: (1,0,0) (0,0,0) (0,0,1)\n{base}"),
            &[0],
        ),
        &opts(),
    );
    assert!(matches!(e, Err(ReadError::Header { .. })), "zero direction: {e:?}");
    let e = read_bytes(
        "rgb.nrrd",
        &nrrd(
            &format!("type: uchar\nsizes: 3 1 1\nspace: RAS\nspace directions: none (1,0,0) (0,1,0)\n{base}"),
            &[0; 3],
        ),
        &opts(),
    );
    assert!(matches!(e, Err(ReadError::Unsupported { .. })), "component axis: {e:?}");
    let e = read_bytes(
        "miss.nhdr",
        b"NRRD0004\ntype: uchar\nsizes: 1 1 1\ndimension: 3\ndata file: nowhere.raw\n",
        &opts(),
    );
    // The error names the header and the data file it names.
    let e = e.unwrap_err();
    assert!(matches!(&e, ReadError::DataFile { source, .. } if matches!(**source, ReadError::Io { .. })), "{e:?}");
    let message = e.to_string();
    assert!(message.contains("miss.nhdr") && message.contains("nowhere.raw"), "{message}");

    // NaN and infinity in float data.
    for bad in [f32::NAN, f32::INFINITY] {
        let data = encode_scalars(&Scalars::F32(vec![0.0, 1.0, bad, 2.0]), Endian::Little);
        let e = read_bytes("nan.nrrd", &nrrd(&format!("type: float\nsizes: 2 2 1\n{base}"), &data), &opts());
        assert!(matches!(e, Err(ReadError::Volume { source: VolumeError::NonFinite { index: 2, .. }, .. })), "{e:?}");
    }
}
