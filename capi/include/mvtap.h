/*
 * mvtap.h - the C API of mvtap, multi-view point tracking on the CPU.
 *
 * Link: cc app.c -Icapi/include target/release/libmvtap.a -lpthread -ldl -lm
 *
 * Conventions (those of the Rust library, see README.md):
 *   - Pixel centres are at integer coordinates: pixel (i, j) covers
 *     [j-0.5, j+0.5] x [i-0.5, i+0.5]. Points are (x, y), x right, y down,
 *     in pixels of the frames passed in.
 *   - Arrays are dense, row-major (C order), with the shapes given below;
 *     V = views, T = frames, H = height, W = width, N = points.
 *   - Intrinsics are pinhole K in pixels (fx, fy, cx, cy are read);
 *     extrinsics map world to camera (OpenCV axes: x right, y down,
 *     z forward), [R | t; 0 0 0 1].
 *
 * Ownership: the library never keeps a pointer it is given past the call
 * that received it; the caller owns every array it passes in and out.
 * Trackers are created by mvtap_tracker_open / _from_bytes / _klt and
 * released with mvtap_tracker_free; online streams by mvtap_online_open,
 * released with mvtap_online_free (the frames a stream returns point into
 * it, see MvtapOnlineFrame).
 *
 * Thread safety: a tracker may be used from several threads at once
 * (concurrent mvtap_track calls on one tracker are safe and give the same
 * results as sequential ones); it must not be freed while in use. Error
 * messages are per thread. The work of one call is spread over an internal
 * thread pool shared by the whole process.
 *
 * Errors: every function that returns MvtapStatus checks each pointer
 * argument for NULL, never lets a Rust panic escape (MVTAP_ERR_INTERNAL),
 * and sets this thread's message for mvtap_last_error ("" on success).
 */
#ifndef MVTAP_H
#define MVTAP_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/* A loaded tracker (network weights, or the weight-free KLT tracker). Opaque. */
typedef struct MvtapTracker MvtapTracker;

/* What a call returned. */
typedef enum MvtapStatus {
  MVTAP_OK = 0,
  MVTAP_ERR_ARGUMENT = 1,  /* NULL pointer, zero size, bad option value */
  MVTAP_ERR_IO = 2,        /* file missing or unreadable */
  MVTAP_ERR_FORMAT = 3,    /* weights or checkpoint malformed, or not a model we know */
  MVTAP_ERR_INPUT = 4,     /* scene invalid: shapes, non-finite values, cameras, queries out of range */
  MVTAP_ERR_CANCELLED = 5, /* the progress callback asked to stop */
  MVTAP_ERR_INTERNAL = 6   /* a bug: a caught panic; the message says where */
} MvtapStatus;

/* Values of MvtapOptions.resolution: the size the network runs at.
 *   MODEL:  the weights' training resolution (frames resized bilinearly,
 *           queries and intrinsics scaled, results mapped back);
 *   NATIVE: the frames as given (height and width divisible by 4);
 *   FIXED:  MvtapOptions.height x MvtapOptions.width (each divisible by 4).
 * Results are always in pixels of the frames passed in. */
enum { MVTAP_RESOLUTION_MODEL = 0, MVTAP_RESOLUTION_NATIVE = 1, MVTAP_RESOLUTION_FIXED = 2 };

/* Values of MvtapOptions.precision. EXACT: fp32, bit-identical for any
 * thread count. FAST: bf16 operands with fp32 accumulation in the encoder,
 * the correlation and the transformer, on the CPU's bf16 units (AMX, else
 * AVX512-BF16); tracks land within about 0.1 px of EXACT. It runs
 * EXACT where the CPU has no bf16 unit. The weight-free tracker ignores it. */
enum { MVTAP_PRECISION_EXACT = 0, MVTAP_PRECISION_FAST = 1 };

/* A multi-view video with its cameras and query points. Borrowed for the
 * duration of mvtap_track only. Every count must be non-zero. */
