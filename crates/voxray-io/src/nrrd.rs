//! NRRD reader (`.nrrd` with attached data, `.nhdr` with a detached data file) and a small writer.
//!
//! Reads NRRD0001–0005 headers: `type` (every NRRD spelling of the integer and float types),
//! `dimension` 2, 3 or 4 (a 4D image only with a leading non-spatial axis of size 1), `sizes`,
//! `encoding` raw, gzip or ascii, `endian`, `space`, `space dimension`, `space directions`
//! (oblique, with `none` for non-spatial axes), `space origin`, `spacings`, `line skip`,
//! `byte skip` (−1 with raw: the data are the last bytes of the file) and `data file`.
//!
//! Invariant: the returned volume is in RAS+ world space. LPS data (`left-posterior-superior`) get
//! their first two world coordinates negated, LAS data their first; RAS data and data without a
//! `space` keep their coordinates. Voxel sizes are checked against the cap before any buffer for
//! them exists, and gzip data never inflate past the size the header promises.

use std::collections::HashMap;
use std::fs::File;
use std::io::{BufRead, BufReader, Read, Seek, SeekFrom, Write};
use std::path::Path;

use voxray_core::Volume;
use voxray_core::volume::{ScalarType, Scalars, ValueScaling};

use crate::common::{
    Compression, Endian, MAX_HEADER_BYTES, check_size, encode_scalars, inflate_scalars, open_regular, read_head,
    read_scalars, read_up_to, within,
};
use crate::{ReadError, ReadOptions};

const FORMAT: &str = "NRRD";

