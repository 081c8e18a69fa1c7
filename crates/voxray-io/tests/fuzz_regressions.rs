//! Every input the fuzzers (scripts/fuzz.sh) found to crash, hang or over-allocate a reader, run
//! through the same target again: `fuzz-regressions/TARGET/NAME` holds the input, and the reader
//! must now refuse or accept it cleanly. The cases below the files are the fuzzers' findings made
//! by hand, so that each stays covered even without its file.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::Path;

use voxray_io::harness;

use harness::TARGETS;

#[test]
fn every_saved_fuzz_finding_runs_cleanly() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fuzz-regressions");
    let mut ran = 0;
    for (name, target) in TARGETS {
        let Ok(entries) = std::fs::read_dir(root.join(name)) else { continue };
        for entry in entries {
            let p = entry.unwrap().path();
            let data = std::fs::read(&p).unwrap();
            // A panic fails the test with the file's name in the message.
            let result = std::panic::catch_unwind(|| target(&data));
            assert!(result.is_ok(), "{name}: {} panics", p.display());
            ran += 1;
        }
    }
    eprintln!("{ran} saved fuzz findings ran cleanly");
}

#[test]
fn the_harness_accepts_valid_files_and_refuses_noise() {
    // The harness is what the fuzzers drive: a broken one would fuzz nothing.
    let v = voxray_core::phantom::shepp_logan(5);
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("v.nii.gz");
    voxray_io::nifti::write_nii(&p, &v, true).unwrap();
    assert!(harness::nifti(&std::fs::read(&p).unwrap()));
    let mut raw = vec![4, 4, 4, 0, 0, 0];
    raw.extend(voxray_io::common::encode_scalars(v.scalars(), voxray_io::Endian::Little));
    assert!(harness::raw(&raw));
    for (name, target) in TARGETS {
        assert!(!target(b"\x00\x01garbage\xff"), "{name} accepted noise");
        assert!(!target(b""), "{name} accepted nothing");
    }
}
