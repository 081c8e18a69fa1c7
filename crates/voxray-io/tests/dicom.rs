//! DICOM series reader: the shared MR scout series, series written here with dicom-object (sorting,
//! transfer syntaxes, rescale), and series whose slices disagree.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};

use dicom_core::value::PrimitiveValue;
use dicom_core::{DataElement, VR};
use dicom_dictionary_std::{tags, uids};
use dicom_object::{FileMetaTableBuilder, InMemDicomObject};
use voxray_core::volume::{ScalarType, Scalars, ValueScaling};
use voxray_io::dicom::read_series;
use voxray_io::{ReadError, ReadOptions};

const SCOUT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../../shared/data/dicom/cptac-sar-mr-scout");

fn opts() -> ReadOptions {
    ReadOptions::default()
}

/// One synthetic slice: 4 columns × 3 rows of u16 unless changed.
#[derive(Clone)]
struct Slice {
    rows: u16,
    cols: u16,
    position: [f64; 3],
    orientation: [f64; 6],
    spacing: [f64; 2],
    rescale: Option<(f64, f64)>,
    signed: bool,
    samples: u16,
    value: u16,
    ts: &'static str,
}

impl Slice {
    fn at(z: f64, value: u16) -> Slice {
        Slice {
            rows: 3,
            cols: 4,
            position: [-10.0, 20.0, z],
            orientation: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0],
            spacing: [0.5, 0.25],
            rescale: None,
            signed: false,
            samples: 1,
            value,
            ts: uids::EXPLICIT_VR_LITTLE_ENDIAN,
        }
    }

    /// Writes the slice as `dir/name`; pixel (x, y) holds `value + x + 10 y`.
    fn write(&self, dir: &Path, name: &str) -> PathBuf {
        let ds = |v: &[f64]| PrimitiveValue::Strs(v.iter().map(|x| x.to_string()).collect::<Vec<_>>().into());
        let mut obj = InMemDicomObject::new_empty();
        let n = self.rows as usize * self.cols as usize;
        let pixels: Vec<u16> = (0..n)
            .map(|i| self.value.wrapping_add((i % self.cols as usize + 10 * (i / self.cols as usize)) as u16))
            .collect();
        obj.put(DataElement::new(tags::SOP_CLASS_UID, VR::UI, PrimitiveValue::from("1.2.840.10008.5.1.4.1.1.4")));
        obj.put(DataElement::new(tags::SAMPLES_PER_PIXEL, VR::US, PrimitiveValue::from(self.samples)));
        obj.put(DataElement::new(tags::ROWS, VR::US, PrimitiveValue::from(self.rows)));
        obj.put(DataElement::new(tags::COLUMNS, VR::US, PrimitiveValue::from(self.cols)));
        obj.put(DataElement::new(tags::BITS_ALLOCATED, VR::US, PrimitiveValue::from(16u16)));
        obj.put(DataElement::new(tags::BITS_STORED, VR::US, PrimitiveValue::from(16u16)));
        obj.put(DataElement::new(tags::PIXEL_REPRESENTATION, VR::US, PrimitiveValue::from(self.signed as u16)));
        obj.put(DataElement::new(tags::PIXEL_SPACING, VR::DS, ds(&self.spacing)));
        obj.put(DataElement::new(tags::IMAGE_POSITION_PATIENT, VR::DS, ds(&self.position)));
        obj.put(DataElement::new(tags::IMAGE_ORIENTATION_PATIENT, VR::DS, ds(&self.orientation)));
        obj.put(DataElement::new(tags::SERIES_INSTANCE_UID, VR::UI, PrimitiveValue::from("1.2.3.4")));
        if let Some((slope, intercept)) = self.rescale {
            obj.put(DataElement::new(tags::RESCALE_SLOPE, VR::DS, ds(&[slope])));
            obj.put(DataElement::new(tags::RESCALE_INTERCEPT, VR::DS, ds(&[intercept])));
        }
        obj.put(DataElement::new(tags::PIXEL_DATA, VR::OW, PrimitiveValue::U16(pixels.into())));
        let meta = FileMetaTableBuilder::new()
            .transfer_syntax(self.ts)
            .media_storage_sop_class_uid("1.2.840.10008.5.1.4.1.1.4")
            .media_storage_sop_instance_uid(format!("1.2.3.4.{}", self.value));
        let path = dir.join(name);
        obj.with_meta(meta).unwrap().write_to_file(&path).unwrap();
        path
    }
}

