//! VTK ImageData reader: the shared hydrogen file, round trips in every storage mode, hand-made
//! big-endian and base64-appended files, and bad input.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::io::Write;
use std::path::{Path, PathBuf};

use base64::Engine;
use base64::engine::general_purpose::STANDARD;
use voxray_core::Volume;
use voxray_core::volume::{ScalarType, Scalars, ValueScaling, VolumeError};
use voxray_io::common::{Endian, encode_scalars};
use voxray_io::vti::{VtiHeader, VtiMode, read, write_vti};
use voxray_io::{ReadError, ReadOptions};

const HYDROGEN: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../../shared/data/vtk/hydrogen.vti");

fn opts() -> ReadOptions {
    ReadOptions::default()
}

fn file(dir: &tempfile::TempDir, name: &str, bytes: &[u8]) -> PathBuf {
    let p = dir.path().join(name);
    std::fs::write(&p, bytes).unwrap();
    p
}

/// Every mode [`write_vti`] has.
fn modes() -> Vec<VtiMode> {
    let mut m = vec![VtiMode::Ascii];
    for header in [VtiHeader::UInt32, VtiHeader::UInt64] {
        for zlib in [false, true] {
            m.push(VtiMode::Binary { zlib, header });
            m.push(VtiMode::Appended { zlib, header });
        }
    }
    m
}

fn oblique(scalars: Scalars, dims: [usize; 3]) -> Volume {
    let (c, s) = (0.3f64.cos(), 0.3f64.sin());
    Volume::new(
        dims,
        scalars,
        [0.5, 1.5, 2.5],
        [4.0, -2.0, 9.0],
        [[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]],
        ValueScaling::IDENTITY,
    )
    .unwrap()
}

/// A file with one hand-made `DataArray` of 2×2×1 voxels.
fn vti(file_attrs: &str, array_attrs: &str, content: &str) -> Vec<u8> {
    format!(
        "<?xml version=\"1.0\"?>\n<VTKFile type=\"ImageData\" version=\"1.0\" {file_attrs}>\n\
         <ImageData WholeExtent=\"0 1 0 1 0 0\" Origin=\"0 0 0\" Spacing=\"1 1 1\">\n<Piece Extent=\"0 1 0 1 0 0\">\n\
         <PointData Scalars=\"v\"><DataArray Name=\"v\" {array_attrs}>{content}</DataArray></PointData>\n\
         </Piece>\n</ImageData>\n</VTKFile>\n"
    )
    .into_bytes()
}

fn zlib(data: &[u8]) -> Vec<u8> {
    let mut e = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::fast());
    e.write_all(data).unwrap();
    e.finish().unwrap()
}

#[test]
fn hydrogen_binary_zlib() {
    if !Path::new(HYDROGEN).exists() {
        eprintln!("skipping: {HYDROGEN} is absent");
        return;
    }
    let v = read(Path::new(HYDROGEN), &opts()).unwrap();
    assert_eq!(v.dims(), [64, 64, 64]);
    assert_eq!(v.scalar_type(), ScalarType::F32);
    assert_eq!(v.spacing().to_array(), [1.0; 3]);
    let (lo, hi) = v.scalars().min_max().unwrap();
    assert!(lo >= 0.0 && hi > lo, "range {lo}..{hi}");
}

#[test]
fn round_trips_in_every_mode() {
    let dir = tempfile::tempdir().unwrap();
    // 20×17×13 u16 is 8840 bytes: three zlib blocks, the last one partial.
    let dims = [20, 17, 13];
    let n = 20 * 17 * 13;
    let volumes = [
        oblique(Scalars::U16((0..n).map(|i| (i * 7 % 65536) as u16).collect()), dims),
        oblique(Scalars::I8((0..60).map(|i| i as i8 - 30).collect()), [5, 4, 3]),
        oblique(Scalars::I32((0..60).map(|i| i * -70_000).collect()), [5, 4, 3]),
        oblique(Scalars::F32((0..60).map(|i| i as f32 * 0.1).collect()), [3, 4, 5]),
        oblique(Scalars::F64((0..60).map(|i| i as f64 * -1e-3).collect()), [3, 4, 5]),
        oblique(Scalars::U64((0..60).map(|i| i * 1_000_000).collect()), [60, 1, 1]),
    ];
    for v in &volumes {
        for mode in modes() {
            let p = dir.path().join("rt.vti");
            write_vti(&p, v, mode).unwrap();
            let back = read(&p, &opts()).unwrap_or_else(|e| panic!("{mode:?} {}: {e}", v.scalar_type()));
            assert_eq!(back.scalars(), v.scalars(), "{mode:?}");
            assert_eq!(back.dims(), v.dims());
            assert!((back.spacing() - v.spacing()).length() < 1e-12);
            assert!((back.origin() - v.origin()).length() < 1e-12);
            assert!(back.direction().abs_diff_eq(v.direction(), 1e-12), "{mode:?}");
        }
    }
}

