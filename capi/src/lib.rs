//! The C ABI of mvtap: `libmvtap.a` / `libmvtap.so`, declared by
//! `capi/include/mvtap.h`.
//!
//! This file handles C types and pointers only: every call into the library
//! goes through its binding core ([`mvtap::binding`]), which the wasm
//! module and the Python package share. Each exported function checks its
//! pointers, catches panics, and records this thread's error message.

// Every `unsafe` operation sits in its own block with a `// SAFETY:` line,
// also inside the exported `unsafe extern "C" fn`s.
#![deny(unsafe_op_in_unsafe_fn, clippy::undocumented_unsafe_blocks)]

use std::cell::RefCell;
use std::ffi::{c_char, c_void, CStr, CString};
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::PathBuf;

use mvtap::binding::{
    self, Engine, FrameCameraArrays, OnlineArrays, OnlineStream, RunOptions, SceneArrays,
};
use mvtap::tracker::FinalFrame;
use mvtap::ErrorKind;

#[cfg(test)]
mod abi_check;

/// A loaded tracker (opaque to C).
pub struct MvtapTracker {
    engine: Engine,
}

// A tracker is shared between threads by C callers.
const _: () = {
    const fn shareable<T: Send + Sync>() {}
    shareable::<MvtapTracker>()
};

/// An online stream (opaque to C): frames pushed one at a time, with the
/// frames that became final at the last push or finish.
pub struct MvtapOnline {
    stream: OnlineStream,
    ready: Vec<FinalFrame>,
}

// A stream may be handed to another thread (one call at a time).
const _: () = {
    const fn movable<T: Send>() {}
    movable::<MvtapOnline>()
};

/// What an online stream tracks (`MvtapOnlineSetup` in the header).
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct MvtapOnlineSetup {
    /// Views V.
    pub views: u32,
    /// Frame height H.
    pub height: u32,
    /// Frame width W.
    pub width: u32,
    /// Query points N per view at the start.
    pub points: u32,
    /// `views*points*3` (t, x, y).
    pub queries: *const f32,
    /// Fixed cameras: `views*9`, or NULL.
    pub intrinsics: *const f32,
    /// Fixed cameras: `views*16`, or NULL.
    pub extrinsics: *const f32,
    /// Fixed cameras: `views*5` distortion, or NULL.
    pub distortion: *const f32,
    /// Non-zero: every push brings its frame's cameras.
    pub per_frame_cameras: u32,
}

/// One final frame of an online stream (`MvtapOnlineFrame` in the header),
/// pointing into the stream.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct MvtapOnlineFrame {
    /// The frame's index in the stream.
    pub frame: u32,
    /// Views V.
    pub views: u32,
    /// Points N.
    pub points: u32,
    /// `views*points*2`.
    pub tracks: *const f32,
    /// `views*points`.
    pub visibility: *const f32,
    /// `views*points`.
    pub confidence: *const f32,
}

/// What a call returned (`MvtapStatus` in the header).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MvtapStatus {
    /// Success.
    Ok = 0,
    /// NULL pointer, zero size, bad option value.
    ErrArgument = 1,
    /// File missing or unreadable.
    ErrIo = 2,
    /// Weights or checkpoint malformed, or not a model we know.
    ErrFormat = 3,
    /// Scene invalid: shapes, non-finite values, cameras, queries out of range.
    ErrInput = 4,
    /// The progress callback asked to stop.
    ErrCancelled = 5,
    /// A bug: a caught panic; the message says where.
    ErrInternal = 6,
}

/// `MvtapOptions::resolution`: the weights' training resolution.
pub const MVTAP_RESOLUTION_MODEL: u32 = binding::RESOLUTION_MODEL;
/// `MvtapOptions::resolution`: the frames as given.
pub const MVTAP_RESOLUTION_NATIVE: u32 = binding::RESOLUTION_NATIVE;
/// `MvtapOptions::resolution`: `height` x `width` of the options.
pub const MVTAP_RESOLUTION_FIXED: u32 = binding::RESOLUTION_FIXED;
/// `MvtapOptions::precision`: fp32, bit-identical for any thread count.
pub const MVTAP_PRECISION_EXACT: u32 = binding::PRECISION_EXACT;
/// `MvtapOptions::precision`: faster arithmetic where available.
pub const MVTAP_PRECISION_FAST: u32 = binding::PRECISION_FAST;

