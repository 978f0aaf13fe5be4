//! Tracking with no weights: pyramidal Lucas-Kanade in each view.
//!
//! Each query is tracked from its frame forwards to the last frame and
//! backwards to the first. Every step solves inverse-compositional LK
//! (`lucas_kanade::track`) from the point's *anchor* — the last frame
//! where it was confidently visible — into the next frame, starting from a
//! constant-velocity prediction. A step is visible when
//! * the forward-backward check passes: tracking the result back into the
//!   anchor frame lands within [`KltParams::fb_threshold`] pixels of the
//!   anchor, and
//! * the appearance matches: the normalised cross-correlation of the
//!   result's patch with the anchor's patch is at least
//!   [`KltParams::ncc_threshold`] and with the query's patch at least
//!   [`KltParams::query_ncc_threshold`].
//!
//! A step that fails these checks is solved again with a smaller window
//! ([`KltParams::retry_radius`]) and checked on patches of that size, with
//! a stricter NCC against the anchor, for points whose full window is
//! mostly a background that moves differently (near an object's
//! silhouette, on a thin object).
//!
//! Visible steps move the anchor; occluded ones keep it, so the point is
//! re-acquired when it reappears near its predicted position. The
//! prediction coasts with a damped velocity while occluded.
//!
//! Outputs follow [`Tracks`]: visibility is 1 or 0; confidence is in
//! [0.8, 1] for visible steps (higher with better appearance) and in
//! [0, 0.3] for occluded ones, so `visibility * confidence > 0.6` equals
//! the visibility decision. A view where a point is not queried (query
//! frame = T) gets visibility and confidence 0 and the query's (x, y).
//!
//! [`track_klt_windowed`] interleaves tracking with a correction of each
//! window of frames (the multi-view triangulation of
//! [`crate::geometry::refine`]): corrected positions of occluded points
//! re-seed the tracker for the next window.
//!
//! Online (the weight-free tracker's online stream) the forward pass runs
//! one frame at a time with the same steps (`KltForward`); there is no
//! backward pass.

pub mod appearance;
pub(crate) mod lucas_kanade;
pub(crate) mod pyramid;

use kernels::lk::sample_patch;

use crate::error::{Error, Result};
use crate::scene::{Scene, Tracks};
use appearance::ncc_with_noise;
use lucas_kanade::{track, LkScratch, LkSettings};
use pyramid::Pyramid;

/// Parameters of the Lucas-Kanade tracker. Pixels are level-0 pixels.
#[derive(Debug, Clone, PartialEq)]
pub struct KltParams {
    /// Window side in pixels (odd, at least 3): the patch matched at every
    /// pyramid level and the patch the appearance checks compare.
    pub window: usize,
    /// Pyramid levels (at least 1); each coarser level halves the size and
    /// doubles the motion LK can capture (about `window / 2 * 2^(levels-1)`
    /// pixels per frame).
    pub levels: usize,
    /// Most Gauss-Newton iterations per level.
    pub iterations: usize,
    /// Convergence: stop a level when the update is below this (pixels).
    pub epsilon: f32,
    /// Forward-backward threshold in pixels: a step whose back-tracked
    /// position misses the anchor by more is occluded.
    pub fb_threshold: f32,
    /// Least NCC of the tracked patch with the anchor's patch for a visible step.
    pub ncc_threshold: f32,
    /// Least NCC of the tracked patch with the query's patch for a visible step.
    pub query_ncc_threshold: f32,
    /// Smallest eigenvalue of the per-pixel structure tensor (intensities
    /// in [0, 1]) for a trackable patch; flatter patches are occluded.
    pub min_eigen: f32,
    /// Velocity damping per occluded frame, in [0, 1] (0: hold the last
    /// position, 1: constant velocity).
    pub coast_damping: f32,
    /// Gain compensation: each warped patch is mapped onto the template's
    /// mean and contrast before the residual, so that exposure changes and
    /// flicker (a gain, not only an offset) do not bias the solve.
    pub gain_compensation: bool,
    /// The appearance checks (NCC with the anchor's and the query's
    /// patch) divide out the attenuation by each frame's estimated sensor
    /// noise ([`appearance::ncc_with_noise`]); the occlusion model's NCC
    /// features do the same.
    pub noise_aware_ncc: bool,
    /// Robust solve: each Gauss-Newton step down-weights the patch pixels
    /// whose residual is an outlier (Tukey's biweight on the residual over
    /// its median absolute deviation), so a shadow edge, a highlight or an
    /// occluder covering part of the window does not drag the estimate.
    pub robust: bool,
    /// Boundary retry (0: off): a step that fails the checks is solved
    /// again, from the same prediction, with a window of `2 retry_radius +
    /// 1` pixels, and checked on patches of that size. A point near an
    /// object's silhouette sees mostly the background in the full window,
    /// which moves differently; the small window sees the object. The
    /// retry's answer must lie within the window's radius of the
    /// prediction and pass [`KltParams::retry_ncc_threshold`]. No retry
    /// runs unless it is smaller than the window's radius.
    pub retry_radius: usize,
    /// Least NCC of the retry's patch with the anchor's patch (in [-1, 1]),
    /// stricter than [`KltParams::ncc_threshold`]: 49 pixels of a smooth
    /// texture correlate by chance more easily than 225. At 0.8 the retry
    /// passed on the edges of the smooth occluders of
    /// `tests/triangulate.rs`, which the triangulation then trusted.
    pub retry_ncc_threshold: f32,
}

