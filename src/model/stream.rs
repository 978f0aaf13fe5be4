//! The model fed one frame at a time: [`ModelStream`] holds what the
//! windows still need (their frames' pyramids and cameras, the queries'
//! track features, the results of frames not yet final) and hands back
//! each frame's results once no later window can change them.
//!
//! The offline passes are this stream fed the whole video and finished, so
//! the online and offline answers are the same computation.

use std::ops::Deref;
use std::sync::Arc;

use kernels::gemm::Precision;

use super::offline::WholeStream;
use super::windowing::WindowStream;
use super::{Model, Observer};
use crate::config::Family;
use crate::error::Result;
use crate::geometry::PinholeCamera;

/// What a stream tracks, at the model's resolution.
pub(crate) struct StreamSpec {
    pub views: usize,
    /// Frame height and width in pixels (divisible by the stride).
    pub height: usize,
    pub width: usize,
    /// `[V][N][3]` queries (t, x, y), x and y in pixels.
    pub queries: Vec<f32>,
    pub points: usize,
    pub iters: usize,
    pub precision: Precision,
}

/// The results of one frame, final.
pub(crate) struct FrameOutput {
    pub frame: usize,
    /// `[V][N][2]` (x, y) pixels.
    pub tracks: Vec<f32>,
    /// `[V][N]` logits.
    pub vis_logits: Vec<f32>,
    pub conf_logits: Vec<f32>,
}

impl FrameOutput {
    pub(super) fn zeros(frame: usize, views: usize, points: usize) -> Self {
        Self {
            frame,
            tracks: vec![0.0; views * points * 2],
            vis_logits: vec![0.0; views * points],
            conf_logits: vec![0.0; views * points],
        }
    }
}

/// One model's stream: sliding windows (MV-TAP) or the whole video as one
/// window (CoTracker3 offline, whose results all become final at `finish`).
pub(crate) enum ModelStream<'m> {
    Windows(WindowStream<'m>),
    Whole(WholeStream<'m>),
}

/// The model a stream runs: borrowed (the offline passes, which end
/// before their caller returns) or shared (an online stream that outlives
/// the tracker it was opened from, e.g. one a binding holds).
pub(crate) enum ModelRef<'m> {
    Borrowed(&'m Model),
    Shared(Arc<Model>),
}

impl Deref for ModelRef<'_> {
    type Target = Model;
    fn deref(&self) -> &Model {
        match self {
            ModelRef::Borrowed(m) => m,
            ModelRef::Shared(m) => m,
        }
    }
}

impl<'m> ModelStream<'m> {
    /// A stream of `model` over `spec`'s queries.
    pub(crate) fn new(model: ModelRef<'m>, spec: StreamSpec) -> Self {
        match model.config.family {
            Family::Mvtap => ModelStream::Windows(WindowStream::new(model, spec)),
            Family::Cotracker3Offline => ModelStream::Whole(WholeStream::new(model, spec)),
        }
    }

    /// Takes frame `t` (the next one) of every view as `[H][W][3]` values in
    /// 0..=255, with its `[V]` cameras when the model uses them; returns the
    /// frames that became final.
    pub(crate) fn push(
        &mut self,
        frames: Vec<Vec<f32>>,
        cameras: Option<Vec<PinholeCamera>>,
        obs: &mut dyn Observer,
    ) -> Result<Vec<FrameOutput>> {
        match self {
            ModelStream::Windows(s) => s.push(frames, cameras, obs),
            ModelStream::Whole(s) => {
                s.push(frames, obs);
                Ok(Vec::new())
            }
        }
    }

    /// Runs what is left with the offline padding rule; returns every frame
    /// not returned yet.
    pub(crate) fn finish(&mut self, obs: &mut dyn Observer) -> Result<Vec<FrameOutput>> {
        match self {
            ModelStream::Windows(s) => s.finish(obs),
            ModelStream::Whole(s) => s.finish(obs),
        }
    }

    /// Whether queries may still be added (their presence changes every
    /// window they take part in, so only before the first one runs); when
    /// not, the frame whose push ran the first window.
    pub(crate) fn first_window_frame(&self) -> Option<usize> {
        match self {
            ModelStream::Windows(s) => s.first_window_frame(),
            ModelStream::Whole(_) => None,
        }
    }

    /// Appends `[V][M][3]` queries to every view's (model pixels); callers
    /// check [`ModelStream::first_window_frame`] first.
    pub(crate) fn add_queries(&mut self, queries: &[f32], added: usize) {
        let (q, n, v) = match self {
            ModelStream::Windows(s) => s.queries_mut(),
            ModelStream::Whole(s) => s.queries_mut(),
        };
        *q = merge_queries(q, *n, queries, added, v);
        *n += added;
        if let ModelStream::Windows(s) = self {
            s.reset_track_features();
        }
    }
}

/// `[V][N+M][3]` from `[V][N][3]` and `[V][M][3]`.
fn merge_queries(old: &[f32], n: usize, new: &[f32], m: usize, views: usize) -> Vec<f32> {
    let mut out = Vec::with_capacity(views * (n + m) * 3);
    for v in 0..views {
        out.extend_from_slice(&old[v * n * 3..(v + 1) * n * 3]);
        out.extend_from_slice(&new[v * m * 3..(v + 1) * m * 3]);
    }
    out
}
