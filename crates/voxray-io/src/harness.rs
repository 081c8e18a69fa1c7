//! Entry points for the fuzz targets (`fuzz/`) and their regression tests: each takes arbitrary
//! bytes, hands them to one reader as a file would, and returns whether the reader accepted them.
//! A reader may refuse any input; what none may do is panic, hang or allocate past the budget.
//!
//! Every call writes its bytes to a file in a directory of its own under the system's temporary
//! directory (`/dev/shm` where there is one, so the writes cost memory copies only), reads it
//! with a budget of [`BUDGET`] bytes, and leaves the file for the next call to overwrite.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use voxray_core::Volume;
use voxray_core::accel::{Coding, Encoder};
use voxray_core::transfer::TransferFunction;

use crate::raw::RawSpec;
use crate::{Endian, ReadOptions, cache, dicom, metaimage, nifti, nrrd, raw, vti};

/// The memory budget of a fuzzed read: 64 MiB, so a accepted input stays small.
pub const BUDGET: u64 = 64 << 20;

/// A fuzz target: the bytes of one input, whether the reader accepted them.
pub type Target = fn(&[u8]) -> bool;

/// Every target by the name `fuzz/fuzz_targets/` and `tests/fuzz-regressions/` give it.
pub const TARGETS: [(&str, Target); 8] = [
    ("nifti", nifti),
    ("nrrd", nrrd),
    ("metaimage", metaimage),
    ("vti", vti),
    ("dicom", dicom),
    ("raw", raw),
    ("transfer_json", transfer_json),
    ("cache_file", cache_file),
];

/// The directory this process writes its inputs to.
fn scratch() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let base = Path::new("/dev/shm");
        let base = if base.is_dir() { base.to_path_buf() } else { std::env::temp_dir() };
        let dir = base.join(format!("voxray-fuzz-{}", std::process::id()));
        let _ = std::fs::create_dir_all(dir.join("series"));
        dir
    })
}

/// Writes `data` as `name` in the scratch directory and returns its path.
fn put(name: &str, data: &[u8]) -> PathBuf {
    let p = scratch().join(name);
    let _ = std::fs::write(&p, data);
    p
}

fn opts() -> ReadOptions {
    ReadOptions::with_budget(BUDGET)
}

/// Checks what every accepted volume must hold: its voxel count matches its dims.
fn accepted(v: Result<Volume, crate::ReadError>) -> bool {
    match v {
        Ok(v) => {
            assert_eq!(v.len(), v.dims().iter().product::<usize>());
            true
        }
        Err(e) => {
            // Every error can be shown.
            let _ = e.to_string();
            false
        }
    }
}

/// A `.nii` file (plain or gzipped, as its first bytes say).
pub fn nifti(data: &[u8]) -> bool {
    accepted(nifti::read(&put("f.nii", data), &opts()))
}

/// A `.nrrd` file with attached data.
pub fn nrrd(data: &[u8]) -> bool {
    accepted(nrrd::read(&put("f.nrrd", data), &opts()))
}

/// A `.mha` file with attached data.
pub fn metaimage(data: &[u8]) -> bool {
    accepted(metaimage::read(&put("f.mha", data), &opts()))
}

/// A `.vti` file.
pub fn vti(data: &[u8]) -> bool {
    accepted(vti::read(&put("f.vti", data), &opts()))
}

/// A DICOM series of one slice.
pub fn dicom(data: &[u8]) -> bool {
    put("series/s.dcm", data);
    accepted(dicom::read_series(&scratch().join("series"), &opts()))
}

/// A raw file: the first six bytes choose the dims (1–16 each), the voxel type, the byte order
/// and a header of 0–15 bytes; the rest is the file.
pub fn raw(data: &[u8]) -> bool {
    let Some((head, file)) = data.split_first_chunk::<6>() else { return false };
    let types = voxray_core::ScalarType::ALL;
    let spec = RawSpec {
        dims: [0, 1, 2].map(|i| usize::from(head[i] % 16) + 1),
        scalar_type: types[usize::from(head[3]) % types.len()],
        endian: if head[4] & 1 == 0 { Endian::Little } else { Endian::Big },
        header_bytes: u64::from(head[5] % 16),
        spacing: [1.0; 3],
        origin: [0.0; 3],
    };
    accepted(raw::read_raw(&put("f.raw", file), &spec, &opts()))
}

/// A transfer function in the JSON format; an accepted one must classify a small volume.
pub fn transfer_json(data: &[u8]) -> bool {
    let Ok(text) = std::str::from_utf8(data) else { return false };
    match TransferFunction::from_json(text) {
        Ok(tf) => {
            let v = voxray_core::phantom::shepp_logan(4);
            let o = voxray_core::transfer::classify(&v, &tf);
            assert_eq!(o.dims(), v.dims());
            true
        }
        Err(e) => {
            let _ = e.to_string();
            false
        }
    }
}

/// The volume, transfer function and key whose coding [`cache_file`] expects.
fn cache_subject() -> &'static (Volume, cache::Key) {
    static SUBJECT: OnceLock<(Volume, cache::Key)> = OnceLock::new();
    SUBJECT.get_or_init(|| {
        let v = voxray_core::phantom::shepp_logan(8);
        let key = cache::Key::new(&v, &voxray_core::phantom::default_transfer(), Encoder::Taylor, 0.015);
        (v, key)
    })
}

/// A cache file for the 8³ phantom's coding: whatever its bytes, a load is a coding of the right
/// dims or a miss.
pub fn cache_file(data: &[u8]) -> bool {
    let (v, key) = cache_subject();
    match cache::load(&put("f.edc", data), key, v.dims()) {
        Ok(c) => {
            assert_eq!(c.dims(), v.dims());
            true
        }
        Err(_) => false,
    }
}

/// A valid cache file for [`cache_file`], to seed its corpus.
pub fn cache_seed(path: &Path) -> std::io::Result<()> {
    let (v, key) = cache_subject();
    let o = voxray_core::transfer::classify(v, &voxray_core::phantom::default_transfer());
    cache::save(path, key, &Coding::build(&o, Encoder::Taylor, 0.015))
}
