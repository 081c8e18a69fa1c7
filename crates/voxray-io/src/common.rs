//! Helpers every reader shares: the memory budget, opening regular files only (inside a root,
//! where one is set), bounded file reads and decompression, and decoding voxel bytes of any type
//! and byte order.
//!
//! Invariant: nothing here allocates for voxels before [`check_size`] has found that the whole
//! pipeline's bytes for them ([`voxray_core::volume::pipeline_bytes`]) fit the budget in
//! [`ReadOptions`]; no file is read that is not a regular file; no read goes past the bytes the
//! caller asked for, and decompression stops one byte past the size the header promised.

use std::fs::File;
use std::io::{Read, Write};
use std::path::{Path, PathBuf};

use voxray_core::volume::{ScalarType, Scalars, pipeline_bytes};

use crate::ReadError;

/// The memory budget where the machine's available memory cannot be read: 8 GiB.
pub const DEFAULT_MAX_BYTES: u64 = 8 << 30;

/// The most bytes a text header (NRRD, MetaImage) may take before its data: 4 MiB. Headers are a
/// few hundred bytes; one longer than this is not a header.
pub const MAX_HEADER_BYTES: u64 = 4 << 20;

/// Options every reader takes.
#[derive(Clone, Debug)]
pub struct ReadOptions {
    /// The memory budget: the most bytes loading, classifying, encoding and rendering one volume
    /// may need ([`voxray_core::volume::pipeline_bytes`]), and the largest file read whole.
    pub max_bytes: u64,
    /// Where set, every file read — the one named and every file a header names — must resolve
    /// (symlinks followed) inside this directory.
    pub root: Option<PathBuf>,
}

impl Default for ReadOptions {
    /// The budget follows the machine ([`default_budget`]); no root.
    fn default() -> Self {
        ReadOptions { max_bytes: default_budget(), root: None }
    }
}

impl ReadOptions {
    /// The default options with a budget of `max_bytes`.
    pub fn with_budget(max_bytes: u64) -> ReadOptions {
        ReadOptions { max_bytes, root: None }
    }
}

/// Three quarters of the memory the machine has available now (`MemAvailable` in
/// `/proc/meminfo`), or [`DEFAULT_MAX_BYTES`] where that cannot be read.
pub fn default_budget() -> u64 {
    let available = std::fs::read_to_string("/proc/meminfo").ok().and_then(|text| {
        let line = text.lines().find(|l| l.starts_with("MemAvailable:"))?;
        let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
        kib.checked_mul(1024)
    });
    available.map_or(DEFAULT_MAX_BYTES, |b| b / 4 * 3)
}

/// Byte order of stored multi-byte values.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Endian {
    /// Least significant byte first.
    Little,
    /// Most significant byte first.
    Big,
}

/// `bytes` as a person reads them: `512 B`, `3.2 MiB`, `16.0 GiB`.
pub fn human_bytes(bytes: u128) -> String {
    const UNITS: [&str; 7] = ["B", "KiB", "MiB", "GiB", "TiB", "PiB", "EiB"];
    let mut value = bytes as f64;
    let mut unit = 0;
    while value >= 1024.0 && unit + 1 < UNITS.len() {
        value /= 1024.0;
        unit += 1;
    }
    if unit == 0 { format!("{bytes} B") } else { format!("{value:.1} {}", UNITS[unit]) }
}

/// Checks that `dims` voxels of `ty` — loaded, classified, encoded and rendered — fit the budget,
/// and returns (voxel count, voxel bytes as loaded).
///
/// Dimensions come from untrusted headers, so they are `u64` and the product is taken in `u128`.
pub fn check_size(
    path: &Path,
    dims: [u64; 3],
    ty: ScalarType,
    opts: &ReadOptions,
) -> Result<(usize, usize), ReadError> {
    // Three u64 factors can overflow even u128: saturate, the budget rejects it either way.
    let voxels = dims.iter().try_fold(1u128, |a, &d| a.checked_mul(d as u128)).unwrap_or(u128::MAX);
    let bytes = voxels.saturating_mul(ty.size() as u128);
    let needed = pipeline_bytes(voxels, ty);
    if needed > opts.max_bytes as u128 || bytes > isize::MAX as u128 {
        return Err(ReadError::TooLarge {
            path: path.to_path_buf(),
            what: format!(
                "loading, classifying, encoding and rendering {}×{}×{} {ty} voxels",
                dims[0], dims[1], dims[2]
            ),
            bytes: needed,
            cap: opts.max_bytes,
        });
    }
    Ok((voxels as usize, bytes as usize))
}

