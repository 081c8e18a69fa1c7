//! NIfTI-1 and NIfTI-2 volumes: `.nii`, `.nii.gz` and `.hdr`/`.img` pairs (either name, each part
//! optionally gzipped), in either byte order.
//!
//! Only the first 3D volume of a 4D–7D file is read. NIfTI world space is RAS+, as voxray's, so the
//! sform (preferred, as the standard says) or qform goes into the [`Volume`] unchanged.
//!
//! Invariant: the header is decoded from a fixed-size prefix; voxel bytes are read (and decompressed)
//! only after their size passed [`check_size`], and never past the first volume the header promises,
//! so trailing data (further volumes, a gzip bomb) costs nothing.

use std::fs::File;
use std::io::{self, BufRead, BufReader, Read, Write};
use std::path::{Path, PathBuf};

use flate2::read::MultiGzDecoder;
use voxray_core::volume::{ScalarType, Scalars, ValueScaling, Volume};

use crate::common::{check_size, encode_scalars, is_gzip, not_regular, open_regular, read_scalars};
use crate::{Endian, ReadError, ReadOptions};

const FORMAT: &str = "NIfTI";

/// NIfTI datatype codes voxray reads, with their storage types.
const DATATYPES: [(i64, ScalarType); 10] = [
    (2, ScalarType::U8),
    (4, ScalarType::I16),
    (8, ScalarType::I32),
    (16, ScalarType::F32),
    (64, ScalarType::F64),
    (256, ScalarType::I8),
    (512, ScalarType::U16),
    (768, ScalarType::U32),
    (1024, ScalarType::I64),
    (1280, ScalarType::U64),
];

/// Valid NIfTI datatype codes voxray does not read.
const UNSUPPORTED: [(i64, &str); 7] = [
    (1, "1-bit binary"),
    (32, "complex64"),
    (128, "RGB24"),
    (1536, "float128"),
    (1792, "complex128"),
    (2048, "complex256"),
    (2304, "RGBA32"),
];

/// The header fields voxray uses, the same for both versions.
struct Header {
    /// Header size: 348 (NIfTI-1) or 540 (NIfTI-2).
    size: usize,
    endian: Endian,
    /// Magic `n+1`/`n+2`: voxels in this file; `ni1`/`ni2`: in the companion `.img`.
    single_file: bool,
    dim: [i64; 8],
    datatype: i64,
    pixdim: [f64; 8],
    vox_offset: f64,
    scl_slope: f64,
    scl_inter: f64,
    qform_code: i64,
    sform_code: i64,
    /// quatern_b, c, d, qoffset_x, y, z.
    quatern: [f64; 6],
    srow: [[f64; 4]; 3],
}

/// Header bytes in one byte order. Callers check the length first; reads past the end give zero.
struct Fields<'a> {
    bytes: &'a [u8],
    endian: Endian,
}

impl Fields<'_> {
    /// `N` bytes at `off`, in little-endian order.
    fn le<const N: usize>(&self, off: usize) -> [u8; N] {
        let mut a = [0u8; N];
        if let Some(s) = self.bytes.get(off..off + N) {
            a.copy_from_slice(s);
        }
        if self.endian == Endian::Big {
            a.reverse();
        }
        a
    }
    fn i16(&self, off: usize) -> i64 {
        i16::from_le_bytes(self.le(off)).into()
    }
    fn i32(&self, off: usize) -> i64 {
        i32::from_le_bytes(self.le(off)).into()
    }
    fn i64(&self, off: usize) -> i64 {
        i64::from_le_bytes(self.le(off))
    }
    fn f32(&self, off: usize) -> f64 {
        f32::from_le_bytes(self.le(off)).into()
    }
    fn f64(&self, off: usize) -> f64 {
        f64::from_le_bytes(self.le(off))
    }
}

