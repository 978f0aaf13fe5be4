//! The one place that calls into the `mvtap` library, in safe Rust: every
//! size and option is checked here before the library sees it, and every
//! failure is a message (the library's own, unchanged, where it is the
//! library that refuses). The wasm exports in `exports.rs` only move
//! numbers and handles; the native tests call these functions directly.

use mvtap::lift::{lift_queries, LiftParams};
use mvtap::synth::{generate, SynthParams, SynthScene};
use mvtap::tracker::{Progress, WeightFree};
use mvtap::{Error, Observer, PointTracker, Resolution, Scene, TrackOptions, Tracker, Tracks};

/// What a JS `Tracker` runs.
pub enum Engine {
    /// A network (MV-TAP or CoTracker3 offline) built from weights.
    Model(Box<Tracker>),
    /// Lucas-Kanade per view, triangulated when the scene has cameras.
    Klt(WeightFree),
}

/// `options.resolution` as the JS layer encodes it.
pub const RESOLUTION_MODEL: u32 = 0;
/// `'native'`.
pub const RESOLUTION_NATIVE: u32 = 1;
/// `[h, w]`.
pub const RESOLUTION_FIXED: u32 = 2;

/// A scene as the page hands it over: sizes and borrowed arrays.
#[derive(Debug, Clone, Copy)]
pub struct SceneArgs<'a> {
    /// V.
    pub views: u32,
    /// T.
    pub frames: u32,
    /// H.
    pub height: u32,
    /// W.
    pub width: u32,
    /// `views*frames*height*width*3` RGB bytes.
    pub video: &'a [u8],
    /// `views*points*3` (t, x, y).
    pub queries: &'a [f32],
    /// `views*frames*9`, with `extrinsics` or neither.
    pub intrinsics: Option<&'a [f32]>,
    /// `views*frames*16` world-to-camera.
    pub extrinsics: Option<&'a [f32]>,
}

/// The library's message for an error.
pub fn message(e: &Error) -> String {
    match e {
        Error::Cancelled => "cancelled by onProgress".to_string(),
        e => e.to_string(),
    }
}

/// `a * b * ...`, or a message naming `what` when it overflows (the
/// library multiplies some sizes unchecked; on wasm32 usize is 32 bits).
fn product(what: &str, factors: &[u32]) -> Result<usize, String> {
    factors
        .iter()
        .try_fold(1usize, |acc, &f| acc.checked_mul(f as usize))
        .filter(|&n| n <= isize::MAX as usize / 4)
        .ok_or_else(|| format!("scene: {what} overflows the address space"))
}

/// The library's scene over the page's arrays (the video is borrowed).
/// The number of points is `queries.len() / (3 * views)`; the library
/// checks every length and value and its message is returned unchanged.
pub fn scene<'a>(a: &SceneArgs<'a>) -> Result<Scene<'a>, String> {
    product(
        "views*frames*height*width*3",
        &[a.views, a.frames, a.height, a.width, 3],
    )?;
    product("views*frames*16", &[a.views, a.frames, 16])?;
    let points = if a.views == 0 {
        0
    } else {
        a.queries.len() / (3 * a.views as usize)
    };
    let scene = Scene {
        video: a.video.into(),
        queries: a.queries.to_vec(),
        intrinsics: a.intrinsics.map(<[f32]>::to_vec),
        extrinsics: a.extrinsics.map(<[f32]>::to_vec),
        distortion: None,
        views: a.views as usize,
        frames: a.frames as usize,
        height: a.height as usize,
        width: a.width as usize,
        points,
    };
    scene.validate().map_err(|e| message(&e))?;
    Ok(scene)
}

/// Options of `tracker.track` from the JS layer's numbers.
pub fn options(
    iters: u32,
    resolution: u32,
    height: u32,
    width: u32,
) -> Result<TrackOptions, String> {
    if iters == 0 {
        return Err("options.iters must be at least 1, got 0".into());
    }
    let resolution = match resolution {
        RESOLUTION_MODEL => Resolution::Model,
        RESOLUTION_NATIVE => Resolution::Native,
        RESOLUTION_FIXED => {
            if height == 0 || width == 0 {
                return Err(format!(
                    "options.resolution [{height}, {width}] has a zero side"
                ));
            }
            Resolution::Fixed {
                height: height as usize,
                width: width as usize,
            }
        }
        r => return Err(format!("options.resolution code {r} is unknown")),
    };
    Ok(TrackOptions {
        iters: iters as usize,
        resolution,
        ..TrackOptions::default()
    })
}