/// A multi-view video with cameras and queries, borrowed from the caller.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct MvtapScene {
    /// Number of views (cameras), V.
    pub views: u32,
    /// Frames per view, T.
    pub frames: u32,
    /// Frame height in pixels, H.
    pub height: u32,
    /// Frame width in pixels, W.
    pub width: u32,
    /// Query points, N.
    pub points: u32,
    /// `views*frames*height*width*3` RGB bytes.
    pub video: *const u8,
    /// `views*points*3` (t, x, y).
    pub queries: *const f32,
    /// `views*frames*9` or NULL.
    pub intrinsics: *const f32,
    /// `views*frames*16` or NULL.
    pub extrinsics: *const f32,
}

/// Progress callback: `(user, done, total)`, non-zero cancels.
pub type MvtapProgress = Option<unsafe extern "C" fn(*mut c_void, u32, u32) -> i32>;

/// Options of one `mvtap_track` call.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct MvtapOptions {
    /// Refinement iterations per window (default 4).
    pub iters: u32,
    /// `MVTAP_RESOLUTION_*` (default MODEL).
    pub resolution: u32,
    /// Height for `MVTAP_RESOLUTION_FIXED`.
    pub height: u32,
    /// Width for `MVTAP_RESOLUTION_FIXED`.
    pub width: u32,
    /// `MVTAP_PRECISION_*` (default EXACT).
    pub precision: u32,
    /// Progress callback, may be NULL.
    pub progress: MvtapProgress,
    /// Passed to `progress`.
    pub user: *mut c_void,
}

impl Default for MvtapOptions {
    fn default() -> Self {
        Self {
            iters: 4,
            resolution: MVTAP_RESOLUTION_MODEL,
            height: 0,
            width: 0,
            precision: MVTAP_PRECISION_EXACT,
            progress: None,
            user: std::ptr::null_mut(),
        }
    }
}

/// A failed call: its status and message.
#[derive(Debug, Clone, PartialEq, Eq)]
struct Failure {
    status: MvtapStatus,
    message: String,
}

impl Failure {
    fn argument(message: impl Into<String>) -> Self {
        Self {
            status: MvtapStatus::ErrArgument,
            message: message.into(),
        }
    }
}

impl From<mvtap::Error> for Failure {
    fn from(e: mvtap::Error) -> Self {
        let status = match e.kind() {
            ErrorKind::Io => MvtapStatus::ErrIo,
            ErrorKind::Input => MvtapStatus::ErrInput,
            ErrorKind::Argument => MvtapStatus::ErrArgument,
            ErrorKind::Cancelled => MvtapStatus::ErrCancelled,
            _ => MvtapStatus::ErrFormat,
        };
        let message = match status {
            MvtapStatus::ErrCancelled => "cancelled by the progress callback".to_string(),
            _ => e.to_string(),
        };
        Self { status, message }
    }
}

thread_local! {
    /// This thread's last error message.
    static LAST_ERROR: RefCell<CString> = RefCell::new(CString::default());
    /// Where the last panic on this thread happened (set by the hook).
    static PANIC_AT: RefCell<Option<String>> = const { RefCell::new(None) };
}

fn set_last_error(message: &str) {
    let c = CString::new(message.replace('\0', " ")).unwrap_or_default();
    LAST_ERROR.with(|e| *e.borrow_mut() = c);
}

/// Records each panic's location for the error message, then runs the
/// hook that was installed before (by default: the message on stderr).
fn install_panic_hook() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let previous = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            if let Some(loc) = info.location() {
                let at = format!("{}:{}", loc.file(), loc.line());
                let _ = PANIC_AT.try_with(|p| *p.borrow_mut() = Some(at));
            }
            previous(info);
        }));
    });
}