/// Writes the slices as `s0.dcm`, `s1.dcm`, … into a fresh directory.
fn series(slices: &[Slice]) -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    for (i, s) in slices.iter().enumerate() {
        s.write(dir.path(), &format!("s{i}.dcm"));
    }
    dir
}

fn series_error(slices: &[Slice]) -> ReadError {
    let dir = series(slices);
    read_series(dir.path(), &opts()).unwrap_err()
}

#[test]
fn shared_scout_series_sorted_by_position() {
    let dir = Path::new(SCOUT);
    if !dir.is_dir() {
        eprintln!("skipping: {SCOUT} is absent");
        return;
    }
    let v = read_series(dir, &opts()).unwrap();
    assert_eq!(v.dims(), [512, 512, 3]);
    assert_eq!(v.scalar_type(), ScalarType::U16);
    let sp = v.spacing().to_array();
    assert!((sp[0] - 0.977).abs() < 1e-3 && (sp[1] - 0.977).abs() < 1e-3 && (sp[2] - 12.0).abs() < 1e-3, "{sp:?}");
    // The files hold z = 12, 0, −12: sorted, slice k lies at origin + k·12 mm along the third
    // direction column, and that column points along the slice normal (here +z, as in LPS).
    let (o, k) = (v.origin().to_array(), v.direction().col(2).to_array());
    let slice_z = |i: f64| o[2] + k[2] * sp[2] * i;
    assert!((slice_z(0.0) + 12.0).abs() < 1e-3 && slice_z(1.0).abs() < 1e-3 && (slice_z(2.0) - 12.0).abs() < 1e-3);
    // The first slice of the volume holds the pixels of the file at z = −12.
    let lowest = (1..=3)
        .map(|i| dicom_object::open_file(dir.join(format!("1-{i}.dcm"))).unwrap())
        .find(|f| f.element(tags::IMAGE_POSITION_PATIENT).unwrap().to_multi_float64().unwrap()[2] < -11.0)
        .unwrap();
    let px = lowest.element(tags::PIXEL_DATA).unwrap().to_bytes().unwrap();
    let first: Vec<u16> = px.chunks_exact(2).take(512 * 512).map(|c| u16::from_le_bytes([c[0], c[1]])).collect();
    assert_eq!(&v.scalars().to_f32_vec()[..512 * 512], &first.iter().map(|&x| x as f32).collect::<Vec<_>>()[..]);
}

#[test]
fn shuffled_slices_are_sorted_and_placed_in_ras() {
    // Names in an order unrelated to position.
    let dir = tempfile::tempdir().unwrap();
    for (name, z, value) in [("b.dcm", 5.0, 200), ("a.dcm", 7.5, 300), ("d.dcm", 0.0, 0), ("c.dcm", 2.5, 100)] {
        Slice::at(z, value).write(dir.path(), name);
    }
    std::fs::write(dir.path().join("CITATION.txt"), "not DICOM").unwrap();
    let v = read_series(dir.path(), &opts()).unwrap();
    assert_eq!(v.dims(), [4, 3, 4]);
    assert_eq!(v.scalar_type(), ScalarType::U16);
    assert_eq!(v.spacing().to_array(), [0.25, 0.5, 2.5]);
    assert_eq!(v.scaling(), ValueScaling::IDENTITY);
    for k in 0..4 {
        for (x, y) in [(0, 0), (3, 0), (1, 2)] {
            assert_eq!(v.scalars().get_f64(v.index(x, y, k)), (100 * k + x + 10 * y) as f64);
        }
    }
    // LPS → RAS: x and y negated.
    assert_eq!(v.origin().to_array(), [10.0, -20.0, 0.0]);
    assert_eq!(v.direction().col(0).to_array(), [-1.0, 0.0, 0.0]);
    assert_eq!(v.direction().col(1).to_array(), [0.0, -1.0, 0.0]);
    assert_eq!(v.direction().col(2).to_array(), [0.0, 0.0, 1.0]);
}