#[test]
fn big_endian_base64_appended_named_array_and_offset_extent() {
    let dir = tempfile::tempdir().unwrap();
    let s = Scalars::I16(vec![-2, 300, 7, -32768]);
    let be = encode_scalars(&s, Endian::Big);
    // Big endian, UInt64 header, header and data in one base64 stream.
    let mut payload = 8u64.to_be_bytes().to_vec();
    payload.extend(&be);
    let f = vti(
        "byte_order=\"BigEndian\" header_type=\"UInt64\"",
        "type=\"Int16\" format=\"binary\"",
        &STANDARD.encode(&payload),
    );
    assert_eq!(read(&file(&dir, "be.vti", &f), &opts()).unwrap().scalars(), &s);

    // Big endian zlib, header base64-encoded apart from the blocks.
    let block = zlib(&be);
    let head: Vec<u8> = [1u32, 8, 0, block.len() as u32].iter().flat_map(|w| w.to_be_bytes()).collect();
    let text = format!("{}{}", STANDARD.encode(&head), STANDARD.encode(&block));
    let f =
        vti("byte_order=\"BigEndian\" compressor=\"vtkZLibDataCompressor\"", "type=\"Int16\" format=\"binary\"", &text);
    assert_eq!(read(&file(&dir, "bez.vti", &f), &opts()).unwrap().scalars(), &s);

    // Base64 appended data at a non-zero offset, with the array the `Scalars` attribute names
    // second, and a piece whose extent starts at (2, 3, 4).
    let le = encode_scalars(&s, Endian::Little);
    let mut other = 8u32.to_le_bytes().to_vec();
    other.extend([9u8; 8]);
    let mut mine = 8u32.to_le_bytes().to_vec();
    mine.extend(&le);
    let (a, b) = (STANDARD.encode(&other), STANDARD.encode(&mine));
    let f = format!(
        "<VTKFile type=\"ImageData\" byte_order=\"LittleEndian\">\n\
         <ImageData WholeExtent=\"2 3 3 4 4 4\" Origin=\"1 1 1\" Spacing=\"2 2 2\">\n<Piece Extent=\"2 3 3 4 4 4\">\n\
         <PointData Scalars=\"mine\">\n<DataArray type=\"UInt8\" Name=\"other\" format=\"appended\" offset=\"0\"/>\n\
         <DataArray type=\"Int16\" Name=\"mine\" format=\"appended\" offset=\"{}\"/>\n</PointData>\n\
         <CellData><DataArray type=\"Float32\" Name=\"cells\" format=\"ascii\">1</DataArray></CellData>\n\
         </Piece>\n</ImageData>\n<AppendedData encoding=\"base64\">\n   _{a}{b}\n</AppendedData>\n</VTKFile>\n",
        a.len()
    );
    let v = read(&file(&dir, "app64.vti", f.as_bytes()), &opts()).unwrap();
    assert_eq!(v.scalars(), &s);
    assert_eq!(v.origin().to_array(), [5.0, 7.0, 9.0]);
}

#[test]
fn truncation_at_every_length_is_an_error() {
    let dir = tempfile::tempdir().unwrap();
    let v = oblique(Scalars::U16((0..60).collect()), [5, 4, 3]);
    for mode in modes() {
        let p = dir.path().join("full.vti");
        write_vti(&p, &v, mode).unwrap();
        let full = std::fs::read(&p).unwrap();
        // Every length within the data and the tags around it; every 7th elsewhere (speed). A cut
        // that only drops the final newline leaves a whole file.
        let whole = full.trim_ascii_end().len();
        for len in (0..whole).filter(|l| l % 7 == 0 || *l > full.len().saturating_sub(400)) {
            let q = file(&dir, "cut.vti", &full[..len]);
            assert!(read(&q, &opts()).is_err(), "{mode:?}: cut at {len} of {}", full.len());
        }
    }
}