/// Runs `body`, turning its failure or panic into a status and this
/// thread's error message.
fn guard(function: &str, body: impl FnOnce() -> Result<(), Failure>) -> MvtapStatus {
    install_panic_hook();
    PANIC_AT.with(|p| *p.borrow_mut() = None);
    let outcome = catch_unwind(AssertUnwindSafe(body));
    let failure = match outcome {
        Ok(Ok(())) => {
            set_last_error("");
            return MvtapStatus::Ok;
        }
        Ok(Err(f)) => f,
        Err(payload) => {
            let what = payload
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| payload.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "a panic".to_string());
            let at = PANIC_AT
                .with(|p| p.borrow_mut().take())
                .map(|a| format!(" at {a}"))
                .unwrap_or_default();
            Failure {
                status: MvtapStatus::ErrInternal,
                message: format!("internal error in {function}: panicked{at}: {what}"),
            }
        }
    };
    set_last_error(&format!("{function}: {}", failure.message));
    failure.status
}

/// Writes the defaults into `*options`; NULL is a no-op.
///
/// # Safety
/// `options` is NULL or points to writable memory for one `MvtapOptions`.
#[no_mangle]
pub unsafe extern "C" fn mvtap_options_default(options: *mut MvtapOptions) {
    if !options.is_null() {
        // SAFETY: non-NULL, and the caller promises it points to writable
        // memory for one MvtapOptions (possibly uninitialised: `write`
        // does not read or drop the old value).
        unsafe { options.write(MvtapOptions::default()) };
    }
}

/// Clears `*out` and checks it is not NULL.
///
/// # Safety
/// `out` is NULL or valid for writing one pointer.
unsafe fn clear_out(out: *mut *mut MvtapTracker) -> Result<(), Failure> {
    if out.is_null() {
        return Err(Failure::argument("out is NULL"));
    }
    // SAFETY: non-NULL; the caller promises it is valid for one write.
    unsafe { out.write(std::ptr::null_mut()) };
    Ok(())
}

/// Boxes `engine` into `*out`.
///
/// # Safety
/// `out` was checked by [`clear_out`].
unsafe fn give(out: *mut *mut MvtapTracker, engine: Engine) {
    let tracker = Box::into_raw(Box::new(MvtapTracker { engine }));
    // SAFETY: `out` is non-NULL and writable (checked by clear_out).
    unsafe { out.write(tracker) };
}

/// Opens a `.safetensors` file or a PyTorch checkpoint.
///
/// # Safety
/// `path` is NULL or a NUL-terminated string; `out` is NULL or writable.
#[no_mangle]
pub unsafe extern "C" fn mvtap_tracker_open(
    path: *const c_char,
    out: *mut *mut MvtapTracker,
) -> MvtapStatus {
    guard("mvtap_tracker_open", || {
        // SAFETY: forwarded caller promise on `out`.
        unsafe { clear_out(out)? };
        if path.is_null() {
            return Err(Failure::argument("path is NULL"));
        }
        // SAFETY: non-NULL and NUL-terminated by the caller's promise.
        let bytes = unsafe { CStr::from_ptr(path) }.to_bytes();
        if bytes.is_empty() {
            return Err(Failure::argument("path is empty"));
        }
        let path = path_from_bytes(bytes)?;
        let engine = Engine::from_file(&path)?;
        // SAFETY: `out` checked by clear_out above.
        unsafe { give(out, engine) };
        Ok(())
    })
}

#[cfg(unix)]
fn path_from_bytes(bytes: &[u8]) -> Result<PathBuf, Failure> {
    use std::os::unix::ffi::OsStrExt;
    Ok(PathBuf::from(std::ffi::OsStr::from_bytes(bytes)))
}

#[cfg(not(unix))]
fn path_from_bytes(bytes: &[u8]) -> Result<PathBuf, Failure> {
    std::str::from_utf8(bytes)
        .map(PathBuf::from)
        .map_err(|_| Failure::argument("path is not UTF-8"))
}