/// Reads an NRRD file (`.nrrd` or `.nhdr`) into a RAS+ volume.
pub fn read(path: &Path, opts: &ReadOptions) -> Result<Volume, ReadError> {
    // The header is the file's first lines, up to a blank line: it is read from the first
    // MAX_HEADER_BYTES only, and the data, attached or detached, are read as a stream.
    let (file, file_len, head) = read_head(path, opts)?;
    let (fields, data_start) = parse_header(path, &head)?;
    let hdr = |what: String| ReadError::header(path, FORMAT, what);
    let field = |key: &str| fields.get(key).map(String::as_str);
    let required = |key: &str| field(key).ok_or_else(|| hdr(format!("missing required field `{key}`")));

    // Voxel type, dimension and sizes.
    let ty = scalar_type(path, required("type")?)?;
    let dimension: usize = required("dimension")?.parse().map_err(|_| hdr("dimension: expected 2, 3 or 4".into()))?;
    if !(2..=4).contains(&dimension) {
        return Err(ReadError::Unsupported {
            path: path.to_path_buf(),
            format: FORMAT,
            what: format!(
                "dimension {dimension}; only 2D and 3D images (or 4D with a leading axis of size 1) are read"
            ),
        });
    }
    let sizes = required("sizes")?
        .split_whitespace()
        .map(|s| s.parse::<u32>().ok().filter(|&n| n > 0).map(u64::from))
        .collect::<Option<Vec<u64>>>()
        .filter(|s| s.len() == dimension)
        .ok_or_else(|| hdr(format!("sizes: expected {dimension} integers from 1 to 2^32 − 1")))?;
    // A 4D image is read only when its first axis is a single (non-spatial) sample.
    let first_spatial = dimension - dimension.min(3);
    if first_spatial == 1 && sizes[0] != 1 {
        return Err(ReadError::Unsupported {
            path: path.to_path_buf(),
            format: FORMAT,
            what: format!("4D image with {} samples on its first axis; only a size-1 first axis is read", sizes[0]),
        });
    }

    // Geometry, then the size check before anything the size of the data is allocated.
    let geom = geometry(path, &fields, dimension, first_spatial)?;
    let mut dims = [1u64; 3];
    dims[..dimension - first_spatial].copy_from_slice(&sizes[first_spatial..]);
    let (count, nbytes) = check_size(path, dims, ty, opts)?;

    // Encoding and byte order.
    let encoding = match field("encoding").unwrap_or("raw") {
        "raw" => Encoding::Raw,
        "gzip" | "gz" => Encoding::Gzip,
        "ascii" | "text" | "txt" => Encoding::Ascii,
        e @ ("bzip2" | "bz2" | "hex" | "zrl") => {
            return Err(ReadError::Unsupported {
                path: path.to_path_buf(),
                format: FORMAT,
                what: format!("encoding `{e}`; convert to raw or gzip (e.g. `unu save -e gzip`)"),
            });
        }
        e => {
            return Err(hdr(format!("encoding: unknown `{e}`; expected raw, gzip or ascii")));
        }
    };
    let endian = match field("endian") {
        Some("little") => Endian::Little,
        Some("big") => Endian::Big,
        None if ty.size() == 1 || encoding == Encoding::Ascii => Endian::Little,
        Some(e) => {
            return Err(hdr(format!("endian: unknown `{e}`; expected little or big")));
        }
        None => {
            return Err(hdr(format!("missing `endian`; {ty} data need little or big")));
        }
    };
    let line_skip: usize = field("line skip")
        .map_or(Ok(0), str::parse)
        .map_err(|_| hdr("line skip: expected a non-negative integer".into()))?;
    let byte_skip: i64 = field("byte skip")
        .map_or(Ok(0), str::parse)
        .map_err(|_| hdr("byte skip: expected -1 or a non-negative integer".into()))?;
    if byte_skip < -1 || (byte_skip == -1 && encoding != Encoding::Raw) {
        return Err(hdr(format!("byte skip: {byte_skip}; expected a non-negative integer (or -1 with raw encoding)")));
    }

    // The data: after the blank line, or in the data file the header names.
    let (data_path, data_file, data_len, detached) = match field("data file") {
        Some(name) => {
            if name == "LIST" || name.starts_with("LIST ") || name.contains('%') {
                return Err(ReadError::Unsupported {
                    path: path.to_path_buf(),
                    format: FORMAT,
                    what: format!("data file `{name}`: lists and format strings of data files; use one data file"),
                });
            }
            let p = path.parent().unwrap_or(Path::new(".")).join(name);
            let (f, len) = open_regular(&p, opts).map_err(|e| e.in_data_file_of(path))?;
            (p, f, len, true)
        }
        None => {
            data_start.ok_or_else(|| {
                if head.len() as u64 == file_len {
                    hdr("no blank line ends the header and there is no `data file`".into())
                } else {
                    hdr(format!("no blank line ends the header within its first {MAX_HEADER_BYTES} bytes"))
                }
            })?;
            (path.to_path_buf(), file, file_len, false)
        }
    };
    let start = if detached { 0 } else { data_start.unwrap_or_default() as u64 };
    let scalars = read_data(
        &data_path,
        data_file,
        data_len,
        start,
        &Layout { encoding, endian, line_skip, byte_skip, ty, count, nbytes },
        opts,
    )
    .map_err(|e| if detached { e.in_data_file_of(path) } else { e })?;
    Volume::new(
        [dims[0] as usize, dims[1] as usize, dims[2] as usize],
        scalars,
        geom.spacing,
        geom.origin,
        geom.direction_rows,
        ValueScaling::IDENTITY,
    )
    .map_err(|source| ReadError::Volume { path: path.to_path_buf(), source })
}

/// Where and how the voxels lie in the data file.
struct Layout {
    encoding: Encoding,
    endian: Endian,
    line_skip: usize,
    byte_skip: i64,
    ty: ScalarType,
    count: usize,
    nbytes: usize,
}

