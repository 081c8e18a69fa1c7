//! MetaImage (ITK MetaIO) volumes: `.mha` with the voxels attached after `ElementDataFile = LOCAL`,
//! and `.mhd` headers naming one data file beside them; raw or zlib-compressed, either byte order,
//! 2D (read as one slice) or 3D, one channel.
//!
//! MetaImage world space is LPS; the reader converts to voxray's RAS by negating world x and y
//! (rows 0 and 1 of the direction, origin x and y), and [`write_mha`] converts back.
//!
//! Invariant: the header is text up to and including its `ElementDataFile` line; voxel sizes pass
//! [`check_size`] before any buffer for them exists, and compressed data inflates to exactly the size
//! `DimSize` × `ElementType` promises.

use std::fs::File;
use std::io::{self, BufRead, BufReader, Read, Seek, SeekFrom, Write};
use std::path::Path;
use std::str::FromStr;

use voxray_core::volume::{ScalarType, Scalars, ValueScaling, Volume};

use crate::common::{
    Compression, check_size, encode_scalars, inflate_scalars, is_gzip, open_regular, read_head, read_scalars,
};
use crate::{Endian, ReadError, ReadOptions};

const FORMAT: &str = "MetaImage";

/// ElementType names and their storage types (MetaIO also spells 32-bit ints MET_LONG/MET_ULONG).
const ELEMENT_TYPES: [(&str, ScalarType); 12] = [
    ("MET_UCHAR", ScalarType::U8),
    ("MET_CHAR", ScalarType::I8),
    ("MET_USHORT", ScalarType::U16),
    ("MET_SHORT", ScalarType::I16),
    ("MET_UINT", ScalarType::U32),
    ("MET_INT", ScalarType::I32),
    ("MET_ULONG_LONG", ScalarType::U64),
    ("MET_LONG_LONG", ScalarType::I64),
    ("MET_FLOAT", ScalarType::F32),
    ("MET_DOUBLE", ScalarType::F64),
    ("MET_ULONG", ScalarType::U32),
    ("MET_LONG", ScalarType::I32),
];

/// LPS ↔ RAS: the sign of each world axis.
const LPS_TO_RAS: [f64; 3] = [-1.0, -1.0, 1.0];

/// The `Key = Value` lines of a header, in order.
struct Fields<'a> {
    path: &'a Path,
    lines: Vec<(String, String)>,
}

impl Fields<'_> {
    /// The value of the first of `keys` present (keys compare case-insensitively).
    fn get(&self, keys: &[&str]) -> Option<&str> {
        keys.iter().find_map(|k| self.lines.iter().find(|(l, _)| l.eq_ignore_ascii_case(k)).map(|(_, v)| v.as_str()))
    }

    fn require(&self, key: &str) -> Result<&str, ReadError> {
        self.get(&[key]).ok_or_else(|| ReadError::header(self.path, FORMAT, format!("{key} is missing")))
    }

    /// Exactly `n` whitespace-separated values of the first of `keys` present.
    fn list<T: FromStr>(&self, keys: &[&str], n: usize) -> Result<Option<Vec<T>>, ReadError> {
        let Some(value) = self.get(keys) else {
            return Ok(None);
        };
        let parsed: Option<Vec<T>> = value.split_whitespace().map(|w| w.parse().ok()).collect();
        match parsed {
            Some(v) if v.len() == n => Ok(Some(v)),
            _ => Err(ReadError::header(
                self.path,
                FORMAT,
                format!("{} = {value:?}; expected {n} numbers", keys.first().unwrap_or(&"")),
            )),
        }
    }

    /// A `True`/`False` flag (also `1`/`0`), `false` when absent.
    fn flag(&self, keys: &[&str]) -> Result<bool, ReadError> {
        match self.get(keys).map(str::to_ascii_lowercase).as_deref() {
            None | Some("false" | "0") => Ok(false),
            Some("true" | "1") => Ok(true),
            Some(v) => Err(ReadError::header(
                self.path,
                FORMAT,
                format!("{} = {v:?}; expected True or False", keys.first().unwrap_or(&"")),
            )),
        }
    }
}