typedef struct MvtapScene {
  uint32_t views, frames, height, width, points;
  const uint8_t *video;      /* views*frames*height*width*3 RGB, row-major */
  const float *queries;      /* views*points*3: (t, x, y) in pixels; t == frames: not queried in that view */
  const float *intrinsics;   /* views*frames*9, row-major K; NULL when there are no cameras */
  const float *extrinsics;   /* views*frames*16, row-major world-to-camera; NULL when there are no cameras */
} MvtapScene;

/* Called as work proceeds (done <= total); return non-zero to cancel.
 * Called on the thread that called mvtap_track, first with done == 0. The
 * units are frames encoded plus windows refined (the weight-free tracker
 * reports 0 of 1 and 1 of 1). A cancelled call returns
 * MVTAP_ERR_CANCELLED at the next point where it can stop. */
typedef int32_t (*MvtapProgress)(void *user, uint32_t done, uint32_t total);

/* Options of one mvtap_track call; fill with mvtap_options_default first. */
typedef struct MvtapOptions {
  uint32_t iters;          /* default 4 */
  uint32_t resolution;     /* MVTAP_RESOLUTION_*; default MODEL */
  uint32_t height, width;  /* for MVTAP_RESOLUTION_FIXED */
  uint32_t precision;      /* MVTAP_PRECISION_*; default EXACT (FAST may fall back where the CPU lacks bf16) */
  MvtapProgress progress;  /* may be NULL */
  void *user;              /* passed to progress */
} MvtapOptions;

/* Writes the defaults: iters 4, resolution MODEL, height = width = 0,
 * precision EXACT, no progress callback. NULL is a no-op. */
void mvtap_options_default(MvtapOptions *options);

/* Loads weights from a file: .safetensors (memory-mapped), or a PyTorch
 * checkpoint .pth, .pt, .ckpt (told apart by their first bytes).
 * On success *out is a new tracker; on error *out is NULL. */
MvtapStatus mvtap_tracker_open(const char *path, MvtapTracker **out);   /* .safetensors, .pth, .pt, .ckpt */

/* Loads weights from memory (the bytes of a .safetensors file or a
 * PyTorch checkpoint); copies what it needs, so data may be freed on
 * return. len == 0 is MVTAP_ERR_ARGUMENT. */
MvtapStatus mvtap_tracker_from_bytes(const uint8_t *data, size_t len, MvtapTracker **out); /* copies what it needs */

/* The weight-free tracker: pyramidal Lucas-Kanade in each view, refined
 * by triangulation across the cameras when the scene has them. It
 * ignores iters, resolution (it runs on the frames as given) and
 * precision. */
MvtapStatus mvtap_tracker_klt(MvtapTracker **out);                       /* the weight-free tracker */

/* Releases a tracker. NULL is a no-op. */
void mvtap_tracker_free(MvtapTracker *tracker);                          /* NULL is a no-op */

/* Tracks the scene's queries in every view. Output arrays, written on
 * success (on error they may hold anything):
 *   tracks      views*frames*points*2: (x, y) in pixels
 *   visibility  views*frames*points: probability the point is visible
 *   confidence  views*frames*points: probability the estimate is within
 *               a few pixels
 * (the MV-TAP evaluation counts a point visible when
 * visibility * confidence > 0.6). The output arrays must not overlap each
 * other or the scene's arrays. options == NULL means the defaults. */
MvtapStatus mvtap_track(const MvtapTracker *tracker, const MvtapScene *scene, const MvtapOptions *options /* NULL: defaults */,
                        float *tracks /* views*frames*points*2 */, float *visibility, float *confidence /* views*frames*points */);

