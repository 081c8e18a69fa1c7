//! Writes the fuzz targets' seed corpora: small valid files of every format, made by the project's
//! own writers from procedural volumes (a 6³ phantom in several voxel types and byte orders), a
//! DICOM slice put together element by element, transfer functions in the README's JSON format,
//! and a valid cache file. Usage: `make-seeds CORPUS_DIR` (one folder per target is made in it).

use std::path::Path;

use voxray_core::volume::{ScalarType, Scalars, ValueScaling, Volume};
use voxray_io::vti::{VtiHeader, VtiMode};
use voxray_io::{Endian, common, harness, metaimage, nifti, nrrd, vti};

fn volumes() -> Vec<Volume> {
    let p = voxray_core::phantom::shepp_logan(6);
    let n = p.len();
    let u16s = Scalars::U16((0..n).map(|i| (i * 37 % 4096) as u16).collect());
    let f32s = Scalars::F32((0..n).map(|i| i as f32 * 0.25 - 3.0).collect());
    let oblique = [[0.8, -0.6, 0.0], [0.6, 0.8, 0.0], [0.0, 0.0, 1.0]];
    let mk = |s, scaling| Volume::new([6, 6, 6], s, [0.5, 0.75, 2.0], [-3.0, 4.0, 1.0], oblique, scaling);
    vec![
        p,
        mk(u16s, ValueScaling { slope: 2.0, intercept: -1024.0 }).expect("a valid volume"),
        mk(f32s, ValueScaling::IDENTITY).expect("a valid volume"),
    ]
}

/// A DICOM Part 10 slice of 4 × 3 u16 pixels, explicit VR little endian.
fn dicom_slice() -> Vec<u8> {
    fn el(out: &mut Vec<u8>, group: u16, element: u16, vr: &[u8; 2], value: &[u8]) {
        out.extend_from_slice(&group.to_le_bytes());
        out.extend_from_slice(&element.to_le_bytes());
        out.extend_from_slice(vr);
        if matches!(vr, b"OB" | b"OW" | b"SQ" | b"UN") {
            out.extend_from_slice(&[0, 0]);
            out.extend_from_slice(&(value.len() as u32).to_le_bytes());
        } else {
            out.extend_from_slice(&(value.len() as u16).to_le_bytes());
        }
        out.extend_from_slice(value);
    }
    let mut meta = Vec::new();
    el(&mut meta, 2, 1, b"OB", &[0, 1]);
    el(&mut meta, 2, 2, b"UI", b"1.2.840.10008.5.1.4.1.1.4\0");
    el(&mut meta, 2, 3, b"UI", b"1.2.3.4\0");
    el(&mut meta, 2, 0x10, b"UI", b"1.2.840.10008.1.2.1\0");
    let mut f = vec![0u8; 128];
    f.extend_from_slice(b"DICM");
    el(&mut f, 2, 0, b"UL", &(meta.len() as u32).to_le_bytes());
    f.extend_from_slice(&meta);
    el(&mut f, 0x0008, 0x0016, b"UI", b"1.2.840.10008.5.1.4.1.1.4\0");
    el(&mut f, 0x0020, 0x000E, b"UI", b"1.2.3.4\0");
    el(&mut f, 0x0020, 0x0032, b"DS", b"-10\\20\\0 ");
    el(&mut f, 0x0020, 0x0037, b"DS", b"1\\0\\0\\0\\1\\0 ");
    el(&mut f, 0x0028, 0x0002, b"US", &1u16.to_le_bytes());
    el(&mut f, 0x0028, 0x0010, b"US", &3u16.to_le_bytes());
    el(&mut f, 0x0028, 0x0011, b"US", &4u16.to_le_bytes());
    el(&mut f, 0x0028, 0x0030, b"DS", b"0.5\\0.25");
    el(&mut f, 0x0028, 0x0100, b"US", &16u16.to_le_bytes());
    el(&mut f, 0x0028, 0x0103, b"US", &0u16.to_le_bytes());
    let pixels: Vec<u8> = (0..12u16).flat_map(|i| (i * 100).to_le_bytes()).collect();
    el(&mut f, 0x7FE0, 0x0010, b"OW", &pixels);
    f
}