/// Splits the header lines from the file; returns them and the byte offset just past the
/// `ElementDataFile` line, where attached voxels start.
fn parse_header<'a>(path: &'a Path, bytes: &[u8]) -> Result<(Fields<'a>, usize), ReadError> {
    let mut lines = Vec::new();
    let mut end = 0;
    for (number, raw) in bytes.split_inclusive(|&b| b == b'\n').enumerate() {
        end += raw.len();
        let text = String::from_utf8_lossy(raw);
        let line = text.trim();
        if line.is_empty() {
            continue;
        }
        let Some((key, value)) = line.split_once('=') else {
            let shown: String = line.chars().take(60).collect();
            let what = format!("line {} {shown:?} is not `Key = Value`", number + 1);
            return Err(if lines.is_empty() {
                ReadError::Magic { path: path.to_path_buf(), format: FORMAT, what }
            } else {
                ReadError::header(path, FORMAT, what)
            });
        };
        let key = key.trim();
        lines.push((key.to_string(), value.trim().to_string()));
        // ElementDataFile ends the header, as in MetaIO.
        if key.eq_ignore_ascii_case("ElementDataFile") {
            return Ok((Fields { path, lines }, end));
        }
    }
    Err(ReadError::header(
        path,
        FORMAT,
        "no ElementDataFile line; expected the header to end with `ElementDataFile = LOCAL` or a data file name",
    ))
}

