//! Ctrl-C (and SIGTERM, SIGHUP) for the command line. A signal ends the
//! process at once with status 130 — except while an output is being
//! written, which is finished first: outputs are written to a temporary
//! file and renamed into place whole (`mvtap::io::output`), so an
//! interrupted run leaves no partial file, no temporary file, and the
//! result of an earlier run untouched. `--online` treats the first signal
//! as the end of its stream (the frames so far are finished and written);
//! a second one ends it at once.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Mutex;

/// The exit status of a run ended by a signal (128 + SIGINT, as shells
/// report it).
pub const EXIT_STATUS: i32 = 130;

static REQUESTED: AtomicBool = AtomicBool::new(false);
static STREAMING: AtomicBool = AtomicBool::new(false);
/// Held while an output is written; the handler waits for it.
static WRITING: Mutex<()> = Mutex::new(());

/// Installs the handler (once, at start-up). Where it cannot be installed,
/// signals keep their default action.
pub fn install() {
    let _ = ctrlc::set_handler(|| {
        let again = REQUESTED.swap(true, Ordering::SeqCst);
        if STREAMING.load(Ordering::SeqCst) && !again {
            return;
        }
        let _finished = WRITING.lock().unwrap_or_else(|e| e.into_inner());
        eprintln!("mvtap: interrupted");
        std::process::exit(EXIT_STATUS);
    });
}

/// Runs `write` (one output's whole write) to its end even if a signal
/// arrives meanwhile; the process then ends.
pub fn writing<T>(write: impl FnOnce() -> T) -> T {
    let _held = WRITING.lock().unwrap_or_else(|e| e.into_inner());
    write()
}

/// From now on the first signal only asks the stream to end
/// ([`requested`]).
pub fn end_streams_on_signal() {
    STREAMING.store(true, Ordering::SeqCst);
}

/// Whether a signal asked the stream to end.
pub fn requested() -> bool {
    REQUESTED.load(Ordering::SeqCst)
}
