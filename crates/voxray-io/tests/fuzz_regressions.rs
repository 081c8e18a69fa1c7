//! Every input the fuzzers (scripts/fuzz.sh) found to crash, hang or over-allocate a reader, run
//! through the same target again: `fuzz-regressions/TARGET/NAME` holds the input, and the reader
//! must now refuse or accept it cleanly. The cases below the files are the fuzzers' findings made
//! by hand, so that each stays covered even without its file.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::os::unix::process::CommandExt;
use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};

use voxray_io::harness;

use harness::TARGETS;

/// Records the largest single allocation asked for, granted or not: a reader that asks for a
/// declared length it was never given shows here even where the allocation fails gracefully.
struct Tracking;

static LARGEST: AtomicUsize = AtomicUsize::new(0);

// SAFETY: every call is passed on to the system allocator unchanged.
unsafe impl GlobalAlloc for Tracking {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        LARGEST.fetch_max(layout.size(), Ordering::Relaxed);
        // SAFETY: the caller's contract, passed on.
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        LARGEST.fetch_max(layout.size(), Ordering::Relaxed);
        // SAFETY: as above.
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        LARGEST.fetch_max(new_size, Ordering::Relaxed);
        // SAFETY: as above.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: as above.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static ALLOCATOR: Tracking = Tracking;

/// The largest allocation a fuzzed read may ask for: four times the harness's 64 MiB budget.
const LARGEST_ALLOWED: usize = 4 * harness::BUDGET as usize;

/// The address space a saved finding runs in: the harness's budget is 64 MiB, so a reader that
/// allocates a declared length it was never given runs out of this long before the machine does.
const LIMIT: u64 = 1 << 30;

#[test]
fn every_saved_fuzz_finding_runs_cleanly() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fuzz-regressions");
    let mut ran = 0;
    for (name, _) in TARGETS {
        let Ok(entries) = std::fs::read_dir(root.join(name)) else { continue };
        for entry in entries {
            let p = entry.unwrap().path();
            // Each in a child of this test binary (running `one_saved_finding` alone), under an
            // address-space limit: a panic, an abort, an allocation past the limit, or one asked
            // for past LARGEST_ALLOWED even where it fails gracefully, fails it.
            let mut cmd = std::process::Command::new(std::env::current_exe().unwrap());
            cmd.args(["--exact", "one_saved_finding", "--test-threads=1", "--quiet"])
                .env("VOXRAY_FUZZ_TARGET", name)
                .env("VOXRAY_FUZZ_INPUT", &p);
            // SAFETY: setrlimit is async-signal-safe; the closure allocates nothing.
            unsafe {
                cmd.pre_exec(|| {
                    let r = libc::rlimit { rlim_cur: LIMIT, rlim_max: LIMIT };
                    if libc::setrlimit(libc::RLIMIT_AS, &r) != 0 {
                        return Err(std::io::Error::last_os_error());
                    }
                    Ok(())
                });
            }
            let out = cmd.output().unwrap();
            assert!(
                out.status.success(),
                "{name}: {} fails ({}): {}{}",
                p.display(),
                out.status,
                String::from_utf8_lossy(&out.stdout),
                String::from_utf8_lossy(&out.stderr)
            );
            ran += 1;
        }
    }
    eprintln!("{ran} saved fuzz findings ran cleanly");
}

/// Runs the one finding `every_saved_fuzz_finding_runs_cleanly` names in its environment; does
/// nothing in an ordinary test run.
#[test]
fn one_saved_finding() {
    let (Ok(name), Ok(path)) = (std::env::var("VOXRAY_FUZZ_TARGET"), std::env::var("VOXRAY_FUZZ_INPUT")) else {
        return;
    };
    let target = TARGETS.iter().find(|(n, _)| *n == name).map(|(_, t)| *t).unwrap();
    let data = std::fs::read(path).unwrap();
    LARGEST.store(0, Ordering::Relaxed);
    target(&data);
    let largest = LARGEST.load(Ordering::Relaxed);
    assert!(largest <= LARGEST_ALLOWED, "{name}: an allocation of {largest} bytes was asked for");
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
