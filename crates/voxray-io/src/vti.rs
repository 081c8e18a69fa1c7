//! VTK XML ImageData reader (`.vti`) and a small writer.
//!
//! Reads one `Piece` of point scalars: `byte_order` Little/BigEndian, `header_type` UInt32 or
//! UInt64, no compressor or `vtkZLibDataCompressor`, `WholeExtent`, `Origin`, `Spacing`, the
//! optional `Direction`, and the `PointData` array named by its `Scalars` attribute (else the first),
//! with one component, stored `ascii`, `binary` (base64) or `appended` (raw or base64) at `offset`.
//!
//! Invariant: coordinates are kept as the file gives them; voxel (0, 0, 0) is the first point of
//! the piece's extent. Raw appended data never reach the XML parser: the file is split at
//! `<AppendedData` first. Sizes are checked against the cap before decoding, and each zlib block
//! inflates to exactly the size its header promises.

use std::collections::HashMap;
use std::path::Path;

use base64::Engine;
use base64::engine::general_purpose::STANDARD;
use quick_xml::events::{BytesStart, Event};
use voxray_core::Volume;
use voxray_core::volume::{ScalarType, ValueScaling};

use crate::common::{
    Compression, Endian, check_size, decode_scalars, decode_vec, encode_scalars, inflate_exact, read_file, slice_voxels,
};
use crate::nrrd::parse_ascii_scalars;
use crate::{ReadError, ReadOptions};

const FORMAT: &str = "VTK ImageData";

/// VTK's names of the voxel types.
const TYPES: [(&str, ScalarType); 10] = [
    ("Int8", ScalarType::I8),
    ("UInt8", ScalarType::U8),
    ("Int16", ScalarType::I16),
    ("UInt16", ScalarType::U16),
    ("Int32", ScalarType::I32),
    ("UInt32", ScalarType::U32),
    ("Int64", ScalarType::I64),
    ("UInt64", ScalarType::U64),
    ("Float32", ScalarType::F32),
    ("Float64", ScalarType::F64),
];

/// Attributes of one element.
type Attrs = HashMap<String, String>;

/// What the XML part of the file says.
#[derive(Default)]
struct Doc {
    file: Option<Attrs>,
    image: Attrs,
    pieces: Vec<Attrs>,
    scalars_name: Option<String>,
    /// `DataArray`s of `PointData`, with their text content.
    arrays: Vec<(Attrs, Vec<u8>)>,
    /// Whether `</VTKFile>` was seen.
    closed: bool,
}