#[test]
fn sagittal_big_endian_implicit_and_signed() {
    // Sagittal: rows along +y (LPS posterior), columns along −z; normal = row × column = −x.
    let mut slices: Vec<Slice> = (0..3)
        .map(|i| Slice {
            orientation: [0.0, 1.0, 0.0, 0.0, 0.0, -1.0],
            position: [-3.0 * i as f64, 0.0, 0.0],
            ..Slice::at(0.0, i * 100)
        })
        .collect();
    slices[1].ts = "1.2.840.10008.1.2.2"; // explicit VR big endian
    slices[2].ts = uids::IMPLICIT_VR_LITTLE_ENDIAN;
    let dir = series(&slices);
    let v = read_series(dir.path(), &opts()).unwrap();
    assert_eq!(v.spacing().to_array(), [0.25, 0.5, 3.0]);
    // Sorted along the normal (−x in LPS): slice 0 is at LPS x = 0, slice 2 at x = −6.
    for k in 0..3 {
        assert_eq!(v.scalars().get_f64(v.index(1, 1, k)), (100 * k + 11) as f64, "slice {k}");
    }
    assert_eq!(v.direction().col(0).to_array(), [-0.0, -1.0, 0.0]);
    assert_eq!(v.direction().col(1).to_array(), [-0.0, -0.0, -1.0]);
    assert_eq!(v.direction().col(2).to_array(), [1.0, -0.0, 0.0]);

    let signed: Vec<Slice> = (0..2).map(|i| Slice { signed: true, ..Slice::at(i as f64, 65535 - 20) }).collect();
    let v = read_series(series(&signed).path(), &opts()).unwrap();
    assert_eq!(v.scalar_type(), ScalarType::I16);
    assert_eq!(v.scalars().get_f64(0), -21.0);
}

#[test]
fn rescale_kept_as_scaling_or_applied_when_slices_differ() {
    let same: Vec<Slice> = (0..2).map(|i| Slice { rescale: Some((2.0, -1024.0)), ..Slice::at(i as f64, 10) }).collect();
    let v = read_series(series(&same).path(), &opts()).unwrap();
    assert_eq!(v.scalar_type(), ScalarType::U16);
    assert_eq!(v.scaling(), ValueScaling { slope: 2.0, intercept: -1024.0 });
    assert_eq!(v.physical(0), -1004.0);

    let mut differ = same.clone();
    differ[1].rescale = Some((0.5, 3.0));
    let v = read_series(series(&differ).path(), &opts()).unwrap();
    assert_eq!(v.scalar_type(), ScalarType::F32);
    assert_eq!(v.scaling(), ValueScaling::IDENTITY);
    let Scalars::F32(f) = v.scalars() else { panic!("expected f32") };
    assert_eq!((f[0], f[12]), (-1004.0, 8.0));
}

#[test]
fn disagreeing_slices_are_series_errors() {
    let base = || (0..3).map(|i| Slice::at(2.0 * i as f64, i as u16)).collect::<Vec<_>>();
    let check = |slices: Vec<Slice>, needle: &str| {
        let e = series_error(&slices);
        match &e {
            ReadError::Series { what, path } => {
                assert!(what.contains(needle), "{needle}: {e}");
                assert!(path.extension().is_some_and(|x| x == "dcm"), "names the slice: {e}");
            }
            _ => panic!("{needle}: expected a Series error, got {e:?}"),
        }
    };
    let mut s = base();
    s[2].rows = 4;
    check(s, "size");
    let mut s = base();
    s[1].orientation = [1.0, 0.0, 0.0, 0.0, 0.999, 0.0447];
    check(s, "ImageOrientationPatient");
    let mut s = base();
    s[1].spacing = [0.5, 0.3];
    check(s, "PixelSpacing");
    let mut s = base();
    s[2].position[2] = 5.0;
    check(s, "uneven gap");
    let mut s = base();
    s[2].position[2] = 2.0;
    check(s, "same position");
    let mut s = base();
    s[1].position[0] += 1.0;
    check(s, "off the line");
}

