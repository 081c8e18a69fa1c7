//! Inputs a hostile user hands `voxray`, each a failure that once took the machine down or lied:
//! memory bombs, devices and FIFOs where files belong, output over a device, closed and full
//! standard output, endless renders, negative numbers, nonsense accepted, and the messages. Every
//! case runs the binary in a child process with a time limit (and, for the bombs, a memory limit
//! and a measurement of its peak resident memory), so that a regression shows as a failed test
//! rather than a stalled or killed suite.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::io::{Read, Write};
use std::os::unix::process::CommandExt;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// How a child run ended.
struct Run {
    /// Exit status, `None` when a signal ended it.
    code: Option<i32>,
    /// The signal that ended it, if one did.
    signal: Option<i32>,
    stdout: String,
    stderr: String,
    /// Peak resident memory, bytes (from `wait4`'s rusage of this child alone).
    peak: u64,
}

/// Seconds a case may run before it counts as a hang.
const HANG: Duration = Duration::from_secs(60);

/// Runs `voxray args` in `dir` with the cache in `dir/cache`, an address-space limit of `limit`
/// bytes where given, stdout and stderr captured, killed after [`HANG`].
fn run_with(dir: &Path, args: &[&str], limit: Option<u64>, stdout: Stdio) -> Run {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_voxray"));
    cmd.current_dir(dir)
        .env("VOXRAY_CACHE_DIR", dir.join("cache"))
        // Two workers whatever the machine, so the address-space limit means the same everywhere.
        .env("RAYON_NUM_THREADS", "2")
        .args(args)
        .stdin(Stdio::null())
        .stdout(stdout)
        .stderr(Stdio::piped());
    if let Some(bytes) = limit {
        // SAFETY: setrlimit is async-signal-safe; the closure allocates nothing.
        unsafe {
            cmd.pre_exec(move || {
                let r = libc::rlimit { rlim_cur: bytes, rlim_max: bytes };
                if libc::setrlimit(libc::RLIMIT_AS, &r) != 0 {
                    return Err(std::io::Error::last_os_error());
                }
                Ok(())
            });
        }
    }
    // Reaped below by wait4, which also gives this child's own peak memory.
    #[allow(clippy::zombie_processes)]
    let mut child = cmd.spawn().unwrap();
    let pipe = |r: Option<Box<dyn Read + Send>>| {
        std::thread::spawn(move || {
            let mut s = String::new();
            if let Some(mut r) = r {
                let _ = r.read_to_string(&mut s);
            }
            s
        })
    };
    let out = pipe(child.stdout.take().map(|s| Box::new(s) as Box<dyn Read + Send>));
    let err = pipe(child.stderr.take().map(|s| Box::new(s) as Box<dyn Read + Send>));
    let pid = child.id() as libc::pid_t;
    let start = Instant::now();
    let (status, usage) = loop {
        let mut status = 0;
        // SAFETY: an all-zero rusage is a valid value; wait4 writes it.
        let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
        // SAFETY: pid is this test's own child; status and usage point at live locals.
        let r = unsafe { libc::wait4(pid, &mut status, libc::WNOHANG, &mut usage) };
        if r == pid {
            break (status, usage);
        }
        if start.elapsed() > HANG {
            let _ = child.kill();
            // SAFETY: as above, blocking this time.
            unsafe { libc::wait4(pid, &mut status, 0, &mut usage) };
            panic!("voxray {args:?} hung for {HANG:?}");
        }
        std::thread::sleep(Duration::from_millis(5));
    };
    let code = libc::WIFEXITED(status).then(|| libc::WEXITSTATUS(status));
    let signal = libc::WIFSIGNALED(status).then(|| libc::WTERMSIG(status));
    Run { code, signal, stdout: out.join().unwrap(), stderr: err.join().unwrap(), peak: usage.ru_maxrss as u64 * 1024 }
}

fn run(dir: &Path, args: &[&str]) -> Run {
    run_with(dir, args, None, Stdio::piped())
}

