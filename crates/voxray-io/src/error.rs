//! The typed errors of every reader. Each names the file and what is wrong with it.

use std::path::PathBuf;

use thiserror::Error;

use crate::common::human_bytes;
use voxray_core::volume::VolumeError;

/// Why a volume could not be read.
#[derive(Debug, Error)]
pub enum ReadError {
    /// The file could not be opened or read.
    #[error("{}: cannot read file: {source}", .path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The file does not start like a file of the expected format.
    #[error("{}: not a {format} file: {what}", .path.display())]
    Magic {
        /// The file.
        path: PathBuf,
        /// The format that was expected.
        format: &'static str,
        /// What was found instead.
        what: String,
    },
    /// A header field is missing, malformed or contradictory.
    #[error("{}: invalid {format} header: {what}", .path.display())]
    Header {
        /// The file.
        path: PathBuf,
        /// The format.
        format: &'static str,
        /// The field and what is wrong with it.
        what: String,
    },
    /// The file holds fewer voxel bytes than its header promises.
    #[error("{}: truncated: the header promises {expected} bytes of voxel data but only {found} are there", .path.display())]
    Truncated {
        /// The file.
        path: PathBuf,
        /// Bytes promised.
        expected: u64,
        /// Bytes found.
        found: u64,
    },
    /// The volume would need more memory than the budget allows.
    #[error(
        "{}: {what} needs {} ({bytes} bytes), more than the memory budget of {} ({cap} bytes); raise the budget if \
         this is really intended",
        .path.display(), human_bytes(*.bytes), human_bytes(*.cap as u128)
    )]
    TooLarge {
        /// The file.
        path: PathBuf,
        /// What needed the memory (e.g. "256×256×128 u16 voxels").
        what: String,
        /// Bytes needed (u128: absurd headers overflow u64).
        bytes: u128,
        /// The budget.
        cap: u64,
    },
    /// The path names something other than a regular file (after following symlinks).
    #[error("{}: is {kind}, not a regular file; voxray reads volumes, headers and transfer functions from regular files only", .path.display())]
    NotRegular {
        /// The path.
        path: PathBuf,
        /// What it is: "a directory", "a FIFO (named pipe)", "a character device", …
        kind: &'static str,
    },
    /// The path resolves outside the directory files may be opened from.
    #[error("{}: resolves to {}, outside {}, the only directory files may be read from here", .path.display(), .resolved.display(), .root.display())]
    OutsideRoot {
        /// The path as given (or as a header names it).
        path: PathBuf,
        /// Where it resolves to.
        resolved: PathBuf,
        /// The root.
        root: PathBuf,
    },
    /// Something is wrong with the data file a header names: the error names both.
    #[error("{}: its data file {source}", .header.display())]
    DataFile {
        /// The header that names the data file.
        header: PathBuf,
        /// What is wrong with the data file (its message names it).
        source: Box<ReadError>,
    },
    /// A valid file that uses a feature voxray does not read.
    #[error("{}: unsupported {format} feature: {what}", .path.display())]
    Unsupported {
        /// The file.
        path: PathBuf,
        /// The format.
        format: &'static str,
        /// The feature.
        what: String,
    },
    /// Compressed or encoded data that does not decode, or decodes to the wrong size.
    #[error("{}: corrupt data: {what}", .path.display())]
    Corrupt {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        what: String,
    },
    /// A DICOM series whose slices do not form one volume.
    #[error("{}: DICOM series: {what}", .path.display())]
    Series {
        /// The directory (or offending slice).
        path: PathBuf,
        /// What disagrees.
        what: String,
    },
    /// The decoded parts do not form a valid volume (e.g. NaN voxels, zero spacing).
    #[error("{}: {source}", .path.display())]
    Volume {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        source: VolumeError,
    },
    /// The format could not be told from the name or the contents.
    #[error("{}: unknown volume format; expected .nii, .nii.gz, .hdr/.img, .nrrd, .nhdr, .mha, .mhd, .vti, a DICOM directory, or raw voxels with their dims and type given", .path.display())]
    UnknownFormat {
        /// The file.
        path: PathBuf,
    },
}

impl ReadError {
    /// Shorthand for a [`ReadError::Header`].
    pub fn header(path: impl Into<PathBuf>, format: &'static str, what: impl Into<String>) -> Self {
        ReadError::Header { path: path.into(), format, what: what.into() }
    }
    /// `self` as an error of the data file `header` names.
    pub fn in_data_file_of(self, header: impl Into<PathBuf>) -> Self {
        ReadError::DataFile { header: header.into(), source: Box::new(self) }
    }
    /// Shorthand for a [`ReadError::Io`].
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        ReadError::Io { path: path.into(), source }
    }
}
