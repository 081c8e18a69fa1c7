//! `voxray`: fast volume rendering from the command line.
//!
//! The binary only wires the library crates together: `voxray-io` reads volumes and writes images,
//! `voxray-core` classifies and renders.

/// Writes a line to standard output. A write error (a closed pipe, a full disk) comes back as a
/// [`StdoutError`] for `?`, never a panic.
macro_rules! out {
    ($($t:tt)*) => {{
        use std::io::Write as _;
        writeln!(std::io::stdout(), $($t)*).map_err($crate::StdoutError)
    }};
}

/// Writes a line to standard error, ignoring a closed or full stderr (there is nowhere left to say
/// so).
macro_rules! note {
    ($($t:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stderr(), $($t)*);
    }};
}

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

/// Standard output could not be written.
#[derive(Debug)]
pub struct StdoutError(std::io::Error);

impl std::fmt::Display for StdoutError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "cannot write to standard output: {}", self.0)
    }
}

impl std::error::Error for StdoutError {}

/// The status of a run that stopped because its standard output was closed (128 + SIGPIPE, as a
/// shell reports a program a closed pipe ended).
const CLOSED_STDOUT: u8 = 141;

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
        // The reader went away (`voxray info … | head -1`): nothing more to say, to anyone.
        Err(e) if e.downcast_ref::<StdoutError>().is_some_and(|s| s.0.kind() == std::io::ErrorKind::BrokenPipe) => {
            std::process::ExitCode::from(CLOSED_STDOUT)
        }
        Err(e) => {
            note!("voxray: error: {}", message(&e));
            std::process::ExitCode::FAILURE
        }
    }
}

/// The error and its causes, joined by `: `, leaving out a cause whose text the message already
/// holds (many errors print their cause themselves: it would otherwise appear twice).
fn message(e: &anyhow::Error) -> String {
    let mut text = String::new();
    for cause in e.chain() {
        let part = cause.to_string();
        if text.contains(&part) {
            continue;
        }
        if !text.is_empty() {
            text.push_str(": ");
        }
        text.push_str(&part);
    }
    text
}