/// Reads the voxels from `file` (`len` bytes, data starting at `start`) as `layout` says: lines and
/// bytes skipped, then exactly the voxels, read straight into their buffer (raw and gzip) or
/// parsed from text (ascii, read whole within the budget).
fn read_data(
    path: &Path,
    file: File,
    len: u64,
    start: u64,
    layout: &Layout,
    opts: &ReadOptions,
) -> Result<Scalars, ReadError> {
    let &Layout { encoding, endian, line_skip, byte_skip, ty, count, nbytes } = layout;
    let truncated = |found: u64| ReadError::Truncated { path: path.to_path_buf(), expected: nbytes as u64, found };
    let io = |e: std::io::Error| ReadError::io(path, e);
    let mut reader = BufReader::new(file);
    reader.seek(SeekFrom::Start(start)).map_err(io)?;
    // `line skip` counts lines of the file as stored (before decompression); a line is read past,
    // never kept.
    let mut at = start;
    for _ in 0..line_skip {
        let n = reader.skip_until(b'\n').map_err(io)? as u64;
        at += n;
        if n == 0 || at > len {
            return Err(truncated(0));
        }
    }
    let remaining = len.saturating_sub(at);
    let skip = u64::try_from(byte_skip.max(0)).unwrap_or(0);
    match encoding {
        Encoding::Raw => {
            // `byte skip: -1`: the voxels are the file's last bytes.
            let offset = if byte_skip == -1 {
                remaining.checked_sub(nbytes as u64).ok_or_else(|| truncated(remaining))?
            } else {
                skip
            };
            let available = remaining.saturating_sub(offset);
            if available < nbytes as u64 {
                return Err(truncated(available));
            }
            reader.seek_relative(offset as i64).map_err(io)?;
            read_scalars(path, reader, count, ty, endian, &io)
        }
        Encoding::Gzip => {
            // `byte skip` counts bytes of the decompressed stream: they are inflated into nothing,
            // no more of them than the budget.
            within(path, &format!("skipping {skip} decompressed bytes"), skip.into(), opts.max_bytes)?;
            inflate_scalars(path, reader.take(remaining), Compression::Gzip, skip, count, ty, endian)
        }
        Encoding::Ascii => {
            within(path, "reading the ascii data", remaining.into(), opts.max_bytes)?;
            let bytes = read_up_to(path, reader, remaining)?;
            let text = std::str::from_utf8(bytes.get(skip as usize..).unwrap_or_default())
                .map_err(|_| ReadError::Corrupt { path: path.to_path_buf(), what: "ascii data are not text".into() })?;
            parse_ascii_scalars(path, text, ty, count)
        }
    }
}

/// How the voxel bytes are stored.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Encoding {
    Raw,
    Gzip,
    Ascii,
}

/// Splits the header into fields (keys lower-case, `datafile` spelled `data file`) and finds where
/// attached data start (just after the blank line; `None` when the header runs to the end).
fn parse_header(path: &Path, bytes: &[u8]) -> Result<(HashMap<String, String>, Option<usize>), ReadError> {
    // Magic: `NRRD000` and a version digit.
    let magic_ok = bytes.len() >= 8 && bytes.starts_with(b"NRRD000") && (b'1'..=b'5').contains(&bytes[7]);
    if !magic_ok {
        let head = String::from_utf8_lossy(&bytes[..bytes.len().min(8)]).into_owned();
        return Err(ReadError::Magic {
            path: path.to_path_buf(),
            format: FORMAT,
            what: format!("starts with {head:?}, expected NRRD0001…NRRD0005"),
        });
    }
    let mut fields = HashMap::new();
    let mut pos = 0;
    let mut line_no = 0;
    while pos < bytes.len() {
        // One line, without its line ending; an empty line ends the header.
        let end = bytes[pos..].iter().position(|&b| b == b'\n').map_or(bytes.len(), |n| pos + n);
        let raw = &bytes[pos..end];
        let raw = raw.strip_suffix(b"\r").unwrap_or(raw);
        pos = (end + 1).min(bytes.len());
        line_no += 1;
        if raw.is_empty() {
            return Ok((fields, Some(pos)));
        }
        if line_no == 1 {
            continue;
        }
        let line = std::str::from_utf8(raw).map_err(|_| {
            ReadError::header(path, FORMAT, format!("line {line_no} is not text (missing blank line before the data?)"))
        })?;
        if line.starts_with('#') {
            continue;
        }
        // `field: value` (fields) or `key:=value` (key/value pairs, ignored).
        let (key, value) = line.split_once(':').ok_or_else(|| {
            ReadError::header(path, FORMAT, format!("line {line_no} {line:?}: expected `field: value`"))
        })?;
        if value.starts_with('=') {
            continue;
        }
        let key = match key.trim().to_ascii_lowercase().as_str() {
            "datafile" => "data file".to_string(),
            k => k.to_string(),
        };
        let value = value.trim();
        // `data file: LIST` ends the header: the data file names follow, one a line.
        let list = key == "data file" && value.starts_with("LIST");
        if fields.insert(key.clone(), value.to_string()).is_some() {
            return Err(ReadError::header(path, FORMAT, format!("field `{key}` appears twice")));
        }
        if list {
            break;
        }
    }
    Ok((fields, None))
}

