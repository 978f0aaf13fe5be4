//! The plain exports `mvtap.js` calls: numbers and handles in, numbers and
//! handles out. Arrays live in wasm memory as objects of a handle table;
//! the page writes its input into them (at the address `mvtap_web_part_ptr`
//! gives) and copies results out before freeing them. No Rust reference
//! into the table is held while JS runs (the progress import), so a
//! callback that calls back in finds a consistent table.
//!
//! Every export is named `mvtap_web_*` (distinct from the C API's `mvtap_*`).
//! A function that fails returns 0 and leaves its message at
//! `mvtap_web_error_ptr` / `mvtap_web_error_len` (UTF-8).

use std::cell::RefCell;
use std::collections::HashMap;
use std::rc::Rc;

use mvtap::synth::SynthScene;
use mvtap::tracker::FinalFrame;
use mvtap::Tracks;

use mvtap::binding::{Engine, OnlineStream};

use crate::api::{self, OnlineArgs, SceneArgs};

/// One object of the handle table.
enum Object {
    /// Bytes the page fills (video, weights).
    Bytes(Vec<u8>),
    /// Floats the page fills (queries, cameras), or lifted queries.
    Floats(Vec<f32>),
    /// A tracker; shared with a run in progress.
    Engine(Rc<Engine>),
    /// A run's results: parts 0 tracks, 1 visibility, 2 confidence.
    Tracks(Tracks),
    /// An online stream (it owns what it needs; the tracker may be freed).
    Online(Box<OnlineStream>),
    /// Frames made final by a push or finish: frame i's parts are 3i
    /// tracks, 3i+1 visibility, 3i+2 confidence (see `mvtap_web_frames_*`).
    Frames(Vec<FinalFrame>),
    /// A generated scene: parts 0 video (u8), 1 queries, 2 intrinsics,
    /// 3 extrinsics, 4 ground-truth tracks, 5 ground-truth visibility (u8).
    Synth(Box<SynthScene>),
}

#[derive(Default)]
struct Table {
    next: u32,
    objects: HashMap<u32, Object>,
}

thread_local! {
    static TABLE: RefCell<Table> = RefCell::new(Table::default());
    static LAST_ERROR: RefCell<String> = const { RefCell::new(String::new()) };
}

fn insert(object: Object) -> u32 {
    TABLE.with(|t| {
        let mut t = t.borrow_mut();
        // Handles are never 0 (0 means failure) and not reused soon.
        t.next = t.next.checked_add(1).unwrap_or(1).max(1);
        while t.objects.contains_key(&t.next) {
            t.next = t.next.checked_add(1).unwrap_or(1).max(1);
        }
        let id = t.next;
        t.objects.insert(id, object);
        id
    })
}

fn take(id: u32) -> Option<Object> {
    TABLE.with(|t| t.borrow_mut().objects.remove(&id))
}

fn fail(message: impl Into<String>) -> u32 {
    let m = message.into();
    LAST_ERROR.with(|e| *e.borrow_mut() = m);
    0
}

fn done(result: Result<Object, String>) -> u32 {
    match result {
        Ok(o) => {
            LAST_ERROR.with(|e| e.borrow_mut().clear());
            insert(o)
        }
        Err(m) => fail(m),
    }
}

#[cfg(target_arch = "wasm32")]
mod host {
    #[link(wasm_import_module = "mvtap")]
    extern "C" {
        /// `onProgress(done, total)`; non-zero asks to stop.
        fn progress(done: u32, total: u32) -> i32;
        /// A panic's message (UTF-8) just before the instance traps.
        fn panicked(ptr: *const u8, len: usize);
    }

    pub fn report(done: u32, total: u32) -> bool {
        // SAFETY: an import of `mvtap.js` that takes and returns plain
        // integers; it touches no Rust memory and any call back into the
        // exports finds no borrow of the table held.
        unsafe { progress(done, total) != 0 }
    }

    pub fn install_panic_hook() {
        static ONCE: std::sync::Once = std::sync::Once::new();
        ONCE.call_once(|| {
            std::panic::set_hook(Box::new(|info| {
                let m = info.to_string();
                // SAFETY: `m` is alive and `len` bytes long for the call;
                // the import only reads them (copies them into a JS string).
                unsafe { panicked(m.as_ptr(), m.len()) };
            }));
        });
    }
}

