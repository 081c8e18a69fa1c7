//! `voxray render`: classify, render one view or an orbit, write PNGs, report statistics.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;
use serde_json::json;
use voxray::Cancel;

use crate::args::{InputArgs, RenderArgs};
use crate::progress::Progress;
use crate::setup;

/// Options of `voxray render`.
#[derive(Args, Debug)]
pub struct RenderCmd {
    #[command(flatten)]
    input: InputArgs,
    #[command(flatten)]
    render: RenderArgs,
    /// Output PNG (an orbit writes NAME-az000.png … NAME-az330.png).
    #[arg(short, long, value_name = "FILE.png", default_value = "voxray.png")]
    output: PathBuf,
    /// Print human-readable statistics.
    #[arg(long)]
    stats: bool,
    /// Print statistics as one JSON object on stdout.
    #[arg(long)]
    json: bool,
}

/// Runs `voxray render`.
pub fn run(cmd: RenderCmd) -> Result<()> {
    let (_, mut input, job) = setup::open(&cmd.input, &cmd.render)?;
    let (w, h) = job.size;
    setup::with_threads(job.threads(), || -> Result<()> {
        let session = &mut input.session;
        let prep = job.prepare(session, job.settings.method())?;
        let classify_ms = prep.classify_ms;
        let views = job.views_of(session)?;
        let mut frames = Vec::new();
        for v in &views {
            session.set_lights(v.lights.clone());
            let bar = Progress::new(1, &v.label);
            let frame = session
                .render_with_progress(&v.camera, &job.settings, (w, h), &Cancel::new(), &|d, n| bar.update(d, n))
                .with_context(|| format!("view {}", v.label))?;
            bar.finish();
            let out = if views.len() > 1 { setup::labelled_path(&cmd.output, &v.label) } else { cmd.output.clone() };
            voxray_io::image_out::write_png(&out, &frame.image, job.settings.gray).context("cannot write the image")?;
            frames.push((v.label.clone(), out, frame.stats));
        }
        let threads = rayon::current_num_threads();
        let volume = session.volume();
        let coding = session.coding(job.settings.method());
        let occupancy = session.opacity().map_or(0.0, |o| o.occupancy());
        if cmd.json {
            let fr: Vec<_> = frames
                .iter()
                .map(|(l, o, s)| json!({"view": l, "output": o, "stats": s, "samples_per_ray": s.samples_per_ray()}))
                .collect();
            let d = volume.dims();
            let out = json!({
                "input": input.label, "format": input.format, "dims": d,
                "scalar_type": volume.scalar_type().name(),
                "size": [w, h], "method": job.settings.method().name(), "threads": threads,
                "classify_ms": classify_ms, "encode_ms": prep.encode_ms, "encode_cached": prep.cached,
                "encoding": coding.map(|c| c.stats()),
                "occupancy": occupancy, "frames": fr,
            });
            out!("{}", serde_json::to_string_pretty(&out)?)?;
        } else if cmd.stats {
            let d = volume.dims();
            out!(
                "{} ({}, {}×{}×{} {}), {w}×{h}, method {}, {threads} threads",
                input.label,
                input.format,
                d[0],
                d[1],
                d[2],
                volume.scalar_type(),
                job.settings.method().name()
            )?;
            out!("  classify {classify_ms:9.1} ms   occupancy {:.1} %", occupancy * 100.0)?;
            if let Some(c) = coding {
                out!(
                    "  encode   {:9.1} ms{}   encoder {}, bound {}, average coherence distance {:.3}",
                    prep.encode_ms,
                    if prep.cached { " (cached)" } else { "" },
                    c.encoder().name(),
                    c.bound(),
                    c.stats().avg_coherence
                )?;
            }
            for (l, o, s) in &frames {
                out!(
                    "  {l:<9}{:9.1} ms   rays {} (hit {})   samples {} ({:.1}/ray)   fetches {:.1}/ray   \
                     segments {}   shaded {}   terminated {}   → {}",
                    s.time_ms,
                    s.rays,
                    s.rays_hit,
                    s.samples,
                    s.samples_per_ray(),
                    s.fetches_per_ray(),
                    s.segments,
                    s.shaded,
                    s.terminated,
                    o.display()
                )?;
            }
        } else {
            for (_, o, _) in &frames {
                note!("wrote {}", o.display());
            }
        }
        Ok(())
    })?
}
