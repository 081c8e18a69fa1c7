//! Every volume in `../shared/data/MANIFEST.md` loads with the dims, type and spacing the manifest
//! lists. The table is parsed here, so a file added to the manifest is tested without a code change.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};

use voxray_core::{ScalarType, Volume};
use voxray_io::raw::{RawSpec, read_slice_series};
use voxray_io::{Endian, ReadOptions, load};

fn data_dir() -> Option<PathBuf> {
    let d = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data");
    d.join("MANIFEST.md").exists().then_some(d)
}

/// One manifest row: the file column and the "size (voxels), type, spacing" column.
struct Row {
    file: String,
    dims: [usize; 3],
    scalar_type: ScalarType,
    spacing: Option<[f64; 3]>,
}

fn parse_type(s: &str) -> ScalarType {
    match s {
        "u8" => ScalarType::U8,
        "u16" => ScalarType::U16,
        "i16" => ScalarType::I16,
        "f32" => ScalarType::F32,
        other => panic!("manifest type '{other}' not known to this test"),
    }
}

fn parse_triple(s: &str) -> Vec<f64> {
    s.split('×').map(|x| x.trim().parse::<f64>().unwrap()).collect()
}

fn rows(manifest: &str) -> Vec<Row> {
    manifest
        .lines()
        .filter(|l| l.starts_with("| ") && !l.starts_with("| file") && !l.starts_with("| ---"))
        .map(|l| {
            let cols: Vec<&str> = l.split('|').map(str::trim).collect();
            let (file, size) = (cols[1], cols[4]);
            let parts: Vec<&str> = size.split(',').map(str::trim).collect();
            let dims = parse_triple(parts[0]);
            let scalar_type = parse_type(parts[1].split_whitespace().next().unwrap());
            let spacing = parts.get(2).map(|s| {
                let s = s.trim_end_matches("mm").trim();
                let v = parse_triple(s);
                if v.len() == 1 { [v[0]; 3] } else { [v[0], v[1], v[2]] }
            });
            Row {
                file: file.to_string(),
                dims: [dims[0] as usize, dims[1] as usize, dims[2] as usize],
                scalar_type,
                spacing,
            }
        })
        .collect()
}

/// Loads a manifest entry: a file, the first file of a `a + b` pair, a DICOM directory (`… 1-3.dcm`)
/// or the headsq slice series (`quarter.1 … quarter.93`).
fn load_entry(data: &Path, row: &Row) -> Volume {
    let first = row.file.split([' ', '…']).next().unwrap();
    let opts = ReadOptions::default();
    if first.ends_with("quarter.1") {
        let pattern = data.join(first.trim_end_matches('1')).to_str().unwrap().to_string() + "%d";
        let spec = RawSpec {
            dims: row.dims,
            scalar_type: row.scalar_type,
            endian: Endian::Little,
            header_bytes: 0,
            spacing: row.spacing.unwrap(),
            origin: [0.0; 3],
        };
        return read_slice_series(&pattern, 1, row.dims[2] as i64, &spec, &opts).unwrap();
    }
    let path = data.join(first);
    load(&path, &opts).unwrap_or_else(|e| panic!("{}: {e}", row.file)).0
}

#[test]
fn every_manifest_volume_loads_as_listed() {
    let Some(data) = data_dir() else {
        eprintln!("skipping: ../shared/data is absent");
        return;
    };
    let manifest = std::fs::read_to_string(data.join("MANIFEST.md")).unwrap();
    let rows = rows(&manifest);
    assert!(rows.len() >= 10, "the manifest table should list at least 10 volumes, parsed {}", rows.len());
    for row in &rows {
        let v = load_entry(&data, row);
        assert_eq!(v.dims(), row.dims, "{}: dims", row.file);
        assert_eq!(v.scalar_type(), row.scalar_type, "{}: type", row.file);
        if let Some(s) = row.spacing {
            let got = v.spacing().to_array();
            // The manifest rounds (0.72, 0.977): compare to its precision.
            for (g, w) in got.iter().zip(s) {
                assert!((g - w).abs() <= 0.006 * w.max(1.0), "{}: spacing {got:?}, manifest {s:?}", row.file);
            }
        }
    }
}