/// `Ok` where `bytes` fit the budget `cap`, else the [`ReadError::TooLarge`] of `what` at `path`.
pub fn within(path: &Path, what: &str, bytes: u128, cap: u64) -> Result<(), ReadError> {
    if bytes <= cap as u128 {
        Ok(())
    } else {
        Err(ReadError::TooLarge { path: path.to_path_buf(), what: what.into(), bytes, cap })
    }
}

/// What a file system entry that is not a regular file is, for messages.
fn kind_of(ft: std::fs::FileType) -> &'static str {
    #[cfg(unix)]
    {
        use std::os::unix::fs::FileTypeExt;
        if ft.is_fifo() {
            return "a FIFO (named pipe)";
        }
        if ft.is_char_device() {
            return "a character device";
        }
        if ft.is_block_device() {
            return "a block device";
        }
        if ft.is_socket() {
            return "a socket";
        }
    }
    if ft.is_dir() { "a directory" } else { "not a regular file" }
}

/// Checks that `path` resolves (symlinks followed) inside `root`.
pub fn check_inside(path: &Path, root: &Path) -> Result<(), ReadError> {
    let root = root.canonicalize().map_err(|e| ReadError::io(root, e))?;
    let resolved = path.canonicalize().map_err(|e| ReadError::io(path, e))?;
    if resolved.starts_with(&root) {
        Ok(())
    } else {
        Err(ReadError::OutsideRoot { path: path.to_path_buf(), resolved, root })
    }
}

/// Opens `path` for reading if it is a regular file (symlinks followed) — inside the root where
/// [`ReadOptions::root`] is set — and returns it with its length.
///
/// A FIFO, device, socket or directory is refused with [`ReadError::NotRegular`] naming what it is.
/// The file is opened without blocking and its type read from the open descriptor, so a FIFO
/// cannot stall the open and nothing can be swapped in between the check and the read.
pub fn open_regular(path: &Path, opts: &ReadOptions) -> Result<(File, u64), ReadError> {
    if let Some(root) = &opts.root {
        check_inside(path, root)?;
    }
    let mut options = std::fs::OpenOptions::new();
    options.read(true);
    #[cfg(unix)]
    {
        use std::os::unix::fs::OpenOptionsExt;
        options.custom_flags(libc::O_NONBLOCK);
    }
    let file = options.open(path).map_err(|e| ReadError::io(path, e))?;
    let meta = file.metadata().map_err(|e| ReadError::io(path, e))?;
    if !meta.is_file() {
        return Err(ReadError::NotRegular { path: path.to_path_buf(), kind: kind_of(meta.file_type()) });
    }
    Ok((file, meta.len()))
}

/// What `path` is when it exists but is not a regular file (`None` for a regular file or a path
/// that does not resolve).
pub fn not_regular(path: &Path) -> Option<&'static str> {
    std::fs::metadata(path).ok().filter(|m| !m.is_file()).map(|m| kind_of(m.file_type()))
}

/// Reads a whole regular file, refusing one larger than the budget.
pub fn read_file(path: &Path, opts: &ReadOptions) -> Result<Vec<u8>, ReadError> {
    read_file_of_at_most(path, opts.max_bytes, opts)
}

/// Reads a whole regular file, refusing one larger than `max` bytes.
pub fn read_file_of_at_most(path: &Path, max: u64, opts: &ReadOptions) -> Result<Vec<u8>, ReadError> {
    let (file, len) = open_regular(path, opts)?;
    within(path, "reading the file", len.into(), max)?;
    read_up_to(path, file, len)
}

/// Reads at most `max` bytes of `reader` (fewer where it ends first).
pub fn read_up_to(path: &Path, reader: impl Read, max: u64) -> Result<Vec<u8>, ReadError> {
    let mut out = Vec::new();
    out.try_reserve_exact(usize::try_from(max).unwrap_or(usize::MAX)).map_err(|_| ReadError::TooLarge {
        path: path.to_path_buf(),
        what: "reading the file (the allocation failed)".into(),
        bytes: max as u128,
        cap: max,
    })?;
    reader.take(max).read_to_end(&mut out).map_err(|e| ReadError::io(path, e))?;
    Ok(out)
}

/// Opens a text-headed file and reads its first bytes, all of it up to [`MAX_HEADER_BYTES`];
/// returns the file (positioned after them), its length and those bytes.
pub fn read_head(path: &Path, opts: &ReadOptions) -> Result<(File, u64, Vec<u8>), ReadError> {
    let (mut file, len) = open_regular(path, opts)?;
    let head = read_up_to(path, &mut file, len.min(MAX_HEADER_BYTES))?;
    Ok((file, len, head))
}

