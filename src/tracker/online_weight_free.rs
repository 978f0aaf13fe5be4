//! The weight-free tracker online: Lucas-Kanade's forward pass one frame
//! at a time ([`crate::klt`]), and with cameras the per-frame
//! triangulation and the occlusion model's causal filter
//! ([`crate::occlusion`]'s causal stage). Every frame is final as soon as
//! it is pushed (no delay: nothing later changes it), so
//! [`OnlineSession::finish`] returns no frames.
//!
//! What the offline tracker does and this one cannot (docs/online.md):
//! track a point backwards from its query frame (earlier frames keep the
//! query's position, visibility 0), propagate a point in time from its
//! neighbours' motion, smooth the occlusion state with later frames, and
//! fit the hidden points' trajectory to later frames.

use super::online::{
    validate_setup, FinalFrame, FrameCameras, OnlineCameras, OnlineEngine, OnlineSession,
    OnlineSetup,
};
use crate::error::{Error, OnlineError, Result};
use crate::geometry::refine::RefineParams;
use crate::geometry::SceneCameras;
use crate::klt::{KltForward, KltParams};
use crate::model::Observer;
use crate::occlusion::causal::CausalOcclusion;
use crate::occlusion::OcclusionModel;
use crate::scene::{Scene, Tracks};

use super::{check_cancel, PointTracker, TrackOptions};

/// What the online weight-free tracker runs after Lucas-Kanade.
pub(super) enum Stage<'a> {
    /// Nothing: each view on its own (no cameras).
    PerView,
    /// Triangulation and the occlusion model (cameras needed).
    Occluded {
        /// Triangulation settings.
        refine: &'a RefineParams,
        /// The occlusion model.
        model: &'a OcclusionModel,
    },
}

/// Opens the online session of the weight-free tracker with `klt` and `stage`.
pub(super) fn open<'a>(
    klt: &KltParams,
    stage: Stage<'_>,
    setup: OnlineSetup,
) -> Result<OnlineSession<'a>> {
    let engine = engine(klt, stage, &setup)?;
    Ok(OnlineSession::new(&setup, Box::new(engine)))
}

/// The engine of [`open`]'s session (after checking the setup).
fn engine(klt: &KltParams, stage: Stage<'_>, setup: &OnlineSetup) -> Result<WeightFreeEngine> {
    validate_setup(setup)?;
    let (v, h, w, n) = (setup.views, setup.height, setup.width, setup.points);
    let lk = KltForward::new(klt, v, h, w, n, &setup.queries)?;
    let occlusion = match stage {
        Stage::PerView => None,
        Stage::Occluded { refine, model } => {
            let fixed = match &setup.cameras {
                OnlineCameras::None => {
                    return Err(Error::Input(
                        "the weight-free tracker with triangulation and the occlusion model needs cameras: the online setup has none"
                            .into(),
                    ))
                }
                OnlineCameras::Fixed(c) => Some(cameras(c, v)?),
                OnlineCameras::PerFrame => None,
            };
            let stage =
                CausalOcclusion::new(model, refine, klt.window / 2, (v, h, w), n, &setup.queries)?;
            Some((stage, fixed))
        }
    };
    Ok(WeightFreeEngine {
        lk,
        occlusion,
        queries: setup.queries.clone(),
        views: v,
    })
}

/// One frame's `[V]` cameras as the one-frame [`SceneCameras`].
fn cameras(c: &FrameCameras, views: usize) -> Result<SceneCameras> {
    let mut cams = SceneCameras::from_arrays(&c.intrinsics, &c.extrinsics, views, 1)?;
    if let Some(d) = &c.distortion {
        cams.set_distortion(d)?;
    }
    Ok(cams)
}

/// The engine behind a weight-free [`OnlineSession`].
pub(crate) struct WeightFreeEngine {
    lk: KltForward,
    /// The occlusion stage and the fixed cameras (`None`: per frame).
    occlusion: Option<(CausalOcclusion, Option<SceneCameras>)>,
    /// `[V][N]` (t, x, y) queries.
    queries: Vec<f32>,
    views: usize,
}

