//! DICOM series reader: a directory of single-frame slices, stacked into one volume.
//!
//! Every file with the DICOM magic (`DICM`, told by a file's first 132 bytes) is a slice, and so
//! must every file named `.dcm`, `.dicom` or `.ima` be; other files (a CITATION.txt) and a
//! DICOMDIR are skipped. A series loads every slice or fails naming the one that is wrong. Slices
//! must share size, orientation, pixel spacing and voxel type, be stored in a
//! native uncompressed transfer syntax, and lie evenly spaced along one line. They are sorted by
//! their position along the slice normal (row × column direction cosines).
//!
//! Invariant: the volume is in RAS+ world space (DICOM's LPS with x and y negated), its z axis
//! runs from the first to the last slice in position order, and its voxels are the stored values
//! with the common RescaleSlope/RescaleIntercept as value scaling — or, when slices disagree on
//! the rescale, physical `f32` values with identity scaling. The whole series is checked against
//! the memory budget once its first slice is read, before the others are. Before the DICOM parser
//! sees a slice, a walk (`scan_structure`) reads it as the parser will, without recursion: every length
//! within the file, numeric values whole, sequences at most [`MAX_SEQUENCE_DEPTH`] deep; the
//! parser recurses on nesting and allocates declared lengths, so neither may reach it unchecked.

use std::path::{Path, PathBuf};

use dicom_core::Tag;
use dicom_core::value::{PrimitiveValue, Value};
use dicom_dictionary_std::{tags, uids};
use dicom_object::file::ReadPreamble;
use dicom_object::{DefaultDicomObject, FileMetaTable, OpenFileOptions};
use voxray_core::Volume;
use voxray_core::volume::{ScalarType, Scalars, ValueScaling};

use crate::common::{
    Endian, check_inside, check_size, decode_vec, open_regular, read_file, read_up_to, slice_voxels, within,
};
use crate::{ReadError, ReadOptions};

const FORMAT: &str = "DICOM";

/// The native (uncompressed, not deflated) transfer syntaxes and their byte order.
const NATIVE: [(&str, Endian); 3] = [
    (uids::IMPLICIT_VR_LITTLE_ENDIAN, Endian::Little),
    (uids::EXPLICIT_VR_LITTLE_ENDIAN, Endian::Little),
    ("1.2.840.10008.1.2.2", Endian::Big), // explicit VR big endian (retired, still read)
];

/// Tolerance on direction cosines and pixel spacings between slices.
const GEOMETRY_TOLERANCE: f64 = 1e-4;

/// One slice: what stacking needs, and its pixels as little-endian samples.
struct Slice {
    path: PathBuf,
    series: Option<String>,
    rows: u64,
    cols: u64,
    /// (between columns, between rows): the x and y spacing.
    spacing: [f64; 2],
    position: [f64; 3],
    /// Row direction cosines, then column direction cosines.
    orientation: [f64; 6],
    ty: ScalarType,
    scaling: ValueScaling,
    thickness: Option<f64>,
    pixels: Vec<u8>,
}