impl Default for KltParams {
    fn default() -> Self {
        Self {
            window: 15,
            levels: 3,
            iterations: 20,
            epsilon: 0.01,
            fb_threshold: 1.0,
            ncc_threshold: 0.8,
            query_ncc_threshold: 0.5,
            min_eigen: 1e-5,
            coast_damping: 0.8,
            gain_compensation: true,
            noise_aware_ncc: true,
            robust: true,
            retry_radius: 3,
            retry_ncc_threshold: 0.9,
        }
    }
}

impl KltParams {
    /// Checks the window against the frames: a window larger than the
    /// frame's shorter side has nothing to track (and its cost grows with
    /// its area).
    pub fn check_frame(&self, height: usize, width: usize) -> Result<()> {
        let side = height.min(width);
        if self.window > side {
            return Err(Error::Input(format!(
                "klt: the window ({} px) is larger than the {width}x{height} frames: it must be at most {side} (odd)",
                self.window
            )));
        }
        Ok(())
    }

    /// Checks the ranges; errors are [`Error::Input`].
    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(Error::Input(format!("klt: {m}")));
        if self.window < 3 || self.window.is_multiple_of(2) {
            return bad(format!(
                "window must be odd and at least 3, got {}",
                self.window
            ));
        }
        if self.levels == 0 || self.levels > 8 {
            return bad(format!("levels must be in 1..=8, got {}", self.levels));
        }
        if self.iterations == 0 {
            return bad("iterations must be at least 1".into());
        }
        let finite_pos = |x: f32| x.is_finite() && x > 0.0;
        if !(finite_pos(self.epsilon)
            && finite_pos(self.fb_threshold)
            && self.min_eigen.is_finite()
            && self.min_eigen >= 0.0)
        {
            return bad("epsilon and fb_threshold must be positive, min_eigen non-negative".into());
        }
        for (name, v) in [
            ("ncc_threshold", self.ncc_threshold),
            ("query_ncc_threshold", self.query_ncc_threshold),
            ("retry_ncc_threshold", self.retry_ncc_threshold),
        ] {
            if !(-1.0..=1.0).contains(&v) {
                return bad(format!("{name} must be in [-1, 1], got {v}"));
            }
        }
        if !(0.0..=1.0).contains(&self.coast_damping) {
            return bad(format!(
                "coast_damping must be in [0, 1], got {}",
                self.coast_damping
            ));
        }
        Ok(())
    }

    fn settings(&self) -> LkSettings {
        LkSettings {
            radius: self.window / 2,
            iterations: self.iterations,
            epsilon: self.epsilon,
            min_eigen: self.min_eigen,
            gain_compensation: self.gain_compensation,
            robust: self.robust,
        }
    }
}

/// What each Lucas-Kanade step measured, per entry, `[V][T][N]` row-major
/// (the layout of [`Tracks::visibility`]). Entries of the query frame and
/// of unqueried views hold the "perfect" values (fb 0, NCCs 1, age 0) and
/// `solved` true; a step whose solve failed holds fb = infinity, NCCs -1.
#[derive(Debug, Clone, PartialEq)]
pub struct KltEvidence {
    /// Forward-backward error in pixels (infinite when a solve failed).
    pub fb: Vec<f32>,
    /// NCC of the tracked patch with the anchor's patch, in [-1, 1].
    pub ncc_anchor: Vec<f32>,
    /// NCC of the tracked patch with the query's patch, in [-1, 1].
    pub ncc_query: Vec<f32>,
    /// Whether the forward solve converged inside the frame.
    pub solved: Vec<bool>,
    /// Frames since the anchor (the last confidently visible frame).
    pub age: Vec<f32>,
    /// `[V][T]` each frame's estimated noise ([`appearance::noise_sigma`],
    /// grey levels in [0, 1]); 0 when [`KltParams::noise_aware_ncc`] is off.
    pub noise: Vec<f32>,
}