/// Decodes a NIfTI-1 or NIfTI-2 header from the first bytes of a file.
fn parse_header(path: &Path, bytes: &[u8]) -> Result<Header, ReadError> {
    // Version and byte order both follow from sizeof_hdr, which is 348 or 540 in one of the orders.
    let first: [u8; 4] = bytes.get(..4).and_then(|b| b.try_into().ok()).ok_or_else(|| {
        ReadError::header(path, FORMAT, format!("the file is only {} bytes; a header needs 348", bytes.len()))
    })?;
    let (size, endian) = match (i32::from_le_bytes(first), i32::from_be_bytes(first)) {
        (348, _) => (348, Endian::Little),
        (540, _) => (540, Endian::Little),
        (_, 348) => (348, Endian::Big),
        (_, 540) => (540, Endian::Big),
        (v, _) => {
            return Err(ReadError::Magic {
                path: path.to_path_buf(),
                format: FORMAT,
                what: format!("sizeof_hdr is {v}; expected 348 (NIfTI-1) or 540 (NIfTI-2) in either byte order"),
            });
        }
    };
    if bytes.len() < size {
        return Err(ReadError::header(
            path,
            FORMAT,
            format!("the file ends after {} bytes, inside the {size}-byte header", bytes.len()),
        ));
    }
    let v2 = size == 540;
    let magic = bytes.get(if v2 { 4..8 } else { 344..348 }).unwrap_or_default();
    let single_file = match (magic, v2) {
        (b"n+1\0", false) | (b"n+2\0", true) => true,
        (b"ni1\0", false) | (b"ni2\0", true) => false,
        _ => {
            let expected = if v2 { "\"n+2\" or \"ni2\"" } else { "\"n+1\" or \"ni1\"" };
            return Err(ReadError::Magic {
                path: path.to_path_buf(),
                format: FORMAT,
                what: format!("magic is {:?}; expected {expected}", String::from_utf8_lossy(magic)),
            });
        }
    };
    let f = Fields { bytes, endian };
    // Field offsets of nifti1.h and nifti2.h.
    Ok(if v2 {
        Header {
            size,
            endian,
            single_file,
            dim: std::array::from_fn(|i| f.i64(16 + 8 * i)),
            datatype: f.i16(12),
            pixdim: std::array::from_fn(|i| f.f64(104 + 8 * i)),
            vox_offset: f.i64(168) as f64,
            scl_slope: f.f64(176),
            scl_inter: f.f64(184),
            qform_code: f.i32(344),
            sform_code: f.i32(348),
            quatern: std::array::from_fn(|i| f.f64(352 + 8 * i)),
            srow: std::array::from_fn(|r| std::array::from_fn(|c| f.f64(400 + 32 * r + 8 * c))),
        }
    } else {
        Header {
            size,
            endian,
            single_file,
            dim: std::array::from_fn(|i| f.i16(40 + 2 * i)),
            datatype: f.i16(70),
            pixdim: std::array::from_fn(|i| f.f32(76 + 4 * i)),
            vox_offset: f.f32(108),
            scl_slope: f.f32(112),
            scl_inter: f.f32(116),
            qform_code: f.i16(252),
            sform_code: f.i16(254),
            quatern: std::array::from_fn(|i| f.f32(256 + 4 * i)),
            srow: std::array::from_fn(|r| std::array::from_fn(|c| f.f32(280 + 16 * r + 4 * c))),
        }
    })
}

/// An open file, decompressed on the fly when it starts with the gzip magic.
struct Source {
    path: PathBuf,
    gzip: bool,
    reader: Box<dyn Read>,
}

impl Source {
    fn open(path: &Path, opts: &ReadOptions) -> Result<Source, ReadError> {
        let mut file = BufReader::new(open_regular(path, opts)?.0);
        let gzip = is_gzip(file.fill_buf().map_err(|e| ReadError::io(path, e))?);
        let reader: Box<dyn Read> = if gzip { Box::new(MultiGzDecoder::new(file)) } else { Box::new(file) };
        Ok(Source { path: path.to_path_buf(), gzip, reader })
    }

