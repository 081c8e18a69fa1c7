//! `voxray bench`: render a scene N times after a warm-up and report median, min and max ms/frame.
//!
//! The `--json` output (one object per measurement) is read by later tools and the peer scripts in
//! `bench/peers/`; its field names are stable.

use anyhow::Result;
use clap::Args;
use serde_json::json;
use voxray_core::raycast::{self, Method, RenderSettings, Renderer};

use crate::args::{InputArgs, RenderArgs};
use crate::progress::Progress;
use crate::setup;

/// Options of `voxray bench`.
#[derive(Args, Debug)]
pub struct BenchCmd {
    #[command(flatten)]
    input: InputArgs,
    #[command(flatten)]
    render: RenderArgs,
    /// Timed frames after one warm-up frame (an orbit cycles through its 12 views).
    #[arg(long, default_value_t = 5, value_parser = clap::value_parser!(u32).range(1..=100_000))]
    frames: u32,
    /// Print one JSON object per measurement.
    #[arg(long)]
    json: bool,
    /// Also measure the resampling bound: the reference method's reads and interpolations alone
    /// (no shading, compositing or early termination) against the full reference kernel with early
    /// termination off, both in ns per sample per core, both on the --simd path.
    #[arg(long)]
    bound: bool,
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 { v[n / 2] } else { 0.5 * (v[n / 2 - 1] + v[n / 2]) }
}

/// Prints the resampling bound and the full kernel's cost per sample (`--bound`).
#[allow(clippy::too_many_arguments)]
fn bound_report(
    job: &crate::setup::Job,
    session: &voxray::Session,
    view: &crate::setup::ViewJob,
    (w, h): (usize, usize),
    frames: usize,
    json: bool,
    name: &str,
) -> Result<()> {
    let exact =
        RenderSettings { renderer: Renderer::RayCaster(Method::Reference), early_termination: 1.0, ..job.settings };
    let scene = session.scene(&exact, &view.lights)?;
    scene.check_work(w, h)?;
    let camera = &view.camera;
    let threads = rayon::current_num_threads() as f64;
    let (mut bound, mut full) = (Vec::new(), Vec::new());
    let mut samples = 0;
    for _ in 0..=frames {
        let (n, ms) = raycast::resample_bound(&scene, camera, w, h);
        bound.push(ms * 1e6 * threads / n.max(1) as f64);
        let f = session.render_scene(&scene, camera, (w, h))?;
        full.push(f.stats.time_ms * 1e6 * threads / f.stats.samples.max(1) as f64);
        samples = n;
    }
    // The first of each is the warm-up.
    let (b, f) = (median(&mut bound[1..].to_vec()), median(&mut full[1..].to_vec()));
    if json {
        out!(
            "{}",
            json!({"scene": name, "size": w, "bound_ns_per_sample": b, "kernel_ns_per_sample": f,
                   "kernel_over_bound": f / b, "samples": samples, "threads": threads})
        )?;
    } else {
        out!(
            "{name} {w}×{h}: resampling bound {b:.1} ns/sample/core, full reference kernel (no early termination) \
             {f:.1} ns/sample/core: {:.2}× the bound, {samples} samples",
            f / b
        )?;
    }
    Ok(())
}

/// Runs `voxray bench`.
pub fn run(cmd: BenchCmd) -> Result<()> {
    let (scene_def, mut input, job) = setup::open(&cmd.input, &cmd.render)?;
    let (w, h) = job.size;
    setup::with_threads(job.threads(), || -> Result<()> {
        let method = job.settings.method();
        let prep = job.prepare(&mut input.session, method)?;
        if cmd.bound {
            job.prepare(&mut input.session, Method::Reference)?;
        }
        let session = &input.session;
        let views = job.views_of(session)?;
        let scenes = views.iter().map(|v| job.scene(session, method, &v.lights)).collect::<Result<Vec<_>>>()?;
        let frames = cmd.frames as usize;
        let bar = Progress::new(frames as u64 + 1, "bench");
        let mut times = Vec::with_capacity(frames);
        let mut samples = Vec::with_capacity(frames);
        let mut rays = 0;
        let mut fetches = 0.0;
        let mut last = raycast::Stats::default();
        for i in 0..=frames {
            // Frame 0 is the warm-up; an orbit starts its timed frames at az 0°.
            let k = if i == 0 { 0 } else { (i - 1) % views.len() };
            let f = session.render_scene(&scenes[k], &views[k].camera, (w, h))?;
            if i > 0 {
                times.push(f.stats.time_ms);
                samples.push(f.stats.samples);
                rays = f.stats.rays_hit;
                fetches = f.stats.fetches as f64;
                last = f.stats;
            }
            bar.set(i as u64 + 1);
        }
        bar.finish();
        let (min, max) = times.iter().fold((f64::INFINITY, 0.0f64), |(a, b), &t| (a.min(t), b.max(t)));
        let med = median(&mut times.clone());
        let mean_samples = samples.iter().sum::<u64>() as f64 / samples.len() as f64;
        let name = scene_def.map(|s| s.name.to_string()).unwrap_or_else(|| input.label.clone());
        let view = format!("{:?}", job.view).to_lowercase();
        let threads = rayon::current_num_threads();
        if cmd.bound {
            bound_report(&job, session, &views[0], (w, h), frames, cmd.json, &name)?;
        }
        if cmd.json {
            let o = json!({
                "scene": name, "view": view, "size": w, "width": w, "height": h, "method": job.settings.method().name(),
                "frames": frames, "ms_median": med, "ms_min": min, "ms_max": max,
                "samples": mean_samples.round() as u64, "samples_per_ray": mean_samples / rays.max(1) as f64,
                "threads": threads, "classify_ms": prep.classify_ms, "encode_ms": prep.encode_ms, "encode_cached": prep.cached,
                "avg_coherence_distance": session.coding(method).map(|c| c.stats().avg_coherence),
                "fetches_per_ray": fetches / rays.max(1) as f64, "ms_all": times,
                "simd": raycast::Kernel::new(&scenes[0]).simd().name(),
                "evaluated_per_ray": last.evaluated as f64 / rays.max(1) as f64,
                "composited_per_ray": last.composited as f64 / rays.max(1) as f64,
                "segments_per_ray": last.segments as f64 / rays.max(1) as f64,
                "pieces_per_ray": last.pieces as f64 / rays.max(1) as f64,
                "terminated_fraction": last.terminated as f64 / rays.max(1) as f64,
            });
            out!("{o}")?;
        } else {
            out!(
                "{name} {view} {w}×{h} {}: median {med:.1} ms/frame (min {min:.1}, max {max:.1}) over {frames} frames, \
                 {:.0} samples/frame ({:.1}/ray), {threads} threads; classify {:.1} ms, encode {:.1} ms",
                job.settings.method().name(),
                mean_samples,
                mean_samples / rays.max(1) as f64,
                prep.classify_ms,
                prep.encode_ms
            )?;
        }
        Ok(())
    })?
}
