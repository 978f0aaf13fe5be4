//! The learned trackers online: the model's stream (the same one the
//! offline `track` runs) behind an [`OnlineSession`], with the tracker's
//! resizing, camera scaling and mapping back applied per frame exactly as
//! `track` applies them to the whole clip.

use super::learned::{
    model_frame_values, probabilities, scene_cameras, tracks_to_scene, ModelFrame, Tracker,
};
use super::online::{
    validate_setup, FinalFrame, FrameCameras, OnlineCameras, OnlineEngine, OnlineSession,
    OnlineSetup,
};
use super::TrackOptions;
use crate::error::{Error, OnlineError, Result};
use crate::geometry::PinholeCamera;
use crate::model::stream::{FrameOutput, ModelRef, ModelStream, StreamSpec};
use crate::model::Observer;

/// Opens `tracker`'s online session.
pub(super) fn open(
    tracker: &Tracker,
    setup: OnlineSetup,
    options: &TrackOptions,
) -> Result<OnlineSession<'static>> {
    validate_setup(&setup)?;
    let frame = tracker.model_frame(setup.height, setup.width, options)?;
    let uses_camera = tracker.config().uses_camera();
    let fixed = match &setup.cameras {
        OnlineCameras::None if uses_camera => {
            return Err(Error::Input(
                "this MV-TAP model uses the camera embedding: the online setup needs cameras"
                    .into(),
            ))
        }
        OnlineCameras::Fixed(c) if uses_camera => Some(cameras(c, &frame)),
        _ => None,
    };
    let mut queries = setup.queries.clone();
    scale_queries(&mut queries, &frame);
    // The stream holds the network (shared), so the session borrows nothing.
    let stream = ModelStream::new(
        ModelRef::Shared(tracker.shared_model()),
        StreamSpec {
            views: setup.views,
            height: frame.height,
            width: frame.width,
            queries,
            points: setup.points,
            iters: options.iters,
            precision: options.precision,
        },
    );
    let engine = LearnedEngine {
        stream,
        frame,
        uses_camera,
        fixed,
        src_height: setup.height,
        src_width: setup.width,
        views: setup.views,
    };
    Ok(OnlineSession::new(&setup, Box::new(engine)))
}

struct LearnedEngine {
    stream: ModelStream<'static>,
    frame: ModelFrame,
    uses_camera: bool,
    /// The setup's cameras at the model's resolution, when fixed.
    fixed: Option<Vec<PinholeCamera>>,
    src_height: usize,
    src_width: usize,
    views: usize,
}

/// `[V]` cameras scaled to the model's resolution, as `track` scales a
/// scene's.
fn cameras(c: &FrameCameras, frame: &ModelFrame) -> Vec<PinholeCamera> {
    scene_cameras(
        &c.intrinsics,
        &c.extrinsics,
        c.distortion.as_deref(),
        frame.sx,
        frame.sy,
    )
}

/// Query pixels to the model's, as `track` scales them.
fn scale_queries(queries: &mut [f32], frame: &ModelFrame) {
    for q in queries.chunks_exact_mut(3) {
        q[1] = (q[1] as f64 * frame.sx) as f32;
        q[2] = (q[2] as f64 * frame.sy) as f32;
    }
}

impl LearnedEngine {
    fn to_final(&self, out: Vec<FrameOutput>) -> Vec<FinalFrame> {
        out.into_iter()
            .map(|mut r| {
                tracks_to_scene(&mut r.tracks, self.frame.sx, self.frame.sy);
                FinalFrame {
                    frame: r.frame,
                    views: self.views,
                    points: r.vis_logits.len() / self.views,
                    tracks: r.tracks,
                    visibility: probabilities(&r.vis_logits),
                    confidence: probabilities(&r.conf_logits),
                }
            })
            .collect()
    }
}

impl OnlineEngine for LearnedEngine {
    fn push(
        &mut self,
        frames: &[&[u8]],
        cameras_now: Option<&FrameCameras>,
        obs: &mut dyn Observer,
    ) -> Result<Vec<FinalFrame>> {
        super::check_cancel(obs)?;
        let (h, w) = (self.frame.height, self.frame.width);
        let values = frames
            .iter()
            .map(|f| {
                let mut out = vec![0f32; h * w * 3];
                model_frame_values(f, self.src_height, self.src_width, h, w, &mut out);
                out
            })
            .collect();
        let cams = if !self.uses_camera {
            None
        } else if let Some(c) = cameras_now {
            Some(cameras(c, &self.frame))
        } else {
            self.fixed.clone()
        };
        let out = self.stream.push(values, cams, obs)?;
        Ok(self.to_final(out))
    }

    fn add_queries(&mut self, queries: &[f32], added: usize) -> Result<()> {
        if let Some(first_window_frame) = self.stream.first_window_frame() {
            return Err(OnlineError::LateQuery { first_window_frame }.into());
        }
        let mut q = queries.to_vec();
        scale_queries(&mut q, &self.frame);
        self.stream.add_queries(&q, added);
        Ok(())
    }

    fn finish(&mut self, obs: &mut dyn Observer) -> Result<Vec<FinalFrame>> {
        let out = self.stream.finish(obs)?;
        super::check_cancel(obs)?;
        Ok(self.to_final(out))
    }
}