/// A run that must end with a clean error (exit 1, no panic, no signal) whose message holds every
/// one of `needles`; returns its stderr.
fn refused(r: &Run, args: &str, needles: &[&str]) -> String {
    assert_eq!(r.signal, None, "voxray {args} was killed by signal {:?}: {}", r.signal, r.stderr);
    assert_eq!(r.code, Some(1), "voxray {args} should fail with exit 1: {}", r.stderr);
    assert!(!r.stderr.contains("panicked"), "voxray {args} panicked: {}", r.stderr);
    for n in needles {
        assert!(r.stderr.contains(n), "voxray {args}: the error should mention {n:?}: {}", r.stderr);
    }
    r.stderr.clone()
}

/// A run that must end with a usage error (exit 2, clap's) whose message holds every one of
/// `needles`.
fn usage(r: &Run, args: &str, needles: &[&str]) {
    assert_eq!(r.code, Some(2), "voxray {args} should be a usage error (exit 2): {}", r.stderr);
    assert!(!r.stderr.contains("unexpected argument"), "voxray {args}: a value, not a flag: {}", r.stderr);
    for n in needles {
        assert!(r.stderr.contains(n), "voxray {args}: the error should mention {n:?}: {}", r.stderr);
    }
}

fn succeeded(r: &Run, args: &str) {
    assert_eq!(r.code, Some(0), "voxray {args} failed: {}", r.stderr);
}

fn gzip(bytes: &[u8]) -> Vec<u8> {
    let mut e = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::best());
    e.write_all(bytes).unwrap();
    e.finish().unwrap()
}

fn zlib(bytes: &[u8]) -> Vec<u8> {
    let mut e = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::best());
    e.write_all(bytes).unwrap();
    e.finish().unwrap()
}

/// A NIfTI-1 header (352 bytes with the extension flag) for `dims` voxels of datatype `code`
/// (`bitpix` bits), spacing `pixdim`, value scaling `slope`, the sform `srow` where given, and
/// magic `n+1` (voxels follow) or `ni1` (voxels in the `.img`).
fn nifti_header(
    dims: [i16; 3],
    code: i16,
    bitpix: i16,
    pixdim: [f32; 3],
    slope: f32,
    srow: Option<[[f32; 4]; 3]>,
    single: bool,
) -> Vec<u8> {
    let mut h = vec![0u8; 352];
    let mut put = |off: usize, b: &[u8]| h[off..off + b.len()].copy_from_slice(b);
    put(0, &348i32.to_le_bytes());
    for (i, d) in [3, dims[0], dims[1], dims[2], 1, 1, 1, 1].iter().enumerate() {
        put(40 + 2 * i, &d.to_le_bytes());
    }
    put(70, &code.to_le_bytes());
    put(72, &bitpix.to_le_bytes());
    for (i, p) in [1.0, pixdim[0], pixdim[1], pixdim[2]].iter().enumerate() {
        put(76 + 4 * i, &p.to_le_bytes());
    }
    put(108, &(if single { 352f32 } else { 0f32 }).to_le_bytes());
    put(112, &slope.to_le_bytes());
    if let Some(rows) = srow {
        put(254, &1i16.to_le_bytes());
        for (r, row) in rows.iter().enumerate() {
            for (c, v) in row.iter().enumerate() {
                put(280 + 16 * r + 4 * c, &v.to_le_bytes());
            }
        }
    }
    put(344, if single { b"n+1\0" } else { b"ni1\0" });
    h
}

/// A `.nii` of `dims` u8 voxels with the given spacing and slope, voxels `f(i)`.
fn small_nii(path: &Path, dims: [i16; 3], pixdim: [f32; 3], slope: f32, srow: Option<[[f32; 4]; 3]>) {
    let n = dims.iter().map(|&d| d as usize).product::<usize>();
    let mut b = nifti_header(dims, 2, 8, pixdim, slope, srow, true);
    b.extend((0..n).map(|i| (i * 7 % 256) as u8));
    std::fs::write(path, b).unwrap();
}

/// The address-space limit of the bomb cases: 1 GiB, far under what any bomb declares.
const BOMB_LIMIT: u64 = 1 << 30;

/// A small file that declares a huge volume is refused from its header alone: the error is the
/// budget's, the child stays inside 1 GiB of address space, and it never ran out.
fn assert_bomb_refused(dir: &Path, file: &str, extra: &[&str]) {
    let mut args = vec!["info", file];
    args.extend_from_slice(extra);
    let r = run_with(dir, &args, Some(BOMB_LIMIT), Stdio::piped());
    refused(&r, &args.join(" "), &["memory budget", file]);
    assert!(r.peak < 200 << 20, "{file}: peak resident memory {} MiB", r.peak >> 20);
}