impl KltEvidence {
    fn new(views: usize, frames: usize, points: usize) -> Self {
        let len = views * frames * points;
        Self {
            noise: vec![0.0; views * frames],
            fb: vec![0.0; len],
            ncc_anchor: vec![1.0; len],
            ncc_query: vec![1.0; len],
            solved: vec![true; len],
            age: vec![0.0; len],
        }
    }
}

/// Tracks every query of `scene` in its own view (no cameras used).
pub fn track_klt(scene: &Scene, params: &KltParams) -> Result<Tracks> {
    track_klt_windowed(
        scene,
        params,
        0,
        &mut |_: &mut Tracks, _: std::ops::Range<usize>| {},
    )
}

/// Like [`track_klt`], also returning each step's measurements (for the
/// occlusion model of [`crate::occlusion`]). The tracks are identical.
pub fn track_klt_evidence(scene: &Scene, params: &KltParams) -> Result<(Tracks, KltEvidence)> {
    track_klt_inner(
        scene,
        params,
        0,
        &mut |_: &mut Tracks, _: std::ops::Range<usize>| {},
    )
}

/// Like [`track_klt`], calling `correct(tracks, frames)` after each window
/// of `window` frames in each temporal direction (`window == 0`: never).
/// `correct` may change any entry of those frames (all views and points);
/// for points it reports occluded, the corrected position becomes the
/// tracker's next prediction. Entries of frames not yet tracked in the
/// current direction hold the other direction's result or the
/// not-yet-tracked placeholder (visibility 0).
pub fn track_klt_windowed(
    scene: &Scene,
    params: &KltParams,
    window: usize,
    correct: &mut dyn FnMut(&mut Tracks, std::ops::Range<usize>),
) -> Result<Tracks> {
    track_klt_inner(scene, params, window, correct).map(|(t, _)| t)
}

fn track_klt_inner(
    scene: &Scene,
    params: &KltParams,
    window: usize,
    correct: &mut dyn FnMut(&mut Tracks, std::ops::Range<usize>),
) -> Result<(Tracks, KltEvidence)> {
    scene.validate()?;
    params.validate()?;
    params.check_frame(scene.height, scene.width)?;
    let mut engine = Engine::new(scene, params)?;
    let (v, t, n) = (scene.views, scene.frames, scene.points);
    let mut out = Tracks::zeros(v, t, n);
    let mut evidence = KltEvidence::new(v, t, n);
    // Placeholders: the query position everywhere, visibility 0.
    for view in 0..v {
        for p in 0..n {
            let q = &scene.queries[(view * n + p) * 3..][..3];
            for f in 0..t {
                let i = out.index(view, f, p);
                out.tracks[2 * i] = q[1];
                out.tracks[2 * i + 1] = q[2];
            }
        }
    }
    for forward in [true, false] {
        let mut states: Vec<State> = (0..v * n)
            .map(|i| State::new(&scene.queries[i * 3..i * 3 + 3]))
            .collect();
        let order: Vec<usize> = if forward {
            (0..t).collect()
        } else {
            (0..t).rev().collect()
        };
        let mut window_start = 0;
        for (k, &f) in order.iter().enumerate() {
            engine.load(&states, f, forward)?;
            for view in 0..v {
                evidence.noise[view * t + f] = engine.pyramid(view, f).noise;
            }
            engine.step_all(&mut states, f, forward);
            for (i, st) in states.iter().enumerate() {
                if let Some(o) = st.out {
                    let (view, p) = (i / n, i % n);
                    let j = out.index(view, f, p);
                    out.tracks[2 * j] = o.pos[0];
                    out.tracks[2 * j + 1] = o.pos[1];
                    out.visibility[j] = o.vis;
                    out.confidence[j] = o.conf;
                    evidence.fb[j] = o.fb;
                    evidence.ncc_anchor[j] = o.ncc_anchor;
                    evidence.ncc_query[j] = o.ncc_query;
                    evidence.solved[j] = o.solved;
                    evidence.age[j] = o.age;
                }
            }
            let window_done = window > 0 && (k + 1 - window_start == window || k + 1 == t);
            if window_done {
                let frames = if forward {
                    order[window_start]..f + 1
                } else {
                    f..order[window_start] + 1
                };
                correct(&mut out, frames);
                window_start = k + 1;
                // Re-seed occluded points from the corrected positions.
                for (i, st) in states.iter_mut().enumerate() {
                    if st.out.is_some() && !st.visible {
                        let (view, p) = (i / n, i % n);
                        let j = out.index(view, f, p);
                        let c = [out.tracks[2 * j], out.tracks[2 * j + 1]];
                        if c[0].is_finite() && c[1].is_finite() {
                            st.last = c;
                            st.vel = [0.0; 2];
                        }
                    }
                }
            }
        }
    }
    Ok((out, evidence))
}

