/*
 * online.c - online streams through the C API: frames pushed one at a
 * time, the ready frames concatenated equal mvtap_track on the same clip
 * bit for bit; the stream outlives its tracker; the error paths.
 *
 *   online FIXTURE_DIR [--quick]     (e.g. fixtures/mvtap_tiny)
 *
 * --quick (for valgrind): the error paths and a one-frame stream whose
 * returned arrays are read, without the whole-clip comparison.
 */
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "check.h"
#include "fixture.h"
#include "mvtap.h"
#include "npz.h"

/* A non-NULL value that must be replaced by NULL on error. */
#define SENTINEL ((MvtapOnline *)(uintptr_t)0x1)

/* Copies the ready frames of the last push or finish into (V, T, N) arrays. */
static void collect(const MvtapOnline *s, uint32_t ready, const MvtapScene *sc, uint32_t *next,
                    float *tr, float *vis, float *conf) {
  uint32_t i, v, n = sc->points, t_ = sc->frames;
  MvtapOnlineFrame f;
  for (i = 0; i < ready; i++) {
    CHECK_STATUS(mvtap_online_frame(s, i, &f), MVTAP_OK);
    CHECK(f.frame == *next);
    CHECK(f.views == sc->views && f.points == n);
    if (f.frame != *next || f.frame >= t_ || f.points != n) return;
    for (v = 0; v < sc->views; v++) {
      size_t dst = ((size_t)v * t_ + f.frame) * n, src = (size_t)v * n;
      memcpy(tr + dst * 2, f.tracks + src * 2, n * 2 * sizeof(float));
      memcpy(vis + dst, f.visibility + src, n * sizeof(float));
      memcpy(conf + dst, f.confidence + src, n * sizeof(float));
    }
    (*next)++;
  }
}

/* Frame t of every view, view-major, into out (V*H*W*3). */
static void frame_of(const MvtapScene *sc, uint32_t t, uint8_t *out) {
  size_t one = (size_t)sc->height * sc->width * 3;
  uint32_t v;
  for (v = 0; v < sc->views; v++) {
    memcpy(out + v * one, sc->video + ((size_t)v * sc->frames + t) * one, one);
  }
}

/* The cameras of frame t of every view: k (V*9), e (V*16). */
static void cameras_of(const MvtapScene *sc, uint32_t t, float *k, float *e) {
  uint32_t v;
  for (v = 0; v < sc->views; v++) {
    memcpy(k + v * 9, sc->intrinsics + ((size_t)v * sc->frames + t) * 9, 9 * sizeof(float));
    memcpy(e + v * 16, sc->extrinsics + ((size_t)v * sc->frames + t) * 16, 16 * sizeof(float));
  }
}