    /// Appends up to `n` more bytes to `out`; fewer means the file (or gzip stream) ended.
    fn read_into(&mut self, out: &mut Vec<u8>, n: u64) -> Result<(), ReadError> {
        let res = (&mut self.reader).take(n).read_to_end(out);
        self.check(res.map(drop))
    }

    /// Skips up to `n` bytes; fewer means the file ended, which the next read reports.
    fn skip(&mut self, n: u64) -> Result<(), ReadError> {
        let res = io::copy(&mut (&mut self.reader).take(n), &mut io::sink());
        self.check(res.map(drop))
    }

    /// Maps a read error; a gzip stream cut short counts as the end of the data, whose shortfall
    /// the caller reports.
    fn check(&self, res: io::Result<()>) -> Result<(), ReadError> {
        match res {
            Err(e) if e.kind() != io::ErrorKind::UnexpectedEof => Err(if self.gzip {
                ReadError::Corrupt { path: self.path.clone(), what: format!("gzip stream: {e}") }
            } else {
                ReadError::io(&self.path, e)
            }),
            _ => Ok(()),
        }
    }

    /// Reads the `count` voxels of `ty` (their size already checked against the budget) that start
    /// `offset` bytes into the file, the first `prefix.len()` bytes of which are already read,
    /// straight into the voxel buffer.
    fn read_voxels(
        &mut self,
        prefix: &[u8],
        offset: u64,
        count: usize,
        ty: ScalarType,
        endian: Endian,
    ) -> Result<Scalars, ReadError> {
        let len = count as u64 * ty.size() as u64;
        // The header read ran into the voxels: those bytes come first; otherwise extensions (or
        // padding) between the header and the voxels are skipped.
        let head = match prefix.get(offset as usize..) {
            Some(head) => head.get(..len as usize).unwrap_or(head),
            None => {
                self.skip(offset - prefix.len() as u64)?;
                &[]
            }
        };
        let (path, gzip) = (self.path.clone(), self.gzip);
        let fail = |e: io::Error| {
            if gzip {
                ReadError::Corrupt { path: path.clone(), what: format!("gzip stream: {e}") }
            } else {
                ReadError::io(&path, e)
            }
        };
        let scalars = read_scalars(&self.path, head.chain(&mut self.reader), count, ty, endian, &fail)?;
        // Drive a gzip stream one byte further, so that a damaged end (checksum, cut trailer) shows;
        // data past the promised volume stays undecompressed.
        if self.gzip
            && let Err(e) = (&mut self.reader).take(1).read_to_end(&mut Vec::new())
        {
            return Err(ReadError::Corrupt { path: self.path.clone(), what: format!("gzip stream end: {e}") });
        }
        Ok(scalars)
    }
}