#[test]
fn memory_bombs_of_a_few_kilobytes_are_refused_from_the_header() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let zeros = vec![0u8; 1 << 20];
    // A 2000³ .nii.gz: 8 GB of voxels, under the old 8G cap; 1 MiB of zeros compressed.
    let mut nii = nifti_header([2000, 2000, 2000], 2, 8, [1.0; 3], 0.0, None, true);
    nii.extend_from_slice(&zeros);
    std::fs::write(d.join("bomb.nii.gz"), gzip(&nii)).unwrap();
    // NRRD with gzip data, MetaImage with a .zraw, VTI with zlib blocks: the same 2000³.
    let nrrd =
        [b"NRRD0004\ntype: uchar\ndimension: 3\nsizes: 2000 2000 2000\nencoding: gzip\n\n".to_vec(), gzip(&zeros)]
            .concat();
    std::fs::write(d.join("bomb.nrrd"), nrrd).unwrap();
    std::fs::write(
        d.join("bomb.mhd"),
        "NDims = 3\nDimSize = 2000 2000 2000\nElementType = MET_UCHAR\nCompressedData = True\nElementDataFile = bomb.zraw\n",
    )
    .unwrap();
    std::fs::write(d.join("bomb.zraw"), zlib(&zeros)).unwrap();
    let block = zlib(&zeros);
    let blocks = 8_000_000_000u64.div_ceil(1 << 20);
    let mut head = vec![blocks, 1 << 20, 0];
    head.extend(std::iter::repeat_n(block.len() as u64, 4));
    let head: Vec<u8> = head.iter().flat_map(|w| w.to_le_bytes()).collect();
    let vti = "<?xml version=\"1.0\"?>\n<VTKFile type=\"ImageData\" version=\"1.0\" byte_order=\"LittleEndian\" header_type=\"UInt64\" \
         compressor=\"vtkZLibDataCompressor\">\n<ImageData WholeExtent=\"0 1999 0 1999 0 1999\" Origin=\"0 0 0\" Spacing=\"1 1 1\">\n\
         <Piece Extent=\"0 1999 0 1999 0 1999\"><PointData Scalars=\"s\">\n<DataArray type=\"UInt8\" Name=\"s\" format=\"appended\" offset=\"0\"/>\n\
         </PointData></Piece></ImageData>\n<AppendedData encoding=\"raw\">_";
    let vti = [vti.as_bytes(), &head, &block, b"</AppendedData></VTKFile>"].concat();
    std::fs::write(d.join("bomb.vti"), vti).unwrap();
    for f in ["bomb.nii.gz", "bomb.nrrd", "bomb.mhd", "bomb.vti"] {
        assert!(std::fs::metadata(d.join(f)).unwrap().len() < 64 << 10, "{f} should be a few kilobytes");
        assert_bomb_refused(d, f, &[]);
    }
}

#[test]
fn a_1024_cubed_gzip_is_refused_for_its_budget_before_decompressing() {
    // 1024³ u8 needs 16 GiB through the pipeline: with --max-memory 8G (and 1G, where it once
    // peaked at 2 GB) the header alone refuses it.
    let dir = tempfile::tempdir().unwrap();
    let mut nii = nifti_header([1024, 1024, 1024], 2, 8, [1.0; 3], 0.0, None, true);
    nii.extend_from_slice(&vec![0u8; 1 << 20]);
    std::fs::write(dir.path().join("big.nii.gz"), gzip(&nii)).unwrap();
    for cap in ["8G", "1G"] {
        assert_bomb_refused(dir.path(), "big.nii.gz", &["--max-memory", cap]);
    }
}