/// Reads the DICOM series in directory `dir` into a RAS+ volume.
pub fn read_series(dir: &Path, opts: &ReadOptions) -> Result<Volume, ReadError> {
    if let Some(root) = &opts.root {
        check_inside(dir, root)?;
    }
    let io = |e| ReadError::io(dir, e);
    let mut paths =
        std::fs::read_dir(dir).map_err(io)?.map(|e| e.map(|e| e.path())).collect::<Result<Vec<_>, _>>().map_err(io)?;
    paths.sort();

    // 1. Which files are slices, told by their first bytes (or a DICOM name) alone: a stray file
    //    costs a read of 132 bytes, whatever its size. A file named as a slice must be one, so that
    //    a series loads whole or not at all.
    let mut candidates = Vec::new();
    for p in &paths {
        let meta = std::fs::metadata(p).map_err(|e| ReadError::io(p, e))?;
        if meta.is_dir() {
            continue;
        }
        let (file, _) = open_regular(p, opts)?;
        let head = read_up_to(p, file, 132)?;
        if magic_offset(&head).is_some() {
            candidates.push(p);
        } else if has_dicom_name(p) {
            return Err(ReadError::Magic {
                path: p.clone(),
                format: FORMAT,
                what: format!(
                    "the file is named as a DICOM slice but has no `DICM` magic ({} bytes; truncated?); a series \
                     loads whole or not at all",
                    head.len()
                ),
            });
        }
    }

    // 2. Read the slices, in name order (the stacking order comes from the positions); once the
    //    first is read, the whole series' size is checked against the budget.
    let mut slices = Vec::new();
    let mut held = 0u128;
    for p in &candidates {
        let Some(s) = read_slice(p, opts)? else { continue };
        if slices.is_empty() {
            check_size(dir, [s.cols, s.rows, candidates.len() as u64], s.ty, opts)?;
        }
        held += s.pixels.len() as u128;
        within(dir, &format!("the pixels of {} slices", slices.len() + 1), held, opts.max_bytes)?;
        slices.push(s);
    }
    let Some(first) = slices.first() else {
        return Err(ReadError::Series {
            path: dir.to_path_buf(),
            what: format!("no DICOM files (files with the `DICM` magic) among the {} files here", paths.len()),
        });
    };

    // Slice normal = row × column direction cosines.
    let o = first.orientation;
    let (row, col) = ([o[0], o[1], o[2]], [o[3], o[4], o[5]]);
    let normal = cross(row, col);
    let len = dot(normal, normal).sqrt();
    if !(0.5..=1.5).contains(&len) {
        return Err(ReadError::header(
            &first.path,
            FORMAT,
            format!("ImageOrientationPatient {o:?}: expected two orthogonal unit vectors"),
        ));
    }
    let normal = normal.map(|x| x / len);

    // Every slice must agree with the first.
    for s in &slices[1..] {
        let disagree = |what: String| ReadError::Series {
            path: s.path.clone(),
            what: format!("{what} (first slice: {})", first.path.display()),
        };
        if s.series.is_some() && first.series.is_some() && s.series != first.series {
            return Err(disagree(format!("SeriesInstanceUID {:?} differs from {:?}", s.series, first.series)));
        }
        if (s.rows, s.cols) != (first.rows, first.cols) {
            return Err(disagree(format!("size {}×{} differs from {}×{}", s.cols, s.rows, first.cols, first.rows)));
        }
        if s.orientation.iter().zip(&o).any(|(a, b)| (a - b).abs() > GEOMETRY_TOLERANCE) {
            return Err(disagree(format!("ImageOrientationPatient {:?} differs from {o:?}", s.orientation)));
        }
        if s.spacing.iter().zip(&first.spacing).any(|(a, b)| (a - b).abs() > GEOMETRY_TOLERANCE * b.abs().max(1.0)) {
            return Err(disagree(format!("PixelSpacing {:?} differs from {:?}", s.spacing, first.spacing)));
        }
        if s.ty != first.ty {
            return Err(disagree(format!("voxel type {} differs from {}", s.ty, first.ty)));
        }
    }

    // Sort by position along the normal; the gaps must be even and non-zero.
    slices.sort_by(|a, b| dot(a.position, normal).total_cmp(&dot(b.position, normal)));
    let n = slices.len();
    let first = &slices[0];
    let last = &slices[n - 1];
    let (p0, d0) = (first.position, dot(first.position, normal));
    let (k_col, spacing_z) = if n == 1 {
        (normal, first.thickness.filter(|t| t.is_finite() && *t > 0.0).unwrap_or(1.0))
    } else {
        let mean_gap = (dot(last.position, normal) - d0) / (n - 1) as f64;
        let tolerance = (0.01 * mean_gap).max(1e-3);
        let gaps = || {
            slices.windows(2).map(|w| (dot(w[1].position, normal) - dot(w[0].position, normal), &w[0].path, &w[1].path))
        };
        if let Some((_, a, b)) = gaps().find(|(gap, ..)| *gap < tolerance) {
            let what = format!("same position along the slice normal as {} (duplicate slice?)", a.display());
            return Err(ReadError::Series { path: b.clone(), what });
        }
        if let Some((gap, a, b)) = gaps().find(|(gap, ..)| (gap - mean_gap).abs() > tolerance) {
            let what = format!(
                "uneven gap: {gap:.4} mm after {}, but the mean gap is {mean_gap:.4} mm (missing slice?)",
                a.display()
            );
            return Err(ReadError::Series { path: b.clone(), what });
        }
        // The stacking step (along the normal, or sheared for a tilted gantry): every slice must lie
        // on the line from the first slice to the last.
        let step = [0, 1, 2].map(|a| (last.position[a] - p0[a]) / (n - 1) as f64);
        for (i, s) in slices.iter().enumerate() {
            let off = [0, 1, 2].map(|a| s.position[a] - p0[a] - i as f64 * step[a]);
            let off = dot(off, off).sqrt();
            if off > tolerance {
                return Err(ReadError::Series {
                    path: s.path.clone(),
                    what: format!("ImagePositionPatient is {off:.4} mm off the line through the other slices"),
                });
            }
        }
        let len = dot(step, step).sqrt();
        (step.map(|x| x / len), len)
    };

    // Stack the pixels, checking the size first.
    let dims = [first.cols, first.rows, n as u64];
    let same_scaling = slices.iter().all(|s| s.scaling == first.scaling);
    let out_ty = if same_scaling { first.ty } else { ScalarType::F32 };
    check_size(dir, dims, out_ty, opts)?;
    let (ty, scaling, per_slice) = (first.ty, first.scaling, slices.iter().map(|s| s.scaling).collect::<Vec<_>>());
    let mut direction_rows = [[0.0; 3]; 3];
    for (r, dr) in direction_rows.iter_mut().enumerate() {
        *dr = [row[r], col[r], k_col[r]];
    }
    let spacing = [first.spacing[0], first.spacing[1], spacing_z];
    let mut origin = p0;
    // LPS → RAS: negate the first two world coordinates.
    for r in 0..2 {
        direction_rows[r] = direction_rows[r].map(|x| -x);
        origin[r] = -origin[r];
    }
    let mut bytes = Vec::new();
    bytes.try_reserve_exact(slices.iter().map(|s| s.pixels.len()).sum()).map_err(|_| ReadError::TooLarge {
        path: dir.to_path_buf(),
        what: "the stacked slices".into(),
        bytes: held,
        cap: opts.max_bytes,
    })?;
    for s in slices {
        bytes.extend_from_slice(&s.pixels);
    }
    let stored = decode_vec(dir, bytes, ty, Endian::Little)?;
    let (scalars, scaling) = if same_scaling {
        (stored, scaling)
    } else {
        // Slices disagree on the rescale: store physical values.
        let per_slice_len = (dims[0] * dims[1]) as usize;
        let mut physical = Vec::with_capacity(stored.len());
        stored.for_each_f64(|i, x| physical.push(per_slice[i / per_slice_len].apply(x) as f32));
        (Scalars::F32(physical), ValueScaling::IDENTITY)
    };
    let dims = [dims[0] as usize, dims[1] as usize, n];
    Volume::new(dims, scalars, spacing, origin, direction_rows, scaling)
        .map_err(|source| ReadError::Volume { path: dir.to_path_buf(), source })
}