fn main() -> std::io::Result<()> {
    let out = std::env::args().nth(1).unwrap_or_else(|| "fuzz/corpus".into());
    let out = Path::new(&out);
    let dir = |t: &str| {
        let d = out.join(t);
        std::fs::create_dir_all(&d).map(|()| d)
    };
    for (i, v) in volumes().iter().enumerate() {
        nifti::write_nii(&dir("nifti")?.join(format!("v{i}.nii")), v, false)?;
        nifti::write_nii(&dir("nifti")?.join(format!("v{i}.nii.gz")), v, true)?;
        nrrd::write_nrrd(&dir("nrrd")?.join(format!("v{i}.nrrd")), v, false)?;
        nrrd::write_nrrd(&dir("nrrd")?.join(format!("v{i}-gz.nrrd")), v, true)?;
        if v.scaling() == ValueScaling::IDENTITY {
            metaimage::write_mha(&dir("metaimage")?.join(format!("v{i}.mha")), v, false)?;
            metaimage::write_mha(&dir("metaimage")?.join(format!("v{i}-z.mha")), v, true)?;
        }
        let modes = [
            VtiMode::Ascii,
            VtiMode::Binary { zlib: false, header: VtiHeader::UInt32 },
            VtiMode::Binary { zlib: true, header: VtiHeader::UInt64 },
            VtiMode::Appended { zlib: true, header: VtiHeader::UInt32 },
            VtiMode::Appended { zlib: false, header: VtiHeader::UInt64 },
        ];
        for (m, mode) in modes.into_iter().enumerate() {
            vti::write_vti(&dir("vti")?.join(format!("v{i}-{m}.vti")), v, mode)?;
        }
        // Raw: the six layout bytes the raw target reads, then the file.
        let ty = ScalarType::ALL.iter().position(|&t| t == v.scalar_type()).unwrap_or(0) as u8;
        let [x, y, z] = v.dims().map(|d| (d - 1) as u8);
        for (e, endian) in [Endian::Little, Endian::Big].into_iter().enumerate() {
            let mut seed = vec![x, y, z, ty, e as u8, 0];
            seed.extend(common::encode_scalars(v.scalars(), endian));
            std::fs::write(dir("raw")?.join(format!("v{i}-{e}.bin")), seed)?;
        }
    }
    std::fs::write(dir("dicom")?.join("slice.dcm"), dicom_slice())?;
    let tfs = [
        r#"{"range": "absolute", "opacity": {"kind": "points", "points": [[150, 0.0], [400, 0.6], [1000, 0.95]]}, "color": {"kind": "points", "points": [[150, 0.9, 0.8, 0.6], [1000, 1.0, 1.0, 0.97]]}}"#,
        r#"{"range": "relative", "opacity": {"kind": "ramp", "lth": 0.2, "hth": 0.5, "high_op": 0.3}, "color": {"kind": "by-opacity", "semi": [0.85, 0.55, 0.35], "opaque": [1, 0.97, 0.9]}}"#,
        r#"{"opacity": {"kind": "ramp", "lth": -1000, "hth": 300, "high_op": 0.2}}"#,
    ];
    for (i, t) in tfs.iter().enumerate() {
        std::fs::write(dir("transfer_json")?.join(format!("tf{i}.json")), t)?;
    }
    harness::cache_seed(&dir("cache_file")?.join("phantom.edc"))?;
    // Every seed must be accepted by its own target, or it seeds nothing. (The corpus folders
    // also hold what the fuzzer kept: only the files written here are checked, by their names.)
    for (target, accepts) in harness::TARGETS {
        for entry in std::fs::read_dir(out.join(target))? {
            let p = entry?.path();
            let name = p.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
            let written = name.contains('.') && !name.starts_with('.');
            if written && !accepts(&std::fs::read(&p)?) {
                eprintln!("make-seeds: warning: {} is not accepted by the {target} target", p.display());
            }
        }
    }
    println!("seeds written to {}", out.display());
    Ok(())
}