/// Maps every NRRD spelling of a type to its [`ScalarType`].
fn scalar_type(path: &Path, name: &str) -> Result<ScalarType, ReadError> {
    use ScalarType::*;
    Ok(match name {
        "signed char" | "int8" | "int8_t" => I8,
        "uchar" | "unsigned char" | "uint8" | "uint8_t" => U8,
        "short" | "short int" | "signed short" | "signed short int" | "int16" | "int16_t" => I16,
        "ushort" | "unsigned short" | "unsigned short int" | "uint16" | "uint16_t" => U16,
        "int" | "signed int" | "int32" | "int32_t" => I32,
        "uint" | "unsigned int" | "uint32" | "uint32_t" => U32,
        "longlong"
        | "long long"
        | "long long int"
        | "signed long long"
        | "signed long long int"
        | "int64"
        | "int64_t" => I64,
        "ulonglong" | "unsigned long long" | "unsigned long long int" | "uint64" | "uint64_t" => U64,
        "float" => F32,
        "double" => F64,
        "block" => {
            return Err(ReadError::Unsupported {
                path: path.to_path_buf(),
                format: FORMAT,
                what: "type `block`".into(),
            });
        }
        t => {
            return Err(ReadError::header(
                path,
                FORMAT,
                format!(
                    "type: unknown `{t}`; expected an integer type (int8 … uint64, with C spellings such as `unsigned short`), float or double"
                ),
            ));
        }
    })
}

/// Placement of the volume in RAS+ world space.
struct Geometry {
    spacing: [f64; 3],
    origin: [f64; 3],
    direction_rows: [[f64; 3]; 3],
}