/// Reads `count` voxels of `ty` in byte order `endian` from `reader`, straight into the voxel
/// buffer (no second copy of the bytes): the buffer is allocated once, at its final size.
///
/// Fewer bytes than promised is [`ReadError::Truncated`] naming `path`; a read error is mapped by
/// `fail` (a gzip stream's error is corruption, a file's an I/O error).
pub fn read_scalars(
    path: &Path,
    mut reader: impl Read,
    count: usize,
    ty: ScalarType,
    endian: Endian,
    fail: &dyn Fn(std::io::Error) -> ReadError,
) -> Result<Scalars, ReadError> {
    let size = ty.size();
    let expected = count as u64 * size as u64;
    let too_large = || ReadError::TooLarge {
        path: path.to_path_buf(),
        what: "the voxel buffer (the allocation failed)".into(),
        bytes: expected as u128,
        cap: expected,
    };
    let truncated = |found: u64| ReadError::Truncated { path: path.to_path_buf(), expected, found };
    macro_rules! stream {
        ($t:ty, $variant:ident) => {{
            const N: usize = std::mem::size_of::<$t>();
            let mut out: Vec<$t> = Vec::new();
            out.try_reserve_exact(count).map_err(|_| too_large())?;
            let mut chunk = vec![0u8; (1 << 16) * N];
            let mut filled = 0;
            while out.len() < count {
                let want = ((count - out.len()) * N).min(chunk.len());
                let n = match reader.read(&mut chunk[filled..want]) {
                    Ok(n) => n,
                    Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
                    Err(e) => return Err(fail(e)),
                };
                if n == 0 {
                    return Err(truncated((out.len() * N + filled) as u64));
                }
                filled += n;
                let whole = filled / N * N;
                out.extend(chunk[..whole].chunks_exact(N).map(|c| {
                    let mut a = [0u8; N];
                    a.copy_from_slice(c);
                    match endian {
                        Endian::Little => <$t>::from_le_bytes(a),
                        Endian::Big => <$t>::from_be_bytes(a),
                    }
                }));
                chunk.copy_within(whole..filled, 0);
                filled -= whole;
            }
            Scalars::$variant(out)
        }};
    }
    Ok(match ty {
        ScalarType::U8 | ScalarType::I8 => {
            let mut bytes = Vec::new();
            bytes.try_reserve_exact(count).map_err(|_| too_large())?;
            (&mut reader).take(expected).read_to_end(&mut bytes).map_err(fail)?;
            if bytes.len() < count {
                return Err(truncated(bytes.len() as u64));
            }
            decode_vec(path, bytes, ty, endian)?
        }
        ScalarType::U16 => stream!(u16, U16),
        ScalarType::I16 => stream!(i16, I16),
        ScalarType::U32 => stream!(u32, U32),
        ScalarType::I32 => stream!(i32, I32),
        ScalarType::U64 => stream!(u64, U64),
        ScalarType::I64 => stream!(i64, I64),
        ScalarType::F32 => stream!(f32, F32),
        ScalarType::F64 => stream!(f64, F64),
    })
}

/// Decompresses `skip` bytes into nothing, then `count` voxels of `ty` from the `kind` stream `data` straight into the voxel buffer,
/// then drives the stream one byte further: more data is [`ReadError::Corrupt`] (the header lies,
/// or a bomb), fewer is [`ReadError::Truncated`]. No more than one byte past the promised size is
/// ever decompressed.
pub fn inflate_scalars(
    path: &Path,
    data: impl Read,
    kind: Compression,
    skip: u64,
    count: usize,
    ty: ScalarType,
    endian: Endian,
) -> Result<Scalars, ReadError> {
    let mut stream: Box<dyn Read> = match kind {
        Compression::Gzip => Box::new(flate2::read::MultiGzDecoder::new(data)),
        Compression::Zlib => Box::new(flate2::read::ZlibDecoder::new(data)),
    };
    let corrupt =
        |e: std::io::Error| ReadError::Corrupt { path: path.to_path_buf(), what: format!("{kind:?} stream: {e}") };
    let skipped = std::io::copy(&mut (&mut stream).take(skip), &mut std::io::sink()).map_err(corrupt)?;
    if skipped < skip {
        return Err(ReadError::Truncated {
            path: path.to_path_buf(),
            expected: skip + count as u64 * ty.size() as u64,
            found: skipped,
        });
    }
    let scalars = read_scalars(path, &mut stream, count, ty, endian, &corrupt)?;
    let mut one = Vec::new();
    stream.take(1).read_to_end(&mut one).map_err(corrupt)?;
    if !one.is_empty() {
        let expected = count as u64 * ty.size() as u64;
        return Err(ReadError::Corrupt {
            path: path.to_path_buf(),
            what: format!("{kind:?} stream expands past the {expected} bytes the header promises"),
        });
    }
    Ok(scalars)
}