/// Builds a tracker from the bytes of a weight file (copied).
///
/// # Safety
/// `data` is NULL or readable for `len` bytes; `out` is NULL or writable.
#[no_mangle]
pub unsafe extern "C" fn mvtap_tracker_from_bytes(
    data: *const u8,
    len: usize,
    out: *mut *mut MvtapTracker,
) -> MvtapStatus {
    guard("mvtap_tracker_from_bytes", || {
        // SAFETY: forwarded caller promise on `out`.
        unsafe { clear_out(out)? };
        if data.is_null() {
            return Err(Failure::argument("data is NULL"));
        }
        if len == 0 {
            return Err(Failure::argument("len is 0"));
        }
        if len > isize::MAX as usize {
            return Err(Failure::argument("len is too large"));
        }
        // SAFETY: non-NULL, len <= isize::MAX, and readable for len bytes
        // by the caller's promise; the slice does not outlive this call
        // (the engine copies what it keeps).
        let bytes = unsafe { std::slice::from_raw_parts(data, len) };
        let engine = Engine::from_bytes(bytes)?;
        // SAFETY: `out` checked by clear_out above.
        unsafe { give(out, engine) };
        Ok(())
    })
}

/// The weight-free tracker (KLT, triangulated when there are cameras).
///
/// # Safety
/// `out` is NULL or writable.
#[no_mangle]
pub unsafe extern "C" fn mvtap_tracker_klt(out: *mut *mut MvtapTracker) -> MvtapStatus {
    guard("mvtap_tracker_klt", || {
        // SAFETY: forwarded caller promise on `out`.
        unsafe { clear_out(out)? };
        // SAFETY: `out` checked by clear_out above.
        unsafe { give(out, Engine::weight_free()) };
        Ok(())
    })
}

/// Frees a tracker; NULL is a no-op.
///
/// # Safety
/// `tracker` is NULL or came from this library and is not used afterwards.
#[no_mangle]
pub unsafe extern "C" fn mvtap_tracker_free(tracker: *mut MvtapTracker) {
    if tracker.is_null() {
        return;
    }
    // A panic while dropping must not cross the boundary; it is not
    // reported (the function returns nothing).
    let _ = catch_unwind(AssertUnwindSafe(|| {
        // SAFETY: made by Box::into_raw in `give`, freed once by contract.
        drop(unsafe { Box::from_raw(tracker) });
    }));
}

/// The length of the array `what`, or an argument error when it overflows.
fn product(what: &str, factors: &[u32]) -> Result<usize, Failure> {
    let factors: Vec<usize> = factors.iter().map(|&f| f as usize).collect();
    Ok(binding::array_len(what, "its size", &factors)?)
}

/// A caller's array as a slice (NULL checked).
///
/// # Safety
/// `ptr` is NULL or readable for `len` elements.
unsafe fn input<'a, T>(what: &str, ptr: *const T, len: usize) -> Result<&'a [T], Failure> {
    if ptr.is_null() {
        return Err(Failure::argument(format!("{what} is NULL")));
    }
    // SAFETY: non-NULL, readable for len elements (caller), len * size_of
    // <= isize::MAX (checked by `product`).
    Ok(unsafe { std::slice::from_raw_parts(ptr, len) })
}

/// Options from C values.
fn options(o: &MvtapOptions) -> Result<RunOptions, Failure> {
    Ok(RunOptions::from_codes(
        o.iters,
        o.resolution,
        o.height,
        o.width,
        o.precision,
    )?)
}