/// Reads a MetaImage `.mha` or `.mhd` volume (see the module docs).
pub fn read(path: &Path, opts: &ReadOptions) -> Result<Volume, ReadError> {
    // 1. The header, from the file's first MAX_HEADER_BYTES; the voxels are read as a stream.
    let (file, file_len, head) = read_head(path, opts)?;
    let (f, header_len) = parse_header(path, &head)?;
    let header = |what: String| ReadError::header(path, FORMAT, what);
    let unsupported = |what: String| ReadError::Unsupported { path: path.to_path_buf(), format: FORMAT, what };

    // 2. What the voxels are: one channel of a known type, binary, in a 2D or 3D grid.
    if let Some(t) = f.get(&["ObjectType"]).filter(|t| !t.eq_ignore_ascii_case("Image")) {
        return Err(unsupported(format!("ObjectType = {t}; voxray reads Image")));
    }
    let ndims = f.require("NDims")?;
    let n = match ndims.parse::<i64>() {
        Ok(n @ (2 | 3)) => n as usize,
        Ok(n) => {
            return Err(unsupported(format!("NDims = {n}; voxray reads 2D and 3D images")));
        }
        Err(_) => return Err(header(format!("NDims = {ndims:?}; expected 2 or 3"))),
    };
    f.require("DimSize")?;
    let size: Vec<i64> = f.list(&["DimSize"], n)?.unwrap_or_default();
    // The upper bound keeps check_size's u128 product from overflowing.
    if let Some(d) = size.iter().find(|&&d| !(1..=i64::from(u32::MAX)).contains(&d)) {
        return Err(header(format!("DimSize has {d}; expected sizes from 1 to {}", u32::MAX)));
    }
    let dims: [u64; 3] = std::array::from_fn(|i| size.get(i).map_or(1, |&d| d as u64));
    let type_name = f.require("ElementType")?;
    let ty = match ELEMENT_TYPES.iter().find(|(name, _)| name.eq_ignore_ascii_case(type_name)) {
        Some(&(_, ty)) => ty,
        None if type_name.to_ascii_uppercase().ends_with("_ARRAY") => {
            return Err(unsupported(format!("ElementType = {type_name}; voxray reads one-channel images")));
        }
        None => {
            let names: Vec<&str> = ELEMENT_TYPES.iter().map(|(name, _)| *name).collect();
            return Err(header(format!("ElementType = {type_name}; expected one of {}", names.join(", "))));
        }
    };
    if let Some([channels]) = f.list::<i64>(&["ElementNumberOfChannels"], 1)?.as_deref()
        && *channels != 1
    {
        return Err(unsupported(format!("ElementNumberOfChannels = {channels}; voxray reads one channel")));
    }
    if f.get(&["BinaryData"]).is_some() && !f.flag(&["BinaryData"])? {
        return Err(unsupported("ASCII voxels (BinaryData = False)".into()));
    }
    let endian = if f.flag(&["ElementByteOrderMSB", "BinaryDataByteOrderMSB"])? { Endian::Big } else { Endian::Little };
    let (count, len) = check_size(path, dims, ty, opts)?;

    // 3. Placement, in LPS: spacing (ElementSize stands in), origin and direction.
    let spacing = f.list::<f64>(&["ElementSpacing", "ElementSize"], n)?.unwrap_or_else(|| vec![1.0; n]);
    let offset = f.list::<f64>(&["Offset", "Origin", "Position"], n)?.unwrap_or_else(|| vec![0.0; n]);
    // MetaIO writes the matrix so that each consecutive n-tuple is the direction of one index axis:
    // ITK's MetaImageIO calls SetDirection(i, m[i·n .. i·n + n]). Those tuples are our columns.
    let matrix = f.list::<f64>(&["TransformMatrix", "Rotation", "Orientation"], n * n)?;
    let axis = |i: usize, r: usize| match &matrix {
        Some(m) if i < n && r < n => m.get(i * n + r).copied().unwrap_or(0.0),
        _ => f64::from(u8::from(i == r)),
    };
    let spacing = std::array::from_fn(|i| spacing.get(i).copied().unwrap_or(1.0));
    let origin = std::array::from_fn(|r| LPS_TO_RAS[r] * offset.get(r).copied().unwrap_or(0.0));
    let direction = std::array::from_fn(|r| std::array::from_fn(|c| LPS_TO_RAS[r] * axis(c, r)));

    // 4. Where the voxels are: after the header (LOCAL) or in one file beside it.
    let data_name = f.require("ElementDataFile")?;
    let local = data_name.eq_ignore_ascii_case("LOCAL");
    if data_name.to_ascii_uppercase().starts_with("LIST") || data_name.contains('%') {
        return Err(unsupported(format!(
            "ElementDataFile = {data_name}; voxray reads LOCAL or one data file, not a list or a numbered \
             pattern (read such slices with raw::read_slice_series)"
        )));
    }
    let data_path = if local { path.to_path_buf() } else { path.parent().unwrap_or(Path::new("")).join(data_name) };
    let (data_file, data_len) =
        if local { (file, file_len) } else { open_regular(&data_path, opts).map_err(|e| e.in_data_file_of(path))? };

    // 5. HeaderSize, as MetaIO reads it: where the voxels start, counted from the start of the data
    //    file (the .mha itself for LOCAL), or -1 for "the last bytes of the file".
    let compressed = f.flag(&["CompressedData"])?;
    let packed = f.list::<u64>(&["CompressedDataSize"], 1)?.and_then(|v| v.first().copied());
    // The bytes the voxels occupy in the file, where known.
    let stored = if compressed { packed } else { Some(len as u64) };
    let start = match f.list::<i64>(&["HeaderSize"], 1)?.as_deref() {
        None | Some([0]) => {
            if local {
                header_len as u64
            } else {
                0
            }
        }
        Some([-1]) => match stored {
            Some(s) => data_len.saturating_sub(s),
            None => {
                return Err(header("HeaderSize = -1 with compressed data needs CompressedDataSize".into()));
            }
        },
        Some([h]) if *h > 0 => *h as u64,
        Some(h) => {
            return Err(header(format!("HeaderSize = {h:?}; expected -1 or a byte count ≥ 0")));
        }
    };

    // 6. Decode: zlib (or gzip) inflates to exactly `len` bytes; raw voxels are read in place.
    let scalars = read_voxels(&data_path, data_file, data_len, start, compressed, count, ty, endian)
        .map_err(|e| if local { e } else { e.in_data_file_of(path) })?;
    Volume::new(dims.map(|d| d as usize), scalars, spacing, origin, direction, ValueScaling::IDENTITY)
        .map_err(|source| ReadError::Volume { path: path.to_path_buf(), source })
}