#[test]
fn a_byte_skip_nrrd_bomb_is_refused_without_memory() {
    // Gzip data that skip 7.5 GB of the decompressed stream before 8 voxels: the skip goes into
    // nothing and the stream ends long before it.
    let dir = tempfile::tempdir().unwrap();
    let nrrd = [
        b"NRRD0004\ntype: uchar\ndimension: 3\nsizes: 2 2 2\nencoding: gzip\nbyte skip: 7500000000\n\n".to_vec(),
        gzip(&vec![0u8; 1 << 20]),
    ]
    .concat();
    std::fs::write(dir.path().join("skip.nrrd"), nrrd).unwrap();
    let r = run_with(dir.path(), &["info", "skip.nrrd", "--max-memory", "64G"], Some(BOMB_LIMIT), Stdio::piped());
    refused(&r, "info skip.nrrd", &["skip.nrrd"]);
    assert!(r.peak < 200 << 20, "peak resident memory {} MiB", r.peak >> 20);
    // Under the default budget the skip itself is refused.
    let r = run_with(dir.path(), &["info", "skip.nrrd", "--max-memory", "1G"], Some(BOMB_LIMIT), Stdio::piped());
    refused(&r, "info skip.nrrd", &["skip.nrrd", "skipping"]);
}

#[test]
fn decoding_keeps_one_copy_of_the_voxels() {
    // 384³ u16 voxels (108 MiB): the reader decodes them straight into their buffer, so the peak
    // stays near one copy (it was two: the bytes and the decoded voxels).
    let dir = tempfile::tempdir().unwrap();
    let n = 384usize;
    let mut nii = nifti_header([n as i16; 3], 512, 16, [1.0; 3], 0.0, None, true);
    nii.resize(352 + n * n * n * 2, 0);
    std::fs::write(dir.path().join("u16.nii.gz"), gzip(&nii)).unwrap();
    drop(nii);
    let r = run(dir.path(), &["info", "u16.nii.gz"]);
    succeeded(&r, "info u16.nii.gz");
    assert!(r.stdout.contains("384 × 384 × 384"), "{}", r.stdout);
    let voxels = (n * n * n * 2) as u64;
    assert!(r.peak < voxels + voxels / 4 + (32 << 20), "peak {} MiB for {} MiB of voxels", r.peak >> 20, voxels >> 20);
}

#[test]
fn devices_and_fifos_as_detached_data_are_refused_at_once() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let fifo = d.join("fifo");
    assert!(Command::new("mkfifo").arg(&fifo).status().unwrap().success());
    std::os::unix::fs::symlink("/dev/zero", d.join("zero.raw")).unwrap();
    std::os::unix::fs::symlink("/dev/urandom", d.join("random.img")).unwrap();
    std::os::unix::fs::symlink("fifo", d.join("slice.2")).unwrap();
    std::fs::write(d.join("slice.1"), [0u8; 4]).unwrap();
    std::fs::write(
        d.join("zero.nhdr"),
        "NRRD0004\ntype: uchar\ndimension: 3\nsizes: 1000 1000 1000\nencoding: raw\ndata file: zero.raw\n",
    )
    .unwrap();
    std::fs::write(d.join("fifo.mhd"), "NDims = 3\nDimSize = 4 4 4\nElementType = MET_UCHAR\nElementDataFile = fifo\n")
        .unwrap();
    std::fs::write(d.join("random.hdr"), nifti_header([1000, 1000, 1000], 2, 8, [1.0; 3], 0.0, None, false)).unwrap();
    let cases: [(&[&str], &[&str]); 6] = [
        (&["info", "zero.nhdr", "--max-memory", "64G"], &["zero.nhdr", "zero.raw", "character device"]),
        (&["info", "fifo.mhd"], &["fifo.mhd", "fifo", "FIFO"]),
        (&["info", "random.hdr", "--max-memory", "64G"], &["random.hdr", "random.img", "character device"]),
        (&["info", "slice.%d", "--raw-dims", "2,2,2", "--raw-series", "1,2"], &["slice.2", "FIFO"]),
        (&["render", "--phantom-size", "8", "--size", "8", "--tf", "fifo"], &["fifo", "FIFO", "--tf"]),
        (&["info", "fifo"], &["fifo"]),
    ];
    for (args, needles) in cases {
        let r = run_with(d, args, Some(BOMB_LIMIT), Stdio::piped());
        refused(&r, &args.join(" "), needles);
    }
}