int main(int argc, char **argv) {
  char path[1024], err[512];
  Fixture fx;
  MvtapTracker *model = NULL, *klt = NULL;
  MvtapOnline *s = SENTINEL, *s2 = NULL;
  MvtapOptions o;
  MvtapOnlineSetup setup;
  MvtapOnlineFrame f;
  const MvtapScene *sc;
  float *tr, *vis, *conf, *tr2, *vis2, *conf2, *k, *e;
  uint8_t *frame;
  size_t n, frame_len;
  uint32_t t, ready = 99, next = 0;
  int quick;

  if (argc < 2 || argc > 3 || (argc == 3 && strcmp(argv[2], "--quick") != 0)) {
    fprintf(stderr, "usage: %s FIXTURE_DIR [--quick]\n", argv[0]);
    return 2;
  }
  quick = argc == 3;
  snprintf(path, sizeof path, "%s/input.npz", argv[1]);
  if (fixture_load(path, &fx, err, sizeof err) != 0) {
    fprintf(stderr, "%s\n", err);
    return 2;
  }
  sc = &fx.scene;
  n = (size_t)sc->views * sc->frames * sc->points;
  frame_len = (size_t)sc->views * sc->height * sc->width * 3;
  tr = (float *)malloc(n * 2 * sizeof(float));
  vis = (float *)malloc(n * sizeof(float));
  conf = (float *)malloc(n * sizeof(float));
  tr2 = (float *)malloc(n * 2 * sizeof(float));
  vis2 = (float *)malloc(n * sizeof(float));
  conf2 = (float *)malloc(n * sizeof(float));
  k = (float *)malloc(sc->views * 9 * sizeof(float));
  e = (float *)malloc(sc->views * 16 * sizeof(float));
  frame = (uint8_t *)malloc(frame_len);
  if (!tr || !vis || !conf || !tr2 || !vis2 || !conf2 || !k || !e || !frame) return 2;

  snprintf(path, sizeof path, "%s/weights.safetensors", argv[1]);
  CHECK_STATUS(mvtap_tracker_open(path, &model), MVTAP_OK);
  mvtap_options_default(&o);
  o.resolution = MVTAP_RESOLUTION_NATIVE;
  memset(&setup, 0, sizeof setup);
  setup.views = sc->views;
  setup.height = sc->height;
  setup.width = sc->width;
  setup.points = sc->points;
  setup.queries = sc->queries;
  setup.per_frame_cameras = 1;
  if (quick) {
    o.iters = 1; /* valgrind's time: one refinement per window */
    goto errors;
  }
  CHECK_STATUS(mvtap_track(model, sc, &o, tr, vis, conf), MVTAP_OK);

  /* The same clip online, one frame at a time, cameras with every frame. */
  CHECK_STATUS(mvtap_online_open(model, &setup, &o, &s), MVTAP_OK);
  /* The stream holds the network: the tracker may go first. */
  mvtap_tracker_free(model);
  model = NULL;
  memset(tr2, 0xff, n * 2 * sizeof(float));
  for (t = 0; t < sc->frames; t++) {
    frame_of(sc, t, frame);
    cameras_of(sc, t, k, e);
    CHECK_STATUS(mvtap_online_push(s, frame, frame_len, k, e, &ready), MVTAP_OK);
    collect(s, ready, sc, &next, tr2, vis2, conf2);
  }
  CHECK_STATUS(mvtap_online_finish(s, &ready), MVTAP_OK);
  collect(s, ready, sc, &next, tr2, vis2, conf2);
  CHECK(next == sc->frames);
  CHECK(memcmp(tr, tr2, n * 2 * sizeof(float)) == 0);
  CHECK(memcmp(vis, vis2, n * sizeof(float)) == 0);
  CHECK(memcmp(conf, conf2, n * sizeof(float)) == 0);
  printf("ok  online == mvtap_track bit for bit (%u frames pushed one at a time)\n", sc->frames);

  /* Used up: push and finish after finish, a frame past the ready ones. */
  CHECK_STATUS(mvtap_online_push(s, frame, frame_len, k, e, &ready), MVTAP_ERR_INPUT);
  CHECK(ready == 0);
  CHECK(strstr(mvtap_last_error(), "finished") != NULL);
  CHECK_STATUS(mvtap_online_finish(s, &ready), MVTAP_ERR_INPUT);
  CHECK_STATUS(mvtap_online_frame(s, 0, &f), MVTAP_ERR_ARGUMENT);
  mvtap_online_free(s);
  s = NULL;
  snprintf(path, sizeof path, "%s/weights.safetensors", argv[1]);
  CHECK_STATUS(mvtap_tracker_open(path, &model), MVTAP_OK);

errors:
  /* Opening: NULLs, zero sizes, bad options, cameras missing. */
  s = SENTINEL;
  CHECK_STATUS(mvtap_online_open(NULL, &setup, NULL, &s), MVTAP_ERR_ARGUMENT);
  CHECK(s == NULL);
  CHECK_STATUS(mvtap_online_open(model, NULL, NULL, &s), MVTAP_ERR_ARGUMENT);
  CHECK_STATUS(mvtap_online_open(model, &setup, NULL, NULL), MVTAP_ERR_ARGUMENT);
  setup.points = 0;
  CHECK_STATUS(mvtap_online_open(model, &setup, NULL, &s), MVTAP_ERR_ARGUMENT);
  setup.points = sc->points;
  o.iters = 0;
  CHECK_STATUS(mvtap_online_open(model, &setup, &o, &s), MVTAP_ERR_ARGUMENT);
  o.iters = quick ? 1 : 4;
  setup.per_frame_cameras = 0;
  CHECK_STATUS(mvtap_online_open(model, &setup, &o, &s), MVTAP_ERR_INPUT);
  CHECK(strstr(mvtap_last_error(), "needs cameras") != NULL);
  setup.queries = NULL;
  CHECK_STATUS(mvtap_online_open(model, &setup, &o, &s), MVTAP_ERR_ARGUMENT);
  setup.queries = sc->queries;

  /* Fixed cameras (frame 0's): pushes bring none. */
  cameras_of(sc, 0, k, e);
  setup.intrinsics = k;
  setup.extrinsics = e;
  CHECK_STATUS(mvtap_online_open(model, &setup, &o, &s2), MVTAP_OK);
  frame_of(sc, 0, frame);
  CHECK_STATUS(mvtap_online_push(s2, frame, frame_len, k, e, &ready), MVTAP_ERR_INPUT);
  CHECK(strstr(mvtap_last_error(), "fixed at setup") != NULL);
  CHECK_STATUS(mvtap_online_push(s2, frame, frame_len, k, NULL, &ready), MVTAP_ERR_ARGUMENT);
  CHECK_STATUS(mvtap_online_push(s2, NULL, frame_len, NULL, NULL, &ready), MVTAP_ERR_ARGUMENT);
  CHECK_STATUS(mvtap_online_push(NULL, frame, frame_len, NULL, NULL, &ready), MVTAP_ERR_ARGUMENT);
  CHECK_STATUS(mvtap_online_finish(s2, &ready), MVTAP_ERR_INPUT); /* no frames yet */
  CHECK_STATUS(mvtap_online_push(s2, frame, frame_len, NULL, NULL, NULL), MVTAP_OK);
  /* Queries: zero points, NULL, then a query outside the frame. */
  CHECK_STATUS(mvtap_online_add_queries(s2, 0, sc->queries), MVTAP_ERR_ARGUMENT);
  CHECK_STATUS(mvtap_online_add_queries(s2, 1, NULL), MVTAP_ERR_ARGUMENT);
  {
    float q[6 * 3];
    uint32_t i;
    for (i = 0; i < sc->views && i < 6; i++) {
      q[i * 3] = 0.0f;
      q[i * 3 + 1] = 1e6f;
      q[i * 3 + 2] = 1.0f;
    }
    if (sc->views <= 6) {
      CHECK_STATUS(mvtap_online_add_queries(s2, 1, q), MVTAP_ERR_INPUT);
      for (i = 0; i < sc->views; i++) q[i * 3 + 1] = 2.0f;
      CHECK_STATUS(mvtap_online_add_queries(s2, 1, q), MVTAP_OK);
    }
  }
  CHECK_STATUS(mvtap_online_finish(s2, &ready), MVTAP_OK);
  CHECK(ready == 1);
  CHECK_STATUS(mvtap_online_frame(s2, 0, &f), MVTAP_OK);
  CHECK(f.frame == 0 && f.points == sc->points + 1 && f.views == sc->views);
  {
    /* Every returned value is readable and finite. */
    size_t i, m = (size_t)f.views * f.points;
    int finite = 1;
    for (i = 0; i < m * 2; i++) finite &= f.tracks[i] == f.tracks[i];
    for (i = 0; i < m; i++) finite &= f.visibility[i] >= 0.0f && f.confidence[i] <= 1.0f;
    CHECK(finite);
  }
  CHECK_STATUS(mvtap_online_frame(s2, 0, NULL), MVTAP_ERR_ARGUMENT);
  CHECK_STATUS(mvtap_online_frame(NULL, 0, &f), MVTAP_ERR_ARGUMENT);
  mvtap_online_free(s2);
  mvtap_online_free(NULL);

  /* The wrong frame size (one byte short) is refused; the stream stays usable. */
  setup.intrinsics = NULL;
  setup.extrinsics = NULL;
  setup.per_frame_cameras = 1;
  CHECK_STATUS(mvtap_online_open(model, &setup, &o, &s2), MVTAP_OK);
  cameras_of(sc, 0, k, e);
  CHECK_STATUS(mvtap_online_push(s2, frame, frame_len - 1, k, e, &ready), MVTAP_ERR_INPUT);
  CHECK(strstr(mvtap_last_error(), "expected V*H*W*3") != NULL);
  CHECK_STATUS(mvtap_online_push(s2, frame, frame_len, k, e, &ready), MVTAP_OK);
  mvtap_online_free(s2);

  /* The weight-free tracker opens a stream or refuses it cleanly. */
  CHECK_STATUS(mvtap_tracker_klt(&klt), MVTAP_OK);
  setup.width = sc->width;
  {
    MvtapStatus st = mvtap_online_open(klt, &setup, NULL, &s2);
    CHECK(st == MVTAP_OK || (st == MVTAP_ERR_ARGUMENT && strstr(mvtap_last_error(), "no online mode")));
    printf("ok  weight-free online: %s\n", st == MVTAP_OK ? "opened" : mvtap_last_error());
    mvtap_online_free(s2);
  }

  mvtap_tracker_free(klt);
  mvtap_tracker_free(model);
  fixture_free(&fx);
  free(tr);
  free(vis);
  free(conf);
  free(tr2);
  free(vis2);
  free(conf2);
  free(k);
  free(e);
  free(frame);
  if (failures) {
    fprintf(stderr, "online: %d failures\n", failures);
    return 1;
  }
  printf("online: all passed\n");
  return 0;
}