impl WeightFreeEngine {
    /// Pyramids held by Lucas-Kanade (the current frame's and the
    /// anchors') and the occlusion stage's trajectory samples.
    #[cfg(test)]
    fn held(&self) -> (usize, usize) {
        let samples = self.occlusion.as_ref().map_or(0, |(s, _)| s.samples_held());
        (self.lk.held_frames(), samples)
    }

    fn to_final(&self, frame: usize, tracks: Tracks) -> FinalFrame {
        FinalFrame {
            frame,
            views: self.views,
            points: tracks.points,
            tracks: tracks.tracks,
            visibility: tracks.visibility,
            confidence: tracks.confidence,
        }
    }
}

impl OnlineEngine for WeightFreeEngine {
    fn push(
        &mut self,
        frames: &[&[u8]],
        cameras_now: Option<&FrameCameras>,
        obs: &mut dyn Observer,
    ) -> Result<Vec<FinalFrame>> {
        check_cancel(obs)?;
        let f = self.lk.frames_pushed();
        // The cameras first: a bad frame of cameras pushes nothing.
        let per_frame = match cameras_now {
            Some(c) => Some(cameras(c, self.views)?),
            None => None,
        };
        let (lk, evidence) = self.lk.push(frames);
        let tracks = match &mut self.occlusion {
            None => lk,
            Some((stage, fixed)) => {
                let cams = per_frame
                    .as_ref()
                    .or(fixed.as_ref())
                    .expect("the session checked that cameras come with every frame");
                let grey: Vec<&[f32]> = (0..self.views)
                    .map(|v| self.lk.grey(v, f).expect("the latest frame is held"))
                    .collect();
                stage.frame(f, &self.queries, &lk, &evidence, &grey, cams)?
            }
        };
        Ok(vec![self.to_final(f, tracks)])
    }

    fn add_queries(&mut self, queries: &[f32], added: usize) -> Result<()> {
        let pushed = self.lk.frames_pushed();
        if let Some(q) = queries
            .chunks_exact(3)
            .find(|q| (q[0].trunc() as usize) < pushed)
        {
            return Err(OnlineError::QueryFramePassed {
                query_frame: q[0].trunc() as usize,
                pushed,
            }
            .into());
        }
        let (v, n) = (self.views, self.lk.points());
        let mut all = Vec::with_capacity(3 * v * (n + added));
        for view in 0..v {
            all.extend_from_slice(&self.queries[3 * view * n..3 * (view + 1) * n]);
            all.extend_from_slice(&queries[3 * view * added..3 * (view + 1) * added]);
        }
        self.queries = all;
        self.lk.add_queries(queries, added);
        if let Some((stage, _)) = &mut self.occlusion {
            stage.add_queries(queries, added);
        }
        Ok(())
    }

    fn finish(&mut self, obs: &mut dyn Observer) -> Result<Vec<FinalFrame>> {
        check_cancel(obs)?;
        // Every frame was final when it was pushed.
        Ok(Vec::new())
    }
}

/// Runs `tracker`'s online session over a whole scene, as a live rig would
/// feed it (frame by frame, the scene's cameras per frame), and gathers
/// the final frames into `(V, T, N)` tracks: what `mvtap quality --online`
/// scores beside the offline `track`.
pub fn replay_online<T: PointTracker + ?Sized>(
    tracker: &T,
    scene: &Scene<'_>,
    options: &TrackOptions,
) -> Result<Tracks> {
    scene.validate()?;
    let (v, t, n) = (scene.views, scene.frames, scene.points);
    let has_cameras = scene.has_cameras();
    let setup = OnlineSetup {
        views: v,
        height: scene.height,
        width: scene.width,
        points: n,
        queries: scene.queries.clone(),
        cameras: if has_cameras {
            OnlineCameras::PerFrame
        } else {
            OnlineCameras::None
        },
    };
    let mut session = tracker.online(setup, options)?;
    let mut out = Tracks::zeros(v, t, n);
    let mut place = |fr: FinalFrame| {
        for view in 0..v {
            for p in 0..n {
                let (i, j) = (out.index(view, fr.frame, p), view * n + p);
                out.tracks[2 * i] = fr.tracks[2 * j];
                out.tracks[2 * i + 1] = fr.tracks[2 * j + 1];
                out.visibility[i] = fr.visibility[j];
                out.confidence[i] = fr.confidence[j];
            }
        }
    };
    for f in 0..t {
        let frames: Vec<_> = (0..v)
            .map(|view| scene.frame(view, f))
            .collect::<Result<_>>()?;
        let refs: Vec<&[u8]> = frames.iter().map(|c| c.as_ref()).collect();
        let cams = has_cameras.then(|| frame_cameras(scene, f));
        for fr in session.push(&refs, cams.as_ref())? {
            place(fr);
        }
    }
    for fr in session.finish()? {
        place(fr);
    }
    Ok(out)
}

