//! `voxray compare`: the dissertation's two-frame program (Fig. 4.28) — one scene rendered by two
//! methods side by side, the error image (Fig. 4.10b), and a row of Table 4.3.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;
use serde_json::json;
use voxray_core::image::{difference, error_percent};
use voxray_core::raycast::{self, Frame};

use crate::args::{InputArgs, RenderArgs};
use crate::setup::{self, parse_method};

/// Options of `voxray compare`.
#[derive(Args, Debug)]
pub struct CompareCmd {
    #[command(flatten)]
    input: InputArgs,
    #[command(flatten)]
    render: RenderArgs,
    /// The reference method of the comparison.
    #[arg(long = "a", value_name = "METHOD", default_value = "old")]
    method_a: String,
    /// The method compared with it.
    #[arg(long = "b", value_name = "METHOD", default_value = "new")]
    method_b: String,
    /// Output prefix: writes PREFIX-a.png, PREFIX-b.png and PREFIX-error.png.
    #[arg(short, long, value_name = "PREFIX", default_value = "compare")]
    output: PathBuf,
    /// Gain applied to |a − b| in the error image.
    #[arg(long, default_value_t = 10.0)]
    gain: f32,
    /// Timed frames per method, alternating a and b (medians are reported), after one warm-up each.
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u32).range(1..=1000))]
    frames: u32,
    /// Print the figures as one JSON object.
    #[arg(long)]
    json: bool,
}

/// Renders both scenes `frames` times each, alternating a and b so machine noise hits both alike,
/// after one warm-up each (through the session's deformation, where one is set); returns the last
/// frame of each with its median time.
fn timed_pair(
    session: &voxray::Session,
    a: &raycast::Scene,
    b: &raycast::Scene,
    cam: &voxray_core::camera::Camera,
    (w, h): (usize, usize),
    frames: u32,
) -> Result<(Frame, Frame)> {
    let render = |s: &raycast::Scene| session.render_scene(s, cam, (w, h));
    let (mut fa, mut fb) = (render(a)?, render(b)?);
    let (mut ta, mut tb) = (Vec::new(), Vec::new());
    for _ in 0..frames {
        fa = render(a)?;
        ta.push(fa.stats.time_ms);
        fb = render(b)?;
        tb.push(fb.stats.time_ms);
    }
    let median = |mut t: Vec<f64>| {
        t.sort_by(f64::total_cmp);
        t[t.len() / 2]
    };
    fa.stats.time_ms = median(ta);
    fb.stats.time_ms = median(tb);
    Ok((fa, fb))
}

/// Runs `voxray compare`.
pub fn run(cmd: CompareCmd) -> Result<()> {
    let (scene_def, mut input, job) = setup::open(&cmd.input, &cmd.render)?;
    let (ma, mb) = (parse_method(&cmd.method_a)?, parse_method(&cmd.method_b)?);
    let (w, h) = job.size;
    setup::with_threads(job.threads(), || -> Result<()> {
        // Filter and classify once; each method gets the coding it needs.
        let pa = job.prepare(&mut input.session, ma)?;
        let pb = job.prepare(&mut input.session, mb)?;
        let session = &input.session;
        let view = job.views_of(session)?.into_iter().next().context("no view to render")?;
        let sa = job.scene(session, ma, &view.lights)?;
        let sb = job.scene(session, mb, &view.lights)?;
        let (fa, fb) = timed_pair(session, &sa, &sb, &view.camera, (w, h), cmd.frames)?;
        let err = error_percent(&fa.image, &fb.image);
        let path = |s: &str| {
            let stem = cmd.output.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
            cmd.output.with_file_name(format!("{stem}-{s}.png"))
        };
        let gray = job.settings.gray;
        for (p, img) in [
            (path("a"), &fa.image),
            (path("b"), &fb.image),
            (path("error"), &difference(&fa.image, &fb.image, cmd.gain)),
        ] {
            voxray_io::image_out::write_png(&p, img, gray).context("cannot write an image")?;
        }
        // The coding statistics are those of whichever side encodes coherence.
        let (coding_a, coding_b) = (session.coding(ma), session.coding(mb));
        let coding = coding_b.or(coding_a);
        let encode_ms = if coding_b.is_some() { pb.encode_ms } else { pa.encode_ms };
        let encoder = coding.map(|c| c.encoder().name()).unwrap_or("none");
        let avg = coding.map(|c| c.stats().avg_coherence).unwrap_or(0.0);
        let (a, b) = (&fa.stats, &fb.stats);
        let speedup_time = a.time_ms / b.time_ms.max(1e-9);
        let speedup_samples = a.samples as f64 / (b.samples.max(1)) as f64;
        let name = scene_def.map(|s| s.name.to_string()).unwrap_or_else(|| input.label.clone());
        if cmd.json {
            let o = json!({
                "scene": name, "size": w, "width": w, "height": h,
                "method_a": ma.name(), "method_b": mb.name(), "encoder": encoder,
                "edc_bound": job.edc_bound, "segments": job.settings.ray.segments.name(),
                "encode_ms": encode_ms, "avg_coherence_distance": avg, "error_percent": err,
                "filter_ms": pa.filter_ms, "denoise_steps": cmd.render.denoise,
                "ms_a": a.time_ms, "ms_b": b.time_ms, "speedup_time": speedup_time,
                "samples_a": a.samples, "samples_b": b.samples, "speedup_samples": speedup_samples,
                "samples_per_ray_a": a.samples_per_ray(), "samples_per_ray_b": b.samples_per_ray(),
                "fetches_per_ray_a": a.fetches_per_ray(), "fetches_per_ray_b": b.fetches_per_ray(),
                "threads": rayon::current_num_threads(),
            });
            out!("{o}")?;
        } else {
            out!(
                "{:<10} {:<7} {:>10} {:>8} {:>8} {:>9} {:>9} {:>9} {:>11} {:>11} {:>10} {:>11} {:>11}",
                "scene",
                "encoder",
                "encode ms",
                "avg dist",
                "error %",
                "ms a",
                "ms b",
                "speedup-I",
                "samples a",
                "samples b",
                "speedup-II",
                "samples/ray",
                "fetches/ray"
            )?;
            out!(
                "{name:<10} {encoder:<7} {encode_ms:>10.1} {avg:>8.3} {err:>8.3} {:>9.1} {:>9.1} {speedup_time:>9.2} {:>11} {:>11} {speedup_samples:>10.2} {:>11} {:>11}",
                a.time_ms,
                b.time_ms,
                a.samples,
                b.samples,
                format!("{:.1}/{:.1}", a.samples_per_ray(), b.samples_per_ray()),
                format!("{:.1}/{:.1}", a.fetches_per_ray(), b.fetches_per_ray()),
            )?;
            note!("wrote {}, {}, {}", path("a").display(), path("b").display(), path("error").display());
        }
        Ok(())
    })?
}