/// Where a Part 10 file's `DICM` magic is in its first bytes: after a 128-byte preamble, or at
/// the start without one.
fn magic_offset(head: &[u8]) -> Option<usize> {
    match (head.get(128..132), head.get(..4)) {
        (Some(b"DICM"), _) => Some(128),
        (_, Some(b"DICM")) => Some(0),
        _ => None,
    }
}

/// Whether a file's name says it is a DICOM slice (`.dcm`, `.dicom`, `.ima`).
fn has_dicom_name(path: &Path) -> bool {
    path.extension().is_some_and(|e| ["dcm", "dicom", "ima"].iter().any(|x| e.eq_ignore_ascii_case(x)))
}

/// Reads one file: `None` when it is a DICOMDIR, else its slice; an error when it does not start
/// like a DICOM file.
fn read_slice(path: &Path, opts: &ReadOptions) -> Result<Option<Slice>, ReadError> {
    let bytes = read_file(path, opts)?;
    let start = magic_offset(&bytes).ok_or_else(|| ReadError::Magic {
        path: path.to_path_buf(),
        format: FORMAT,
        what: "no `DICM` magic at byte 128 or 0".into(),
    })?;
    let body = &bytes[start..];
    let hdr = |what: String| ReadError::header(path, FORMAT, what);
    let corrupt = |what: String| ReadError::Corrupt { path: path.to_path_buf(), what };

    // The file meta group (explicit VR little endian) is walked before the parser reads it.
    let meta_end = scan_meta(&bytes, start + 4).map_err(|e| hdr(format!("file meta group: {e}")))?;

    // The transfer syntax must be native, so that PixelData holds the samples themselves.
    let meta = guard(path, || FileMetaTable::from_reader(body))
        .and_then(|r| r.map_err(|e| hdr(format!("file meta group: {e}"))))?;
    if meta.media_storage_sop_class_uid() == uids::MEDIA_STORAGE_DIRECTORY_STORAGE {
        return Ok(None);
    }
    let ts = meta.transfer_syntax();
    let endian = NATIVE.iter().find(|(uid, _)| *uid == ts).map(|(_, e)| *e).ok_or_else(|| ReadError::Unsupported {
        path: path.to_path_buf(),
        format: FORMAT,
        what: format!(
            "transfer syntax {ts} is compressed, encapsulated or deflated; voxray reads native uncompressed \
             DICOM (implicit/explicit VR little endian, explicit VR big endian): convert the series first, \
             e.g. `gdcmconv --raw IN OUT` or `dcmdjpeg IN OUT`"
        ),
    })?;
    // The data set is walked too, in its transfer syntax: every length within the file, sequences
    // nested at most MAX_SEQUENCE_DEPTH deep. Only then does the parser (which recurses and
    // allocates declared lengths) see it.
    let encoding = Encoding { explicit: ts != uids::IMPLICIT_VR_LITTLE_ENDIAN, big_endian: endian == Endian::Big };
    scan_structure(&bytes, meta_end, encoding, None).map_err(|e| corrupt(format!("data set: {e}")))?;
    let obj = guard(path, || OpenFileOptions::new().read_preamble(ReadPreamble::Never).from_reader(body))
        .and_then(|r| r.map_err(|e| corrupt(format!("data set: {e}"))))?;

    // The image attributes.
    let samples = int(&obj, path, tags::SAMPLES_PER_PIXEL, "SamplesPerPixel")?.unwrap_or(1);
    let frames = int(&obj, path, tags::NUMBER_OF_FRAMES, "NumberOfFrames")?.unwrap_or(1);
    if samples != 1 || frames != 1 {
        return Err(ReadError::Unsupported {
            path: path.to_path_buf(),
            format: FORMAT,
            what: format!(
                "{samples} samples per pixel and {frames} frames; only single-frame grey-scale slices are read"
            ),
        });
    }
    let required = |tag, name: &str| int(&obj, path, tag, name)?.ok_or_else(|| hdr(format!("missing {name}")));
    let rows = required(tags::ROWS, "Rows")?;
    let cols = required(tags::COLUMNS, "Columns")?;
    let bits = required(tags::BITS_ALLOCATED, "BitsAllocated")?;
    let signed = int(&obj, path, tags::PIXEL_REPRESENTATION, "PixelRepresentation")?.unwrap_or(0);
    let ty = match (bits, signed) {
        (8, 0) => ScalarType::U8,
        (8, 1) => ScalarType::I8,
        (16, 0) => ScalarType::U16,
        (16, 1) => ScalarType::I16,
        (32, 0) => ScalarType::U32,
        (32, 1) => ScalarType::I32,
        _ => {
            return Err(ReadError::Unsupported {
                path: path.to_path_buf(),
                format: FORMAT,
                what: format!(
                    "BitsAllocated {bits} with PixelRepresentation {signed}; expected 8, 16 or 32 bits, representation 0 or 1"
                ),
            });
        }
    };
    let floats_required = |tag, name: &str, n: usize| {
        floats(&obj, path, tag, name, n)?.ok_or_else(|| hdr(format!("missing {name} (needed to place the slice)")))
    };
    let ps = floats_required(tags::PIXEL_SPACING, "PixelSpacing", 2)?;
    let position = floats_required(tags::IMAGE_POSITION_PATIENT, "ImagePositionPatient", 3)?;
    let orientation = floats_required(tags::IMAGE_ORIENTATION_PATIENT, "ImageOrientationPatient", 6)?;
    let one = |tag, name: &str| Ok::<_, ReadError>(floats(&obj, path, tag, name, 1)?.map(|v| v[0]));
    let scaling = ValueScaling {
        slope: one(tags::RESCALE_SLOPE, "RescaleSlope")?.unwrap_or(1.0),
        intercept: one(tags::RESCALE_INTERCEPT, "RescaleIntercept")?.unwrap_or(0.0),
    };
    let thickness = one(tags::SLICE_THICKNESS, "SliceThickness")?;
    let series = obj
        .element_opt(tags::SERIES_INSTANCE_UID)
        .ok()
        .flatten()
        .and_then(|e| e.to_str().ok())
        .map(|s| s.trim_end_matches(['\0', ' ']).to_string());

    // The pixel bytes, as little-endian samples, checked against the cap and the size.
    let (_, nbytes) = check_size(path, [cols, rows, 1], ty, opts)?;
    let pixel_data = obj
        .element_opt(tags::PIXEL_DATA)
        .map_err(|e| hdr(format!("PixelData: {e}")))?
        .ok_or_else(|| hdr("missing PixelData".into()))?;
    let sample = ty.size();
    let le: Vec<u8> = match pixel_data.value() {
        // Bytes as stored: swap each sample of big-endian data.
        Value::Primitive(PrimitiveValue::U8(b)) => {
            let mut v = slice_voxels(path, b, 0, nbytes)?.to_vec();
            if endian == Endian::Big {
                v.chunks_exact_mut(sample).for_each(<[u8]>::reverse);
            }
            v
        }
        // Words the parser already decoded: re-encoded in file order they are the file's bytes.
        Value::Primitive(PrimitiveValue::U16(w)) => w.iter().flat_map(|x| x.to_le_bytes()).collect(),
        Value::Primitive(PrimitiveValue::I16(w)) => w.iter().flat_map(|x| x.to_le_bytes()).collect(),
        Value::Primitive(PrimitiveValue::U32(w)) => w.iter().flat_map(|x| x.to_le_bytes()).collect(),
        Value::Primitive(PrimitiveValue::I32(w)) => w.iter().flat_map(|x| x.to_le_bytes()).collect(),
        Value::PixelSequence(_) => {
            return Err(ReadError::Unsupported {
                path: path.to_path_buf(),
                format: FORMAT,
                what: "encapsulated PixelData; convert the series to native pixel data (`gdcmconv --raw IN OUT`)"
                    .into(),
            });
        }
        _ => return Err(hdr("PixelData: expected OB or OW pixel bytes".into())),
    };
    let pixels = slice_voxels(path, &le, 0, nbytes)?.to_vec();
    Ok(Some(Slice {
        path: path.to_path_buf(),
        series,
        rows,
        cols,
        spacing: [ps[1], ps[0]],
        position: [position[0], position[1], position[2]],
        orientation: [orientation[0], orientation[1], orientation[2], orientation[3], orientation[4], orientation[5]],
        ty,
        scaling,
        thickness,
        pixels,
    }))
}