/// Reads a NIfTI-1 or NIfTI-2 volume (see the module docs for what is read).
///
/// `path` may name a `.nii`, `.nii.gz`, `.hdr` or `.img` (optionally `.gz`); a `.img` finds its
/// `.hdr` and a header with magic `ni1`/`ni2` finds its `.img`. For files with more than three
/// dimensions only the first 3D volume is returned.
pub fn read(path: &Path, opts: &ReadOptions) -> Result<Volume, ReadError> {
    // 1. A `.img` names its `.hdr`; anything else is the header itself.
    let lower = path.to_string_lossy().to_ascii_lowercase();
    let is_img = lower.ends_with(".img") || lower.ends_with(".img.gz");
    let hdr_path = if is_img { companion(path, "hdr")? } else { path.to_path_buf() };

    // 2. Decode the header from the first 540 bytes (enough for both versions).
    let mut src = Source::open(&hdr_path, opts)?;
    let mut prefix = Vec::new();
    src.read_into(&mut prefix, 540)?;
    let h = parse_header(&hdr_path, &prefix)?;

    // 3. Size, type and offset, all checked before any voxel buffer exists.
    let dims = dims(&hdr_path, &h)?;
    let ty = scalar_type(&hdr_path, h.datatype)?;
    let (count, _) = check_size(&hdr_path, dims, ty, opts)?;
    let offset = h.vox_offset;
    let min_offset = if h.single_file { h.size as f64 } else { 0.0 };
    if !(offset.is_finite() && offset >= min_offset && offset.fract() == 0.0) {
        return Err(ReadError::header(
            &hdr_path,
            FORMAT,
            format!("vox_offset = {offset}; expected a whole number of bytes ≥ {min_offset}"),
        ));
    }

    // 4. The first volume: after vox_offset in this file (n+1, n+2) or in the `.img` (ni1, ni2).
    let scalars = if h.single_file {
        src.read_voxels(&prefix, offset as u64, count, ty, h.endian)?
    } else {
        let img = companion(&hdr_path, "img")?;
        Source::open(&img, opts)
            .and_then(|mut s| s.read_voxels(&[], offset as u64, count, ty, h.endian))
            .map_err(|e| e.in_data_file_of(&hdr_path))?
    };

    // 5. Value scaling: a zero or non-finite slope means none, as the standard says.
    let scaling = if h.scl_slope == 0.0 || !h.scl_slope.is_finite() {
        ValueScaling::IDENTITY
    } else {
        ValueScaling { slope: h.scl_slope, intercept: h.scl_inter }
    };

    // 6. Placement: sform, else qform, else the pixdim diagonal.
    let (spacing, origin, direction) = geometry(&h);
    Volume::new(dims.map(|d| d as usize), scalars, spacing, origin, direction, scaling)
        .map_err(|source| ReadError::Volume { path: path.to_path_buf(), source })
}

/// The x, y, z sizes from `dim`, checking every used axis (dims 4–7 only select the first volume).
fn dims(path: &Path, h: &Header) -> Result<[u64; 3], ReadError> {
    let ndim = h.dim[0];
    if !(1..=7).contains(&ndim) {
        return Err(ReadError::header(path, FORMAT, format!("dim[0] = {ndim}; expected 1 to 7")));
    }
    let mut dims = [1u64; 3];
    for (i, &d) in h.dim.iter().enumerate().skip(1).take(ndim as usize) {
        // The upper bound keeps check_size's u128 product from overflowing.
        if !(1..=i64::from(u32::MAX)).contains(&d) {
            return Err(ReadError::header(path, FORMAT, format!("dim[{i}] = {d}; expected 1 to {}", u32::MAX)));
        }
        if let Some(slot) = dims.get_mut(i - 1) {
            *slot = d as u64;
        }
    }
    Ok(dims)
}

/// The storage type of a datatype code.
fn scalar_type(path: &Path, code: i64) -> Result<ScalarType, ReadError> {
    if let Some(&(_, ty)) = DATATYPES.iter().find(|(c, _)| *c == code) {
        return Ok(ty);
    }
    let supported = "2, 4, 8, 16, 64, 256, 512, 768, 1024 or 1280 (integer and real scalars)";
    match UNSUPPORTED.iter().find(|(c, _)| *c == code) {
        Some((_, name)) => Err(ReadError::Unsupported {
            path: path.to_path_buf(),
            format: FORMAT,
            what: format!("datatype {code} ({name}); voxray reads datatypes {supported}"),
        }),
        None => Err(ReadError::header(path, FORMAT, format!("datatype {code} is unknown; expected {supported}"))),
    }
}