/// Reads a VTK XML ImageData file.
pub fn read(path: &Path, opts: &ReadOptions) -> Result<Volume, ReadError> {
    let bytes = read_file(path, opts)?;
    let hdr = |what: String| ReadError::header(path, FORMAT, what);
    let unsupported = |what: String| ReadError::Unsupported { path: path.to_path_buf(), format: FORMAT, what };

    // Magic: an XML document (optionally after a byte-order mark) with a <VTKFile> element.
    let magic = |what: &str| ReadError::Magic { path: path.to_path_buf(), format: FORMAT, what: what.into() };
    let head = bytes.strip_prefix(b"\xef\xbb\xbf").unwrap_or(&bytes).trim_ascii_start();
    if !(head.starts_with(b"<?xml") || head.starts_with(b"<VTKFile") || head.starts_with(b"<!--")) {
        return Err(magic("does not start with `<?xml` or `<VTKFile`"));
    }

    // Split off the appended data before parsing the XML.
    let (xml, appended) = split_appended(path, &bytes)?;
    let doc = parse_xml(path, xml)?;
    let file = doc.file.ok_or_else(|| magic("no <VTKFile> element"))?;
    // A whole file ends with `</VTKFile>`: a truncated one would otherwise parse as far as it goes.
    let complete = match appended {
        None => doc.closed,
        Some(_) => bytes.trim_ascii_end().ends_with(b"</VTKFile>"),
    };
    if !complete {
        return Err(ReadError::Corrupt {
            path: path.to_path_buf(),
            what: "the file ends before </VTKFile> (truncated?)".into(),
        });
    }

    // File-level settings.
    match file.get("type").map(String::as_str) {
        Some("ImageData") => {}
        t => {
            return Err(unsupported(format!("VTKFile type {t:?}; only ImageData is read")));
        }
    }
    let endian = match file.get("byte_order").map(String::as_str) {
        None | Some("LittleEndian") => Endian::Little,
        Some("BigEndian") => Endian::Big,
        Some(o) => {
            return Err(hdr(format!("byte_order `{o}`; expected LittleEndian or BigEndian")));
        }
    };
    let word = match file.get("header_type").map(String::as_str) {
        None | Some("UInt32") => 4,
        Some("UInt64") => 8,
        Some(t) => return Err(hdr(format!("header_type `{t}`; expected UInt32 or UInt64"))),
    };
    let zlib = match file.get("compressor").map(String::as_str) {
        None | Some("") => false,
        Some("vtkZLibDataCompressor") => true,
        Some(c) => {
            return Err(unsupported(format!("compressor `{c}`; only vtkZLibDataCompressor is read")));
        }
    };

    // Extent of the one piece, and the placement.
    let piece = match doc.pieces.as_slice() {
        [p] => p,
        [] => return Err(hdr("no <Piece> element".into())),
        ps => {
            return Err(unsupported(format!("{} pieces; only single-piece files are read", ps.len())));
        }
    };
    let extent = piece.get("Extent").or_else(|| doc.image.get("WholeExtent"));
    let extent = extent
        .and_then(|e| e.split_whitespace().map(|x| x.parse::<i64>().ok()).collect::<Option<Vec<i64>>>())
        .filter(|e| e.len() == 6)
        .ok_or_else(|| hdr("Piece Extent: expected six integers `x0 x1 y0 y1 z0 z1`".into()))?;
    let mut dims = [0u64; 3];
    for (a, d) in dims.iter_mut().enumerate() {
        let n = extent[2 * a + 1] as i128 - extent[2 * a] as i128 + 1;
        *d = u32::try_from(n).ok().filter(|&n| n > 0).map(u64::from).ok_or_else(|| {
            hdr(format!(
                "Extent: axis {a} runs from {} to {}; expected its end ≥ its start and under 2^32 points",
                extent[2 * a],
                extent[2 * a + 1]
            ))
        })?;
    }
    let numbers = |key: &str, default: &[f64]| -> Result<Vec<f64>, ReadError> {
        match doc.image.get(key) {
            None => Ok(default.to_vec()),
            Some(v) => v
                .split_whitespace()
                .map(|x| x.parse::<f64>().ok())
                .collect::<Option<Vec<f64>>>()
                .filter(|v| v.len() == default.len())
                .ok_or_else(|| hdr(format!("ImageData {key}: expected {} numbers", default.len()))),
        }
    };
    let origin = numbers("Origin", &[0.0; 3])?;
    let spacing = numbers("Spacing", &[1.0; 3])?;
    let d = numbers("Direction", &[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0])?;
    let direction_rows = [[d[0], d[1], d[2]], [d[3], d[4], d[5]], [d[6], d[7], d[8]]];
    // VTK spacing may be negative along an axis: keep it positive and flip that column instead.
    let mut flipped = direction_rows;
    for (a, s) in spacing.iter().enumerate() {
        if *s < 0.0 {
            flipped.iter_mut().for_each(|row| row[a] = -row[a]);
        }
    }
    // World position of the piece's first point: origin + direction · (spacing ∘ extent start).
    let mut origin_of_piece = [0.0; 3];
    for (r, o) in origin_of_piece.iter_mut().enumerate() {
        *o = origin[r] + (0..3).map(|c| direction_rows[r][c] * spacing[c] * extent[2 * c] as f64).sum::<f64>();
    }

    // The scalar array: the one `Scalars` names, else the first.
    let (attrs, text) = match &doc.scalars_name {
        Some(name) => doc.arrays.iter().find(|(a, _)| a.get("Name") == Some(name)),
        None => doc.arrays.first(),
    }
    .ok_or_else(|| {
        hdr(format!(
            "no PointData DataArray{}",
            doc.scalars_name.as_ref().map_or(String::new(), |n| format!(" named {n:?}"))
        ))
    })?;
    let name = attrs.get("Name").map_or("(unnamed)", String::as_str);
    match attrs.get("NumberOfComponents").map(String::as_str) {
        None | Some("1") => {}
        Some(n) => {
            return Err(unsupported(format!(
                "DataArray {name:?} has {n} components; only scalar (1-component) arrays are read"
            )));
        }
    }
    let ty_name = attrs.get("type").map_or("", String::as_str);
    let ty = TYPES.iter().find(|(n, _)| *n == ty_name).map(|(_, t)| *t).ok_or_else(|| {
        hdr(format!("DataArray {name:?} type `{ty_name}`; expected one of Int8, UInt8, Int16, UInt16, Int32, UInt32, Int64, UInt64, Float32, Float64"))
    })?;
    let (count, nbytes) = check_size(path, dims, ty, opts)?;

    // Decode the voxels from the array's format.
    let format = attrs.get("format").map_or("ascii", String::as_str);
    let scalars = if format == "ascii" {
        let text = std::str::from_utf8(text).map_err(|_| ReadError::Corrupt {
            path: path.to_path_buf(),
            what: format!("DataArray {name:?} ascii data are not text"),
        })?;
        parse_ascii_scalars(path, text, ty, count)?
    } else {
        let decoded;
        let stream: &[u8] = match format {
            "binary" => {
                decoded = base64_quanta(path, text)?;
                &decoded
            }
            "appended" => {
                let (encoding, data) = appended
                    .ok_or_else(|| hdr(format!("DataArray {name:?} is appended but there is no <AppendedData>")))?;
                let offset = attrs.get("offset").and_then(|o| o.parse::<usize>().ok()).ok_or_else(|| {
                    hdr(format!("DataArray {name:?}: appended data need a non-negative integer `offset`"))
                })?;
                let rest = data.get(offset..).ok_or_else(|| ReadError::Truncated {
                    path: path.to_path_buf(),
                    expected: nbytes as u64,
                    found: 0,
                })?;
                if encoding == AppendedEncoding::Raw {
                    rest
                } else {
                    // Base64 appended data run to the closing tag.
                    let end = rest.iter().position(|&b| b == b'<').unwrap_or(rest.len());
                    decoded = base64_quanta(path, &rest[..end])?;
                    &decoded
                }
            }
            f => {
                return Err(hdr(format!("DataArray {name:?} format `{f}`; expected ascii, binary or appended")));
            }
        };
        let raw = payload(path, stream, word, endian, zlib, nbytes)?;
        decode_vec(path, raw, ty, endian)?
    };
    let dims = [dims[0] as usize, dims[1] as usize, dims[2] as usize];
    let spacing = [spacing[0].abs(), spacing[1].abs(), spacing[2].abs()];
    Volume::new(dims, scalars, spacing, origin_of_piece, flipped, ValueScaling::IDENTITY)
        .map_err(|source| ReadError::Volume { path: path.to_path_buf(), source })
}

