//! The one place that calls into the `mvtap` library, in safe Rust: every
//! size and option is checked here before the library sees it, and every
//! failure is a message (the library's own, unchanged, where it is the
//! library that refuses). The wasm exports in `exports.rs` only move
//! numbers and handles; the native tests call these functions directly.

use mvtap::binding::{
    array_len, Engine, FrameCameraArrays, OnlineArrays, OnlineStream, Progress, RunOptions,
    SceneArrays,
};
use mvtap::lift::{lift_queries, LiftParams};
use mvtap::synth::{generate, SynthParams, SynthScene};
use mvtap::tracker::FinalFrame;
use mvtap::{Error, Scene, Tracks};

pub use mvtap::binding::{RESOLUTION_FIXED, RESOLUTION_MODEL, RESOLUTION_NATIVE};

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

/// The library's scene over the page's arrays (the video is borrowed).
/// The number of points is `queries.len() / (3 * views)`; the library
/// checks every length and value and its message is returned unchanged.
pub fn scene<'a>(a: &SceneArgs<'a>) -> Result<Scene<'a>, String> {
    SceneArrays {
        intrinsics: a.intrinsics,
        extrinsics: a.extrinsics,
        ..SceneArrays::new(
            a.views as usize,
            a.frames as usize,
            a.height as usize,
            a.width as usize,
            a.video,
            Some(a.queries),
        )
    }
    .scene()
    .map_err(|e| message(&e))
}

/// Options of `tracker.track` from the JS layer's numbers.
pub fn options(iters: u32, resolution: u32, height: u32, width: u32) -> Result<RunOptions, String> {
    RunOptions::from_codes(
        iters,
        resolution,
        height,
        width,
        mvtap::binding::PRECISION_EXACT,
    )
    .map_err(|e| message(&e))
}

/// Builds a tracker from the bytes of a `.safetensors`, `.pth` or `.ckpt`
/// file.
pub fn from_bytes(bytes: &[u8]) -> Result<Engine, String> {
    Engine::from_bytes(bytes).map_err(|e| message(&e))
}

/// The weight-free tracker.
pub fn klt() -> Engine {
    Engine::weight_free()
}

/// Tracks `scene` (already checked by [`scene`]); `progress(done, total)`
/// returns `true` to stop the run.
pub fn track(
    engine: &Engine,
    scene: &Scene<'_>,
    options: &RunOptions,
    progress: &mut dyn FnMut(u32, u32) -> bool,
) -> Result<Tracks, String> {
    let saturate = |n: u64| u32::try_from(n).unwrap_or(u32::MAX);
    engine
        .track(scene, options, &mut |p: Progress| {
            progress(saturate(p.done), saturate(p.total))
        })
        .map_err(|e| message(&e))
}

/// What `tracker.online(setup)` hands over: sizes, queries and the fixed
/// cameras (`[V][3][3]`, `[V][4][4]`, or neither; `per_frame_cameras`:
/// each push brings its own).
#[derive(Debug, Clone, Copy)]
pub struct OnlineArgs<'a> {
    /// V.
    pub views: u32,
    /// H.
    pub height: u32,
    /// W.
    pub width: u32,
    /// `views*points*3` (t, x, y).
    pub queries: &'a [f32],
    /// `views*9`, with `extrinsics` or neither.
    pub intrinsics: Option<&'a [f32]>,
    /// `views*16` world-to-camera.
    pub extrinsics: Option<&'a [f32]>,
    /// Every push brings its frame's cameras.
    pub per_frame_cameras: bool,
}

/// Opens an online stream; the library checks every size and value.
pub fn online(
    engine: &Engine,
    a: &OnlineArgs<'_>,
    options: &RunOptions,
) -> Result<OnlineStream, String> {
    let arrays = OnlineArrays {
        intrinsics: a.intrinsics,
        extrinsics: a.extrinsics,
        per_frame_cameras: a.per_frame_cameras,
        ..OnlineArrays::new(
            a.views as usize,
            a.height as usize,
            a.width as usize,
            a.queries,
        )
    };
    engine.online(&arrays, options).map_err(|e| message(&e))
}

/// Pushes frame t of every view (`views*height*width*3` bytes) with its
/// cameras when the stream takes them per frame (`intrinsics` and
/// `extrinsics` together); returns the frames that became final.
pub fn push(
    stream: &mut OnlineStream,
    frames: &[u8],
    intrinsics: Option<&[f32]>,
    extrinsics: Option<&[f32]>,
) -> Result<Vec<FinalFrame>, String> {
    let cameras = match (intrinsics, extrinsics) {
        (None, None) => None,
        (Some(intrinsics), Some(extrinsics)) => Some(FrameCameraArrays {
            intrinsics,
            extrinsics,
            distortion: None,
        }),
        _ => return Err("push: intrinsics and extrinsics are given together (or neither)".into()),
    };
    stream
        .push(frames, cameras, &mut || false)
        .map_err(|e| message(&e))
}

/// Adds `views*m*3` queries to the stream.
pub fn add_queries(stream: &mut OnlineStream, queries: &[f32]) -> Result<(), String> {
    stream.add_queries(queries).map_err(|e| message(&e))
}

/// Ends the stream; returns the frames not returned yet.
pub fn finish(stream: &mut OnlineStream) -> Result<Vec<FinalFrame>, String> {
    stream.finish(&mut || false).map_err(|e| message(&e))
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
    let bytes = array_len(
        "video",
        "views*frames*height*width*3",
        &[views, frames, height, width, 3].map(|n| n as usize),
    )
    .map_err(|e| message(&e))?;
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
    use mvtap::Resolution;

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
    fn klt_online_opens_or_refuses_with_a_message() {
        let s = tiny();
        let o = options(4, RESOLUTION_MODEL, 0, 0).unwrap();
        let a = OnlineArgs {
            views: 2,
            height: 48,
            width: 64,
            queries: &s.queries,
            intrinsics: None,
            extrinsics: None,
            per_frame_cameras: false,
        };
        match online(&klt(), &a, &o) {
            Ok(mut stream) => {
                let frame = &s.video[..0];
                assert!(push(&mut stream, frame, None, None)
                    .unwrap_err()
                    .contains("frames have 0 bytes"));
            }
            Err(e) => assert!(e.contains("no online mode"), "{e}"),
        }
        let bad = OnlineArgs { views: 0, ..a };
        assert!(online(&klt(), &bad, &o)
            .unwrap_err()
            .contains("empty online setup"));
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