/// One output entry.
#[derive(Debug, Clone, Copy)]
struct Obs {
    pos: [f32; 2],
    vis: f32,
    conf: f32,
    fb: f32,
    ncc_anchor: f32,
    ncc_query: f32,
    solved: bool,
    age: f32,
}

impl Obs {
    /// The query frame's entry.
    fn query(pos: [f32; 2]) -> Self {
        Self {
            pos,
            vis: 1.0,
            conf: 1.0,
            fb: 0.0,
            ncc_anchor: 1.0,
            ncc_query: 1.0,
            solved: true,
            age: 0.0,
        }
    }
}

/// A solve with its checks ([`Engine::solve`]).
#[derive(Debug, Clone, Copy)]
struct Checked {
    /// Level-0 position in the target frame.
    pos: [f32; 2],
    /// Forward-backward error in pixels (infinite when the back solve failed).
    fb: f32,
    /// NCC with the anchor's patch.
    ncc_anchor: f32,
    /// NCC with the query's patch.
    ncc_query: f32,
}

/// Patch buffers of the checks, reused across steps.
#[derive(Debug, Clone, Default)]
struct StepPatches {
    anchor: Vec<f32>,
    target: Vec<f32>,
    query: Vec<f32>,
}

impl StepPatches {
    /// Sizes every buffer for a `side` x `side` patch.
    fn resize(&mut self, side: usize) {
        for b in [&mut self.anchor, &mut self.target, &mut self.query] {
            b.resize(side * side, 0.0);
        }
    }
}

/// The tracker's state for one (view, point) in one direction.
#[derive(Debug, Clone)]
struct State {
    query_t: usize,
    query: [f32; 2],
    anchor_t: usize,
    anchor: [f32; 2],
    last: [f32; 2],
    vel: [f32; 2],
    visible: bool,
    started: bool,
    /// The output of the latest step (None before the query frame).
    out: Option<Obs>,
}

impl State {
    /// Whether [`Engine::step`] runs for this state at frame `f` (queried,
    /// due in this direction, and not at the query frame itself).
    fn steps_at(&self, f: usize, forward: bool, frames: usize) -> bool {
        let due = if forward {
            f >= self.query_t
        } else {
            f <= self.query_t
        };
        self.query_t < frames && due && f != self.query_t
    }

    fn new(q: &[f32]) -> Self {
        let qt = q[0].trunc().max(0.0) as usize;
        Self {
            query_t: qt,
            query: [q[1], q[2]],
            anchor_t: qt,
            anchor: [q[1], q[2]],
            last: [q[1], q[2]],
            vel: [0.0; 2],
            visible: true,
            started: false,
            out: None,
        }
    }
}

/// The pyramid Lucas-Kanade reads of one `[h][w][3]` RGB frame, with its
/// noise estimate when [`KltParams::noise_aware_ncc`].
pub(crate) fn frame_pyramid(rgb: &[u8], h: usize, w: usize, params: &KltParams) -> Pyramid {
    let mut p = Pyramid::from_rgb(rgb, h, w, params.levels, params.window);
    if params.noise_aware_ncc {
        p.noise = appearance::noise_sigma(&p.levels[0].img, h, w);
    }
    p
}

/// Pyramids of the frames `keys` (`view * T + frame`), built in parallel
/// from frames read from the scene (memory or stream).
fn build_pyramids(scene: &Scene, params: &KltParams, keys: &[usize]) -> Result<Vec<Pyramid>> {
    let (t, h, w) = (scene.frames, scene.height, scene.width);
    let mut built: Vec<Option<Result<Pyramid>>> = (0..keys.len()).map(|_| None).collect();
    kernels::par::for_each_chunk(&mut built, 1, |i, slot| {
        let k = keys[i];
        slot[0] = Some(
            scene
                .frame(k / t, k % t)
                .map(|rgb| frame_pyramid(&rgb, h, w, params)),
        );
    });
    built
        .into_iter()
        .map(|p| p.expect("every slot is filled"))
        .collect()
}