/// How the `<AppendedData>` section is encoded.
#[derive(Clone, Copy, PartialEq, Eq)]
enum AppendedEncoding {
    Raw,
    Base64,
}

/// The encoding and bytes of an `<AppendedData>` section, from just after its `_`.
type Appended<'a> = Option<(AppendedEncoding, &'a [u8])>;

/// Splits the file into the XML before `<AppendedData` and the appended bytes after its `_`.
fn split_appended<'a>(path: &Path, bytes: &'a [u8]) -> Result<(&'a [u8], Appended<'a>), ReadError> {
    const TAG: &[u8] = b"<AppendedData";
    let Some(start) = bytes.windows(TAG.len()).position(|w| w == TAG) else {
        return Ok((bytes, None));
    };
    let corrupt = |what: &str| ReadError::Corrupt { path: path.to_path_buf(), what: what.into() };
    // Parse only the opening tag with the XML parser.
    let gt = bytes[start..]
        .iter()
        .position(|&b| b == b'>')
        .map(|n| start + n)
        .ok_or_else(|| corrupt("<AppendedData> tag is not closed"))?;
    let mut reader = quick_xml::Reader::from_reader(&bytes[start..=gt]);
    let encoding = match reader.read_event() {
        Ok(Event::Start(e) | Event::Empty(e)) => attrs(path, &e)?.remove("encoding"),
        _ => return Err(corrupt("<AppendedData> tag does not parse")),
    };
    let encoding = match encoding.as_deref() {
        Some("raw") => AppendedEncoding::Raw,
        Some("base64") => AppendedEncoding::Base64,
        e => {
            return Err(ReadError::header(
                path,
                FORMAT,
                format!("AppendedData encoding {e:?}; expected raw or base64"),
            ));
        }
    };
    // The data start after the `_` that follows the tag.
    let rest = &bytes[gt + 1..];
    let underscore = rest.iter().position(|b| !b.is_ascii_whitespace());
    match underscore {
        Some(u) if rest[u] == b'_' => Ok((&bytes[..start], Some((encoding, &rest[u + 1..])))),
        _ => Err(corrupt("<AppendedData> content must start with `_`")),
    }
}

