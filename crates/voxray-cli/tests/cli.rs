//! The `voxray` binary as a user runs it: render, info and bench, scenes, and the errors bad input
//! gets.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn voxray(dir: &Path, args: &[&str]) -> Output {
    // The encoding cache goes to the test's own directory.
    Command::new(env!("CARGO_BIN_EXE_voxray"))
        .current_dir(dir)
        .env("VOXRAY_CACHE_DIR", dir.join("cache"))
        .args(args)
        .output()
        .unwrap()
}

fn ok(dir: &Path, args: &[&str]) -> String {
    let out = voxray(dir, args);
    assert!(out.status.success(), "voxray {args:?} failed: {}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8(out.stdout).unwrap()
}

/// Runs a command that must fail cleanly (exit 1, not a panic) and returns its stderr.
fn fails(dir: &Path, args: &[&str]) -> String {
    let out = voxray(dir, args);
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(out.status.code(), Some(1), "voxray {args:?} should fail with exit 1: {err}");
    assert!(!err.contains("panicked"), "voxray {args:?} panicked: {err}");
    err
}

fn shared_data() -> Option<PathBuf> {
    let d = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data");
    if d.join("MANIFEST.md").exists() {
        Some(d)
    } else {
        eprintln!("skipping: ../shared/data is absent");
        None
    }
}

fn png_size(path: &Path) -> (u32, u32) {
    let b = std::fs::read(path).unwrap();
    assert_eq!(&b[..8], b"\x89PNG\r\n\x1a\n", "{} is not a PNG", path.display());
    (u32::from_be_bytes(b[16..20].try_into().unwrap()), u32::from_be_bytes(b[20..24].try_into().unwrap()))
}

#[test]
fn render_without_input_draws_the_phantom() {
    let dir = tempfile::tempdir().unwrap();
    let json = ok(dir.path(), &["render", "--phantom-size", "48", "--size", "80x60", "--json"]);
    assert_eq!(png_size(&dir.path().join("voxray.png")), (80, 60));
    let v: serde_json::Value = serde_json::from_str(&json).unwrap();
    assert_eq!(v["dims"], serde_json::json!([48, 48, 48]));
    let stats = &v["frames"][0]["stats"];
    assert_eq!(stats["rays"], 80 * 60);
    assert!(stats["samples"].as_u64().unwrap() > 0);
}

#[test]
fn output_is_identical_for_any_thread_count() {
    let dir = tempfile::tempdir().unwrap();
    let common = ["render", "--phantom-size", "40", "--size", "64"];
    ok(dir.path(), &[&common[..], &["--threads", "1", "-o", "one.png"]].concat());
    ok(dir.path(), &[&common[..], &["--threads", "2", "-o", "two.png"]].concat());
    let a = std::fs::read(dir.path().join("one.png")).unwrap();
    let b = std::fs::read(dir.path().join("two.png")).unwrap();
    assert_eq!(a, b);
}

#[test]
fn inner_view_from_inside_the_volume_and_orbit_files() {
    let dir = tempfile::tempdir().unwrap();
    let json = ok(dir.path(), &["render", "--phantom-size", "40", "--size", "32", "--view", "inner", "--json"]);
    let v: serde_json::Value = serde_json::from_str(&json).unwrap();
    // Every ray starts inside the volume, so every ray meets it.
    assert_eq!(v["frames"][0]["stats"]["rays_hit"], 32 * 32);
    ok(dir.path(), &["render", "--phantom-size", "32", "--size", "16", "--view", "orbit", "-o", "o.png"]);
    for az in (0..360).step_by(30) {
        assert!(dir.path().join(format!("o-az{az:03}.png")).exists(), "missing az {az}");
    }
}

#[test]
fn transfer_function_from_json_and_ramp_and_gray() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(
        dir.path().join("tf.json"),
        r#"{"opacity": {"kind": "ramp", "lth": 40, "hth": 120, "high_op": 0.3},
            "color": {"kind": "by-opacity", "semi": [0.9, 0.5, 0.3], "opaque": [1, 1, 1]}}"#,
    )
    .unwrap();
    ok(dir.path(), &["render", "--phantom-size", "32", "--size", "24", "--tf", "tf.json", "-o", "a.png"]);
    ok(
        dir.path(),
        &["render", "--phantom-size", "32", "--size", "24", "--ramp", "40,120,0.3", "--gray", "-o", "b.png"],
    );
    let b = std::fs::read(dir.path().join("b.png")).unwrap();
    assert_eq!(b[25], 0, "gray output must be a gray-scale PNG (colour type 0)");
}

