//! `voxray`: fast volume rendering from the command line.
//!
//! The binary only wires the library crates together: `voxray-io` reads volumes and writes images,
//! `voxray-core` classifies and renders.

mod args;
mod bench;
mod compare;
mod encode;
mod info;
mod progress;
mod render;
mod scenes;
mod setup;

use clap::{Parser, Subcommand};

/// Fast volume rendering of CT, MRI and simulation data.
///
/// With no input file, commands use a built-in 3D Shepp–Logan head phantom.
/// Scenes from BENCH.md (E-semi, E-opaque, A-semi, A-opaque) load with --scene.
#[derive(Parser, Debug)]
#[command(name = "voxray", version, about, long_about = None, after_help = "Examples:\n  \
    voxray render                                   # the phantom → voxray.png\n  \
    voxray render scan.nii.gz --preset ct-bone -o bone.png\n  \
    voxray render --scene E-semi --size 512 --stats\n  \
    voxray info ../shared/data/mri/FLAIR.nrrd\n  \
    voxray bench --scene E-semi --size 512 --frames 5 --json")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Render a volume (or the phantom, or a --scene) to a PNG.
    Render(render::RenderCmd),
    /// Describe a volume: format, dims, type, spacing, orientation, value range, histogram.
    Info(info::InfoCmd),
    /// Time repeated renders of a scene: median, min and max ms/frame.
    Bench(bench::BenchCmd),
    /// Build the coding array (leap and coherence distances) and store it in the encoding cache.
    Encode(encode::EncodeCmd),
    /// Render one scene with two methods; write both images and the error image; print speedups.
    Compare(compare::CompareCmd),
}

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Render(c) => render::run(c),
        Command::Info(c) => info::run(c),
        Command::Bench(c) => bench::run(c),
        Command::Compare(c) => compare::run(c),
        Command::Encode(c) => encode::run(c),
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("voxray: error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