struct Engine<'a> {
    scene: &'a Scene<'a>,
    params: &'a KltParams,
    /// The steps themselves (shared with the online tracker).
    stepper: Stepper,
    /// `[V][T]` pyramids, `Some` only for the frames the current step reads.
    pyramids: Vec<Option<Pyramid>>,
}

/// What a Lucas-Kanade step reads besides the pyramids: the settings and
/// every query's patch and noise.
#[derive(Debug, Clone)]
struct Stepper {
    params: KltParams,
    settings: LkSettings,
    /// Points N per view.
    points: usize,
    /// Frames T: a query frame at or past it means "not queried"
    /// (`usize::MAX` online, where the length is not known).
    frames: usize,
    /// `[V][N]` query patches (level 0), empty when not queried.
    query_patches: Vec<Vec<f32>>,
    /// `[V][N]` noise of each query's frame ([`Pyramid::noise`], 0 when
    /// not estimated).
    query_noise: Vec<f32>,
}

impl<'a> Engine<'a> {
    /// Samples the query patches, reading each query frame once; no
    /// pyramid is kept (frames are loaded per step by [`Engine::load`]).
    fn new(scene: &'a Scene, params: &'a KltParams) -> Result<Self> {
        let (v, t, n) = (scene.views, scene.frames, scene.points);
        let r = params.window / 2;
        let s = 2 * r + 1;
        // The distinct (view, query frame) pairs, each read once.
        let mut keys: Vec<usize> = (0..v * n)
            .filter_map(|i| {
                let qt = scene.queries[i * 3].trunc() as usize;
                (qt < t).then_some((i / n) * t + qt)
            })
            .collect();
        keys.sort_unstable();
        keys.dedup();
        let levels = build_pyramids(scene, params, &keys)?;
        let query_patches = (0..v * n)
            .map(|i| {
                let q = &scene.queries[i * 3..i * 3 + 3];
                let qt = q[0].trunc() as usize;
                if qt >= t {
                    return Vec::new();
                }
                let k = keys
                    .binary_search(&((i / n) * t + qt))
                    .expect("every query frame was read");
                let l0 = &levels[k].levels[0];
                let mut patch = vec![0.0; s * s];
                sample_patch(&l0.img, l0.h, l0.w, q[1], q[2], r, &mut patch);
                patch
            })
            .collect();
        let query_noise = (0..v * n)
            .map(|i| {
                let qt = scene.queries[i * 3].trunc() as usize;
                keys.binary_search(&((i / n) * t + qt))
                    .map_or(0.0, |k| levels[k].noise)
            })
            .collect();
        Ok(Self {
            scene,
            params,
            stepper: Stepper {
                params: params.clone(),
                settings: params.settings(),
                points: n,
                frames: t,
                query_patches,
                query_noise,
            },
            pyramids: vec![None; v * t],
        })
    }

    /// Makes the pyramids [`Engine::step_all`] at frame `f` reads resident
    /// — frame `f` of every view and the anchor frame of every point that
    /// steps — and drops the others, so at most V frames plus the
    /// distinct anchors are held.
    fn load(&mut self, states: &[State], f: usize, forward: bool) -> Result<()> {
        let (t, n) = (self.scene.frames, self.scene.points);
        let mut need = vec![false; self.pyramids.len()];
        for view in 0..self.scene.views {
            need[view * t + f] = true;
        }
        for (i, st) in states.iter().enumerate() {
            if st.steps_at(f, forward, t) {
                need[(i / n) * t + st.anchor_t] = true;
            }
        }
        for (slot, &keep) in self.pyramids.iter_mut().zip(&need) {
            if !keep {
                *slot = None;
            }
        }
        let missing: Vec<usize> = (0..need.len())
            .filter(|&k| need[k] && self.pyramids[k].is_none())
            .collect();
        for (k, p) in missing
            .iter()
            .zip(build_pyramids(self.scene, self.params, &missing)?)
        {
            self.pyramids[*k] = Some(p);
        }
        Ok(())
    }

    fn pyramid(&self, view: usize, f: usize) -> &Pyramid {
        self.pyramids[view * self.scene.frames + f]
            .as_ref()
            .expect("Engine::load made the frames of this step resident")
    }

    /// Advances every state to frame `f` in one direction.
    fn step_all(&self, states: &mut [State], f: usize, forward: bool) {
        let pyramid = |view: usize, frame: usize| self.pyramid(view, frame);
        self.stepper.step_all(states, f, forward, &pyramid);
    }
}

/// The pyramid of (view, frame) for a step (resident by then).
type PyramidOf<'p> = dyn Fn(usize, usize) -> &'p Pyramid + Sync + 'p;