/// Collects the elements the reader needs from the XML part.
fn parse_xml(path: &Path, xml: &[u8]) -> Result<Doc, ReadError> {
    let mut reader = quick_xml::Reader::from_reader(xml);
    let mut doc = Doc::default();
    // Whether we are inside `PointData`, and inside one of its `DataArray`s.
    let (mut in_point_data, mut in_array) = (false, false);
    loop {
        let event = reader.read_event().map_err(|e| ReadError::Corrupt {
            path: path.to_path_buf(),
            what: format!("XML at byte {}: {e}", reader.buffer_position()),
        })?;
        match event {
            Event::Start(ref e) | Event::Empty(ref e) => {
                let is_start = matches!(event, Event::Start(_));
                match e.name().as_ref() {
                    b"VTKFile" => doc.file = Some(attrs(path, e)?),
                    b"ImageData" => doc.image = attrs(path, e)?,
                    b"Piece" => doc.pieces.push(attrs(path, e)?),
                    b"PointData" => {
                        doc.scalars_name = attrs(path, e)?.remove("Scalars");
                        in_point_data = is_start;
                    }
                    b"DataArray" if in_point_data => {
                        doc.arrays.push((attrs(path, e)?, Vec::new()));
                        in_array = is_start;
                    }
                    _ => {}
                }
            }
            Event::Text(t) if in_array => extend_last(&mut doc, &t),
            Event::CData(t) if in_array => extend_last(&mut doc, &t),
            Event::End(e) => match e.name().as_ref() {
                b"PointData" => in_point_data = false,
                b"DataArray" => in_array = false,
                b"VTKFile" => doc.closed = true,
                _ => {}
            },
            Event::Eof => return Ok(doc),
            _ => {}
        }
    }
}

/// Appends text to the content of the last `DataArray`.
fn extend_last(doc: &mut Doc, text: &[u8]) {
    if let Some((_, t)) = doc.arrays.last_mut() {
        t.extend_from_slice(text);
    }
}

/// The attributes of an element, unescaped.
fn attrs(path: &Path, e: &BytesStart) -> Result<Attrs, ReadError> {
    let bad = |what: String| ReadError::Corrupt { path: path.to_path_buf(), what };
    e.attributes()
        .map(|a| {
            let a = a.map_err(|err| bad(format!("XML attribute: {err}")))?;
            let value = a.unescape_value().map_err(|err| bad(format!("XML attribute: {err}")))?;
            Ok((String::from_utf8_lossy(a.key.as_ref()).into_owned(), value.into_owned()))
        })
        .collect()
}

/// Decodes base64 text that may be several streams one after another (VTK encodes a compressed
/// array's header apart from its blocks): each run of 4-character quanta ending in padding is one.
fn base64_quanta(path: &Path, text: &[u8]) -> Result<Vec<u8>, ReadError> {
    let clean: Vec<u8> = text.iter().copied().filter(|b| !b.is_ascii_whitespace()).collect();
    let corrupt = |what: String| ReadError::Corrupt { path: path.to_path_buf(), what };
    if !clean.len().is_multiple_of(4) {
        return Err(corrupt(format!("base64 data of {} characters; expected a multiple of 4", clean.len())));
    }
    let mut out = Vec::with_capacity(clean.len() / 4 * 3);
    let mut start = 0;
    for end in (4..=clean.len()).step_by(4) {
        if clean[end - 1] == b'=' || end == clean.len() {
            STANDARD.decode_vec(&clean[start..end], &mut out).map_err(|e| corrupt(format!("base64 data: {e}")))?;
            start = end;
        }
    }
    Ok(out)
}