#[test]
fn unsupported_and_bad_files() {
    // A compressed transfer syntax: patch the meta group of a valid file to RLE Lossless.
    let dir = series(&[Slice::at(0.0, 0)]);
    let p = dir.path().join("s0.dcm");
    let mut bytes = std::fs::read(&p).unwrap();
    let at = bytes.windows(20).position(|w| w == b"1.2.840.10008.1.2.1\0").unwrap();
    bytes[at..at + 20].copy_from_slice(b"1.2.840.10008.1.2.5\0");
    std::fs::write(&p, &bytes).unwrap();
    match read_series(dir.path(), &opts()) {
        Err(ReadError::Unsupported { what, .. }) => {
            assert!(what.contains("1.2.840.10008.1.2.5") && what.contains("gdcmconv"))
        }
        e => panic!("expected Unsupported, got {e:?}"),
    }

    let e = read_series(series(&[Slice { samples: 3, ..Slice::at(0.0, 0) }]).path(), &opts());
    assert!(matches!(e, Err(ReadError::Unsupported { .. })), "{e:?}");

    // No DICOM files at all.
    let empty = tempfile::tempdir().unwrap();
    std::fs::write(empty.path().join("CITATION.txt"), "text").unwrap();
    let e = read_series(empty.path(), &opts());
    assert!(matches!(e, Err(ReadError::Series { .. })), "{e:?}");

    // The memory cap.
    let two = series(&[Slice::at(0.0, 0), Slice::at(1.0, 0)]);
    let e = read_series(two.path(), &ReadOptions::with_budget(40));
    assert!(matches!(e, Err(ReadError::TooLarge { .. })), "{e:?}");

    // A file cut at any length is an error, never a panic.
    let one = series(&[Slice::at(0.0, 0)]);
    let full = std::fs::read(one.path().join("s0.dcm")).unwrap();
    let cut = tempfile::tempdir().unwrap();
    for len in 0..full.len() {
        std::fs::write(cut.path().join("cut.dcm"), &full[..len]).unwrap();
        assert!(read_series(cut.path(), &opts()).is_err(), "cut at {len} of {}", full.len());
    }
}

#[test]
fn a_truncated_last_or_middle_slice_fails_naming_it() {
    // Cut to 100 bytes the last slice lost its magic and was skipped (a series one slice short,
    // exit 0); a cut middle slice was skipped and the gap blamed. A series is whole or an error.
    for victim in ["s2.dcm", "s1.dcm"] {
        let dir = series(&[Slice::at(0.0, 0), Slice::at(1.0, 0), Slice::at(2.0, 0)]);
        let p = dir.path().join(victim);
        let bytes = std::fs::read(&p).unwrap();
        for len in [100, 131, bytes.len() / 2, bytes.len() - 1] {
            std::fs::write(&p, &bytes[..len]).unwrap();
            let e = read_series(dir.path(), &opts()).unwrap_err();
            let message = e.to_string();
            assert!(message.contains(victim), "{victim} cut to {len}: {message}");
            assert!(!message.contains("gap"), "{victim} cut to {len}: {message}");
        }
    }
}

#[test]
fn stray_files_are_told_by_their_first_bytes() {
    // A 3 GiB stray file (sparse) beside the slices, under a 1 GiB budget: it was read whole to
    // look for the magic (and refused for its size); now 132 bytes tell it is not a slice.
    let dir = series(&[Slice::at(0.0, 0), Slice::at(1.0, 0)]);
    let stray = std::fs::File::create(dir.path().join("scanner-dump.bin")).unwrap();
    stray.set_len(3 << 30).unwrap();
    let v = read_series(dir.path(), &ReadOptions::with_budget(1 << 30)).unwrap();
    assert_eq!(v.dims(), [4, 3, 2]);
}