/// Spacing, origin and direction rows of the header's world placement.
fn geometry(h: &Header) -> ([f64; 3], [f64; 3], [[f64; 3]; 3]) {
    // pixdim of axes past dim[0] is meaningless; treat it as 1.
    let p: [f64; 8] = std::array::from_fn(|i| if i as i64 > h.dim[0] && i > 0 { 1.0 } else { h.pixdim[i] });
    let (linear, origin): ([[f64; 3]; 3], [f64; 3]) = if h.sform_code > 0 {
        // sform: the rows of the affine, voxel → world.
        let s = &h.srow;
        (std::array::from_fn(|r| [s[r][0], s[r][1], s[r][2]]), [s[0][3], s[1][3], s[2][3]])
    } else if h.qform_code > 0 {
        // qform: rotation from the unit quaternion (a, b, c, d) with a ≥ 0 implied, times
        // diag(pixdim) with qfac = pixdim[0] flipping k (0 counts as 1), as in nifti1_io.c.
        let [b, c, d, x, y, z] = h.quatern;
        let a2 = 1.0 - (b * b + c * c + d * d);
        let (a, b, c, d) = if a2 < 1e-7 {
            // A 180° rotation: renormalise (b, c, d) and take a = 0.
            let n = (b * b + c * c + d * d).sqrt();
            (0.0, b / n, c / n, d / n)
        } else {
            (a2.sqrt(), b, c, d)
        };
        let r = [
            [a * a + b * b - c * c - d * d, 2.0 * (b * c - a * d), 2.0 * (b * d + a * c)],
            [2.0 * (b * c + a * d), a * a + c * c - b * b - d * d, 2.0 * (c * d - a * b)],
            [2.0 * (b * d - a * c), 2.0 * (c * d + a * b), a * a + d * d - c * c - b * b],
        ];
        let qfac = if p[0] < 0.0 { -1.0 } else { 1.0 };
        let scale = [p[1], p[2], qfac * p[3]];
        (std::array::from_fn(|i| std::array::from_fn(|j| r[i][j] * scale[j])), [x, y, z])
    } else {
        // Neither: the ANALYZE-style diagonal at the origin.
        ([[p[1], 0.0, 0.0], [0.0, p[2], 0.0], [0.0, 0.0, p[3]]], [0.0; 3])
    };
    // Spacing is the column norms; direction the unit columns (a zero column fails Volume::new).
    let spacing: [f64; 3] = std::array::from_fn(|j| linear.iter().map(|row| row[j] * row[j]).sum::<f64>().sqrt());
    let direction = std::array::from_fn(|i| std::array::from_fn(|j| linear[i][j] / spacing[j]));
    (spacing, origin, direction)
}

/// The file beside `path` with the same stem and extension `ext` (`hdr` or `img`), plain or `.gz`,
/// in the letter case `path` uses.
fn companion(path: &Path, ext: &str) -> Result<PathBuf, ReadError> {
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let lower = name.to_ascii_lowercase();
    let base = lower.strip_suffix(".gz").unwrap_or(&lower);
    let stem_len = base.rfind('.').unwrap_or(base.len());
    let stem = name.get(..stem_len).unwrap_or(&name);
    let upper = name.get(stem_len + 1..stem_len + 2).is_some_and(|c| c.chars().all(|c| c.is_ascii_uppercase()));
    let ext = if upper { ext.to_ascii_uppercase() } else { ext.to_string() };
    let gz = if upper { "GZ" } else { "gz" };
    let candidates = [format!("{stem}.{ext}"), format!("{stem}.{ext}.{gz}")].map(|n| path.with_file_name(n));
    if let Some(found) = candidates.iter().find(|c| c.is_file()) {
        return Ok(found.clone());
    }
    // Something is there that is not a file (a directory, a device, a FIFO, a dangling or looping
    // symlink): say what, rather than that nothing is.
    for c in &candidates {
        if let Some(kind) = not_regular(c) {
            return Err(ReadError::NotRegular { path: c.clone(), kind }.in_data_file_of(path));
        }
        if c.symlink_metadata().is_ok() {
            // A symlink that does not resolve: the OS error says why (missing target, a loop).
            let e = std::fs::metadata(c).err().unwrap_or_else(|| io::ErrorKind::NotFound.into());
            return Err(ReadError::io(c, e).in_data_file_of(path));
        }
    }
    let [plain, _] = &candidates;
    let what = format!("no companion .{ext} or .{ext}.{gz} beside {}", path.display());
    Err(ReadError::io(plain, io::Error::new(io::ErrorKind::NotFound, what)))
}