#[cfg(not(target_arch = "wasm32"))]
mod host {
    pub fn report(_done: u32, _total: u32) -> bool {
        false
    }
    pub fn install_panic_hook() {}
}

/// Allocates `len` zeroed bytes; returns the handle (0: out of memory).
#[no_mangle]
pub extern "C" fn mvtap_web_alloc_bytes(len: usize) -> u32 {
    host::install_panic_hook();
    let mut v = Vec::new();
    if v.try_reserve_exact(len).is_err() {
        return fail(format!("out of memory: {len} bytes"));
    }
    v.resize(len, 0u8);
    done(Ok(Object::Bytes(v)))
}

/// Allocates `len` zeroed floats; returns the handle (0: out of memory).
#[no_mangle]
pub extern "C" fn mvtap_web_alloc_floats(len: usize) -> u32 {
    host::install_panic_hook();
    let mut v = Vec::new();
    if v.try_reserve_exact(len).is_err() {
        return fail(format!("out of memory: {len} floats"));
    }
    v.resize(len, 0f32);
    done(Ok(Object::Floats(v)))
}

/// Address and element count of part `part` of object `id`.
fn part(id: u32, part: u32) -> Option<(*mut u8, usize)> {
    fn of<T>(v: &mut [T]) -> (*mut u8, usize) {
        (v.as_mut_ptr().cast(), v.len())
    }
    TABLE.with(|t| {
        let mut t = t.borrow_mut();
        Some(match (t.objects.get_mut(&id)?, part) {
            (Object::Bytes(v), 0) => of(v),
            (Object::Floats(v), 0) => of(v),
            (Object::Tracks(r), 0) => of(&mut r.tracks),
            (Object::Tracks(r), 1) => of(&mut r.visibility),
            (Object::Tracks(r), 2) => of(&mut r.confidence),
            (Object::Frames(f), p) => {
                let frame = f.get_mut(p as usize / 3)?;
                match p % 3 {
                    0 => of(&mut frame.tracks),
                    1 => of(&mut frame.visibility),
                    _ => of(&mut frame.confidence),
                }
            }
            (Object::Synth(s), 0) => of(&mut s.video),
            (Object::Synth(s), 1) => of(&mut s.queries),
            (Object::Synth(s), 2) => of(&mut s.intrinsics),
            (Object::Synth(s), 3) => of(&mut s.extrinsics),
            (Object::Synth(s), 4) => of(&mut s.gt_tracks),
            // bool is one byte, 0 or 1.
            (Object::Synth(s), 5) => of(&mut s.gt_visibility),
            _ => return None,
        })
    })
}

/// Where part `part` of object `id` starts in memory (null: no such part).
#[no_mangle]
pub extern "C" fn mvtap_web_part_ptr(id: u32, which: u32) -> *mut u8 {
    part(id, which).map_or(std::ptr::null_mut(), |p| p.0)
}

/// How many elements part `part` of object `id` has (0: no such part).
#[no_mangle]
pub extern "C" fn mvtap_web_part_len(id: u32, which: u32) -> usize {
    part(id, which).map_or(0, |p| p.1)
}

/// Frees object `id` (unknown handles are ignored). A tracker in use by a
/// run lives until the run ends.
#[no_mangle]
pub extern "C" fn mvtap_web_free(id: u32) {
    drop(take(id));
}

/// The last failure's message: its address ...
#[no_mangle]
pub extern "C" fn mvtap_web_error_ptr() -> *const u8 {
    LAST_ERROR.with(|e| e.borrow().as_ptr())
}

/// ... and its length in bytes.
#[no_mangle]
pub extern "C" fn mvtap_web_error_len() -> usize {
    LAST_ERROR.with(|e| e.borrow().len())
}

/// The vector instructions this module was built with: 2 relaxed SIMD
/// (`mvtap_web_relaxed.wasm`), 1 simd128 (`mvtap_web.wasm`), 0 none (a
/// build without `web/build.sh`'s flags). `mvtap.js` reports it as
/// `simdLevel()`, also for a module the page passed in itself.
#[no_mangle]
pub extern "C" fn mvtap_web_simd_level() -> u32 {
    if cfg!(all(target_arch = "wasm32", target_feature = "relaxed-simd")) {
        2
    } else if cfg!(all(target_arch = "wasm32", target_feature = "simd128")) {
        1
    } else {
        0
    }
}