/// Tracks a scene into the caller's output arrays.
///
/// # Safety
/// Every pointer is NULL or valid for the sizes the header states:
/// `tracker` from this library, `scene` and `options` readable, the
/// scene's arrays readable for their sizes, the outputs writable for
/// theirs and overlapping nothing else passed in.
#[no_mangle]
pub unsafe extern "C" fn mvtap_track(
    tracker: *const MvtapTracker,
    scene: *const MvtapScene,
    options: *const MvtapOptions,
    tracks: *mut f32,
    visibility: *mut f32,
    confidence: *mut f32,
) -> MvtapStatus {
    guard("mvtap_track", || {
        for (name, null) in [
            ("tracker", tracker.is_null()),
            ("scene", scene.is_null()),
            ("tracks", tracks.is_null()),
            ("visibility", visibility.is_null()),
            ("confidence", confidence.is_null()),
        ] {
            if null {
                return Err(Failure::argument(format!("{name} is NULL")));
            }
        }
        // SAFETY: non-NULL; made by this library and alive by contract;
        // shared use from several threads is fine (MvtapTracker: Sync).
        let tracker = unsafe { &*tracker };
        // SAFETY: non-NULL and readable by the caller's promise; copied.
        let s = unsafe { scene.read() };
        let o = if options.is_null() {
            MvtapOptions::default()
        } else {
            // SAFETY: non-NULL and readable by the caller's promise; copied.
            unsafe { options.read() }
        };
        let run = self::options(&o)?;
        let (v, t, h, w, n) = (s.views, s.frames, s.height, s.width, s.points);
        if v == 0 || t == 0 || h == 0 || w == 0 || n == 0 {
            return Err(Failure::argument(format!(
                "scene has a zero size: views={v} frames={t} height={h} width={w} points={n}"
            )));
        }
        let video_len = product("video", &[v, t, h, w, 3])?;
        let query_len = product("queries", &[v, n, 3])?;
        let k_len = product("intrinsics", &[v, t, 9])?;
        let e_len = product("extrinsics", &[v, t, 16])?;
        let point_len = product("outputs", &[v, t, n, 2])?;
        let result = {
            // The slices end with this block, before any output is written.
            // SAFETY: readable for video_len bytes by the caller's promise.
            let video = unsafe { input("scene.video", s.video, video_len)? };
            // SAFETY: readable for query_len floats by the caller's promise.
            let queries = unsafe { input("scene.queries", s.queries, query_len)? };
            let intrinsics = if s.intrinsics.is_null() {
                None
            } else {
                // SAFETY: non-NULL, readable for k_len floats (caller).
                Some(unsafe { input("scene.intrinsics", s.intrinsics, k_len)? })
            };
            let extrinsics = if s.extrinsics.is_null() {
                None
            } else {
                // SAFETY: non-NULL, readable for e_len floats (caller).
                Some(unsafe { input("scene.extrinsics", s.extrinsics, e_len)? })
            };
            let arrays = SceneArrays {
                intrinsics,
                extrinsics,
                ..SceneArrays::new(
                    v as usize,
                    t as usize,
                    h as usize,
                    w as usize,
                    video,
                    Some(queries),
                )
            };
            let scene = arrays.scene()?;
            let mut report = |p: binding::Progress| match o.progress {
                // SAFETY: a C function pointer given by the caller for this
                // purpose, called with the caller's own `user`.
                Some(f) => unsafe { f(o.user, saturate(p.done), saturate(p.total)) != 0 },
                None => false,
            };
            tracker.engine.track(&scene, &run, &mut report)?
        };
        let out_len = point_len / 2;
        if result.tracks.len() != point_len
            || result.visibility.len() != out_len
            || result.confidence.len() != out_len
        {
            return Err(Failure {
                status: MvtapStatus::ErrInternal,
                message: "internal error: the library returned arrays of the wrong size".into(),
            });
        }
        // SAFETY: each destination is non-NULL and writable for its length
        // (caller), and does not overlap our freshly allocated sources.
        unsafe {
            std::ptr::copy_nonoverlapping(result.tracks.as_ptr(), tracks, point_len);
            std::ptr::copy_nonoverlapping(result.visibility.as_ptr(), visibility, out_len);
            std::ptr::copy_nonoverlapping(result.confidence.as_ptr(), confidence, out_len);
        }
        Ok(())
    })
}

