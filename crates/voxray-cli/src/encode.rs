//! `voxray encode`: build the coding array (leap and coherence distances) and write it to the cache
//! (or a file), with its key, so renders of the same data and transfer function start at once.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;
use serde_json::json;
use voxray_core::accel::Coding;

use crate::args::{InputArgs, RenderArgs};
use crate::setup;

/// Options of `voxray encode`.
#[derive(Args, Debug)]
pub struct EncodeCmd {
    #[command(flatten)]
    input: InputArgs,
    #[command(flatten)]
    render: RenderArgs,
    /// Where to write the coding. [default: the cache directory, named by its key]
    #[arg(short, long, value_name = "FILE")]
    output: Option<PathBuf>,
    /// Print the figures as one JSON object.
    #[arg(long)]
    json: bool,
}

/// Runs `voxray encode`.
pub fn run(cmd: EncodeCmd) -> Result<()> {
    let (_, mut input, job) = setup::open(&cmd.input, &cmd.render)?;
    setup::with_threads(job.threads(), || -> Result<()> {
        // Filter and classify as a render would; the coding itself is always built afresh here.
        job.prepare(&mut input.session, voxray_core::raycast::Method::Reference)?;
        let session = &input.session;
        let volume = session.classified_volume();
        let opacity = session.opacity().context("the volume was not classified")?;
        let spinner = indicatif::ProgressBar::new_spinner();
        if std::io::IsTerminal::is_terminal(&std::io::stderr()) {
            spinner.set_message(format!("encoding ({})", job.encoder.name()));
            spinner.enable_steady_tick(std::time::Duration::from_millis(120));
        } else {
            spinner.set_draw_target(indicatif::ProgressDrawTarget::hidden());
        }
        let coding = Coding::build(opacity, job.encoder, job.edc_bound);
        spinner.finish_and_clear();
        let key = voxray_io::cache::Key::new(volume, &job.tf, job.encoder, job.edc_bound);
        let path = cmd.output.clone().unwrap_or_else(|| voxray_io::cache::path_in(&job.cache_dir(), &key));
        voxray_io::cache::save(&path, &key, &coding).with_context(|| format!("cannot write {}", path.display()))?;
        let s = coding.stats();
        if cmd.json {
            out!(
                "{}",
                json!({"input": input.label, "encoder": job.encoder.name(), "edc_bound": job.edc_bound,
                    "distance_ms": s.distance_ms, "edc_ms": s.edc_ms, "encode_ms": s.total_ms(),
                    "non_empty": s.non_empty, "avg_coherence_distance": s.avg_coherence,
                    "output": path, "key": key.hex()})
            )?;
        } else {
            out!(
                "{}: encoder {}, bound {}: distance transforms {:.1} ms, EDC {:.1} ms, {} non-empty voxels, \
                 average coherence distance {:.3} → {}",
                input.label,
                job.encoder.name(),
                job.edc_bound,
                s.distance_ms,
                s.edc_ms,
                s.non_empty,
                s.avg_coherence,
                path.display()
            )?;
        }
        Ok(())
    })?
}