#[test]
fn a_cache_entry_that_is_a_fifo_is_ignored_and_left_alone() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let args = ["render", "--phantom-size", "16", "--size", "16", "--method", "old", "-o", "a.png"];
    succeeded(&run(d, &args), "render (fills the cache)");
    let cache = d.join("cache");
    let mode = std::os::unix::fs::PermissionsExt::mode(&std::fs::metadata(&cache).unwrap().permissions());
    assert_eq!(mode & 0o777, 0o700, "the cache directory is private");
    // Every entry becomes a FIFO: the render neither blocks on it nor replaces it.
    let entries: Vec<_> = std::fs::read_dir(&cache).unwrap().map(|e| e.unwrap().path()).collect();
    assert!(!entries.is_empty());
    for e in &entries {
        std::fs::remove_file(e).unwrap();
        assert!(Command::new("mkfifo").arg(e).status().unwrap().success());
    }
    let r = run(d, &args);
    succeeded(&r, "render over FIFO cache entries");
    assert!(r.stderr.contains("not a cache entry"), "the warning says so: {}", r.stderr);
    for e in &entries {
        use std::os::unix::fs::FileTypeExt;
        assert!(std::fs::symlink_metadata(e).unwrap().file_type().is_fifo(), "{} was replaced", e.display());
    }
}

#[test]
fn output_over_a_device_node_writes_in_place_and_reports_no_space() {
    // SAFETY: geteuid has no preconditions.
    if unsafe { libc::geteuid() } != 0 {
        eprintln!("skipping: making a device node needs root");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let node = dir.path().join("full");
    // The same device as /dev/full (1, 7), made here: /dev itself is never touched.
    if !Command::new("mknod").arg(&node).args(["c", "1", "7"]).status().unwrap().success() {
        eprintln!("skipping: mknod is not permitted here");
        return;
    }
    let r = run(dir.path(), &["render", "--phantom-size", "16", "--size", "16", "-o", "full"]);
    refused(&r, "render -o full", &["full", "No space left on device"]);
    use std::os::unix::fs::FileTypeExt;
    assert!(std::fs::symlink_metadata(&node).unwrap().file_type().is_char_device(), "the node was replaced");
    // A directory is refused; a new path and a regular file are written.
    std::fs::create_dir(dir.path().join("d.png")).unwrap();
    refused(
        &run(dir.path(), &["render", "--phantom-size", "16", "--size", "16", "-o", "d.png"]),
        "-o d.png",
        &["directory"],
    );
}

#[test]
fn a_closed_or_full_stdout_ends_quietly_without_a_panic() {
    let dir = tempfile::tempdir().unwrap();
    // `voxray info | head -1`: the reader closed the pipe (before the child starts, so that the
    // child cannot finish writing first however the machine schedules the two).
    let (reader, writer) = std::io::pipe().unwrap();
    drop(reader);
    let child = Command::new(env!("CARGO_BIN_EXE_voxray"))
        .current_dir(dir.path())
        .args(["info", "--phantom-size", "16"])
        .stdout(writer)
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(141), "a closed stdout ends with 141: {err}");
    assert!(err.is_empty(), "quietly: {err}");
    // `voxray info > /dev/full`: an error, not a panic.
    let Ok(full) = std::fs::OpenOptions::new().write(true).open("/dev/full") else {
        eprintln!("skipping the full-stdout half: this system has no /dev/full");
        return;
    };
    let r = run_with(dir.path(), &["info", "--phantom-size", "16"], None, Stdio::from(full));
    refused(&r, "info > /dev/full", &["standard output", "No space left on device"]);
}