/// Reads a binary array from `stream` (its header, then its data or zlib blocks) into exactly
/// `nbytes` bytes.
fn payload(
    path: &Path,
    stream: &[u8],
    word: usize,
    endian: Endian,
    zlib: bool,
    nbytes: usize,
) -> Result<Vec<u8>, ReadError> {
    // Header words are UInt32 or UInt64 in the file's byte order.
    let read_word = |i: usize| -> Result<u64, ReadError> {
        let b = slice_voxels(path, stream, i.saturating_mul(word), word)?;
        Ok(decode_scalars(path, b, if word == 4 { ScalarType::U32 } else { ScalarType::U64 }, endian)?.get_f64(0)
            as u64)
    };
    let mismatch = |what: &str, n: u128| {
        ReadError::header(
            path,
            FORMAT,
            format!("the DataArray header {what} {n} bytes but the extent and type need {nbytes}"),
        )
    };
    if !zlib {
        // Uncompressed: one word with the byte count, then the bytes.
        let n = read_word(0)?;
        if n != nbytes as u64 {
            return Err(mismatch("promises", n as u128));
        }
        return Ok(slice_voxels(path, stream, word, nbytes)?.to_vec());
    }
    // Compressed: block count, block size, size of the last block (0: a full one), compressed sizes.
    let (nblocks, block, last) = (read_word(0)?, read_word(1)?, read_word(2)?);
    let last = if last == 0 { block } else { last };
    let total = if nblocks == 0 { 0 } else { (nblocks as u128 - 1) * block as u128 + last as u128 };
    if total != nbytes as u128 {
        return Err(mismatch("decompresses to", total));
    }
    // The whole header must be there before its block count is trusted.
    let head_len = (3 + nblocks as u128) * word as u128;
    if head_len > stream.len() as u128 {
        return Err(ReadError::Truncated {
            path: path.to_path_buf(),
            expected: u64::try_from(head_len).unwrap_or(u64::MAX),
            found: stream.len() as u64,
        });
    }
    let (nblocks, mut at) = (nblocks as usize, head_len as usize);
    let mut out = Vec::with_capacity(nbytes);
    for b in 0..nblocks {
        let size = usize::try_from(read_word(3 + b)?).unwrap_or(usize::MAX);
        let compressed = slice_voxels(path, stream, at, size)?;
        at += size;
        let want = if b + 1 == nblocks { last } else { block };
        out.extend_from_slice(&inflate_exact(path, compressed, Compression::Zlib, want as usize)?);
    }
    Ok(out)
}

/// Width of the words in a binary array's header.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum VtiHeader {
    /// `header_type="UInt32"`.
    UInt32,
    /// `header_type="UInt64"`.
    UInt64,
}

/// How [`write_vti`] stores the voxels.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum VtiMode {
    /// Numbers as text in the `DataArray`.
    Ascii,
    /// Base64 in the `DataArray`.
    Binary {
        /// Compress with `vtkZLibDataCompressor`.
        zlib: bool,
        /// Header word width.
        header: VtiHeader,
    },
    /// Raw bytes in `<AppendedData encoding="raw">`.
    Appended {
        /// Compress with `vtkZLibDataCompressor`.
        zlib: bool,
        /// Header word width.
        header: VtiHeader,
    },
}

/// Uncompressed size of the zlib blocks [`write_vti`] writes (small, so tests see several).
const BLOCK: usize = 4096;