/// Writes `bytes` to a temporary file beside `path`, synced, and renames it over `path`, so a reader
/// never sees a half-written file; the temporary file is removed if any step fails.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let dir = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let tmp = dir.join(format!(".{name}.{}.tmp", std::process::id()));
    let written = (|| {
        let mut file = std::fs::File::create(&tmp)?;
        file.write_all(bytes)?;
        file.sync_all()
    })();
    written.and_then(|()| std::fs::rename(&tmp, path)).inspect_err(|_| {
        let _ = std::fs::remove_file(&tmp);
    })
}

/// Whether `bytes` start with the gzip magic.
pub fn is_gzip(bytes: &[u8]) -> bool {
    bytes.len() >= 2 && bytes[0] == 0x1f && bytes[1] == 0x8b
}

/// Kind of deflate stream.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Compression {
    /// gzip (RFC 1952), possibly several members.
    Gzip,
    /// zlib (RFC 1950).
    Zlib,
}

/// Decompresses `data`, expecting exactly `expected` bytes out.
///
/// Stops reading one byte past `expected`, so a stream that would expand further (a "zip bomb" or a
/// header that lies) costs no more than `expected + 1` bytes. Fewer bytes is [`ReadError::Truncated`];
/// more is [`ReadError::Corrupt`].
pub fn inflate_exact(path: &Path, data: &[u8], kind: Compression, expected: usize) -> Result<Vec<u8>, ReadError> {
    let mut out = Vec::new();
    out.try_reserve_exact(expected.saturating_add(1)).map_err(|_| ReadError::TooLarge {
        path: path.to_path_buf(),
        what: "the decompressed data".into(),
        bytes: expected as u128 + 1,
        cap: expected as u64,
    })?;
    let limit = expected as u64 + 1;
    let res = match kind {
        Compression::Gzip => flate2::read::MultiGzDecoder::new(data).take(limit).read_to_end(&mut out),
        Compression::Zlib => flate2::read::ZlibDecoder::new(data).take(limit).read_to_end(&mut out),
    };
    if let Err(e) = res {
        // A stream cut short reads as an error from flate2; report what arrived.
        if out.len() < expected {
            return Err(ReadError::Corrupt {
                path: path.to_path_buf(),
                what: format!("{kind:?} stream ends or fails after {} of {expected} bytes: {e}", out.len()),
            });
        }
        return Err(ReadError::Corrupt { path: path.to_path_buf(), what: format!("{kind:?} stream: {e}") });
    }
    if out.len() > expected {
        return Err(ReadError::Corrupt {
            path: path.to_path_buf(),
            what: format!("{kind:?} stream expands past the {expected} bytes the header promises"),
        });
    }
    if out.len() < expected {
        return Err(ReadError::Truncated {
            path: path.to_path_buf(),
            expected: expected as u64,
            found: out.len() as u64,
        });
    }
    Ok(out)
}

/// Takes `len` bytes at `offset` of `data`, or says how many voxel bytes are missing.
pub fn slice_voxels<'a>(path: &Path, data: &'a [u8], offset: usize, len: usize) -> Result<&'a [u8], ReadError> {
    let available = data.len().saturating_sub(offset);
    if available < len {
        return Err(ReadError::Truncated { path: path.to_path_buf(), expected: len as u64, found: available as u64 });
    }
    Ok(&data[offset..offset + len])
}