/// Frame `f`'s `[V]` cameras of a scene with cameras.
fn frame_cameras(scene: &Scene<'_>, f: usize) -> FrameCameras {
    let (v, t) = (scene.views, scene.frames);
    let pick = |a: &[f32], k: usize| -> Vec<f32> {
        (0..v)
            .flat_map(|view| {
                a[(view * t + f) * k..(view * t + f + 1) * k]
                    .iter()
                    .copied()
            })
            .collect()
    };
    FrameCameras {
        intrinsics: pick(scene.intrinsics.as_deref().unwrap_or_default(), 9),
        extrinsics: pick(scene.extrinsics.as_deref().unwrap_or_default(), 16),
        distortion: scene.distortion.as_deref().map(|d| pick(d, 5)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::trajectory::HiddenParams;
    use crate::model::NoObserver;
    use crate::synth::{generate, SynthParams};

    /// Memory is flat in the stream's length: over 200 pushes (a 24-frame
    /// clip played forwards and backwards, so points stay in the frame and
    /// some are hidden for long stretches) the pyramids held never exceed
    /// the current frame's plus one anchor per (view, point), and the
    /// trajectory samples the fit's window per point; the tracker's
    /// per-point state keeps its size.
    #[test]
    fn memory_stays_flat_over_200_pushes() {
        let s = generate(&SynthParams {
            seed: 4242,
            views: 3,
            frames: 24,
            height: 64,
            width: 80,
            points: 12,
            supersample: 1,
            ..SynthParams::default()
        })
        .unwrap();
        let sc = s.scene();
        let (v, t, n) = (sc.views, sc.frames, sc.points);
        // Every query at frame 0 (the stream starts there).
        let mut queries = sc.queries.clone();
        for q in queries.chunks_exact_mut(3) {
            q[0] = 0.0;
        }
        let k = sc.intrinsics.as_ref().unwrap();
        let e = sc.extrinsics.as_ref().unwrap();
        let pick = |a: &[f32], len: usize| -> Vec<f32> {
            (0..v)
                .flat_map(|view| a[view * t * len..view * t * len + len].to_vec())
                .collect()
        };
        let setup = OnlineSetup {
            views: v,
            height: sc.height,
            width: sc.width,
            points: n,
            queries,
            cameras: OnlineCameras::Fixed(FrameCameras {
                intrinsics: pick(k, 9),
                extrinsics: pick(e, 16),
                distortion: None,
            }),
        };
        let refine = RefineParams::default();
        let model = OcclusionModel::fitted();
        let stage = Stage::Occluded {
            refine: &refine,
            model: &model,
        };
        let mut engine = engine(&KltParams::default(), stage, &setup).unwrap();
        let window = HiddenParams::default().trajectory.half_window + 1;
        let mut most = (0, 0);
        for push in 0..200 {
            // 0, 1, ..., 23, 22, ..., 1, 0, 1, ...
            let phase = push % (2 * (t - 1));
            let f = if phase < t {
                phase
            } else {
                2 * (t - 1) - phase
            };
            let frames: Vec<&[u8]> = (0..v).map(|view| s.frame(view, f)).collect();
            let out = engine.push(&frames, None, &mut NoObserver).unwrap();
            assert_eq!(out.len(), 1);
            assert_eq!(out[0].frame, push);
            assert_eq!(out[0].tracks.len(), v * n * 2);
            let (pyramids, samples) = engine.held();
            assert!(pyramids <= v * (n + 1), "push {push}: {pyramids} pyramids");
            assert!(samples <= n * window, "push {push}: {samples} samples");
            most = (most.0.max(pyramids), most.1.max(samples));
        }
        assert!(most.0 >= v, "the current frame is held");
        assert_eq!(most.1, n * window, "the window fills and stays full");
        assert!(engine.finish(&mut NoObserver).unwrap().is_empty());
    }
}
