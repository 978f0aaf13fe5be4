//! A progress bar on stderr for long runs (frames encoded, windows done).

use std::time::{Duration, Instant};

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use mvtap::tracker::{Observer, Progress};

/// How long a run must last before the bar appears.
const SHOW_AFTER: Duration = Duration::from_millis(700);

/// Observer that drives an indicatif bar; never shown when `quiet`, and
/// only after the run has lasted a moment otherwise.
pub struct Bar {
    bar: ProgressBar,
    windows: u64,
    started: Instant,
    quiet: bool,
    shown: bool,
}

impl Bar {
    /// A bar over `frames` encoder calls.
    pub fn new(frames: u64, quiet: bool) -> Self {
        let bar = ProgressBar::with_draw_target(Some(frames), ProgressDrawTarget::hidden());
        bar.set_style(
            ProgressStyle::with_template(
                "{spinner} {elapsed_precise} [{bar:30}] {pos}/{len} frames encoded, {msg}",
            )
            .expect("valid template")
            .progress_chars("=> "),
        );
        bar.set_message("0 windows done");
        Self {
            bar,
            windows: 0,
            started: Instant::now(),
            quiet,
            shown: false,
        }
    }

    pub fn finish(&self) {
        self.bar.finish_and_clear();
    }
}

impl Observer for Bar {
    fn progress(&mut self, event: Progress) {
        if !self.quiet && !self.shown && self.started.elapsed() > SHOW_AFTER {
            self.bar
                .set_draw_target(ProgressDrawTarget::stderr_with_hz(4));
            self.shown = true;
        }
        match event {
            Progress::FrameEncoded => self.bar.inc(1),
            Progress::WindowDone { total } => {
                self.windows += 1;
                self.bar
                    .set_message(format!("{}/{total} windows done", self.windows));
            }
        }
    }
}