/// A tracker from the bytes of object `bytes` (which this consumes).
#[no_mangle]
pub extern "C" fn mvtap_web_tracker_from_bytes(bytes: u32) -> u32 {
    host::install_panic_hook();
    let Some(Object::Bytes(b)) = take(bytes) else {
        return fail("weights: no such byte buffer");
    };
    done(api::from_bytes(&b).map(|e| Object::Engine(Rc::new(e))))
}

/// The weight-free tracker.
#[no_mangle]
pub extern "C" fn mvtap_web_tracker_klt() -> u32 {
    host::install_panic_hook();
    done(Ok(Object::Engine(Rc::new(api::klt()))))
}

/// The arrays of a scene, taken out of the table (consumed).
struct SceneArrays {
    video: Vec<u8>,
    queries: Vec<f32>,
    intrinsics: Option<Vec<f32>>,
    extrinsics: Option<Vec<f32>>,
}

/// The engine behind a tracker handle (`None` once freed, or for a handle
/// of another kind).
fn engine_of(tracker: u32) -> Option<Rc<Engine>> {
    TABLE.with(|t| match t.borrow().objects.get(&tracker) {
        Some(Object::Engine(e)) => Some(Rc::clone(e)),
        _ => None,
    })
}

fn scene_arrays(video: u32, queries: u32, k: u32, e: u32) -> Result<SceneArrays, String> {
    let floats = |id: u32, what: &str| match take(id) {
        Some(Object::Floats(v)) => Ok(v),
        _ => Err(format!("scene: {what} is not a float buffer")),
    };
    let optional = |id: u32, what: &str| (id != 0).then(|| floats(id, what)).transpose();
    let video = match take(video) {
        Some(Object::Bytes(v)) => v,
        _ => return Err("scene: video is not a byte buffer".into()),
    };
    Ok(SceneArrays {
        video,
        queries: floats(queries, "queries")?,
        intrinsics: optional(k, "intrinsics")?,
        extrinsics: optional(e, "extrinsics")?,
    })
}

impl SceneArrays {
    fn args(&self, views: u32, frames: u32, height: u32, width: u32) -> SceneArgs<'_> {
        SceneArgs {
            views,
            frames,
            height,
            width,
            video: &self.video,
            queries: &self.queries,
            intrinsics: self.intrinsics.as_deref(),
            extrinsics: self.extrinsics.as_deref(),
        }
    }
}

/// Tracks a scene with tracker `tracker`. The scene's buffers (`video`
/// bytes; `queries`, `intrinsics`, `extrinsics` floats, 0 for no cameras)
/// are consumed. `resolution`: 0 model, 1 native, 2 `height` x `width`.
/// Returns a tracks object (parts 0-2).
#[no_mangle]
#[allow(clippy::too_many_arguments)]
pub extern "C" fn mvtap_web_track(
    tracker: u32,
    views: u32,
    frames: u32,
    height: u32,
    width: u32,
    video: u32,
    queries: u32,
    intrinsics: u32,
    extrinsics: u32,
    iters: u32,
    resolution: u32,
    res_height: u32,
    res_width: u32,
) -> u32 {
    host::install_panic_hook();
    let engine = engine_of(tracker);
    let arrays = scene_arrays(video, queries, intrinsics, extrinsics);
    let Some(engine) = engine else {
        return fail("the tracker was freed");
    };
    let run = || -> Result<Object, String> {
        let arrays = arrays?;
        let options = api::options(iters, resolution, res_height, res_width)?;
        let scene = api::scene(&arrays.args(views, frames, height, width))?;
        api::track(&engine, &scene, &options, &mut host::report).map(Object::Tracks)
    };
    done(run())
}