/* ---- Online tracking: a live rig's frames pushed as they arrive. ----
 *
 * mvtap_online_open starts a stream on a tracker; mvtap_online_push takes
 * frame t of every view (t = 0, 1, ...) and makes ready the frames whose
 * tracks became final; mvtap_online_finish ends the stream and makes the
 * rest ready. Read the ready frames with mvtap_online_frame. For the
 * learned models, the frames of all pushes and the finish, in order, are
 * bit for bit what mvtap_track gives on the whole clip (same options).
 * Trackers without an online mode refuse at open with MVTAP_ERR_ARGUMENT
 * ("... has no online mode").
 *
 * Ownership: the stream holds what it needs (the learned network is
 * shared with the tracker, not copied), so the tracker may be freed while
 * the stream is in use. A stream is used by one call at a time (it may
 * move between threads); free it with mvtap_online_free. */
typedef struct MvtapOnline MvtapOnline;

/* What a stream tracks. Borrowed for the duration of mvtap_online_open only. */
typedef struct MvtapOnlineSetup {
  uint32_t views, height, width, points; /* non-zero; frames are height x width */
  const float *queries;    /* views*points*3: (t, x, y), t the stream's frame index */
  const float *intrinsics; /* views*9 cameras fixed for the whole stream, or NULL */
  const float *extrinsics; /* views*16 world-to-camera, or NULL (with intrinsics) */
  const float *distortion; /* views*5 OpenCV (k1, k2, p1, p2, k3) of the fixed cameras, or NULL */
  uint32_t per_frame_cameras; /* non-zero: every push brings its frame's cameras (fixed ones NULL) */
} MvtapOnlineSetup;

/* One frame whose tracks are final. Its arrays point into the stream and
 * stay valid until the next push, finish or free of that stream. */
typedef struct MvtapOnlineFrame {
  uint32_t frame;            /* index in the stream */
  uint32_t views, points;    /* points: every query added before the frame became final */
  const float *tracks;       /* views*points*2: (x, y) in pixels */
  const float *visibility;   /* views*points */
  const float *confidence;   /* views*points */
} MvtapOnlineFrame;

/* Opens a stream. options: iters, resolution, precision as for mvtap_track
 * (NULL: defaults); its progress callback is not called. On error *out is NULL. */
MvtapStatus mvtap_online_open(const MvtapTracker *tracker, const MvtapOnlineSetup *setup,
                              const MvtapOptions *options /* NULL: defaults */, MvtapOnline **out);

/* Pushes the next frame: frames is len == views*height*width*3 RGB bytes
 * (frame t of every view, view-major; another len is MVTAP_ERR_INPUT). intrinsics (views*9) and extrinsics
 * (views*16) are that frame's cameras when the setup said per_frame_cameras,
 * else NULL. *ready (may be NULL) is set to the number of frames made ready
 * (0 on error). Push after finish: MVTAP_ERR_INPUT. */
MvtapStatus mvtap_online_push(MvtapOnline *stream, const uint8_t *frames, size_t len,
                              const float *intrinsics, const float *extrinsics, uint32_t *ready);

/* Adds points queries per view (views*points*3, (t, x, y)) after the
 * existing ones; refused (MVTAP_ERR_INPUT) once they would change frames
 * already made ready. */
MvtapStatus mvtap_online_add_queries(MvtapOnline *stream, uint32_t points, const float *queries);

/* Ends the stream; *ready (may be NULL) frames not made ready before are now. */
MvtapStatus mvtap_online_finish(MvtapOnline *stream, uint32_t *ready);

/* Ready frame index (0 <= index < *ready of the last push or finish), in
 * stream order. */
MvtapStatus mvtap_online_frame(const MvtapOnline *stream, uint32_t index, MvtapOnlineFrame *out);

/* Releases a stream. NULL is a no-op. */
void mvtap_online_free(MvtapOnline *stream);

/* This thread's last error message, "" after success; valid until the next call on this thread.
 * Set by every function returning MvtapStatus; never NULL. */
const char *mvtap_last_error(void);

/* The library version, e.g. "0.1.0"; a static string. */
const char *mvtap_version(void);

#ifdef __cplusplus
}
#endif

#endif /* MVTAP_H */
