//! Helpers every reader shares: the memory cap, bounded file reads and decompression, and decoding
//! voxel bytes of any type and byte order.
//!
//! Invariant: nothing here allocates more than the cap in [`ReadOptions`]; a size is checked before
//! the buffer for it exists, and decompression stops one byte past the size the header promised.

use std::io::Read;
use std::path::Path;

use voxray_core::volume::{ScalarType, Scalars};

use crate::ReadError;

/// The default memory cap for one volume's voxels: 8 GiB.
pub const DEFAULT_MAX_BYTES: u64 = 8 << 30;

/// Options every reader takes.
#[derive(Clone, Debug)]
pub struct ReadOptions {
    /// Largest number of bytes a volume's voxels (or a file read whole) may occupy.
    pub max_bytes: u64,
}

impl Default for ReadOptions {
    fn default() -> Self {
        ReadOptions { max_bytes: DEFAULT_MAX_BYTES }
    }
}

/// Byte order of stored multi-byte values.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Endian {
    /// Least significant byte first.
    Little,
    /// Most significant byte first.
    Big,
}

/// Checks that `dims` voxels of `ty` fit the cap and returns (voxel count, byte count).
///
/// Dimensions come from untrusted headers, so they are `u64` and the product is taken in `u128`.
pub fn check_size(
    path: &Path,
    dims: [u64; 3],
    ty: ScalarType,
    opts: &ReadOptions,
) -> Result<(usize, usize), ReadError> {
    // Three u64 factors can overflow even u128: saturate, the cap rejects it either way.
    let voxels = dims.iter().try_fold(1u128, |a, &d| a.checked_mul(d as u128)).unwrap_or(u128::MAX);
    let bytes = voxels.saturating_mul(ty.size() as u128);
    if bytes > opts.max_bytes as u128 || bytes > isize::MAX as u128 {
        return Err(ReadError::TooLarge {
            path: path.to_path_buf(),
            what: format!("{}×{}×{} {} voxels", dims[0], dims[1], dims[2], ty),
            bytes,
            cap: opts.max_bytes,
        });
    }
    Ok((voxels as usize, bytes as usize))
}

/// Reads a whole file, refusing files larger than the cap.
pub fn read_file(path: &Path, opts: &ReadOptions) -> Result<Vec<u8>, ReadError> {
    let meta = std::fs::metadata(path).map_err(|e| ReadError::io(path, e))?;
    if meta.is_dir() {
        return Err(ReadError::io(path, std::io::Error::new(std::io::ErrorKind::InvalidInput, "is a directory")));
    }
    if meta.len() > opts.max_bytes {
        return Err(ReadError::TooLarge {
            path: path.to_path_buf(),
            what: "the file".into(),
            bytes: meta.len() as u128,
            cap: opts.max_bytes,
        });
    }
    std::fs::read(path).map_err(|e| ReadError::io(path, e))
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

/// Decompresses a gzip stream of unknown length, refusing to produce more than `max` bytes.
pub fn gunzip_bounded(path: &Path, data: &[u8], max: u64) -> Result<Vec<u8>, ReadError> {
    let mut out = Vec::new();
    flate2::read::MultiGzDecoder::new(data)
        .take(max + 1)
        .read_to_end(&mut out)
        .map_err(|e| ReadError::Corrupt { path: path.to_path_buf(), what: format!("gzip stream: {e}") })?;
    if out.len() as u64 > max {
        return Err(ReadError::TooLarge {
            path: path.to_path_buf(),
            what: "the decompressed file".into(),
            bytes: out.len() as u128,
            cap: max,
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
        let o = ReadOptions { max_bytes: 1000 };
        assert!(check_size(p, [10, 10, 10], ScalarType::U8, &o).is_ok());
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