impl Stepper {
    /// Advances every state to frame `f` in one direction, reading the
    /// pyramids through `pyramid`.
    fn step_all<'p>(&self, states: &mut [State], f: usize, forward: bool, pyramid: &PyramidOf<'p>) {
        let n = self.points;
        kernels::par::for_each_chunk(states, 32, |c, chunk| {
            let mut scratch = LkScratch::default();
            let mut patches = StepPatches::default();
            for (k, st) in chunk.iter_mut().enumerate() {
                let i = c * 32 + k;
                let (view, p) = (i / n, i % n);
                if st.query_t >= self.frames {
                    st.out = None;
                    continue;
                }
                let due = if forward {
                    f >= st.query_t
                } else {
                    f <= st.query_t
                };
                if !due {
                    st.out = None;
                    continue;
                }
                if f == st.query_t {
                    st.started = true;
                    st.out = Some(Obs::query(st.query));
                    continue;
                }
                let o = self.step(view, p, st, f, pyramid, &mut scratch, &mut patches);
                st.out = Some(o);
            }
        });
    }

    /// Solves `anchor` (level-0 pixels of `src`) into `dst` from `guess`
    /// with `settings`, and measures the checks on patches of the
    /// settings' radius; `None` when the forward solve fails.
    #[allow(clippy::too_many_arguments)]
    fn solve(
        &self,
        src: &Pyramid,
        dst: &Pyramid,
        anchor: [f32; 2],
        guess: [f32; 2],
        query: usize,
        settings: &LkSettings,
        scratch: &mut LkScratch,
        patches: &mut StepPatches,
    ) -> Option<Checked> {
        let res = track(src, dst, anchor, guess, settings, scratch)?;
        let back = track(dst, src, res.pos, anchor, settings, scratch);
        let fb = back
            .map(|b| ((b.pos[0] - anchor[0]).powi(2) + (b.pos[1] - anchor[1]).powi(2)).sqrt())
            .unwrap_or(f32::INFINITY);
        let r = settings.radius;
        patches.resize(2 * r + 1);
        let (a0, d0) = (&src.levels[0], &dst.levels[0]);
        sample_patch(
            &a0.img,
            a0.h,
            a0.w,
            anchor[0],
            anchor[1],
            r,
            &mut patches.anchor,
        );
        sample_patch(
            &d0.img,
            d0.h,
            d0.w,
            res.pos[0],
            res.pos[1],
            r,
            &mut patches.target,
        );
        let full = &self.query_patches[query];
        let query_patch = if r == self.params.window / 2 {
            full.as_slice()
        } else {
            // The centre of the query's full-window patch.
            let (side, small) = (self.params.window, 2 * r + 1);
            let off = self.params.window / 2 - r;
            for (k, out) in patches.query.iter_mut().enumerate() {
                *out = full[(off + k / small) * side + off + k % small];
            }
            patches.query.as_slice()
        };
        // The noise is 0 unless `noise_aware_ncc`: then plain NCC.
        let ncc_anchor = ncc_with_noise(&patches.anchor, &patches.target, src.noise, dst.noise);
        let ncc_query = ncc_with_noise(
            query_patch,
            &patches.target,
            self.query_noise[query],
            dst.noise,
        );
        Some(Checked {
            pos: res.pos,
            fb,
            ncc_anchor,
            ncc_query,
        })
    }

    /// Whether a solve passes the forward-backward and appearance checks.
    fn passes(&self, c: &Checked) -> bool {
        c.fb <= self.params.fb_threshold
            && c.ncc_anchor >= self.params.ncc_threshold
            && c.ncc_query >= self.params.query_ncc_threshold
    }

    #[allow(clippy::too_many_arguments)]
    fn step<'p>(
        &self,
        view: usize,
        p: usize,
        st: &mut State,
        f: usize,
        pyramid: &PyramidOf<'p>,
        scratch: &mut LkScratch,
        patches: &mut StepPatches,
    ) -> Obs {
        let src = pyramid(view, st.anchor_t);
        let dst = pyramid(view, f);
        let guess = [st.last[0] + st.vel[0], st.last[1] + st.vel[1]];
        let qi = view * self.points + p;
        let first = self.solve(
            src,
            dst,
            st.anchor,
            guess,
            qi,
            &self.settings,
            scratch,
            patches,
        );
        let mut verdict = first.filter(|c| self.passes(c));
        let retry = self.params.retry_radius;
        if verdict.is_none() && retry > 0 && retry < self.settings.radius {
            let small = LkSettings {
                radius: retry,
                ..self.settings
            };
            // The retry is for a point the full window held back, so its
            // answer must lie inside the full window around the
            // prediction: a small patch matches by chance farther away
            // (a smooth occluder's neighbourhood); nearer, the stricter
            // NCC (`retry_ncc_threshold`) keeps chance matches out. The
            // measurements stay those of the full window (the occlusion
            // model reads them).
            let reach = self.settings.radius as f32;
            verdict = self
                .solve(src, dst, st.anchor, guess, qi, &small, scratch, patches)
                .filter(|c| {
                    let moved = (c.pos[0] - guess[0]).hypot(c.pos[1] - guess[1]);
                    moved <= reach
                        && self.passes(c)
                        && c.ncc_anchor >= self.params.retry_ncc_threshold
                });
        }
        let (fb, ncc_anchor, ncc_query, solved) = first
            .map_or((f32::INFINITY, -1.0, -1.0, false), |c| {
                (c.fb, c.ncc_anchor, c.ncc_query, true)
            });
        let age = (f as f32 - st.anchor_t as f32).abs();
        match verdict.map(|c| (c.pos, c.ncc_query)) {
            Some((pos, q)) => {
                if st.visible {
                    st.vel = [pos[0] - st.last[0], pos[1] - st.last[1]];
                } else {
                    st.vel = [0.0; 2];
                }
                st.last = pos;
                st.anchor = pos;
                st.anchor_t = f;
                st.visible = true;
                Obs {
                    pos,
                    vis: 1.0,
                    conf: 0.8 + 0.2 * q.clamp(0.0, 1.0),
                    fb,
                    ncc_anchor,
                    ncc_query,
                    solved,
                    age,
                }
            }
            None => {
                st.visible = false;
                let d = self.params.coast_damping;
                st.vel = [st.vel[0] * d, st.vel[1] * d];
                st.last = guess;
                Obs {
                    pos: guess,
                    vis: 0.0,
                    conf: 0.3 / (1.0 + 0.25 * age),
                    fb,
                    ncc_anchor,
                    ncc_query,
                    solved,
                    age,
                }
            }
        }
    }
}

