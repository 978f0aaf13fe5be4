//! A progress bar on stderr for long runs (frames encoded, windows done).

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use mvtap::model::{Observer, Progress};

/// Observer that drives an indicatif bar; hidden when `quiet`.
pub struct Bar {
    bar: ProgressBar,
    windows: u64,
}

impl Bar {
    /// A bar over `frames` encoder calls (the bar appears only for runs that
    /// last longer than a moment: indicatif draws after its first tick).
    pub fn new(frames: u64, quiet: bool) -> Self {
        let bar = ProgressBar::with_draw_target(
            Some(frames),
            if quiet {
                ProgressDrawTarget::hidden()
            } else {
                ProgressDrawTarget::stderr_with_hz(4)
            },
        );
        bar.set_style(
            ProgressStyle::with_template(
                "{spinner} {elapsed_precise} [{bar:30}] {pos}/{len} frames encoded, {msg}",
            )
            .expect("valid template")
            .progress_chars("=> "),
        );
        bar.set_message("0 windows done");
        Self { bar, windows: 0 }
    }

    pub fn finish(&self) {
        self.bar.finish_and_clear();
    }
}

impl Observer for Bar {
    fn progress(&mut self, event: Progress) {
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