/// Opens an online stream on `tracker`.
///
/// # Safety
/// `tracker` is NULL or from this library; `setup` and `options` NULL or
/// readable, the setup's arrays readable for their sizes; `out` NULL or
/// writable.
#[no_mangle]
pub unsafe extern "C" fn mvtap_online_open(
    tracker: *const MvtapTracker,
    setup: *const MvtapOnlineSetup,
    options: *const MvtapOptions,
    out: *mut *mut MvtapOnline,
) -> MvtapStatus {
    guard("mvtap_online_open", || {
        if out.is_null() {
            return Err(Failure::argument("out is NULL"));
        }
        // SAFETY: non-NULL; the caller promises it is valid for one write.
        unsafe { out.write(std::ptr::null_mut()) };
        if tracker.is_null() {
            return Err(Failure::argument("tracker is NULL"));
        }
        if setup.is_null() {
            return Err(Failure::argument("setup is NULL"));
        }
        // SAFETY: non-NULL; made by this library and alive by contract.
        let tracker = unsafe { &*tracker };
        // SAFETY: non-NULL and readable by the caller's promise; copied.
        let s = unsafe { setup.read() };
        let o = if options.is_null() {
            MvtapOptions::default()
        } else {
            // SAFETY: non-NULL and readable by the caller's promise; copied.
            unsafe { options.read() }
        };
        let run = self::options(&o)?;
        let (v, n) = (s.views, s.points);
        if v == 0 || s.height == 0 || s.width == 0 || n == 0 {
            return Err(Failure::argument(format!(
                "setup has a zero size: views={v} height={} width={} points={n}",
                s.height, s.width
            )));
        }
        let query_len = product("queries", &[v, n, 3])?;
        // The slices end with this block: the stream copies what it keeps.
        let stream = {
            // SAFETY: readable for query_len floats by the caller's promise.
            let queries = unsafe { input("setup.queries", s.queries, query_len)? };
            let camera = |what: &str, ptr: *const f32, k: u32| -> Result<Option<&[f32]>, Failure> {
                if ptr.is_null() {
                    return Ok(None);
                }
                let len = product(what, &[v, k])?;
                // SAFETY: non-NULL, readable for views*k floats (caller).
                Ok(Some(unsafe { input(what, ptr, len)? }))
            };
            let arrays = OnlineArrays {
                intrinsics: camera("setup.intrinsics", s.intrinsics, 9)?,
                extrinsics: camera("setup.extrinsics", s.extrinsics, 16)?,
                distortion: camera("setup.distortion", s.distortion, 5)?,
                per_frame_cameras: s.per_frame_cameras != 0,
                ..OnlineArrays::new(v as usize, s.height as usize, s.width as usize, queries)
            };
            tracker.engine.online(&arrays, &run)?
        };
        let handle = Box::into_raw(Box::new(MvtapOnline {
            stream,
            ready: Vec::new(),
        }));
        // SAFETY: `out` is non-NULL and writable (checked above).
        unsafe { out.write(handle) };
        Ok(())
    })
}

/// The stream behind a handle, checked for NULL.
///
/// # Safety
/// `stream` is NULL or from `mvtap_online_open`, not freed, used by no
/// other call at the same time.
unsafe fn stream_mut<'a>(stream: *mut MvtapOnline) -> Result<&'a mut MvtapOnline, Failure> {
    if stream.is_null() {
        return Err(Failure::argument("stream is NULL"));
    }
    // SAFETY: non-NULL, from Box::into_raw, exclusive by the caller's promise.
    Ok(unsafe { &mut *stream })
}

/// Writes the number of ready frames, when asked.
///
/// # Safety
/// `ready` is NULL or writable.
unsafe fn tell_ready(ready: *mut u32, s: &MvtapOnline) {
    if !ready.is_null() {
        // SAFETY: non-NULL and writable by the caller's promise.
        unsafe { ready.write(saturate(s.ready.len() as u64)) };
    }
}