/// Lucas-Kanade forward in time, one frame at a time: the forward pass of
/// [`track_klt`] for a stream (the online tracker). A point is tracked
/// from its query frame on; there is no backward pass, so frames before
/// it keep the placeholder (the query's position, visibility 0). Holds
/// the pyramids of the current frame and of the points' anchor frames (at
/// most one per (view, point)), nothing that grows with the stream.
#[derive(Debug)]
pub(crate) struct KltForward {
    stepper: Stepper,
    views: usize,
    height: usize,
    width: usize,
    /// `[V][N]` (t, x, y) queries.
    queries: Vec<f32>,
    /// `[V][N]` tracker states (the forward direction's).
    states: Vec<State>,
    /// The pyramids held, by (view, frame).
    held: std::collections::HashMap<(usize, usize), Pyramid>,
    /// Frames pushed so far (the next frame's index).
    frame: usize,
}

impl KltForward {
    /// A stream of `views` views of `height` x `width` frames tracking
    /// `[V][N]` queries (t, x, y); the parameters are checked.
    pub(crate) fn new(
        params: &KltParams,
        views: usize,
        height: usize,
        width: usize,
        points: usize,
        queries: &[f32],
    ) -> Result<Self> {
        params.validate()?;
        params.check_frame(height, width)?;
        Ok(Self {
            stepper: Stepper {
                params: params.clone(),
                settings: params.settings(),
                points,
                frames: usize::MAX,
                query_patches: vec![Vec::new(); views * points],
                query_noise: vec![0.0; views * points],
            },
            views,
            height,
            width,
            queries: queries.to_vec(),
            states: queries.chunks_exact(3).map(State::new).collect(),
            held: std::collections::HashMap::new(),
            frame: 0,
        })
    }

    /// Adds `[V][M][3]` queries after every view's existing ones (their
    /// frames not pushed yet: the caller checks).
    pub(crate) fn add_queries(&mut self, queries: &[f32], added: usize) {
        let (v, n) = (self.views, self.stepper.points);
        let m = n + added;
        let old_q = std::mem::take(&mut self.queries);
        let old_s = std::mem::take(&mut self.states);
        let old_p = std::mem::take(&mut self.stepper.query_patches);
        let old_noise = std::mem::take(&mut self.stepper.query_noise);
        for view in 0..v {
            let (a, b) = (view * n, (view + 1) * n);
            self.queries.extend_from_slice(&old_q[3 * a..3 * b]);
            self.queries
                .extend_from_slice(&queries[3 * view * added..3 * (view + 1) * added]);
            self.states.extend_from_slice(&old_s[a..b]);
            self.states.extend(
                queries[3 * view * added..3 * (view + 1) * added]
                    .chunks_exact(3)
                    .map(State::new),
            );
            self.stepper.query_patches.extend_from_slice(&old_p[a..b]);
            self.stepper
                .query_patches
                .extend((0..added).map(|_| Vec::new()));
            self.stepper.query_noise.extend_from_slice(&old_noise[a..b]);
            self.stepper.query_noise.extend((0..added).map(|_| 0.0));
        }
        self.stepper.points = m;
    }