#[test]
fn deep_nesting_is_refused_by_a_walk_that_does_not_recurse() {
    // A valid slice with 50 000 nested sequences before its pixels, read on a thread with a
    // 256 KiB stack: the parser's recursion would overflow it; the walk refuses the file first.
    let dir = series(&[Slice::at(0.0, 0)]);
    let p = dir.path().join("s0.dcm");
    let bytes = std::fs::read(&p).unwrap();
    // The data set starts after the meta group: its first element is SOP Class UID (0008,0016).
    let at = bytes.windows(4).rposition(|w| w == [0x08, 0x00, 0x16, 0x00]).unwrap();
    let mut nested = Vec::new();
    for _ in 0..50_000 {
        nested.extend_from_slice(&[0x08, 0x00, 0x15, 0x11, b'S', b'Q', 0, 0, 0xFF, 0xFF, 0xFF, 0xFF]);
        nested.extend_from_slice(&[0xFE, 0xFF, 0x00, 0xE0, 0xFF, 0xFF, 0xFF, 0xFF]);
    }
    std::fs::write(&p, [&bytes[..at], &nested, &bytes[at..]].concat()).unwrap();
    let path = dir.path().to_path_buf();
    let e = std::thread::Builder::new()
        .stack_size(256 << 10)
        .spawn(move || read_series(&path, &opts()).unwrap_err().to_string())
        .unwrap()
        .join()
        .unwrap();
    assert!(e.contains("nest") && e.contains("s0.dcm"), "{e}");
    // The walk accepts every file the other tests write: here, the unmodified slice.
    std::fs::write(&p, &bytes).unwrap();
    assert!(read_series(dir.path(), &opts()).is_ok());
}

#[test]
fn a_lying_element_length_is_refused_before_the_parser_allocates_it() {
    // PixelSpacing claiming 3.9 GB in a file of a few hundred bytes.
    let dir = series(&[Slice::at(0.0, 0)]);
    let p = dir.path().join("s0.dcm");
    let mut bytes = std::fs::read(&p).unwrap();
    let at = bytes.windows(4).rposition(|w| w == [0x28, 0x00, 0x30, 0x00]).unwrap();
    // Explicit VR little endian: tag, "DS", a 2-byte length; make it an "UN" with a 4-byte one.
    let rest = bytes.split_off(at);
    bytes.extend_from_slice(&[0x28, 0x00, 0x30, 0x00, b'U', b'N', 0, 0]);
    bytes.extend_from_slice(&0xF000_0000u32.to_le_bytes());
    bytes.extend_from_slice(&rest[8..]);
    std::fs::write(&p, &bytes).unwrap();
    let e = read_series(dir.path(), &opts()).unwrap_err().to_string();
    assert!(e.contains("declares") && e.contains("s0.dcm"), "{e}");
}

#[test]
fn an_undefined_length_un_sequence_is_walked_in_the_data_sets_encoding() {
    // The parser reads an undefined-length UN element as a sequence in the data set's own
    // encoding (explicit VR here), so the walk must too: read as implicit VR, the inner element's
    // VR and length bytes would make a length of 280 917 and the valid file would be refused.
    let dir = series(&[Slice::at(0.0, 0)]);
    let p = dir.path().join("s0.dcm");
    let bytes = std::fs::read(&p).unwrap();
    let at = bytes.windows(4).rposition(|w| w == [0x08, 0x00, 0x16, 0x00]).unwrap();
    let mut un = vec![0x08, 0x00, 0x15, 0x11, b'U', b'N', 0, 0, 0xFF, 0xFF, 0xFF, 0xFF];
    un.extend_from_slice(&[0xFE, 0xFF, 0x00, 0xE0, 0xFF, 0xFF, 0xFF, 0xFF]);
    un.extend_from_slice(&[0x08, 0x00, 0x50, 0x11, b'U', b'I', 4, 0, b'1', b'.', b'2', 0]);
    un.extend_from_slice(&[0xFE, 0xFF, 0x0D, 0xE0, 0, 0, 0, 0]);
    un.extend_from_slice(&[0xFE, 0xFF, 0xDD, 0xE0, 0, 0, 0, 0]);
    std::fs::write(&p, [&bytes[..at], &un, &bytes[at..]].concat()).unwrap();
    let v = read_series(dir.path(), &opts()).unwrap();
    assert_eq!(v.dims(), [4, 3, 1]);
}
