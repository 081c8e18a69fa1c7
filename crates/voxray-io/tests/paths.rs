//! Where files may come from: with a root set (as the viewer and the Python servers set it), every
//! file read — the one named and every file a header names — must resolve inside it, symlinks
//! followed; without one, a header may name any regular file.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::Path;

use voxray_io::{ReadError, ReadOptions, load};

fn rooted(root: &Path) -> ReadOptions {
    ReadOptions { root: Some(root.to_path_buf()), ..ReadOptions::default() }
}

/// A NRRD header naming `data` as its data file (64 u8 voxels).
fn nhdr(path: &Path, data: &str) {
    let text = format!("NRRD0004\ntype: uchar\ndimension: 3\nsizes: 4 4 4\nencoding: raw\ndata file: {data}\n");
    std::fs::write(path, text).unwrap();
}

fn is_outside(e: &ReadError) -> bool {
    match e {
        ReadError::OutsideRoot { .. } => true,
        ReadError::DataFile { source, .. } => is_outside(source),
        _ => false,
    }
}

#[test]
fn header_named_data_files_must_resolve_inside_the_root() {
    let top = tempfile::tempdir().unwrap();
    let root = top.path().join("root");
    std::fs::create_dir_all(root.join("sub")).unwrap();
    std::fs::write(top.path().join("secret.raw"), [9u8; 64]).unwrap();
    std::fs::write(root.join("sub/inside.raw"), [1u8; 64]).unwrap();

    // Inside: read.
    nhdr(&root.join("ok.nhdr"), "sub/inside.raw");
    let (v, _) = load(&root.join("ok.nhdr"), &rooted(&root)).unwrap();
    assert_eq!(v.dims(), [4, 4, 4]);

    // `../`, an absolute path, and a symlink inside the root that points out: refused with the root
    // set, every message naming the header and where the path leads.
    let secret = top.path().join("secret.raw");
    std::os::unix::fs::symlink(&secret, root.join("link.raw")).unwrap();
    let cases = [
        ("up.nhdr", "../secret.raw".to_string()),
        ("abs.nhdr", secret.display().to_string()),
        ("link.nhdr", "link.raw".into()),
    ];
    for (name, data) in &cases {
        nhdr(&root.join(name), data);
        let e = load(&root.join(name), &rooted(&root)).unwrap_err();
        assert!(is_outside(&e), "{name}: {e:?}");
        let message = e.to_string();
        assert!(message.contains(name) && message.contains("outside"), "{message}");
        // Without a root (one's own files), the same header reads its data.
        assert!(load(&root.join(name), &ReadOptions::default()).is_ok(), "{name} without a root");
    }

    // MetaImage's ElementDataFile likewise.
    std::fs::write(
        root.join("abs.mhd"),
        format!("NDims = 3\nDimSize = 4 4 4\nElementType = MET_UCHAR\nElementDataFile = {}\n", secret.display()),
    )
    .unwrap();
    assert!(is_outside(&load(&root.join("abs.mhd"), &rooted(&root)).unwrap_err()));

    // The file named itself, and a DICOM directory, outside the root.
    let e = load(&secret, &rooted(&root));
    assert!(e.is_err(), "{e:?}");
    let e = load(top.path(), &rooted(&root)).unwrap_err();
    assert!(is_outside(&e), "{e:?}");
}

#[test]
fn inputs_must_be_regular_files() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::os::unix::fs::symlink("/dev/zero", d.join("zero.nii")).unwrap();
    assert!(std::process::Command::new("mkfifo").arg(d.join("pipe.nrrd")).status().unwrap().success());
    std::fs::create_dir(d.join("folder.vti")).unwrap();
    for (name, kind) in [("zero.nii", "character device"), ("pipe.nrrd", "FIFO"), ("folder.vti", "directory")] {
        let e = load(&d.join(name), &ReadOptions::default()).unwrap_err();
        assert!(matches!(e, ReadError::NotRegular { .. }), "{name}: {e:?}");
        assert!(e.to_string().contains(kind), "{name}: {e}");
    }
    // A text file: the same rule, and a size limit.
    std::fs::write(d.join("tf.json"), "{}").unwrap();
    assert_eq!(voxray_io::read_text(&d.join("tf.json"), 16, &ReadOptions::default()).unwrap(), "{}");
    assert!(matches!(
        voxray_io::read_text(&d.join("tf.json"), 1, &ReadOptions::default()),
        Err(ReadError::TooLarge { .. })
    ));
    assert!(matches!(
        voxray_io::read_text(&d.join("pipe.nrrd"), 16, &ReadOptions::default()),
        Err(ReadError::NotRegular { .. })
    ));
}