/// Pushes the next frame of every view.
///
/// # Safety
/// `stream` NULL or a live stream used by no other call at the same time;
/// `frames` NULL or readable for `len` bytes; `intrinsics`
/// and `extrinsics` NULL or readable for views*9 and views*16 floats;
/// `ready` NULL or writable.
#[no_mangle]
pub unsafe extern "C" fn mvtap_online_push(
    stream: *mut MvtapOnline,
    frames: *const u8,
    len: usize,
    intrinsics: *const f32,
    extrinsics: *const f32,
    ready: *mut u32,
) -> MvtapStatus {
    guard("mvtap_online_push", || {
        // SAFETY: forwarded caller promise.
        let s = unsafe { stream_mut(stream)? };
        s.ready.clear();
        // SAFETY: forwarded caller promise on `ready`.
        unsafe { tell_ready(ready, s) };
        let v = saturate(s.stream.views() as u64);
        if len > isize::MAX as usize {
            return Err(Failure::argument("len is too large"));
        }
        // SAFETY: readable for `len` bytes (caller), len <= isize::MAX; the
        // core checks it is views*height*width*3.
        let frames = unsafe { input("frames", frames, len)? };
        let cameras = match (intrinsics.is_null(), extrinsics.is_null()) {
            (true, true) => None,
            (false, false) => Some(FrameCameraArrays {
                // SAFETY: non-NULL, readable for views*9 floats (caller).
                intrinsics: unsafe {
                    input("intrinsics", intrinsics, product("intrinsics", &[v, 9])?)?
                },
                // SAFETY: non-NULL, readable for views*16 floats (caller).
                extrinsics: unsafe {
                    input("extrinsics", extrinsics, product("extrinsics", &[v, 16])?)?
                },
                distortion: None,
            }),
            _ => {
                return Err(Failure::argument(
                    "intrinsics and extrinsics are given together (or neither)",
                ))
            }
        };
        s.ready = s.stream.push(frames, cameras, &mut || false)?;
        // SAFETY: forwarded caller promise on `ready`.
        unsafe { tell_ready(ready, s) };
        Ok(())
    })
}

/// Adds query points to every view.
///
/// # Safety
/// `stream` NULL or a live stream used by no other call at the same time;
/// `queries` NULL or readable for views*points*3 floats.
#[no_mangle]
pub unsafe extern "C" fn mvtap_online_add_queries(
    stream: *mut MvtapOnline,
    points: u32,
    queries: *const f32,
) -> MvtapStatus {
    guard("mvtap_online_add_queries", || {
        // SAFETY: forwarded caller promise.
        let s = unsafe { stream_mut(stream)? };
        if points == 0 {
            return Err(Failure::argument("points is 0"));
        }
        let len = product("queries", &[saturate(s.stream.views() as u64), points, 3])?;
        // SAFETY: readable for views*points*3 floats (caller).
        let queries = unsafe { input("queries", queries, len)? };
        s.stream.add_queries(queries)?;
        Ok(())
    })
}

/// Ends the stream; the frames not returned yet become ready.
///
/// # Safety
/// `stream` NULL or a live stream used by no other call at the same time;
/// `ready` NULL or writable.
#[no_mangle]
pub unsafe extern "C" fn mvtap_online_finish(
    stream: *mut MvtapOnline,
    ready: *mut u32,
) -> MvtapStatus {
    guard("mvtap_online_finish", || {
        // SAFETY: forwarded caller promise.
        let s = unsafe { stream_mut(stream)? };
        s.ready.clear();
        // SAFETY: forwarded caller promise on `ready`.
        unsafe { tell_ready(ready, s) };
        s.ready = s.stream.finish(&mut || false)?;
        // SAFETY: forwarded caller promise on `ready`.
        unsafe { tell_ready(ready, s) };
        Ok(())
    })
}

/// Ready frame `index` of the last push or finish.
///
/// # Safety
/// `stream` NULL or a live stream not being pushed to by another call;
/// `out` NULL or writable.
#[no_mangle]
pub unsafe extern "C" fn mvtap_online_frame(
    stream: *const MvtapOnline,
    index: u32,
    out: *mut MvtapOnlineFrame,
) -> MvtapStatus {
    guard("mvtap_online_frame", || {
        if stream.is_null() {
            return Err(Failure::argument("stream is NULL"));
        }
        if out.is_null() {
            return Err(Failure::argument("out is NULL"));
        }
        // SAFETY: non-NULL, from Box::into_raw, alive by contract; read only.
        let s = unsafe { &*stream };
        let Some(f) = s.ready.get(index as usize) else {
            return Err(Failure::argument(format!(
                "index {index}: the last push or finish made {} frames ready",
                s.ready.len()
            )));
        };
        let frame = MvtapOnlineFrame {
            frame: saturate(f.frame as u64),
            views: saturate(f.views as u64),
            points: saturate(f.points as u64),
            tracks: f.tracks.as_ptr(),
            visibility: f.visibility.as_ptr(),
            confidence: f.confidence.as_ptr(),
        };
        // SAFETY: non-NULL and writable by the caller's promise.
        unsafe { out.write(frame) };
        Ok(())
    })
}