#[test]
fn bad_input_gets_the_right_error() {
    let dir = tempfile::tempdir().unwrap();
    let ascii4 = "type=\"UInt8\" format=\"ascii\"";
    let r = |name: &str, bytes: &[u8], o: &ReadOptions| read(&file(&dir, name, bytes), o);

    let e = r("magic.vti", b"\x89PNG\r\n", &opts());
    assert!(matches!(e, Err(ReadError::Magic { .. })), "{e:?}");
    let e = r("nofile.vti", b"<?xml version=\"1.0\"?><Other/>", &opts());
    assert!(matches!(e, Err(ReadError::Magic { .. })), "{e:?}");
    let e = r("comp.vti", &vti("", "type=\"UInt8\" format=\"ascii\" NumberOfComponents=\"3\"", "1 2 3 4"), &opts());
    assert!(matches!(e, Err(ReadError::Unsupported { .. })), "{e:?}");
    let e = r("lz4.vti", &vti("compressor=\"vtkLZ4DataCompressor\"", ascii4, "1 2 3 4"), &opts());
    assert!(matches!(e, Err(ReadError::Unsupported { .. })), "{e:?}");
    let e = r("type.vti", &vti("", "type=\"Complex64\" format=\"ascii\"", "1 2 3 4"), &opts());
    assert!(matches!(e, Err(ReadError::Header { .. })), "{e:?}");
    let e = r("few.vti", &vti("", ascii4, "1 2 3"), &opts());
    assert!(matches!(e, Err(ReadError::Corrupt { .. })), "{e:?}");
    let two = String::from_utf8(vti("", ascii4, "1 2 3 4"))
        .unwrap()
        .replace("</Piece>", "</Piece><Piece Extent=\"0 1 0 1 0 0\"></Piece>");
    let e = r("two.vti", two.as_bytes(), &opts());
    assert!(matches!(e, Err(ReadError::Unsupported { .. })), "{e:?}");

    // Absurd, negative and overflowing extents.
    let good = String::from_utf8(vti("", ascii4, "1 2 3 4")).unwrap();
    for (extent, tooler) in [
        ("0 2147483647 0 2147483647 0 2147483647", true),
        ("0 -5 0 1 0 0", false),
        ("0 9223372036854775807 0 1 0 0", false),
        ("-9223372036854775808 9223372036854775807 0 1 0 0", false),
        ("0 1 0 1", false),
    ] {
        let f = good.replace("Extent=\"0 1 0 1 0 0\">", &format!("Extent=\"{extent}\">"));
        let e = r("ext.vti", f.as_bytes(), &opts());
        if tooler {
            assert!(matches!(e, Err(ReadError::TooLarge { .. })), "{extent}: {e:?}");
        } else {
            assert!(matches!(e, Err(ReadError::Header { .. })), "{extent}: {e:?}");
        }
    }
    let e = r("cap.vti", &vti("", "type=\"Float64\" format=\"ascii\"", "1 2 3 4"), &ReadOptions::with_budget(31));
    assert!(matches!(e, Err(ReadError::TooLarge { .. })), "{e:?}");

    // A header promising more bytes than the array needs; data shorter than promised.
    let payload = [20u32.to_le_bytes().to_vec(), vec![0; 20]].concat();
    let e = r("lie.vti", &vti("", "type=\"UInt8\" format=\"binary\"", &STANDARD.encode(&payload)), &opts());
    assert!(matches!(e, Err(ReadError::Header { .. })), "{e:?}");
    let payload = [4u32.to_le_bytes().to_vec(), vec![0; 3]].concat();
    let e = r("short.vti", &vti("", "type=\"UInt8\" format=\"binary\"", &STANDARD.encode(&payload)), &opts());
    assert!(matches!(e, Err(ReadError::Truncated { .. })), "{e:?}");

    // A zlib block that expands past the 4 bytes its header promises.
    let bomb = zlib(&[0u8; 50_000]);
    let head: Vec<u8> = [1u32, 4, 0, bomb.len() as u32].iter().flat_map(|w| w.to_le_bytes()).collect();
    let text = format!("{}{}", STANDARD.encode(&head), STANDARD.encode(&bomb));
    let e =
        r("bomb.vti", &vti("compressor=\"vtkZLibDataCompressor\"", "type=\"UInt8\" format=\"binary\"", &text), &opts());
    assert!(matches!(e, Err(ReadError::Corrupt { .. })), "{e:?}");
    // A block count so large its header cannot be there.
    let head: Vec<u8> = [u32::MAX, 0, 4].iter().flat_map(|w| w.to_le_bytes()).collect();
    let e = r(
        "blocks.vti",
        &vti("compressor=\"vtkZLibDataCompressor\"", "type=\"UInt8\" format=\"binary\"", &STANDARD.encode(&head)),
        &opts(),
    );
    assert!(matches!(e, Err(ReadError::Truncated { .. })), "{e:?}");
    let e = r("b64.vti", &vti("", "type=\"UInt8\" format=\"binary\"", "!!!!"), &opts());
    assert!(matches!(e, Err(ReadError::Corrupt { .. })), "{e:?}");

    // NaN and infinity.
    for bad in ["nan", "inf", "-inf"] {
        let e = r("nan.vti", &vti("", "type=\"Float32\" format=\"ascii\"", &format!("0 1 {bad} 2")), &opts());
        assert!(
            matches!(e, Err(ReadError::Volume { source: VolumeError::NonFinite { index: 2, .. }, .. })),
            "{bad}: {e:?}"
        );
    }
}
