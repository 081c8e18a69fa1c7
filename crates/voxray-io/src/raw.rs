//! Raw voxels described by the caller: one file holding the whole volume, or a numbered series of
//! files holding one slice each (as VTK's `headsq/quarter.%d`).
//!
//! Invariant: every file holds exactly `header_bytes` plus the voxel bytes the [`RawSpec`] promises;
//! fewer is [`ReadError::Truncated`], more is a [`ReadError::Header`] naming the expected size, since
//! a wrong dims or type guess is the usual reason. Sizes pass [`check_size`] before anything is read.

use std::fs::File;
use std::io::{BufReader, Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};

use voxray_core::volume::{IDENTITY_ROWS, ScalarType, Scalars, ValueScaling, Volume};

use crate::common::{check_size, decode_vec, open_regular, read_scalars};
use crate::{Endian, ReadError, ReadOptions};

const FORMAT: &str = "raw";

/// What raw files hold: the grid, the voxel type and byte order, and the placement.
#[derive(Clone, Debug, PartialEq)]
pub struct RawSpec {
    /// Voxels along x, y, z. For a slice series `dims[2]` must equal the number of slices.
    pub dims: [usize; 3],
    /// The stored type of one voxel.
    pub scalar_type: ScalarType,
    /// Byte order of multi-byte voxels.
    pub endian: Endian,
    /// Bytes skipped at the start of each file.
    pub header_bytes: u64,
    /// Voxel spacing along x, y, z.
    pub spacing: [f64; 3],
    /// World position of voxel (0, 0, 0); the index axes are the world axes (identity direction).
    pub origin: [f64; 3],
}

/// Reads one raw file holding `spec.header_bytes` followed by exactly the whole volume.
pub fn read_raw(path: &Path, spec: &RawSpec, opts: &ReadOptions) -> Result<Volume, ReadError> {
    let len = check_spec(path, spec, opts)?;
    let mut file = open_payload(path, spec.header_bytes, len, opts)?;
    let count = len / spec.scalar_type.size();
    let io = |e| ReadError::io(path, e);
    make_volume(path, spec, read_scalars(path, &mut file, count, spec.scalar_type, spec.endian, &io)?)
}

/// Reads slices `first..=last` of a numbered series, one `dims[0] × dims[1]` slice a file.
///
/// `dims[2]` must equal `last − first + 1`: a mismatch is reported, never taken as a request to
/// crop. `pattern` holds one `%d`, `%Nd` or `%0Nd` (see [`SlicePattern`]); a missing slice is a
/// [`ReadError::Io`] naming that file.
pub fn read_slice_series(
    pattern: &str,
    first: i64,
    last: i64,
    spec: &RawSpec,
    opts: &ReadOptions,
) -> Result<Volume, ReadError> {
    let pat = SlicePattern::parse(pattern)?;
    let at = Path::new(pattern);
    // 1. The range and dims[2] must agree.
    let count = i128::from(last) - i128::from(first) + 1;
    if count < 1 {
        let what = format!("slice range {first}..={last} is empty; expected first ≤ last");
        return Err(ReadError::header(at, FORMAT, what));
    }
    if spec.dims[2] as i128 != count {
        let what = format!("dims[2] = {} but slices {first}..={last} are {count}; they must agree", spec.dims[2]);
        return Err(ReadError::header(at, FORMAT, what));
    }
    let len = check_spec(at, spec, opts)?;
    let slice_len = len / spec.dims[2];

    // 2. Each file in turn: its size checked, its header skipped, exactly one slice of voxels kept.
    let mut bytes = Vec::new();
    bytes.try_reserve_exact(len).map_err(|_| ReadError::TooLarge {
        path: at.to_path_buf(),
        what: "the slices' voxels (the allocation failed)".into(),
        bytes: len as u128,
        cap: opts.max_bytes,
    })?;
    for n in first..=last {
        let path = pat.path(n);
        let file = open_payload(&path, spec.header_bytes, slice_len, opts)?;
        let before = bytes.len();
        file.take(slice_len as u64).read_to_end(&mut bytes).map_err(|e| ReadError::io(&path, e))?;
        if bytes.len() - before < slice_len {
            let found = (bytes.len() - before) as u64;
            return Err(ReadError::Truncated { path, expected: slice_len as u64, found });
        }
    }
    make_volume(at, spec, decode_vec(at, bytes, spec.scalar_type, spec.endian)?)
}

/// Checks the spec's dims against the cap and returns the voxel byte count.
fn check_spec(path: &Path, spec: &RawSpec, opts: &ReadOptions) -> Result<usize, ReadError> {
    // The upper bound keeps check_size's u128 product from overflowing.
    if spec.dims.iter().any(|&d| d == 0 || d as u64 > u64::from(u32::MAX)) {
        let what = format!("dims {:?}; expected sizes from 1 to {}", spec.dims, u32::MAX);
        return Err(ReadError::header(path, FORMAT, what));
    }
    Ok(check_size(path, spec.dims.map(|d| d as u64), spec.scalar_type, opts)?.1)
}