/// Builds a tracker from the bytes of a `.safetensors`, `.pth` or `.ckpt`
/// file.
pub fn from_bytes(bytes: &[u8]) -> Result<Engine, String> {
    if bytes.is_empty() {
        return Err("weights: the file is empty".into());
    }
    Tracker::from_bytes(bytes)
        .map(|t| Engine::Model(Box::new(t)))
        .map_err(|e| message(&e))
}

/// The weight-free tracker.
pub fn klt() -> Engine {
    Engine::Klt(WeightFree::default())
}

/// Turns the library's progress events into (done, total) for the page:
/// one unit per encoded frame (V*T) plus one per window. The windows'
/// count is known after the first window; until then it counts as 1.
struct Reporter<'a> {
    progress: &'a mut dyn FnMut(u32, u32) -> bool,
    frames: u32,
    encoded: u32,
    windows_done: u32,
    windows: u32,
    cancel: bool,
}

impl Reporter<'_> {
    fn report(&mut self) {
        if self.cancel {
            return;
        }
        let total = self.frames.saturating_add(self.windows.max(1));
        let done = self
            .encoded
            .min(self.frames)
            .saturating_add(self.windows_done)
            .min(total);
        self.cancel = (self.progress)(done, total);
    }
}

impl Observer for Reporter<'_> {
    fn progress(&mut self, event: Progress) {
        match event {
            Progress::FrameEncoded => self.encoded = self.encoded.saturating_add(1),
            Progress::WindowDone { total } => {
                self.windows_done = self.windows_done.saturating_add(1);
                self.windows = u32::try_from(total).unwrap_or(u32::MAX);
            }
        }
        self.report();
    }
    fn cancelled(&self) -> bool {
        self.cancel
    }
}

/// Tracks `scene` (already checked by [`scene`]); `progress(done, total)`
/// returns `true` to stop the run.
pub fn track(
    engine: &Engine,
    scene: &Scene<'_>,
    options: &TrackOptions,
    progress: &mut dyn FnMut(u32, u32) -> bool,
) -> Result<Tracks, String> {
    match engine {
        Engine::Model(tracker) => {
            let frames = u32::try_from(scene.views * scene.frames).unwrap_or(u32::MAX);
            let mut reporter = Reporter {
                progress,
                frames,
                encoded: 0,
                windows_done: 0,
                windows: 0,
                cancel: false,
            };
            reporter.report();
            if reporter.cancel {
                return Err(message(&Error::Cancelled));
            }
            PointTracker::track(&**tracker, scene, options, &mut reporter).map_err(|e| message(&e))
        }
        Engine::Klt(klt) => {
            // KLT reports no progress of its own; iters and resolution do
            // not apply (they were checked all the same).
            if progress(0, 1) {
                return Err(message(&Error::Cancelled));
            }
            struct Quiet;
            impl Observer for Quiet {}
            let tracks = klt
                .track(scene, options, &mut Quiet)
                .map_err(|e| message(&e))?;
            if progress(1, 1) {
                return Err(message(&Error::Cancelled));
            }
            Ok(tracks)
        }
    }
}

/// A synthetic scene from the library's generator (its other parameters
/// at their defaults; the generator checks every value). `supersample`:
/// samples per pixel side (the library's default is 3).
#[allow(clippy::too_many_arguments)]
pub fn synth(
    seed: u32,
    views: u32,
    frames: u32,
    height: u32,
    width: u32,
    points: u32,
    moving_cameras: bool,
    supersample: u32,
) -> Result<SynthScene, String> {
    // The video must fit a 32-bit address space with room to spare.
    let bytes = product(
        "views*frames*height*width*3",
        &[views, frames, height, width, 3],
    )?;
    if bytes > 1 << 30 {
        return Err(format!(
            "synth: the video would take {} MB; keep it under 1024 MB in the browser",
            bytes >> 20
        ));
    }
    generate(&SynthParams {
        seed: seed as u64,
        views: views as usize,
        frames: frames as usize,
        height: height as usize,
        width: width as usize,
        points: points as usize,
        moving_cameras,
        supersample: supersample as usize,
        ..SynthParams::default()
    })
    .map_err(|e| e.to_string())
}