/// Reads `space`, `space dimension`, `space directions`, `space origin` and `spacings`.
fn geometry(
    path: &Path,
    fields: &HashMap<String, String>,
    dimension: usize,
    first_spatial: usize,
) -> Result<Geometry, ReadError> {
    let hdr = |what: String| ReadError::header(path, FORMAT, what);
    let field = |key: &str| fields.get(key).map(String::as_str);

    // The world space: which world axes to negate to reach RAS, and the length of its vectors.
    let (flip, space_dim) = match field("space") {
        None => (0, None),
        Some("right-anterior-superior" | "RAS" | "scanner-xyz" | "3D-right-handed" | "3D-left-handed") => (0, Some(3)),
        Some("left-anterior-superior" | "LAS") => (1, Some(3)),
        Some("left-posterior-superior" | "LPS") => (2, Some(3)),
        Some(s) => {
            return Err(ReadError::Unsupported {
                path: path.to_path_buf(),
                format: FORMAT,
                what: format!(
                    "space `{s}`; expected a 3D space (RAS, LAS, LPS, scanner-xyz, 3D-right-handed, 3D-left-handed)"
                ),
            });
        }
    };
    let space_dim = match (space_dim, field("space dimension")) {
        (sd, None) => sd,
        (sd, Some(v)) => {
            let n = v.parse::<usize>().ok().filter(|n| (2..=3).contains(n));
            match (sd, n) {
                (_, None) => return Err(hdr(format!("space dimension: `{v}`; expected 2 or 3"))),
                (Some(a), Some(b)) if a != b => {
                    return Err(hdr(format!("space dimension {b} contradicts space (dimension {a})")));
                }
                (_, n) => n,
            }
        }
    };
    // Reads one `(x,y[,z])` vector of the space's dimension, padded to 3D.
    let to_3d = |v: &[f64], what: &str| -> Result<[f64; 3], ReadError> {
        let n = space_dim.unwrap_or(v.len());
        if v.len() != n || !(2..=3).contains(&n) || v.iter().any(|x| !x.is_finite()) {
            return Err(hdr(format!("{what}: expected a vector of {n} finite numbers")));
        }
        Ok([v[0], v[1], v.get(2).copied().unwrap_or(0.0)])
    };

    let nspatial = dimension - first_spatial;
    let mut cols = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    let mut spacing = [1.0; 3];
    if let Some(v) = field("space directions") {
        // One vector per axis; `none` marks the non-spatial axis of a 4D image.
        let dirs = parse_vectors(v)
            .filter(|d| d.len() == dimension)
            .ok_or_else(|| hdr(format!("space directions: expected {dimension} entries `(x,y,z)` or `none`")))?;
        if first_spatial == 1 && dirs[0].is_some() {
            return Err(hdr("space directions: the first axis of a 4D image must be `none`".into()));
        }
        for (a, d) in dirs[first_spatial..].iter().enumerate() {
            // A `none` among the first three axes is a component axis (vectors, colours).
            let d = d.as_ref().ok_or_else(|| ReadError::Unsupported {
                path: path.to_path_buf(),
                format: FORMAT,
                what: format!("axis {} is not spatial (`none`); only scalar volumes are read", a + first_spatial),
            })?;
            let d = to_3d(d, "space directions")?;
            let norm = d.iter().map(|x| x * x).sum::<f64>().sqrt();
            if norm == 0.0 {
                return Err(hdr(format!("space directions: axis {a} has a zero vector")));
            }
            spacing[a] = norm;
            cols[a] = d.map(|x| x / norm);
        }
        if nspatial == 2 {
            // A 2D image in 3D space: the third axis is the normal of the first two.
            let [a, b] = [cols[0], cols[1]];
            let n = [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
            let len = n.iter().map(|x| x * x).sum::<f64>().sqrt();
            if len < 1e-12 {
                return Err(hdr("space directions: the two axes are parallel".into()));
            }
            cols[2] = n.map(|x| x / len);
        }
    } else if let Some(v) = field("spacings") {
        // Axis-aligned spacings; a negative spacing flips its axis.
        let s: Vec<&str> = v.split_whitespace().collect();
        if s.len() != dimension {
            return Err(hdr(format!("spacings: expected {dimension} numbers")));
        }
        for (a, t) in s[first_spatial..].iter().enumerate() {
            let x = t.parse::<f64>().ok().filter(|x| x.is_finite() && *x != 0.0);
            let x = x.ok_or_else(|| {
                hdr(format!("spacings: `{t}` for spatial axis {a}; expected a finite non-zero number"))
            })?;
            spacing[a] = x.abs();
            cols[a][a] = x.signum();
        }
    }
    let mut origin = match field("space origin") {
        Some(v) => {
            let o = parse_vectors(v).filter(|o| o.len() == 1).and_then(|mut o| o.pop().flatten());
            to_3d(&o.ok_or_else(|| hdr("space origin: expected one vector `(x,y,z)`".into()))?, "space origin")?
        }
        None => [0.0; 3],
    };

    // Rows of the direction matrix from its columns, then LPS/LAS → RAS.
    let mut direction_rows = [[0.0; 3]; 3];
    for (r, row) in direction_rows.iter_mut().enumerate() {
        *row = [cols[0][r], cols[1][r], cols[2][r]];
    }
    for r in 0..flip {
        direction_rows[r] = direction_rows[r].map(|x| -x);
        origin[r] = -origin[r];
    }
    Ok(Geometry { spacing, origin, direction_rows })
}

/// Parses a list of `(a,b,c)` vectors and `none` entries.
fn parse_vectors(s: &str) -> Option<Vec<Option<Vec<f64>>>> {
    let mut out = Vec::new();
    let mut rest = s.trim_start();
    while !rest.is_empty() {
        if let Some(r) = rest.strip_prefix("none") {
            out.push(None);
            rest = r;
        } else {
            let (inner, r) = rest.strip_prefix('(')?.split_once(')')?;
            out.push(Some(inner.split(',').map(|x| x.trim().parse().ok()).collect::<Option<Vec<f64>>>()?));
            rest = r;
        }
        rest = rest.trim_start();
    }
    Some(out)
}

/// Parses exactly `count` whitespace- or comma-separated values of type `ty` from text.
///
/// Shared by the NRRD and VTI readers for their ascii encodings.
pub(crate) fn parse_ascii_scalars(path: &Path, text: &str, ty: ScalarType, count: usize) -> Result<Scalars, ReadError> {
    let mut tokens = text.split(|c: char| c.is_ascii_whitespace() || c == ',').filter(|t| !t.is_empty());
    let corrupt = |what: String| ReadError::Corrupt { path: path.to_path_buf(), what };
    // Every value takes a character at least: text shorter than the count cannot hold them, and
    // the buffer for them is not made.
    if text.len() < count {
        return Err(corrupt(format!(
            "{} bytes of ascii data cannot hold the {count} values the header promises",
            text.len()
        )));
    }
    macro_rules! parse {
        ($t:ty, $variant:ident) => {{
            let mut out: Vec<$t> = Vec::with_capacity(count);
            for i in 0..count {
                let tok =
                    tokens.next().ok_or_else(|| corrupt(format!("ascii data end after {i} of {count} values")))?;
                out.push(tok.parse().map_err(|_| corrupt(format!("ascii value {i} `{tok}` is not a {ty}")))?);
            }
            Scalars::$variant(out)
        }};
    }
    let s = match ty {
        ScalarType::U8 => parse!(u8, U8),
        ScalarType::I8 => parse!(i8, I8),
        ScalarType::U16 => parse!(u16, U16),
        ScalarType::I16 => parse!(i16, I16),
        ScalarType::U32 => parse!(u32, U32),
        ScalarType::I32 => parse!(i32, I32),
        ScalarType::U64 => parse!(u64, U64),
        ScalarType::I64 => parse!(i64, I64),
        ScalarType::F32 => parse!(f32, F32),
        ScalarType::F64 => parse!(f64, F64),
    };
    if tokens.next().is_some() {
        return Err(corrupt(format!("ascii data hold more than the {count} values the header promises")));
    }
    Ok(s)
}

/// Writes `volume` as an attached NRRD file in RAS space, little-endian, raw or gzip-encoded.
///
/// The value scaling is not stored (NRRD has no standard field for it).
pub fn write_nrrd(path: &Path, volume: &Volume, gzip: bool) -> std::io::Result<()> {
    let [nx, ny, nz] = volume.dims();
    let (sp, o, m) = (volume.spacing(), volume.origin(), volume.direction());
    let ty = match volume.scalar_type() {
        ScalarType::U8 => "uint8",
        ScalarType::I8 => "int8",
        ScalarType::U16 => "uint16",
        ScalarType::I16 => "int16",
        ScalarType::U32 => "uint32",
        ScalarType::I32 => "int32",
        ScalarType::U64 => "uint64",
        ScalarType::I64 => "int64",
        ScalarType::F32 => "float",
        ScalarType::F64 => "double",
    };
    // Each space direction is a column of the direction matrix scaled by its spacing.
    let dirs: Vec<String> = (0..3)
        .map(|a| {
            let c = m.col(a) * sp[a];
            format!("({},{},{})", c.x, c.y, c.z)
        })
        .collect();
    let mut out = format!(
        "NRRD0004\n# written by voxray\ntype: {ty}\ndimension: 3\nspace: right-anterior-superior\nsizes: {nx} {ny} {nz}\n\
         space directions: {}\nkinds: domain domain domain\nendian: little\nencoding: {}\nspace origin: ({},{},{})\n\n",
        dirs.join(" "),
        if gzip { "gzip" } else { "raw" },
        o.x,
        o.y,
        o.z
    )
    .into_bytes();
    let voxels = encode_scalars(volume.scalars(), Endian::Little);
    if gzip {
        let mut e = flate2::write::GzEncoder::new(out, flate2::Compression::fast());
        e.write_all(&voxels)?;
        out = e.finish()?;
    } else {
        out.extend_from_slice(&voxels);
    }
    std::fs::write(path, out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vectors_parse_with_none_and_spaces() {
        let v = parse_vectors("none ( 1, 0,0) (0,2.5,0)").unwrap();
        assert_eq!(v, vec![None, Some(vec![1.0, 0.0, 0.0]), Some(vec![0.0, 2.5, 0.0])]);
        assert!(parse_vectors("(1,0,0").is_none());
        assert!(parse_vectors("(1,x,0)").is_none());
    }

    #[test]
    fn ascii_counts_and_types() {
        let p = Path::new("x");
        assert_eq!(parse_ascii_scalars(p, "1 2\n3", ScalarType::I16, 3).unwrap(), Scalars::I16(vec![1, 2, 3]));
        assert!(matches!(parse_ascii_scalars(p, "1 2", ScalarType::U8, 3), Err(ReadError::Corrupt { .. })));
        assert!(matches!(parse_ascii_scalars(p, "1 2 3 4", ScalarType::U8, 3), Err(ReadError::Corrupt { .. })));
        assert!(matches!(parse_ascii_scalars(p, "1 300 3", ScalarType::U8, 3), Err(ReadError::Corrupt { .. })));
    }
}