/// Runs the DICOM parser, turning a panic in it into an error naming the file (the walk before it
/// keeps the inputs known to hurt it away; this is the second line).
fn guard<T>(path: &Path, f: impl FnOnce() -> T) -> Result<T, ReadError> {
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)).map_err(|_| ReadError::Corrupt {
        path: path.to_path_buf(),
        what: "the DICOM parser failed on this file".into(),
    })
}

/// An optional non-negative integer attribute.
fn int(obj: &DefaultDicomObject, path: &Path, tag: Tag, name: &str) -> Result<Option<u64>, ReadError> {
    let Some(e) = obj.element_opt(tag).map_err(|e| ReadError::header(path, FORMAT, format!("{name}: {e}")))? else {
        return Ok(None);
    };
    e.to_int::<u64>()
        .map(Some)
        .map_err(|e| ReadError::header(path, FORMAT, format!("{name}: expected a non-negative integer ({e})")))
}

/// An optional attribute of `n` finite numbers.
fn floats(
    obj: &DefaultDicomObject,
    path: &Path,
    tag: Tag,
    name: &str,
    n: usize,
) -> Result<Option<Vec<f64>>, ReadError> {
    let Some(e) = obj.element_opt(tag).map_err(|e| ReadError::header(path, FORMAT, format!("{name}: {e}")))? else {
        return Ok(None);
    };
    if matches!(e.value(), Value::Primitive(PrimitiveValue::Empty)) {
        return Ok(None);
    }
    e.to_multi_float64()
        .ok()
        .filter(|v| v.len() == n && v.iter().all(|x| x.is_finite()))
        .map(Some)
        .ok_or_else(|| ReadError::header(path, FORMAT, format!("{name}: expected {n} finite numbers")))
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

/// Walks the file meta group at `start` as the parser reads it: a group length element
/// (0002,0000) UL, then elements until that many bytes are read, whatever their tags. Returns
/// where the data set starts.
fn scan_meta(data: &[u8], start: usize) -> Result<usize, String> {
    let head = data.get(start..start + 12).ok_or("the file ends inside the meta group's length")?;
    if head[..8] != [0x02, 0x00, 0x00, 0x00, b'U', b'L', 0x04, 0x00] {
        return Err("it does not start with its group length (0002,0000) UL".into());
    }
    let length = u32::from_le_bytes([head[8], head[9], head[10], head[11]]) as usize;
    let end = (start + 12).checked_add(length).ok_or("its group length overflows")?;
    scan_structure(data, start + 12, Encoding { explicit: true, big_endian: false }, Some(end))
}

/// The deepest nesting of sequences a slice may have: real image headers nest a handful deep.
/// Bounding it keeps the DICOM parser's recursion off the end of the stack.
pub const MAX_SEQUENCE_DEPTH: usize = 24;

/// The VRs whose explicit-VR header holds a 2-byte length (PS3.5 7.1.2).
const SHORT_LENGTH_VRS: [&[u8; 2]; 21] = [
    b"AE", b"AS", b"AT", b"CS", b"DA", b"DS", b"DT", b"FL", b"FD", b"IS", b"LO", b"LT", b"PN", b"SH", b"SL", b"SS",
    b"ST", b"TM", b"UI", b"UL", b"US",
];

/// The VRs whose explicit-VR header holds 2 reserved bytes and a 4-byte length.
const LONG_LENGTH_VRS: [&[u8; 2]; 13] =
    [b"OB", b"OD", b"OF", b"OL", b"OV", b"OW", b"SQ", b"SV", b"UC", b"UN", b"UR", b"UT", b"UV"];

/// How a data set is encoded (the same at every depth: the parser reads nested items, and an
/// undefined-length element of any VR as a sequence, in the data set's encoding).
#[derive(Clone, Copy, PartialEq, Eq)]
struct Encoding {
    explicit: bool,
    big_endian: bool,
}

/// An open sequence or item while scanning a data set.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Open {
    /// A sequence of items (`pixels`: an encapsulated pixel data sequence, whose items are raw
    /// fragments).
    Sequence { end: Option<usize>, pixels: bool },
    /// An item holding a nested data set.
    Item { end: Option<usize> },
}