/// Writes `volume` as a little-endian VTK XML ImageData file (value scaling is not stored; ascii
/// values go through `f64`, exact for all but 64-bit integers beyond 2^53).
pub fn write_vti(path: &Path, volume: &Volume, mode: VtiMode) -> std::io::Result<()> {
    let [nx, ny, nz] = volume.dims();
    let (sp, o, m) = (volume.spacing(), volume.origin(), volume.direction());
    let ty = TYPES.iter().find(|(_, t)| *t == volume.scalar_type()).map_or("UInt8", |(n, _)| n);
    let (zlib, header) = match mode {
        VtiMode::Ascii => (false, VtiHeader::UInt32),
        VtiMode::Binary { zlib, header } | VtiMode::Appended { zlib, header } => (zlib, header),
    };
    let w = |n: usize| match header {
        VtiHeader::UInt32 => (n as u32).to_le_bytes().to_vec(),
        VtiHeader::UInt64 => (n as u64).to_le_bytes().to_vec(),
    };
    // The binary payload as header words and the data (or zlib blocks).
    let data = encode_scalars(volume.scalars(), Endian::Little);
    let (head, body) = if zlib {
        let blocks: Vec<Vec<u8>> = data
            .chunks(BLOCK)
            .map(|c| {
                let mut e = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::fast());
                std::io::Write::write_all(&mut e, c)?;
                e.finish()
            })
            .collect::<std::io::Result<_>>()?;
        let mut head = [w(blocks.len()), w(BLOCK), w(data.len() % BLOCK)].concat();
        blocks.iter().for_each(|b| head.extend(w(b.len())));
        (head, blocks.concat())
    } else {
        (w(data.len()), data)
    };
    let (format, inline, appended) = match mode {
        VtiMode::Ascii => {
            let mut t = String::new();
            volume.scalars().for_each_f64(|_, x| t.push_str(&format!("{x} ")));
            ("ascii", t, None)
        }
        VtiMode::Binary { .. } => ("binary", STANDARD.encode(&head) + &STANDARD.encode(&body), None),
        VtiMode::Appended { .. } => ("appended\" offset=\"0", String::new(), Some([head, body].concat())),
    };
    let col = |a: usize| m.col(a);
    let dir: Vec<String> = (0..3).flat_map(|r| (0..3).map(move |c| col(c)[r].to_string())).collect();
    let mut out = format!(
        "<?xml version=\"1.0\"?>\n<VTKFile type=\"ImageData\" version=\"1.0\" byte_order=\"LittleEndian\" header_type=\"{}\"{}>\n\
         <ImageData WholeExtent=\"0 {} 0 {} 0 {}\" Origin=\"{} {} {}\" Spacing=\"{} {} {}\" Direction=\"{}\">\n\
         <Piece Extent=\"0 {} 0 {} 0 {}\">\n<PointData Scalars=\"values\">\n\
         <DataArray type=\"{ty}\" Name=\"values\" format=\"{format}\">{inline}</DataArray>\n\
         </PointData>\n</Piece>\n</ImageData>\n",
        if header == VtiHeader::UInt32 { "UInt32" } else { "UInt64" },
        if zlib { " compressor=\"vtkZLibDataCompressor\"" } else { "" },
        nx - 1, ny - 1, nz - 1, o.x, o.y, o.z, sp.x, sp.y, sp.z, dir.join(" "),
        nx - 1, ny - 1, nz - 1,
    )
    .into_bytes();
    if let Some(a) = appended {
        out.extend_from_slice(b"<AppendedData encoding=\"raw\">\n_");
        out.extend_from_slice(&a);
        out.extend_from_slice(b"\n</AppendedData>\n");
    }
    out.extend_from_slice(b"</VTKFile>\n");
    std::fs::write(path, out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn base64_of_concatenated_streams() {
        let (a, b) = (b"ab".as_slice(), b"cdefg".as_slice());
        let text = format!("{}\n  {}", STANDARD.encode(a), STANDARD.encode(b));
        assert_eq!(base64_quanta(Path::new("x"), text.as_bytes()).unwrap(), b"abcdefg");
        assert!(base64_quanta(Path::new("x"), b"abc").is_err());
    }

    #[test]
    fn split_keeps_binary_out_of_the_xml() {
        let f = b"<VTKFile><AppendedData encoding=\"raw\">\n _\x00<\xff</AppendedData>";
        let (xml, app) = split_appended(Path::new("x"), f).unwrap();
        assert_eq!(xml, b"<VTKFile>");
        let (enc, data) = app.unwrap();
        assert!(enc == AppendedEncoding::Raw && data.starts_with(b"\x00<\xff"));
    }
}