#[test]
fn bench_json_has_the_stable_fields() {
    let dir = tempfile::tempdir().unwrap();
    let out = ok(dir.path(), &["bench", "--phantom-size", "32", "--size", "32", "--frames", "3", "--json"]);
    let v: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    for key in ["scene", "size", "method", "frames", "ms_median", "ms_min", "ms_max", "samples", "threads"] {
        assert!(v.get(key).is_some(), "bench --json lacks '{key}': {out}");
    }
    assert_eq!(v["frames"], 3);
    assert_eq!(v["method"], "new");
    assert!(v["ms_min"].as_f64().unwrap() <= v["ms_median"].as_f64().unwrap());
    assert!(v["ms_median"].as_f64().unwrap() <= v["ms_max"].as_f64().unwrap());
}

#[test]
fn bench_bound_reports_cost_per_sample() {
    let dir = tempfile::tempdir().unwrap();
    let out = ok(dir.path(), &["bench", "--phantom-size", "32", "--size", "32", "--frames", "1", "--bound", "--json"]);
    let first: serde_json::Value = serde_json::from_str(out.lines().next().unwrap()).unwrap();
    for key in ["bound_ns_per_sample", "kernel_ns_per_sample", "kernel_over_bound", "samples"] {
        assert!(first.get(key).is_some(), "bench --bound --json lacks '{key}': {out}");
    }
    assert!(first["samples"].as_u64().unwrap() > 0);
}

#[test]
fn scenes_render_from_the_shared_data() {
    let Some(data) = shared_data() else { return };
    let dir = tempfile::tempdir().unwrap();
    let d = data.to_str().unwrap();
    for scene in ["E-semi", "A-opaque"] {
        let out =
            ok(dir.path(), &["bench", "--scene", scene, "--data-dir", d, "--size", "48", "--frames", "1", "--json"]);
        let v: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
        assert_eq!(v["scene"], scene);
        assert!(v["samples"].as_u64().unwrap() > 0);
    }
    let info = ok(dir.path(), &["info", &format!("{d}/mri/FLAIR.nrrd")]);
    assert!(info.contains("124 × 160 × 140"), "{info}");
    let info = ok(
        dir.path(),
        &[
            "info",
            &format!("{d}/vtk/headsq/quarter.%d"),
            "--raw-dims",
            "64,64,93",
            "--raw-type",
            "u16",
            "--raw-series",
            "1,93",
            "--raw-spacing",
            "3.2,3.2,1.5",
            "--json",
        ],
    );
    let v: serde_json::Value = serde_json::from_str(&info).unwrap();
    assert_eq!(v["stored_range"], serde_json::json!([0.0, 3926.0]));
}

