//! `voxray info`: what a volume file holds — format, geometry, value range and a histogram summary.

use anyhow::Result;
use clap::Args;
use serde_json::json;
use voxray_core::Volume;

use crate::args::InputArgs;
use crate::setup;

/// Options of `voxray info`.
#[derive(Args, Debug)]
pub struct InfoCmd {
    #[command(flatten)]
    input: InputArgs,
    /// Print as one JSON object.
    #[arg(long)]
    json: bool,
}

/// Bins of the histogram used for percentiles.
const FINE_BINS: usize = 1024;
/// Bars printed.
const SHOWN_BINS: usize = 16;

/// Histogram of physical values over `FINE_BINS` bins spanning `[lo, hi]`.
fn histogram(v: &Volume, lo: f64, hi: f64) -> Vec<u64> {
    let mut bins = vec![0u64; FINE_BINS];
    let width = (hi - lo).max(f64::MIN_POSITIVE);
    let s = v.scaling();
    v.scalars().for_each_f64(|_, x| {
        let b = (((s.apply(x) - lo) / width) * FINE_BINS as f64) as usize;
        bins[b.min(FINE_BINS - 1)] += 1;
    });
    bins
}

fn percentile(bins: &[u64], lo: f64, hi: f64, q: f64) -> f64 {
    let total: u64 = bins.iter().sum();
    let target = (q * total as f64).ceil().max(1.0) as u64;
    let mut acc = 0;
    for (i, &c) in bins.iter().enumerate() {
        acc += c;
        if acc >= target {
            return lo + (i as f64 + 0.5) / bins.len() as f64 * (hi - lo);
        }
    }
    hi
}

/// Runs `voxray info`.
pub fn run(cmd: InfoCmd) -> Result<()> {
    let scene = setup::bench_scene(&cmd.input)?;
    let input = setup::load_input(&cmd.input, scene)?;
    let v = input.session.volume();
    let d = v.dims();
    let (lo, hi) = v.physical_range();
    let (slo, shi) = v.scalars().min_max().unwrap_or((0.0, 0.0));
    let bins = histogram(v, lo, hi);
    let pct: Vec<(f64, f64)> =
        [0.01, 0.25, 0.5, 0.75, 0.99].iter().map(|&q| (q, percentile(&bins, lo, hi, q))).collect();
    let coarse: Vec<u64> = bins.chunks(FINE_BINS / SHOWN_BINS).map(|c| c.iter().sum()).collect();
    let dir = v.direction();
    let rows: Vec<[f64; 3]> = (0..3).map(|r| [dir.col(0)[r], dir.col(1)[r], dir.col(2)[r]]).collect();
    let sp = v.spacing();
    let o = v.origin();
    let bytes = v.len() * v.scalar_type().size();
    if cmd.json {
        let out = json!({
            "input": input.label, "format": input.format, "dims": d,
            "scalar_type": v.scalar_type().name(), "spacing": sp.to_array(), "origin": o.to_array(),
            "direction": rows, "scaling": {"slope": v.scaling().slope, "intercept": v.scaling().intercept},
            "stored_range": [slo, shi], "physical_range": [lo, hi], "bytes": bytes,
            "percentiles": pct.iter().map(|(q, x)| json!({"q": q, "value": x})).collect::<Vec<_>>(),
            "histogram": {"min": lo, "max": hi, "counts": coarse},
        });
        out!("{}", serde_json::to_string_pretty(&out)?)?;
        return Ok(());
    }
    out!("{}", input.label)?;
    out!("  format      {}", input.format)?;
    out!("  dims        {} × {} × {}  ({} voxels, {:.1} MiB)", d[0], d[1], d[2], v.len(), bytes as f64 / 1048576.0)?;
    out!("  type        {}", v.scalar_type())?;
    out!("  spacing     {:.4} × {:.4} × {:.4}", sp.x, sp.y, sp.z)?;
    out!("  origin      ({:.3}, {:.3}, {:.3})", o.x, o.y, o.z)?;
    for (i, r) in rows.iter().enumerate() {
        let head = if i == 0 { "direction" } else { "" };
        out!("  {head:<11} [{:8.5} {:8.5} {:8.5}]", r[0], r[1], r[2])?;
    }
    out!("  scaling     physical = {} · stored + {}", v.scaling().slope, v.scaling().intercept)?;
    out!("  stored      {slo} … {shi}")?;
    out!("  physical    {lo:.4} … {hi:.4}")?;
    let p: Vec<String> = pct.iter().map(|(q, x)| format!("p{:.0} {:.1}", q * 100.0, x)).collect();
    out!("  percentiles {}", p.join("   "))?;
    out!("  histogram (log scale)")?;
    let max = coarse.iter().copied().max().unwrap_or(1).max(1) as f64;
    for (i, &c) in coarse.iter().enumerate() {
        let a = lo + (hi - lo) * i as f64 / SHOWN_BINS as f64;
        let len = if c == 0 { 0 } else { (((c as f64).ln_1p() / max.ln_1p()) * 40.0).round().max(1.0) as usize };
        out!("    {a:>12.2} {:<40} {c}", "#".repeat(len))?;
    }
    Ok(())
}