/// Finds the queries of `view` in the other views (epipolar search with
/// the default parameters); returns the new `[V][N][3]` queries and how
/// many (point, view) pairs were lifted.
pub fn lift(scene: &Scene<'_>, view: u32) -> Result<(Vec<f32>, usize), String> {
    let (lifted, stats) = lift_queries(scene, view as usize, None, &LiftParams::default())
        .map_err(|e| message(&e))?;
    Ok((lifted.queries, stats.lifted))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tiny() -> SynthScene {
        synth(3, 2, 6, 48, 64, 8, false, 2).unwrap()
    }

    fn args(s: &SynthScene) -> SceneArgs<'_> {
        SceneArgs {
            views: 2,
            frames: 6,
            height: 48,
            width: 64,
            video: &s.video,
            queries: &s.queries,
            intrinsics: Some(&s.intrinsics),
            extrinsics: Some(&s.extrinsics),
        }
    }

    #[test]
    fn bad_scenes_give_the_library_message() {
        let s = tiny();
        let mut a = args(&s);
        a.video = &s.video[1..];
        let e = scene(&a).unwrap_err();
        assert!(e.starts_with("input: video has"), "{e}");
        let mut a = args(&s);
        a.views = 0;
        assert!(scene(&a).unwrap_err().starts_with("input: empty scene"));
        let mut a = args(&s);
        a.intrinsics = None;
        assert!(scene(&a).unwrap_err().contains("together"));
        let mut a = args(&s);
        a.views = u32::MAX;
        a.frames = u32::MAX;
        assert!(scene(&a).unwrap_err().contains("overflows"));
    }

    #[test]
    fn bad_options_and_bytes() {
        assert!(options(0, RESOLUTION_MODEL, 0, 0).is_err());
        assert!(options(4, RESOLUTION_FIXED, 0, 8).is_err());
        assert!(options(4, 7, 0, 0).is_err());
        assert_eq!(
            options(2, RESOLUTION_FIXED, 8, 12).unwrap().resolution,
            Resolution::Fixed {
                height: 8,
                width: 12
            }
        );
        assert!(from_bytes(b"").is_err());
        let e = from_bytes(b"definitely not weights").err().unwrap();
        assert!(
            e.starts_with("weights") || e.starts_with("checkpoint"),
            "{e}"
        );
    }

    #[test]
    fn klt_tracks_and_cancels() {
        let s = tiny();
        let sc = scene(&args(&s)).unwrap();
        let o = options(4, RESOLUTION_MODEL, 0, 0).unwrap();
        let mut seen = Vec::new();
        let out = track(&klt(), &sc, &o, &mut |d, t| {
            seen.push((d, t));
            false
        })
        .unwrap();
        assert_eq!(out.tracks.len(), 2 * 6 * 8 * 2);
        assert_eq!(seen, vec![(0, 1), (1, 1)]);
        let e = track(&klt(), &sc, &o, &mut |_, _| true).unwrap_err();
        assert!(e.contains("cancelled"));
    }

    #[test]
    fn lift_fills_other_views() {
        let s = tiny();
        let mut q = s.queries.clone();
        // Keep view 0's queries, clear view 1's.
        for p in q[8 * 3..].chunks_exact_mut(3) {
            p.copy_from_slice(&[6.0, 0.0, 0.0]);
        }
        let mut a = args(&s);
        a.queries = &q;
        let (lifted, _) = lift(&scene(&a).unwrap(), 0).unwrap();
        assert_eq!(lifted.len(), q.len());
        assert_eq!(lifted[..24], q[..24]);
        assert!(lift(&scene(&a).unwrap(), 5).is_err());
    }
}