#[test]
fn bad_input_gets_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path();
    assert!(fails(p, &["render", "missing.nii.gz"]).contains("missing.nii.gz"));
    assert!(fails(p, &["render", "--preset", "bone"]).contains("ct-bone"));
    assert!(fails(p, &["render", "--scene", "X"]).contains("E-semi"));
    std::fs::write(p.join("bad.json"), "{\"opacity\": 3}").unwrap();
    assert!(fails(p, &["render", "--tf", "bad.json"]).contains("bad.json"));
    std::fs::write(p.join("trunc.nii"), [0u8; 100]).unwrap();
    assert!(fails(p, &["info", "trunc.nii"]).contains("trunc.nii"));
    std::fs::write(p.join("x.unknown"), [0u8; 10]).unwrap();
    assert!(fails(p, &["info", "x.unknown"]).contains("unknown volume format"));
    // Option errors come from the parser, with exit code 2 and the reason.
    let out = voxray(p, &["render", "--size", "0"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("between 1 and 8192"));
    assert!(fails(p, &["bench", "--method", "magic"]).contains("reference, old, new"));
    assert!(fails(p, &["render", "--near", "5", "--far", "2"]).contains("--near"));
    assert!(fails(p, &["render", "--light", "spot:1,2,3"]).contains("dir, point"));
    let out = voxray(p, &["render", "--dense-run", "0"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("1..=4096"));
    // The pipeline's memory is checked against the cap, not only the file's voxels.
    assert!(fails(p, &["render", "--phantom-size", "64", "--max-memory", "1M"]).contains("--max-memory"));
    assert!(fails(p, &["render", "--phantom-size", "16", "--resample", "2000,2000,2000"]).contains("--max-memory"));
}

/// Method `old` renders the reference's image bytes whatever its minimum ordinary run.
#[test]
fn old_matches_the_reference_for_any_dense_run() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path();
    let render = |extra: &[&str]| {
        ok(p, &[&["render", "--phantom-size", "40", "--size", "48", "-o", "x.png"][..], extra].concat());
        std::fs::read(p.join("x.png")).unwrap()
    };
    let reference = render(&["--method", "reference"]);
    for run in ["1", "3", "8", "64"] {
        assert_eq!(render(&["--method", "old", "--dense-run", run]), reference, "--dense-run {run}");
    }
}

#[test]
fn encoding_cache_is_reused_and_rebuilt_when_damaged() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path();
    let args = ["render", "--phantom-size", "40", "--size", "32", "--method", "new", "--json"];
    let cached =
        |out: &str| serde_json::from_str::<serde_json::Value>(out).unwrap()["encode_cached"].as_bool().unwrap();
    let first = ok(p, &args);
    assert!(!cached(&first), "the first render must encode");
    let image = std::fs::read(p.join("voxray.png")).unwrap();
    assert!(cached(&ok(p, &args)), "the second render must reuse the cache");
    assert_eq!(std::fs::read(p.join("voxray.png")).unwrap(), image, "a cached coding renders the same image");
    // Damage the cache file: the next render rebuilds it silently and renders the same image.
    let file = std::fs::read_dir(p.join("cache")).unwrap().next().unwrap().unwrap().path();
    let mut bytes = std::fs::read(&file).unwrap();
    let mid = bytes.len() / 2;
    bytes[mid] ^= 1;
    std::fs::write(&file, &bytes).unwrap();
    let out = voxray(p, &args);
    assert!(out.status.success());
    assert!(!cached(&String::from_utf8(out.stdout).unwrap()), "a corrupt cache must be rebuilt");
    assert!(out.stderr.is_empty(), "rebuilding is silent: {}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(std::fs::read(p.join("voxray.png")).unwrap(), image);
    // A changed transfer function is another key: a fresh encode.
    let changed = ok(p, &[&args[..], &["--ramp", "40,120,0.3"]].concat());
    assert!(!cached(&changed));
    // voxray encode writes a file render can use.
    let enc = ok(p, &["encode", "--phantom-size", "40", "--json"]);
    let v: serde_json::Value = serde_json::from_str(&enc).unwrap();
    assert!(v["avg_coherence_distance"].as_f64().unwrap() > 0.0);
    assert!(Path::new(v["output"].as_str().unwrap()).exists());
}