#[test]
fn deeply_nested_dicom_sequences_are_an_error_not_a_stack_overflow() {
    let dir = tempfile::tempdir().unwrap();
    // A Part 10 file: preamble, magic, a meta group, then 100 000 nested undefined-length
    // sequences (ReferencedSeriesSequence) each opening an item.
    let mut meta = Vec::new();
    let ts = b"1.2.840.10008.1.2.1\0";
    let mut el = |tag: [u8; 4], vr: &[u8; 2], value: &[u8]| {
        meta.extend_from_slice(&tag);
        meta.extend_from_slice(vr);
        meta.extend_from_slice(&(value.len() as u16).to_le_bytes());
        meta.extend_from_slice(value);
    };
    el([2, 0, 2, 0], b"UI", b"1.2.840.10008.5.1.4.1.1.4\0");
    el([2, 0, 3, 0], b"UI", b"1.2.3.4\0");
    el([2, 0, 0x10, 0], b"UI", ts);
    let mut file = vec![0u8; 128];
    file.extend_from_slice(b"DICM");
    file.extend_from_slice(&[2, 0, 0, 0]);
    file.extend_from_slice(b"UL");
    file.extend_from_slice(&4u16.to_le_bytes());
    file.extend_from_slice(&(meta.len() as u32).to_le_bytes());
    file.extend_from_slice(&meta);
    for _ in 0..100_000 {
        file.extend_from_slice(&[0x08, 0x00, 0x15, 0x11]);
        file.extend_from_slice(b"SQ\0\0");
        file.extend_from_slice(&u32::MAX.to_le_bytes());
        file.extend_from_slice(&[0xFE, 0xFF, 0x00, 0xE0]);
        file.extend_from_slice(&u32::MAX.to_le_bytes());
    }
    std::fs::create_dir(dir.path().join("series")).unwrap();
    std::fs::write(dir.path().join("series/deep.dcm"), file).unwrap();
    let r = run(dir.path(), &["info", "series"]);
    refused(&r, "info series", &["deep.dcm", "nest"]);
}

#[test]
fn a_tiny_denoise_kappa_renders_and_an_unstable_lambda_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let base = ["render", "--phantom-size", "16", "--size", "16", "--denoise", "2"];
    succeeded(&run(dir.path(), &[&base[..], &["--denoise-kappa", "1e-30"]].concat()), "--denoise-kappa 1e-30");
    for bad in ["0.5", "-0.1", "0"] {
        let r = run(dir.path(), &[&base[..], &["--denoise-lambda", bad]].concat());
        usage(&r, "--denoise-lambda", &["--denoise-lambda", "1/6"]);
    }
}

#[test]
fn endless_renders_and_silent_blanks_are_refused_with_the_range() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let render = |args: &[&str]| run(d, &[&["render", "--size", "16", "-o", "x.png"][..], args].concat());
    for step in ["1e-9", "1e-300", "-1", "0"] {
        usage(&render(&["--phantom-size", "16", "--step", step]), "--step", &["--step", "0.01", "64"]);
    }
    usage(&render(&["--phantom-size", "16", "--scale", "1e300"]), "--scale", &["--scale", "1000"]);
    // Spacings of 1e-20, 1e-300 and 1e300 on one axis, in NIfTI and raw files.
    for s in [1e-20f32, 1e-30, 1e30] {
        small_nii(&d.join("s.nii"), [4, 4, 4], [1.0, s, 1.0], 0.0, None);
        refused(&render(&["s.nii"]), "spacing", &["s.nii", "spacing"]);
    }
    std::fs::write(d.join("v.raw"), [7u8; 64]).unwrap();
    for s in ["1,1e-20,1", "1,1e-300,1", "1e300,1,1"] {
        let r = render(&["v.raw", "--raw-dims", "4,4,4", "--raw-spacing", s]);
        refused(&r, "--raw-spacing", &["spacing"]);
    }
    // Legal spacings so anisotropic that a ray would take millions of samples.
    let r = render(&["v.raw", "--raw-dims", "4,4,4", "--raw-spacing", "1,1e-7,1"]);
    refused(&r, "anisotropic", &["samples", "step"]);
    // A NIfTI-2 scl_slope of 1e308 takes u8 values to infinity: refused, where `info` printed a
    // NaN histogram and `render` a blank image.
    let mut h = vec![0u8; 544];
    h[..4].copy_from_slice(&540i32.to_le_bytes());
    h[4..12].copy_from_slice(b"n+2\0\r\n\x1a\n");
    h[12..14].copy_from_slice(&2i16.to_le_bytes());
    h[14..16].copy_from_slice(&8i16.to_le_bytes());
    for (i, v) in [3i64, 4, 4, 4, 1, 1, 1, 1].iter().enumerate() {
        h[16 + 8 * i..24 + 8 * i].copy_from_slice(&v.to_le_bytes());
    }
    for (i, v) in [1f64, 1.0, 1.0, 1.0].iter().enumerate() {
        h[104 + 8 * i..112 + 8 * i].copy_from_slice(&v.to_le_bytes());
    }
    h[168..176].copy_from_slice(&544i64.to_le_bytes());
    h[176..184].copy_from_slice(&1e308f64.to_le_bytes());
    h.extend((0..64u8).map(|i| i * 3));
    std::fs::write(d.join("slope.nii"), h).unwrap();
    for cmd in ["info", "render"] {
        refused(
            &run(d, &[cmd, "slope.nii", "-o", "x.png"][..if cmd == "info" { 2 } else { 4 }]),
            cmd,
            &["slope.nii", "infinite"],
        );
    }
}