/// Decodes `bytes` (exactly `count × ty.size()` of them) into voxels of `ty` in byte order `endian`.
pub fn decode_scalars(path: &Path, bytes: &[u8], ty: ScalarType, endian: Endian) -> Result<Scalars, ReadError> {
    let n = ty.size();
    if !bytes.len().is_multiple_of(n) {
        return Err(ReadError::Corrupt {
            path: path.to_path_buf(),
            what: format!("{} bytes is not a whole number of {ty} voxels", bytes.len()),
        });
    }
    macro_rules! dec {
        ($t:ty, $variant:ident) => {{
            let it = bytes.chunks_exact(n).map(|c| {
                let mut a = [0u8; std::mem::size_of::<$t>()];
                a.copy_from_slice(c);
                match endian {
                    Endian::Little => <$t>::from_le_bytes(a),
                    Endian::Big => <$t>::from_be_bytes(a),
                }
            });
            Scalars::$variant(it.collect())
        }};
    }
    Ok(match ty {
        ScalarType::U8 => Scalars::U8(bytes.to_vec()),
        ScalarType::I8 => Scalars::I8(bytes.iter().map(|&b| b as i8).collect()),
        ScalarType::U16 => dec!(u16, U16),
        ScalarType::I16 => dec!(i16, I16),
        ScalarType::U32 => dec!(u32, U32),
        ScalarType::I32 => dec!(i32, I32),
        ScalarType::U64 => dec!(u64, U64),
        ScalarType::I64 => dec!(i64, I64),
        ScalarType::F32 => dec!(f32, F32),
        ScalarType::F64 => dec!(f64, F64),
    })
}

/// Decodes owned voxel bytes: byte types keep the buffer (no copy), wider types are decoded.
pub fn decode_vec(path: &Path, bytes: Vec<u8>, ty: ScalarType, endian: Endian) -> Result<Scalars, ReadError> {
    match ty {
        ScalarType::U8 => Ok(Scalars::U8(bytes)),
        // The same size and alignment: the collect reuses the allocation.
        ScalarType::I8 => Ok(Scalars::I8(bytes.into_iter().map(|b| b as i8).collect())),
        _ => decode_scalars(path, &bytes, ty, endian),
    }
}

/// Encodes voxels as bytes in `endian` order (for writers and tests).
pub fn encode_scalars(s: &Scalars, endian: Endian) -> Vec<u8> {
    macro_rules! enc {
        ($v:expr) => {
            $v.iter()
                .flat_map(|x| match endian {
                    Endian::Little => x.to_le_bytes().to_vec(),
                    Endian::Big => x.to_be_bytes().to_vec(),
                })
                .collect()
        };
    }
    match s {
        Scalars::U8(v) => v.clone(),
        Scalars::I8(v) => v.iter().map(|&b| b as u8).collect(),
        Scalars::U16(v) => enc!(v),
        Scalars::I16(v) => enc!(v),
        Scalars::U32(v) => enc!(v),
        Scalars::I32(v) => enc!(v),
        Scalars::U64(v) => enc!(v),
        Scalars::I64(v) => enc!(v),
        Scalars::F32(v) => enc!(v),
        Scalars::F64(v) => enc!(v),
    }
}

/// Parses a whitespace-separated list of exactly `N` numbers.
pub fn parse_numbers<const N: usize>(s: &str) -> Option<[f64; N]> {
    let mut out = [0.0; N];
    let mut it = s.split_whitespace();
    for o in out.iter_mut() {
        *o = it.next()?.parse().ok()?;
    }
    if it.next().is_some() {
        return None;
    }
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    #[test]
    fn size_cap_and_overflow() {
        let p = Path::new("x");
        // 1000 u8 voxels need 16 000 bytes through the pipeline, u16 ones 17 000.
        let o = ReadOptions::with_budget(16_000);
        assert_eq!(check_size(p, [10, 10, 10], ScalarType::U8, &o).unwrap(), (1000, 1000));
        assert!(matches!(check_size(p, [10, 10, 10], ScalarType::U16, &o), Err(ReadError::TooLarge { .. })));
        assert!(matches!(check_size(p, [u64::MAX, u64::MAX, 2], ScalarType::F64, &o), Err(ReadError::TooLarge { .. })));
    }

    #[test]
    fn inflate_refuses_expansion_and_truncation() {
        let mut e = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::fast());
        e.write_all(&vec![7u8; 10_000]).unwrap();
        let gz = e.finish().unwrap();
        let p = Path::new("bomb.gz");
        assert!(inflate_exact(p, &gz, Compression::Gzip, 10_000).is_ok());
        assert!(matches!(inflate_exact(p, &gz, Compression::Gzip, 100), Err(ReadError::Corrupt { .. })));
        assert!(matches!(inflate_exact(p, &gz, Compression::Gzip, 20_000), Err(ReadError::Truncated { .. })));
        assert!(inflate_exact(p, &gz[..gz.len() / 2], Compression::Gzip, 10_000).is_err());
    }

    #[test]
    fn decode_round_trip_both_orders() {
        let s = Scalars::I16(vec![-2, 300, i16::MAX]);
        for e in [Endian::Little, Endian::Big] {
            let b = encode_scalars(&s, e);
            assert_eq!(decode_scalars(Path::new("x"), &b, ScalarType::I16, e).unwrap(), s);
        }
    }
}
