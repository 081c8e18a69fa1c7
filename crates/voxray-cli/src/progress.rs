//! Progress bars on stderr, shown only when stderr is a terminal and the work has taken over a second.

use std::io::IsTerminal;
use std::sync::OnceLock;
use std::time::{Duration, Instant};

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

/// A progress bar that stays hidden for the first second and off terminals.
pub struct Progress {
    bar: ProgressBar,
    start: Instant,
    shown: OnceLock<()>,
    tty: bool,
}

impl Progress {
    /// A bar over `total` units, labelled `message`.
    pub fn new(total: u64, message: &str) -> Progress {
        let bar = ProgressBar::with_draw_target(Some(total), ProgressDrawTarget::hidden());
        if let Ok(style) = ProgressStyle::with_template("{msg:>10} [{bar:40}] {pos}/{len} ({eta} left)") {
            bar.set_style(style.progress_chars("=> "));
        }
        bar.set_message(message.to_string());
        Progress { bar, start: Instant::now(), shown: OnceLock::new(), tty: std::io::stderr().is_terminal() }
    }

    /// Sets the position (callable from any thread).
    pub fn set(&self, pos: u64) {
        if self.tty && self.start.elapsed() > Duration::from_secs(1) {
            self.shown.get_or_init(|| self.bar.set_draw_target(ProgressDrawTarget::stderr()));
        }
        self.bar.set_position(pos);
    }

    /// Sets position and length together (for callbacks that report `done, total`).
    pub fn update(&self, done: usize, total: usize) {
        self.bar.set_length(total as u64);
        self.set(done as u64);
    }

    /// Removes the bar.
    pub fn finish(&self) {
        self.bar.finish_and_clear();
    }
}