#[test]
fn negative_numbers_parse_and_are_validated_with_the_range() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // CT in Hounsfield units: the ramp starts below zero.
    let r = run(d, &["render", "--phantom-size", "16", "--size", "16", "--ramp", "-1000,300,0.2", "-o", "ct.png"]);
    succeeded(&r, "--ramp -1000,300,0.2");
    // A slice series numbered from -5: the value parses, and the error names the missing file.
    let r = run(d, &["info", "q.%d", "--raw-dims", "2,2,11", "--raw-series", "-5,5"]);
    refused(&r, "--raw-series -5,5", &["q.-5"]);
    for (flag, value, range) in
        [("--fov", "-30", "170"), ("--step", "-1", "64"), ("--zoom", "-2", "1000"), ("--edc-bound", "-1", "positive")]
    {
        usage(&run(d, &["render", "--phantom-size", "16", flag, value]), flag, &[range]);
    }
}

#[test]
fn nonsense_fields_of_view_and_singular_geometry_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    for fov in ["180", "360", "1e6", "0"] {
        usage(&run(d, &["render", "--phantom-size", "16", "--fov", fov]), "--fov", &["170"]);
    }
    // An sform whose second column nearly equals its first: a near-zero determinant.
    let srow = [[1.0, 1.0, 0.0, 0.0], [0.0, 1e-6, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]];
    small_nii(&d.join("flat.nii"), [4, 4, 4], [1.0; 3], 0.0, Some(srow));
    refused(&run(d, &["info", "flat.nii"]), "info flat.nii", &["flat.nii", "direction"]);
}

#[test]
fn two_file_errors_name_both_files_and_say_what_is_there() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // A truncated .img: the error names the header that promised the size and the data file.
    std::fs::write(d.join("trunc.hdr"), nifti_header([4, 4, 4], 2, 8, [1.0; 3], 0.0, None, false)).unwrap();
    std::fs::write(d.join("trunc.img"), [0u8; 10]).unwrap();
    let err = refused(&run(d, &["info", "trunc.hdr"]), "info trunc.hdr", &["trunc.hdr", "trunc.img", "truncated"]);
    assert_eq!(err.matches("truncated").count(), 1, "said once: {err}");
    // The .img is a directory, a symlink loop, a device: said, not "no companion".
    std::fs::write(d.join("dir.hdr"), nifti_header([4, 4, 4], 2, 8, [1.0; 3], 0.0, None, false)).unwrap();
    std::fs::create_dir(d.join("dir.img")).unwrap();
    refused(&run(d, &["info", "dir.hdr"]), "info dir.hdr", &["dir.img", "directory"]);
    std::fs::write(d.join("loop.hdr"), nifti_header([4, 4, 4], 2, 8, [1.0; 3], 0.0, None, false)).unwrap();
    std::os::unix::fs::symlink("loop.img", d.join("loop.img")).unwrap();
    let err = refused(&run(d, &["info", "loop.hdr"]), "info loop.hdr", &["loop.img"]);
    assert!(!err.contains("no companion"), "{err}");
    std::fs::write(d.join("dev.hdr"), nifti_header([4, 4, 4], 2, 8, [1.0; 3], 0.0, None, false)).unwrap();
    std::os::unix::fs::symlink("/dev/null", d.join("dev.img")).unwrap();
    refused(&run(d, &["info", "dev.hdr"]), "info dev.hdr", &["dev.img", "character device"]);
    // No message repeats its cause.
    let err = refused(&run(d, &["info", "nowhere.nii"]), "info nowhere.nii", &["nowhere.nii"]);
    assert_eq!(err.matches("No such file").count(), 1, "{err}");
}