/// Opens a regular file that must hold exactly `header` bytes and then `len` voxel bytes, and
/// returns it positioned at the voxels. Its size is checked before anything is read.
fn open_payload(path: &Path, header: u64, len: usize, opts: &ReadOptions) -> Result<BufReader<File>, ReadError> {
    let (file, size) = open_regular(path, opts)?;
    let expected = u128::from(header) + len as u128;
    if size as u128 > expected {
        let what = format!(
            "the file is {size} bytes but {header} header bytes + {len} voxel bytes make {expected}; \
             check the dims, the scalar type and the header size"
        );
        return Err(ReadError::header(path, FORMAT, what));
    }
    if (size as u128) < expected {
        let found = size.saturating_sub(header);
        return Err(ReadError::Truncated { path: path.to_path_buf(), expected: len as u64, found });
    }
    let mut reader = BufReader::new(file);
    reader.seek(SeekFrom::Start(header)).map_err(|e| ReadError::io(path, e))?;
    Ok(reader)
}

/// The volume of `spec` holding `scalars`.
fn make_volume(path: &Path, spec: &RawSpec, scalars: Scalars) -> Result<Volume, ReadError> {
    Volume::new(spec.dims, scalars, spec.spacing, spec.origin, IDENTITY_ROWS, ValueScaling::IDENTITY)
        .map_err(|source| ReadError::Volume { path: path.to_path_buf(), source })
}

/// A printf-like file name pattern with exactly one integer conversion: `%d`, `%Nd` (padded with
/// spaces to width N) or `%0Nd` (padded with zeros); `%%` is a literal `%`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SlicePattern {
    prefix: String,
    suffix: String,
    width: usize,
    zero_pad: bool,
}

impl SlicePattern {
    /// Parses `pattern`, refusing one without exactly one integer conversion or with any other
    /// conversion.
    pub fn parse(pattern: &str) -> Result<SlicePattern, ReadError> {
        let bad = |what: String| ReadError::header(pattern, "slice pattern", what);
        let (mut prefix, mut suffix) = (String::new(), String::new());
        let mut conversion = None;
        let mut chars = pattern.chars().peekable();
        while let Some(ch) = chars.next() {
            let out = if conversion.is_some() { &mut suffix } else { &mut prefix };
            if ch != '%' {
                out.push(ch);
                continue;
            }
            if chars.next_if_eq(&'%').is_some() {
                out.push('%');
                continue;
            }
            let mut digits = String::new();
            while let Some(d) = chars.next_if(char::is_ascii_digit) {
                digits.push(d);
            }
            if chars.next() != Some('d') {
                return Err(bad(format!("`%{digits}…` is not an integer conversion; expected %d, %Nd or %0Nd")));
            }
            if conversion.is_some() {
                return Err(bad("more than one integer conversion; expected exactly one".into()));
            }
            let width = if digits.is_empty() { 0 } else { digits.parse().unwrap_or(usize::MAX) };
            if width > 20 {
                return Err(bad(format!("width {digits} is more than any 64-bit number needs (20)")));
            }
            conversion = Some((width, digits.starts_with('0')));
        }
        let (width, zero_pad) = conversion.ok_or_else(|| {
            bad("no integer conversion; expected one %d, %Nd or %0Nd, as in quarter.%d or slice%03d.raw".into())
        })?;
        Ok(SlicePattern { prefix, suffix, width, zero_pad })
    }

    /// The file name of slice number `n`.
    pub fn path(&self, n: i64) -> PathBuf {
        let (w, p, s) = (self.width, &self.prefix, &self.suffix);
        PathBuf::from(if self.zero_pad { format!("{p}{n:0w$}{s}") } else { format!("{p}{n:w$}{s}") })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn patterns_format_like_printf() {
        let p = |s: &str, n| SlicePattern::parse(s).unwrap().path(n);
        assert_eq!(p("a/quarter.%d", 7), PathBuf::from("a/quarter.7"));
        assert_eq!(p("s%03d.raw", 7), PathBuf::from("s007.raw"));
        assert_eq!(p("s%3d", 7), PathBuf::from("s  7"));
        assert_eq!(p("100%%_%d", -2), PathBuf::from("100%_-2"));
        for bad in ["none", "%d%d", "%s", "%5", "%x%d", "%099999999999999999999d"] {
            assert!(matches!(SlicePattern::parse(bad), Err(ReadError::Header { .. })), "{bad}");
        }
    }
}