/// Frees a stream; NULL is a no-op.
///
/// # Safety
/// `stream` is NULL or came from `mvtap_online_open` and is not used afterwards.
#[no_mangle]
pub unsafe extern "C" fn mvtap_online_free(stream: *mut MvtapOnline) {
    if stream.is_null() {
        return;
    }
    let _ = catch_unwind(AssertUnwindSafe(|| {
        // SAFETY: made by Box::into_raw in mvtap_online_open, freed once by contract.
        drop(unsafe { Box::from_raw(stream) });
    }));
}

/// A count as the C header's `uint32_t`, saturated.
fn saturate(n: u64) -> u32 {
    u32::try_from(n).unwrap_or(u32::MAX)
}

/// This thread's last error message ("" after success).
#[no_mangle]
pub extern "C" fn mvtap_last_error() -> *const c_char {
    LAST_ERROR
        .try_with(|e| e.borrow().as_ptr())
        .unwrap_or(c"".as_ptr())
}

/// The library version (static).
#[no_mangle]
pub extern "C" fn mvtap_version() -> *const c_char {
    const VERSION: &CStr =
        match CStr::from_bytes_with_nul(concat!(env!("CARGO_PKG_VERSION"), "\0").as_bytes()) {
            Ok(v) => v,
            Err(_) => c"unknown",
        };
    VERSION.as_ptr()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn last_error() -> String {
        // SAFETY: mvtap_last_error returns a valid NUL-terminated string.
        unsafe { CStr::from_ptr(mvtap_last_error()) }
            .to_string_lossy()
            .into_owned()
    }

    #[test]
    fn a_panic_is_an_internal_error_saying_where() {
        let status = guard("mvtap_test", || panic!("boom"));
        assert_eq!(status, MvtapStatus::ErrInternal);
        let message = last_error();
        assert!(message.contains("mvtap_test"), "{message}");
        assert!(message.contains("boom"), "{message}");
        assert!(message.contains("lib.rs:"), "{message}");
        assert_eq!(guard("mvtap_test", || Ok(())), MvtapStatus::Ok);
        assert_eq!(last_error(), "");
    }

    #[test]
    fn library_errors_map_to_categories() {
        let cases = [
            (mvtap::Error::Input("x".into()), MvtapStatus::ErrInput),
            (mvtap::Error::Cancelled, MvtapStatus::ErrCancelled),
            (mvtap::Error::Config("x".into()), MvtapStatus::ErrFormat),
            (
                mvtap::Error::WeightFormat("x".into()),
                MvtapStatus::ErrFormat,
            ),
            (
                mvtap::Error::Io {
                    path: "p".into(),
                    source: std::io::Error::from(std::io::ErrorKind::NotFound),
                },
                MvtapStatus::ErrIo,
            ),
            (
                mvtap::Error::Checkpoint(mvtap::checkpoint::CheckpointError::NotAnArchive),
                MvtapStatus::ErrFormat,
            ),
        ];
        for (e, want) in cases {
            assert_eq!(Failure::from(e).status, want);
        }
    }

    #[test]
    fn options_are_checked() {
        let ok = MvtapOptions::default();
        assert!(options(&ok).is_ok());
        for bad in [
            MvtapOptions { iters: 0, ..ok },
            MvtapOptions {
                resolution: 3,
                ..ok
            },
            MvtapOptions { precision: 2, ..ok },
            MvtapOptions {
                resolution: MVTAP_RESOLUTION_FIXED,
                height: 0,
                width: 64,
                ..ok
            },
        ] {
            assert_eq!(options(&bad).unwrap_err().status, MvtapStatus::ErrArgument);
        }
    }

    #[test]
    fn version_is_the_crate_version() {
        // SAFETY: a static NUL-terminated string.
        let v = unsafe { CStr::from_ptr(mvtap_version()) };
        assert_eq!(v.to_str().unwrap(), env!("CARGO_PKG_VERSION"));
    }
}