/// Reads `count` voxels of `ty` that start `start` bytes into `file` (`len` bytes long), raw or
/// compressed, straight into their buffer.
#[allow(clippy::too_many_arguments)]
fn read_voxels(
    path: &Path,
    file: File,
    len: u64,
    start: u64,
    compressed: bool,
    count: usize,
    ty: ScalarType,
    endian: Endian,
) -> Result<Scalars, ReadError> {
    let io = |e: io::Error| ReadError::io(path, e);
    let nbytes = count as u64 * ty.size() as u64;
    let available = len.saturating_sub(start);
    let mut reader = BufReader::new(file);
    reader.seek(SeekFrom::Start(start.min(len))).map_err(io)?;
    if compressed {
        // The stream delimits itself, so CompressedDataSize does not cut it short: vtk-data's
        // frogtissue.mhd states 260020 bytes for its 262087-byte stream.
        let kind = if is_gzip(reader.fill_buf().map_err(io)?) { Compression::Gzip } else { Compression::Zlib };
        inflate_scalars(path, reader.take(available), kind, 0, count, ty, endian)
    } else {
        if available < nbytes {
            return Err(ReadError::Truncated { path: path.to_path_buf(), expected: nbytes, found: available });
        }
        read_scalars(path, reader, count, ty, endian, &io)
    }
}

/// Writes `volume` as a little-endian `.mha` with attached voxels, zlib-compressed when
/// `compressed`, its placement converted to MetaImage's LPS.
///
/// MetaImage has no value scaling: a volume whose scaling is not the identity is refused with
/// [`io::ErrorKind::InvalidInput`] rather than written with its physical values lost.
pub fn write_mha(path: &Path, volume: &Volume, compressed: bool) -> io::Result<()> {
    if volume.scaling() != ValueScaling::IDENTITY {
        return Err(io::Error::new(io::ErrorKind::InvalidInput, "MetaImage cannot store value scaling"));
    }
    let ty = volume.scalar_type();
    let type_name = ELEMENT_TYPES.iter().find(|(_, t)| *t == ty).map_or("MET_OTHER", |(name, _)| name);
    let mut data = encode_scalars(volume.scalars(), Endian::Little);
    if compressed {
        let mut e = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::fast());
        e.write_all(&data)?;
        data = e.finish()?;
    }
    // Columns are the index axes' directions; each goes out as one triple, in LPS.
    let cols = volume.direction().to_cols_array_2d();
    let matrix: Vec<String> = cols.iter().flat_map(|c| (0..3).map(|r| (LPS_TO_RAS[r] * c[r]).to_string())).collect();
    let origin = volume.origin().to_array();
    let join = |v: &[f64]| v.iter().map(f64::to_string).collect::<Vec<_>>().join(" ");
    let [nx, ny, nz] = volume.dims();
    let mut header = format!(
        "ObjectType = Image\nNDims = 3\nBinaryData = True\nBinaryDataByteOrderMSB = False\n\
         CompressedData = {}\n",
        if compressed { "True" } else { "False" }
    );
    if compressed {
        header += &format!("CompressedDataSize = {}\n", data.len());
    }
    header += &format!(
        "TransformMatrix = {}\nOffset = {}\nElementSpacing = {}\nDimSize = {nx} {ny} {nz}\n\
         ElementType = {type_name}\nElementDataFile = LOCAL\n",
        matrix.join(" "),
        join(&[LPS_TO_RAS[0] * origin[0], LPS_TO_RAS[1] * origin[1], origin[2]]),
        join(&volume.spacing().to_array()),
    );
    let mut out = header.into_bytes();
    out.extend(data);
    std::fs::write(path, out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_stops_at_element_data_file() {
        let text = b"NDims = 3\r\n  DimSize=1 2 3 \nElementDataFile = LOCAL\nxx";
        let (f, end) = parse_header(Path::new("x.mha"), text).unwrap();
        assert_eq!(f.get(&["dimsize"]), Some("1 2 3"));
        assert_eq!(&text[end..], b"xx");
        assert!(matches!(parse_header(Path::new("x"), b"\x00\x01\n"), Err(ReadError::Magic { .. })));
    }
}