/// Writes `volume` as a little-endian NIfTI-1 `.nii` (gzipped when `gzip`) with its placement as
/// the sform and its value scaling as scl_slope/scl_inter.
///
/// Fails with [`io::ErrorKind::InvalidInput`] when a dimension exceeds NIfTI-1's 32767. The sform
/// and scaling are stored as `f32`.
pub fn write_nii(path: &Path, volume: &Volume, gzip: bool) -> io::Result<()> {
    let dims = volume.dims().map(i16::try_from);
    let [Ok(nx), Ok(ny), Ok(nz)] = dims else {
        return Err(io::Error::new(io::ErrorKind::InvalidInput, "NIfTI-1 dimensions must be at most 32767"));
    };
    let ty = volume.scalar_type();
    let code = DATATYPES.iter().find(|(_, t)| *t == ty).map_or(0, |(c, _)| *c) as i16;
    let mut h = vec![0u8; 352];
    let mut put = |off: usize, bytes: &[u8]| h[off..off + bytes.len()].copy_from_slice(bytes);
    put(0, &348i32.to_le_bytes());
    for (i, d) in [3, nx, ny, nz, 1, 1, 1, 1].iter().enumerate() {
        put(40 + 2 * i, &d.to_le_bytes());
    }
    put(70, &code.to_le_bytes());
    put(72, &(8 * ty.size() as i16).to_le_bytes());
    let s = volume.spacing().to_array();
    for (i, v) in [1.0, s[0], s[1], s[2], 1.0, 1.0, 1.0, 1.0].iter().enumerate() {
        put(76 + 4 * i, &(*v as f32).to_le_bytes());
    }
    put(108, &352f32.to_le_bytes());
    put(112, &(volume.scaling().slope as f32).to_le_bytes());
    put(116, &(volume.scaling().intercept as f32).to_le_bytes());
    put(123, &[2]); // xyzt_units: mm
    put(254, &1i16.to_le_bytes()); // sform_code: scanner
    let cols = volume.world_from_index_linear().to_cols_array_2d();
    let origin = volume.origin().to_array();
    for r in 0..3 {
        for (c, v) in [cols[0][r], cols[1][r], cols[2][r], origin[r]].iter().enumerate() {
            put(280 + 16 * r + 4 * c, &(*v as f32).to_le_bytes());
        }
    }
    put(344, b"n+1\0");
    h.extend(encode_scalars(volume.scalars(), Endian::Little));
    if gzip {
        let mut e = flate2::write::GzEncoder::new(File::create(path)?, flate2::Compression::fast());
        e.write_all(&h)?;
        e.finish()?.flush()
    } else {
        std::fs::write(path, h)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn companion_keeps_case_and_finds_gz() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("A.HDR"), b"").unwrap();
        std::fs::write(dir.path().join("b.img.gz"), b"").unwrap();
        assert_eq!(companion(&dir.path().join("A.IMG"), "hdr").unwrap(), dir.path().join("A.HDR"));
        assert_eq!(companion(&dir.path().join("b.hdr"), "img").unwrap(), dir.path().join("b.img.gz"));
        assert!(matches!(companion(&dir.path().join("c.img"), "hdr"), Err(ReadError::Io { .. })));
    }

    #[test]
    fn qform_identity_and_flip() {
        let mut h = parse_header(Path::new("x"), &{
            let mut b = vec![0u8; 348];
            b[..4].copy_from_slice(&348i32.to_le_bytes());
            b[344..].copy_from_slice(b"n+1\0");
            b
        })
        .unwrap();
        h.dim = [3, 2, 2, 2, 1, 1, 1, 1];
        h.pixdim = [-1.0, 2.0, 3.0, 4.0, 0.0, 0.0, 0.0, 0.0];
        h.qform_code = 1;
        let (spacing, _, dir) = geometry(&h);
        assert_eq!(spacing, [2.0, 3.0, 4.0]);
        assert_eq!(dir, [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]]);
    }
}