#[test]
fn compare_prints_the_table_row() {
    let dir = tempfile::tempdir().unwrap();
    let out = ok(dir.path(), &["compare", "--phantom-size", "40", "--size", "48", "--frames", "1", "--json"]);
    let v: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    for key in [
        "scene",
        "size",
        "method_a",
        "method_b",
        "encoder",
        "encode_ms",
        "avg_coherence_distance",
        "error_percent",
        "ms_a",
        "ms_b",
        "speedup_time",
        "samples_a",
        "samples_b",
        "speedup_samples",
    ] {
        assert!(v.get(key).is_some(), "compare --json lacks '{key}'");
    }
    assert_eq!(v["method_a"], "old");
    assert!(v["speedup_samples"].as_f64().unwrap() > 1.0);
    for f in ["compare-a.png", "compare-b.png", "compare-error.png"] {
        assert!(dir.path().join(f).exists(), "{f} missing");
    }
}

#[test]
fn help_explains_options_with_defaults() {
    let dir = tempfile::tempdir().unwrap();
    let help = ok(dir.path(), &["render", "--help"]);
    for needle in ["--early-termination", "[default: 0.95]", "--step", "[default: 0.5]", "--scene", "--view"] {
        assert!(help.contains(needle), "render --help lacks '{needle}'");
    }
}

/// `--deform` bends the rays: an image different from the undeformed one (and the same with an
/// amplitude of 0), a control-point file read, and every bad deformation a clean error that says
/// what to give.
#[test]
fn deform_renders_and_refuses_bad_deformations() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let base = ["render", "--phantom-size", "24", "--size", "24"];
    fn with<'a>(base: &[&'a str], extra: &[&'a str]) -> Vec<&'a str> {
        [base, extra].concat()
    }
    let with = |extra: &[&'static str]| with(&base, extra);
    ok(d, &with(&["-o", "straight.png"]));
    ok(d, &with(&["-o", "still.png", "--deform", "circle:amplitude=0"]));
    ok(d, &with(&["-o", "wave.png", "--deform", "circle:amplitude=3", "--division", "fixed:1", "--inverse", "exact"]));
    ok(
        d,
        &with(&["-o", "lit.png", "--deform", "circle:amplitude=3", "--shading-adjust", "on", "--point-cache", "off"]),
    );
    let read = |f: &str| std::fs::read(d.join(f)).unwrap();
    assert_eq!(read("straight.png"), read("still.png"), "an amplitude of 0 moves nothing");
    assert_ne!(read("straight.png"), read("wave.png"), "the wave changed nothing");
    std::fs::write(d.join("points.json"), r#"{"subcube": 8, "points": [{"i": 2, "j": 2, "k": 2, "d": [2, 0, 0]}]}"#)
        .unwrap();
    ok(d, &with(&["-o", "points.png", "--deform", "points:points.json"]));
    assert_ne!(read("straight.png"), read("points.png"), "the moved control point changed nothing");
    for (args, says) in [
        (vec!["--deform", "wave:amplitude=3"], "sine, circle, random"),
        (vec!["--deform", "circle:amplitude=NaN"], "--deform"),
        (vec!["--deform", "circle:amplitude=3", "--subcube", "1e9"], "--subcube"),
        (vec!["--deform", "circle:amplitude=3", "--division", "fixed:0"], "positive"),
        (vec!["--deform", "circle:amplitude=3", "--division", "bricks:8"], "fixed:N"),
        (vec!["--deform", "circle:amplitude=3", "--division", "adaptive:-1"], "positive"),
        (vec!["--deform", "circle:amplitude=3", "--inverse", "newton"], "--inverse"),
        (vec!["--deform", "points:missing.json"], "missing.json"),
        (vec!["--deform", "circle:amplitude=3", "--shading-adjust", "maybe"], "on, off"),
        (vec!["--deform", "circle:amplitude=3", "--point-cache", "maybe"], "on, off"),
    ] {
        let err = fails(d, &with(&[&["-o", "bad.png"][..], &args[..]].concat()));
        assert!(err.contains(says), "{args:?}: {err}");
    }
    assert!(!d.join("bad.png").exists(), "a refused deformation wrote an image");
}