impl Open {
    fn end(&self) -> Option<usize> {
        match *self {
            Open::Sequence { end, .. } | Open::Item { end } => end,
        }
    }
}

/// Walks the elements of `data` (from `start`, until the end or, with `stop`, the first element
/// at or after that offset outside any sequence) without recursion or allocation beyond a stack of open sequences,
/// checking that every element's declared length fits the bytes that hold it and that sequences
/// nest at most [`MAX_SEQUENCE_DEPTH`] deep. Returns where the walk stopped.
///
/// The DICOM parser allocates a buffer of an element's declared length before reading it and
/// recurses into nested sequences; this walk runs first, so that neither a lying length nor a
/// deeply nested file reaches it.
fn scan_structure(data: &[u8], start: usize, enc: Encoding, stop: Option<usize>) -> Result<usize, String> {
    const UNDEFINED: u32 = 0xFFFF_FFFF;
    let mut stack: Vec<Open> = Vec::new();
    let mut pos = start;
    loop {
        // Close the defined-length sequences and items that end here.
        while let Some(end) = stack.last().and_then(Open::end) {
            if pos < end {
                break;
            }
            if pos > end {
                return Err(format!("an element runs past the end of its sequence or item at byte {end}"));
            }
            stack.pop();
        }
        if pos >= data.len() {
            return Ok(pos);
        }
        let limit = stack.iter().rev().find_map(Open::end).unwrap_or(data.len());
        let u16_at = |o: usize| {
            let b = [data[o], data[o + 1]];
            if enc.big_endian { u16::from_be_bytes(b) } else { u16::from_le_bytes(b) }
        };
        let u32_at = |o: usize| {
            let b = [data[o], data[o + 1], data[o + 2], data[o + 3]];
            if enc.big_endian { u32::from_be_bytes(b) } else { u32::from_le_bytes(b) }
        };
        if pos + 8 > limit {
            return Err(format!("an element header at byte {pos} runs past the end of the data"));
        }
        let (group, element) = (u16_at(pos), u16_at(pos + 2));
        if let Some(stop) = stop
            && stack.is_empty()
            && pos >= stop
        {
            return Ok(pos);
        }
        let tag = format!("({group:04X},{element:04X})");
        let at = pos;
        let fits = |from: usize, len: u32| {
            from.checked_add(len as usize).filter(|&e| e <= limit).ok_or_else(|| {
                format!(
                    "element {tag} at byte {at} declares {len} bytes but only {} remain",
                    limit.saturating_sub(from)
                )
            })
        };
        if group == 0xFFFE {
            // Item and delimiters: a tag and a 4-byte length in every encoding.
            let len = u32_at(pos + 4);
            pos += 8;
            match (element, stack.last().copied()) {
                (0xE000, Some(Open::Sequence { pixels: true, .. })) => pos = fits(pos, len)?,
                (0xE000, Some(Open::Sequence { .. })) => {
                    let end = if len == UNDEFINED { None } else { Some(fits(pos, len)?) };
                    stack.push(Open::Item { end });
                }
                (0xE00D, Some(Open::Item { end: None, .. })) | (0xE0DD, Some(Open::Sequence { end: None, .. })) => {
                    stack.pop();
                }
                // A delimiter that closes nothing open, or an item outside a sequence: the parser
                // would read it as something else, so the walk stops here.
                _ => return Err(format!("item or delimiter tag {tag} at byte {at} where none belongs")),
            }
            continue;
        }
        if let Some(Open::Sequence { .. }) = stack.last() {
            return Err(format!("element {tag} at byte {pos} where a sequence's item should start"));
        }
        // An element: VR and length as the encoding says.
        let (vr, len, header) = if enc.explicit {
            // An unknown VR is UN to the parser, and so to this walk.
            let vr = [data[pos + 4], data[pos + 5]];
            let vr = if SHORT_LENGTH_VRS.contains(&&vr) || LONG_LENGTH_VRS.contains(&&vr) { vr } else { *b"UN" };
            let long = !SHORT_LENGTH_VRS.contains(&&vr);
            if long {
                if pos + 12 > limit {
                    return Err(format!("element {tag} at byte {pos}: its header runs past the end of the data"));
                }
                (vr, u32_at(pos + 8), 12)
            } else {
                (vr, u32::from(u16_at(pos + 6)), 8)
            }
        } else {
            // The VR the parser takes: pixel and overlay data are OW, every other tag's comes
            // from the dictionary (UN where it has none).
            use dicom_core::dictionary::{DataDictionary, DataDictionaryEntry};
            let vr = if (group, element) == (0x7FE0, 0x0010) || (group >> 8 == 0x60 && element == 0x3000) {
                dicom_core::VR::OW
            } else {
                dicom_dictionary_std::StandardDataDictionary
                    .by_tag(Tag(group, element))
                    .map_or(dicom_core::VR::UN, |e| e.vr().relaxed())
            };
            let name = vr.to_string().as_bytes();
            let vr = [name[0], name[1]];
            (vr, u32_at(pos + 4), 8)
        };
        pos += header;
        if &vr == b"SQ" || len == UNDEFINED {
            // A sequence: the parser reads every undefined-length element as one, in the data
            // set's encoding, and undefined-length pixel data as encapsulated fragments.
            let pixels = (group, element) == (0x7FE0, 0x0010) && &vr != b"SQ";
            let end = if len == UNDEFINED { None } else { Some(fits(pos, len)?) };
            stack.push(Open::Sequence { end, pixels });
            let depth = stack.iter().filter(|o| matches!(o, Open::Sequence { .. })).count();
            if depth > MAX_SEQUENCE_DEPTH {
                return Err(format!(
                    "sequences nest more than {MAX_SEQUENCE_DEPTH} deep at element {tag} (byte {pos}); image headers nest \
                     a few deep"
                ));
            }
        } else {
            // The parser reads a numeric value as whole numbers of its size and moves on by
            // those bytes only: a length that is not a multiple of it would leave the parser
            // elsewhere than this walk (and is not DICOM).
            let size = value_size(&vr);
            if !(len as usize).is_multiple_of(size) {
                let vr = String::from_utf8_lossy(&vr);
                return Err(format!(
                    "element {tag} at byte {at}: {len} bytes of {vr} are not whole {size}-byte values"
                ));
            }
            pos = fits(pos, len)?;
        }
    }
}

/// The bytes of one value of a numeric VR (1 for every other).
fn value_size(vr: &[u8; 2]) -> usize {
    match vr {
        b"US" | b"SS" | b"OW" => 2,
        b"UL" | b"SL" | b"FL" | b"OF" | b"OL" | b"AT" => 4,
        b"FD" | b"OD" | b"SV" | b"UV" | b"OV" => 8,
        _ => 1,
    }
}