    /// Points per view.
    pub(crate) fn points(&self) -> usize {
        self.stepper.points
    }

    /// Frames pushed so far.
    pub(crate) fn frames_pushed(&self) -> usize {
        self.frame
    }

    /// Pyramids held now (the current frame's and the anchors').
    #[cfg(test)]
    pub(crate) fn held_frames(&self) -> usize {
        self.held.len()
    }

    /// The pushed frame `f`'s level-0 grey image of `view`, while held
    /// (the latest frame always is).
    pub(crate) fn grey(&self, view: usize, f: usize) -> Option<&[f32]> {
        self.held
            .get(&(view, f))
            .map(|p| p.levels[0].img.as_slice())
    }

    /// Tracks the next frame (`[V]` RGB frames of the stream's size):
    /// `(V, 1, N)` tracks and Lucas-Kanade's measurements, as the offline
    /// forward pass writes them for this frame.
    pub(crate) fn push(&mut self, frames: &[&[u8]]) -> (Tracks, KltEvidence) {
        let (v, n, f) = (self.views, self.stepper.points, self.frame);
        let (h, w) = (self.height, self.width);
        let params = &self.stepper.params;
        let mut built: Vec<Option<Pyramid>> = (0..v).map(|_| None).collect();
        kernels::par::for_each_chunk(&mut built, 1, |view, slot| {
            slot[0] = Some(frame_pyramid(frames[view], h, w, params));
        });
        for (view, p) in built.into_iter().enumerate() {
            self.held
                .insert((view, f), p.expect("every slot is filled"));
        }
        // Query patches of the points whose query frame this is.
        let r = params.window / 2;
        for i in 0..v * n {
            if self.states[i].query_t == f {
                let q = &self.queries[i * 3..i * 3 + 3];
                let pyr = &self.held[&(i / n, f)];
                let l0 = &pyr.levels[0];
                let mut patch = vec![0.0; (2 * r + 1) * (2 * r + 1)];
                sample_patch(&l0.img, l0.h, l0.w, q[1], q[2], r, &mut patch);
                self.stepper.query_patches[i] = patch;
                self.stepper.query_noise[i] = pyr.noise;
            }
        }
        let held = &self.held;
        let pyramid = |view: usize, frame: usize| {
            held.get(&(view, frame))
                .expect("the anchor frames of stepping points are held")
        };
        self.stepper.step_all(&mut self.states, f, true, &pyramid);
        let mut out = Tracks::zeros(v, 1, n);
        let mut evidence = KltEvidence::new(v, 1, n);
        for view in 0..v {
            evidence.noise[view] = self.held[&(view, f)].noise;
        }
        for (i, st) in self.states.iter().enumerate() {
            let o = st.out.unwrap_or(Obs {
                pos: [self.queries[i * 3 + 1], self.queries[i * 3 + 2]],
                vis: 0.0,
                conf: 0.0,
                ..Obs::query([0.0; 2])
            });
            out.tracks[2 * i] = o.pos[0];
            out.tracks[2 * i + 1] = o.pos[1];
            out.visibility[i] = o.vis;
            out.confidence[i] = o.conf;
            if st.out.is_some() {
                evidence.fb[i] = o.fb;
                evidence.ncc_anchor[i] = o.ncc_anchor;
                evidence.ncc_query[i] = o.ncc_query;
                evidence.solved[i] = o.solved;
                evidence.age[i] = o.age;
            }
        }
        self.frame += 1;
        self.drop_unused(f);
        (out, evidence)
    }

    /// Keeps the pyramids a later step reads: the anchors of the points
    /// being tracked, and frame `f` (the latest, for [`KltForward::grey`]
    /// and as the next step's anchor).
    fn drop_unused(&mut self, f: usize) {
        let n = self.stepper.points;
        let mut need = std::collections::HashSet::new();
        for view in 0..self.views {
            need.insert((view, f));
        }
        for (i, st) in self.states.iter().enumerate() {
            if st.started {
                need.insert((i / n, st.anchor_t));
            }
        }
        self.held.retain(|k, _| need.contains(k));
    }
}
