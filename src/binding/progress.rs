//! Progress as (done, total) with the total known from the first event.

use crate::tracker::{Observer, Progress as Event};

/// How far a run is: `done` of `total` units (`done <= total`). The
/// learned models count one unit per encoded frame of each view and one
/// per window (times two with the backward pass); trackers that report
/// nothing of their own count `0 of 1` and `1 of 1`. The first event has
/// `done == 0`, the last `done == total`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Progress {
    /// Units done.
    pub done: u64,
    /// Units in the whole run.
    pub total: u64,
}

/// Turns the trackers' events into [`Progress`] for a caller's callback,
/// which returns `true` to cancel the run.
pub(super) struct Reporter<'a> {
    callback: &'a mut dyn FnMut(Progress) -> bool,
    done: u64,
    total: u64,
    cancel: bool,
}

impl<'a> Reporter<'a> {
    pub(super) fn new(total: u64, callback: &'a mut dyn FnMut(Progress) -> bool) -> Self {
        let mut reporter = Self {
            callback,
            done: 0,
            total: total.max(1),
            cancel: false,
        };
        reporter.report();
        reporter
    }

    fn report(&mut self) {
        if !self.cancel {
            self.cancel = (self.callback)(Progress {
                done: self.done.min(self.total),
                total: self.total,
            });
        }
    }

    /// Reports the end of the run unless the last event already did.
    pub(super) fn finish(&mut self) {
        if self.done < self.total {
            self.done = self.total;
            self.report();
        }
    }
}

impl Observer for Reporter<'_> {
    fn progress(&mut self, _event: Event) {
        self.done = self.done.saturating_add(1);
        self.report();
    }
    fn cancelled(&self) -> bool {
        self.cancel
    }
}