/// Opens an online stream on tracker `tracker`; `queries` (floats) and the
/// fixed cameras `intrinsics`, `extrinsics` (floats, 0 for none) are
/// consumed; `per_frame_cameras` non-zero: every push brings its cameras.
/// Returns the stream's handle.
#[no_mangle]
#[allow(clippy::too_many_arguments)]
pub extern "C" fn mvtap_web_online_open(
    tracker: u32,
    views: u32,
    height: u32,
    width: u32,
    queries: u32,
    intrinsics: u32,
    extrinsics: u32,
    per_frame_cameras: u32,
    iters: u32,
    resolution: u32,
    res_height: u32,
    res_width: u32,
) -> u32 {
    host::install_panic_hook();
    let engine = engine_of(tracker);
    let floats = |id: u32, what: &str| match take(id) {
        Some(Object::Floats(v)) => Ok(v),
        _ => Err(format!("online: {what} is not a float buffer")),
    };
    let queries = floats(queries, "queries");
    let k = (intrinsics != 0).then(|| floats(intrinsics, "intrinsics"));
    let e = (extrinsics != 0).then(|| floats(extrinsics, "extrinsics"));
    let Some(engine) = engine else {
        return fail("the tracker was freed");
    };
    let run = || -> Result<Object, String> {
        let (queries, k, e) = (queries?, k.transpose()?, e.transpose()?);
        let options = api::options(iters, resolution, res_height, res_width)?;
        let args = OnlineArgs {
            views,
            height,
            width,
            queries: &queries,
            intrinsics: k.as_deref(),
            extrinsics: e.as_deref(),
            per_frame_cameras: per_frame_cameras != 0,
        };
        api::online(&engine, &args, &options).map(|s| Object::Online(Box::new(s)))
    };
    done(run())
}

/// Runs `f` on stream `stream`, taken out of the table for the call (so no
/// borrow of the table is held) and put back after.
fn with_stream<T>(
    stream: u32,
    f: impl FnOnce(&mut OnlineStream) -> Result<T, String>,
) -> Result<T, String> {
    let Some(Object::Online(mut s)) = take(stream) else {
        return Err("the online stream was freed (or is not one)".into());
    };
    let out = f(&mut s);
    TABLE.with(|t| t.borrow_mut().objects.insert(stream, Object::Online(s)));
    out
}

/// Pushes the next frame: `frames` (bytes, `views*height*width*3`) and the
/// frame's cameras (floats, 0 unless the stream takes them per frame) are
/// consumed. Returns a frames object (see [`Object::Frames`]).
#[no_mangle]
pub extern "C" fn mvtap_web_online_push(
    stream: u32,
    frames: u32,
    intrinsics: u32,
    extrinsics: u32,
) -> u32 {
    host::install_panic_hook();
    let bytes = match take(frames) {
        Some(Object::Bytes(v)) => Ok(v),
        _ => Err("push: frames is not a byte buffer".to_string()),
    };
    let floats = |id: u32, what: &str| match take(id) {
        Some(Object::Floats(v)) => Ok(v),
        _ => Err(format!("push: {what} is not a float buffer")),
    };
    let k = (intrinsics != 0).then(|| floats(intrinsics, "intrinsics"));
    let e = (extrinsics != 0).then(|| floats(extrinsics, "extrinsics"));
    let run = || -> Result<Object, String> {
        let (bytes, k, e) = (bytes?, k.transpose()?, e.transpose()?);
        with_stream(stream, |s| api::push(s, &bytes, k.as_deref(), e.as_deref()))
            .map(Object::Frames)
    };
    done(run())
}

/// Adds the queries of float object `queries` (consumed) to the stream;
/// returns 1, or 0 on failure.
#[no_mangle]
pub extern "C" fn mvtap_web_online_add_queries(stream: u32, queries: u32) -> u32 {
    host::install_panic_hook();
    let Some(Object::Floats(q)) = take(queries) else {
        return fail("add_queries: queries is not a float buffer");
    };
    match with_stream(stream, |s| api::add_queries(s, &q)) {
        Ok(()) => {
            LAST_ERROR.with(|e| e.borrow_mut().clear());
            1
        }
        Err(m) => fail(m),
    }
}

/// Ends the stream; returns a frames object with the frames left.
#[no_mangle]
pub extern "C" fn mvtap_web_online_finish(stream: u32) -> u32 {
    host::install_panic_hook();
    done(with_stream(stream, api::finish).map(Object::Frames))
}

/// How many frames a frames object holds.
#[no_mangle]
pub extern "C" fn mvtap_web_frames_count(id: u32) -> u32 {
    TABLE.with(|t| match t.borrow().objects.get(&id) {
        Some(Object::Frames(f)) => u32::try_from(f.len()).unwrap_or(u32::MAX),
        _ => 0,
    })
}

