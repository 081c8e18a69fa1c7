//! Reading volumes from the formats CT, MRI and simulation data come in, and writing images.
//!
//! Every reader returns a [`voxray_core::Volume`] with dims, scalar type, spacing, origin, direction
//! matrix and value scaling, or a [`ReadError`] that names the file and what is wrong. Readers never
//! panic on bad input and never allocate past [`ReadOptions::max_bytes`].
//!
//! | format | module |
//! | --- | --- |
//! | NIfTI-1/2 `.nii`, `.nii.gz`, `.hdr`/`.img` | [`nifti`] |
//! | NRRD `.nrrd`, `.nhdr` | [`nrrd`] |
//! | MetaImage `.mha`, `.mhd` | [`metaimage`] |
//! | VTK XML ImageData `.vti` | [`vti`] |
//! | DICOM series (a directory) | [`dicom`] |
//! | raw voxels and numbered slice series | [`raw`] |

pub mod cache;
pub mod common;
pub mod dicom;
mod error;
#[doc(hidden)]
pub mod harness;
pub mod image_out;
pub mod metaimage;
pub mod nifti;
pub mod nrrd;
pub mod raw;
pub mod vti;

use std::path::Path;

pub use common::{Endian, ReadOptions};
pub use error::ReadError;
use voxray_core::Volume;

/// The formats voxray reads.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    /// NIfTI-1 or NIfTI-2.
    Nifti,
    /// NRRD.
    Nrrd,
    /// MetaImage.
    MetaImage,
    /// VTK XML ImageData.
    Vti,
    /// A DICOM series.
    Dicom,
    /// Raw voxels described on the command line.
    Raw,
}

impl Format {
    /// Human-readable name.
    pub fn name(self) -> &'static str {
        match self {
            Format::Nifti => "NIfTI",
            Format::Nrrd => "NRRD",
            Format::MetaImage => "MetaImage",
            Format::Vti => "VTK ImageData",
            Format::Dicom => "DICOM series",
            Format::Raw => "raw",
        }
    }

    /// Guesses the format from a path: a directory is a DICOM series (unless its name ends like a
    /// volume file's, which its reader then refuses as a directory), otherwise the extension
    /// decides (`.nii.gz` and friends included).
    pub fn from_path(path: &Path) -> Option<Format> {
        let by_name = path.file_name().and_then(|name| {
            let name = name.to_string_lossy().to_ascii_lowercase();
            let name = name.strip_suffix(".gz").unwrap_or(&name);
            match name.rsplit_once('.').map(|(_, e)| e)? {
                "nii" | "hdr" | "img" => Some(Format::Nifti),
                "nrrd" | "nhdr" => Some(Format::Nrrd),
                "mha" | "mhd" => Some(Format::MetaImage),
                "vti" => Some(Format::Vti),
                "dcm" => Some(Format::Dicom),
                _ => None,
            }
        });
        if path.is_dir() {
            return Some(by_name.unwrap_or(Format::Dicom));
        }
        by_name
    }
}

/// Reads a UTF-8 text file (a transfer function, say) of at most `max` bytes: a regular file only,
/// inside [`ReadOptions::root`] where one is set.
pub fn read_text(path: &Path, max: u64, opts: &ReadOptions) -> Result<String, ReadError> {
    let bytes = common::read_file_of_at_most(path, max, opts)?;
    String::from_utf8(bytes).map_err(|e| ReadError::Corrupt {
        path: path.to_path_buf(),
        what: format!("not UTF-8 text (byte {} is not part of a UTF-8 character)", e.utf8_error().valid_up_to()),
    })
}

/// Loads a volume whose format is told by its name (see [`Format::from_path`]).
///
/// A single `.dcm` file loads the series in its directory.
pub fn load(path: &Path, opts: &ReadOptions) -> Result<(Volume, Format), ReadError> {
    let Some(format) = Format::from_path(path) else {
        // A path that is not there says so, whatever its name.
        std::fs::metadata(path).map_err(|e| ReadError::io(path, e))?;
        return Err(ReadError::UnknownFormat { path: path.to_path_buf() });
    };
    let volume = match format {
        Format::Nifti => nifti::read(path, opts)?,
        Format::Nrrd => nrrd::read(path, opts)?,
        Format::MetaImage => metaimage::read(path, opts)?,
        Format::Vti => vti::read(path, opts)?,
        Format::Dicom => {
            if !path.is_dir() {
                // A `.dcm` names its directory; it must itself be a slice of it (a regular file).
                common::open_regular(path, opts)?;
            }
            let parent = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
            dicom::read_series(if path.is_dir() { path } else { parent }, opts)?
        }
        Format::Raw => return Err(ReadError::UnknownFormat { path: path.to_path_buf() }),
    };
    Ok((volume, format))
}