/// The stream index of frame `i` of a frames object (`u32::MAX`: none).
#[no_mangle]
pub extern "C" fn mvtap_web_frames_index(id: u32, i: u32) -> u32 {
    TABLE.with(|t| match t.borrow().objects.get(&id) {
        Some(Object::Frames(f)) => f
            .get(i as usize)
            .map_or(u32::MAX, |f| u32::try_from(f.frame).unwrap_or(u32::MAX)),
        _ => u32::MAX,
    })
}

/// A synthetic scene (parts 0-5 of the object); `supersample` samples
/// per pixel side.
#[no_mangle]
#[allow(clippy::too_many_arguments)]
pub extern "C" fn mvtap_web_synth(
    seed: u32,
    views: u32,
    frames: u32,
    height: u32,
    width: u32,
    points: u32,
    moving_cameras: u32,
    supersample: u32,
) -> u32 {
    host::install_panic_hook();
    done(
        api::synth(
            seed,
            views,
            frames,
            height,
            width,
            points,
            moving_cameras != 0,
            supersample,
        )
        .map(|s| Object::Synth(Box::new(s))),
    )
}

/// Lifts the queries of `view` into the other views; the scene's buffers
/// are consumed. Returns a float object with the new queries.
#[no_mangle]
#[allow(clippy::too_many_arguments)]
pub extern "C" fn mvtap_web_lift(
    views: u32,
    frames: u32,
    height: u32,
    width: u32,
    video: u32,
    queries: u32,
    intrinsics: u32,
    extrinsics: u32,
    view: u32,
) -> u32 {
    host::install_panic_hook();
    let run = || -> Result<Object, String> {
        let arrays = scene_arrays(video, queries, intrinsics, extrinsics)?;
        let scene = api::scene(&arrays.args(views, frames, height, width))?;
        api::lift(&scene, view).map(|(q, _)| Object::Floats(q))
    };
    done(run())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn error() -> String {
        LAST_ERROR.with(|e| e.borrow().clone())
    }

    fn fill_floats(data: &[f32]) -> u32 {
        let id = mvtap_web_alloc_floats(data.len());
        let mut ok = false;
        TABLE.with(|t| {
            if let Some(Object::Floats(v)) = t.borrow_mut().objects.get_mut(&id) {
                v.copy_from_slice(data);
                ok = true;
            }
        });
        assert!(ok);
        id
    }

    #[test]
    fn round_trip_through_handles() {
        let s = mvtap_web_synth(5, 2, 6, 40, 48, 6, 0, 2);
        assert_ne!(s, 0, "{}", error());
        assert_eq!(mvtap_web_part_len(s, 0), 2 * 6 * 40 * 48 * 3);
        assert_eq!(mvtap_web_part_len(s, 1), 2 * 6 * 3);
        assert_eq!(mvtap_web_part_len(s, 9), 0);
        assert!(mvtap_web_part_ptr(s, 9).is_null());
        let Some(Object::Synth(scene)) = take(s) else {
            panic!("not a synth scene")
        };
        let video = mvtap_web_alloc_bytes(scene.video.len());
        TABLE.with(|t| {
            if let Some(Object::Bytes(v)) = t.borrow_mut().objects.get_mut(&video) {
                v.copy_from_slice(&scene.video);
            }
        });
        let q = fill_floats(&scene.queries);
        let k = fill_floats(&scene.intrinsics);
        let e = fill_floats(&scene.extrinsics);
        let klt = mvtap_web_tracker_klt();
        let r = mvtap_web_track(klt, 2, 6, 40, 48, video, q, k, e, 4, 0, 0, 0);
        assert_ne!(r, 0, "{}", error());
        assert_eq!(mvtap_web_part_len(r, 0), 2 * 6 * 6 * 2);
        assert_eq!(mvtap_web_part_len(r, 2), 2 * 6 * 6);
        // The inputs were consumed.
        assert_eq!(mvtap_web_part_len(q, 0), 0);
        mvtap_web_free(r);
        // A freed tracker and bad buffers fail with a message.
        mvtap_web_free(klt);
        let q = fill_floats(&scene.queries);
        assert_eq!(
            mvtap_web_track(klt, 2, 6, 40, 48, 0, q, 0, 0, 4, 0, 0, 0),
            0
        );
        assert_eq!(error(), "the tracker was freed");
        let bytes = mvtap_web_alloc_bytes(3);
        assert_eq!(mvtap_web_tracker_from_bytes(bytes), 0);
        assert!(!error().is_empty());
        assert_eq!(mvtap_web_error_len(), error().len());
    }

    fn fill_bytes(data: &[u8]) -> u32 {
        let id = mvtap_web_alloc_bytes(data.len());
        TABLE.with(|t| {
            if let Some(Object::Bytes(v)) = t.borrow_mut().objects.get_mut(&id) {
                v.copy_from_slice(data);
            }
        });
        id
    }

    fn floats_of(id: u32, part: u32) -> Vec<f32> {
        let (ptr, len) = (mvtap_web_part_ptr(id, part), mvtap_web_part_len(id, part));
        assert!(!ptr.is_null());
        TABLE
            .with(|t| match t.borrow().objects.get(&id) {
                Some(Object::Frames(f)) => {
                    let f = &f[part as usize / 3];
                    match part % 3 {
                        0 => f.tracks.clone(),
                        1 => f.visibility.clone(),
                        _ => f.confidence.clone(),
                    }
                }
                _ => panic!("not frames"),
            })
            .into_iter()
            .take(len)
            .collect()
    }

    #[test]
    fn online_through_handles_equals_track() {
        let weights = std::fs::read(
            std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("../fixtures/mvtap_tiny/weights.safetensors"),
        )
        .unwrap();
        let tracker = mvtap_web_tracker_from_bytes(fill_bytes(&weights));
        assert_ne!(tracker, 0, "{}", error());
        let s = api::synth(4, 2, 10, 48, 64, 5, true, 1).unwrap();
        let (v, t_, n, one) = (2usize, 10usize, 5usize, 48 * 64 * 3);
        let r = mvtap_web_track(
            tracker,
            2,
            10,
            48,
            64,
            fill_bytes(&s.video),
            fill_floats(&s.queries),
            fill_floats(&s.intrinsics),
            fill_floats(&s.extrinsics),
            4,
            1,
            0,
            0,
        );
        assert_ne!(r, 0, "{}", error());
        let Some(Object::Tracks(offline)) = take(r) else {
            panic!("not tracks")
        };
        let stream = mvtap_web_online_open(
            tracker,
            2,
            48,
            64,
            fill_floats(&s.queries),
            0,
            0,
            1,
            4,
            1,
            0,
            0,
        );
        assert_ne!(stream, 0, "{}", error());
        // The stream holds what it needs.
        mvtap_web_free(tracker);
        let mut tracks = vec![0f32; v * t_ * n * 2];
        let mut seen = 0;
        let mut collect = |frames: u32| {
            assert_ne!(frames, 0, "{}", error());
            for i in 0..mvtap_web_frames_count(frames) {
                let f = mvtap_web_frames_index(frames, i) as usize;
                assert_eq!(f, seen);
                let part = floats_of(frames, 3 * i);
                for view in 0..v {
                    let dst = (view * t_ + f) * n * 2;
                    tracks[dst..dst + n * 2]
                        .copy_from_slice(&part[view * n * 2..(view + 1) * n * 2]);
                }
                seen += 1;
            }
            mvtap_web_free(frames);
        };
        for t in 0..t_ {
            let frame: Vec<u8> = (0..v)
                .flat_map(|view| s.video[(view * t_ + t) * one..(view * t_ + t + 1) * one].to_vec())
                .collect();
            let pick = |a: &[f32], k: usize| -> Vec<f32> {
                (0..v)
                    .flat_map(|view| a[(view * t_ + t) * k..(view * t_ + t + 1) * k].to_vec())
                    .collect()
            };
            collect(mvtap_web_online_push(
                stream,
                fill_bytes(&frame),
                fill_floats(&pick(&s.intrinsics, 9)),
                fill_floats(&pick(&s.extrinsics, 16)),
            ));
        }
        collect(mvtap_web_online_finish(stream));
        assert_eq!(seen, t_);
        let bits = |x: &[f32]| x.iter().map(|f| f.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&tracks), bits(&offline.tracks));
        // Used up, then freed: messages, no panic.
        assert_eq!(mvtap_web_online_finish(stream), 0);
        assert!(error().contains("finished"), "{}", error());
        mvtap_web_free(stream);
        assert_eq!(mvtap_web_online_push(stream, fill_bytes(&[0; 3]), 0, 0), 0);
        assert!(error().contains("freed"), "{}", error());
    }
}
