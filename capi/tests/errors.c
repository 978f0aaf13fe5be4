/*
 * errors.c - the C API's error paths and the weight-free tracker.
 *
 *   errors FIXTURE_DIR     (e.g. fixtures/mvtap_tiny)
 */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "check.h"
#include "fixture.h"
#include "mvtap.h"
#include "npz.h"

/* A non-NULL value that must be replaced by NULL on error. */
#define SENTINEL ((MvtapTracker *)(uintptr_t)0x1)

static int32_t cancel_at(void *user, uint32_t done, uint32_t total) {
  uint32_t *at = (uint32_t *)user;
  (void)total;
  return done >= *at;
}

static int32_t never(void *user, uint32_t done, uint32_t total) {
  uint32_t *calls = (uint32_t *)user;
  (*calls)++;
  return done > total; /* 0 */
}

int main(int argc, char **argv) {
  char path[1024], err[512];
  Fixture fx;
  MvtapTracker *t = SENTINEL, *model = NULL, *klt = NULL, *copy = NULL;
  MvtapOptions o;
  MvtapScene s;
  float *tr, *vis, *conf, *tr2, *vis2, *conf2;
  float *queries;
  size_t n, i, len = 0;
  unsigned char *bytes;
  uint32_t at, calls = 0;
  static const unsigned char garbage[64] = "this is not a weight file, nor a checkpoint; only bytes.";

  if (argc != 2) {
    fprintf(stderr, "usage: %s FIXTURE_DIR\n", argv[0]);
    return 2;
  }
  snprintf(path, sizeof path, "%s/input.npz", argv[1]);
  if (fixture_load(path, &fx, err, sizeof err) != 0) {
    fprintf(stderr, "%s\n", err);
    return 2;
  }
  n = (size_t)fx.scene.views * fx.scene.frames * fx.scene.points;
  tr = (float *)malloc(n * 2 * sizeof(float));
  vis = (float *)malloc(n * sizeof(float));
  conf = (float *)malloc(n * sizeof(float));
  tr2 = (float *)malloc(n * 2 * sizeof(float));
  vis2 = (float *)malloc(n * sizeof(float));
  conf2 = (float *)malloc(n * sizeof(float));
  queries = (float *)malloc(fx.queries.count * sizeof(float));
  if (!tr || !vis || !conf || !tr2 || !vis2 || !conf2 || !queries) return 2;

  /* Defaults. */
  mvtap_options_default(NULL);
  memset(&o, 0xff, sizeof o);
  mvtap_options_default(&o);
  CHECK(o.iters == 4 && o.resolution == MVTAP_RESOLUTION_MODEL && o.precision == MVTAP_PRECISION_EXACT);
  CHECK(o.progress == NULL && o.user == NULL && o.height == 0 && o.width == 0);
  CHECK(strlen(mvtap_version()) > 0);
  mvtap_tracker_free(NULL);

  /* Opening: NULLs, missing file, garbage. *out is NULL after each error. */
  CHECK_STATUS(mvtap_tracker_open(NULL, &t), MVTAP_ERR_ARGUMENT);
  CHECK(t == NULL);
  CHECK_STATUS(mvtap_tracker_open("x.safetensors", NULL), MVTAP_ERR_ARGUMENT);
  t = SENTINEL;
  CHECK_STATUS(mvtap_tracker_open("", &t), MVTAP_ERR_ARGUMENT);
  CHECK(t == NULL);
  t = SENTINEL;
  CHECK_STATUS(mvtap_tracker_open("/nonexistent/mvtap/weights.safetensors", &t), MVTAP_ERR_IO);
  CHECK(t == NULL);
  t = SENTINEL;
  CHECK_STATUS(mvtap_tracker_open("/nonexistent/mvtap/checkpoint.ckpt", &t), MVTAP_ERR_IO);
  CHECK(t == NULL);
  t = SENTINEL;
  CHECK_STATUS(mvtap_tracker_open(path /* an npz: a zip, not a checkpoint */, &t), MVTAP_ERR_FORMAT);
  CHECK(t == NULL);
  t = SENTINEL;
  CHECK_STATUS(mvtap_tracker_from_bytes(NULL, 10, &t), MVTAP_ERR_ARGUMENT);
  CHECK(t == NULL);
  t = SENTINEL;
  CHECK_STATUS(mvtap_tracker_from_bytes(garbage, 0, &t), MVTAP_ERR_ARGUMENT);
  CHECK(t == NULL);
  CHECK_STATUS(mvtap_tracker_from_bytes(garbage, sizeof garbage, NULL), MVTAP_ERR_ARGUMENT);
  t = SENTINEL;
  CHECK_STATUS(mvtap_tracker_from_bytes(garbage, sizeof garbage, &t), MVTAP_ERR_FORMAT);
  CHECK(t == NULL);
  t = SENTINEL;
  CHECK_STATUS(mvtap_tracker_from_bytes((const unsigned char *)"PK\x03\x04garbage", 11, &t), MVTAP_ERR_FORMAT);
  CHECK(t == NULL);
  CHECK_STATUS(mvtap_tracker_klt(NULL), MVTAP_ERR_ARGUMENT);

  snprintf(path, sizeof path, "%s/weights.safetensors", argv[1]);
  CHECK_STATUS(mvtap_tracker_open(path, &model), MVTAP_OK);
  CHECK_STATUS(mvtap_tracker_klt(&klt), MVTAP_OK);
  if (!model || !klt) {
    fprintf(stderr, "cannot continue without trackers\n");
    return 1;
  }

  /* Truncated weights are a format error. */
  bytes = read_file(path, &len);
  CHECK(bytes != NULL);
  if (bytes) {
    t = SENTINEL;
    CHECK_STATUS(mvtap_tracker_from_bytes(bytes, len / 2, &t), MVTAP_ERR_FORMAT);
    CHECK(t == NULL);
    /* The whole file from memory, freed before use: same results as open. */
    CHECK_STATUS(mvtap_tracker_from_bytes(bytes, len, &copy), MVTAP_OK);
    memset(bytes, 0, len);
    free(bytes);
  }

  mvtap_options_default(&o);
  o.resolution = MVTAP_RESOLUTION_NATIVE;

  /* mvtap_track: NULL arguments. */
  CHECK_STATUS(mvtap_track(NULL, &fx.scene, &o, tr, vis, conf), MVTAP_ERR_ARGUMENT);
  CHECK_STATUS(mvtap_track(model, NULL, &o, tr, vis, conf), MVTAP_ERR_ARGUMENT);
  CHECK_STATUS(mvtap_track(model, &fx.scene, &o, NULL, vis, conf), MVTAP_ERR_ARGUMENT);
  CHECK_STATUS(mvtap_track(model, &fx.scene, &o, tr, NULL, conf), MVTAP_ERR_ARGUMENT);
  CHECK_STATUS(mvtap_track(model, &fx.scene, &o, tr, vis, NULL), MVTAP_ERR_ARGUMENT);
  s = fx.scene;
  s.video = NULL;
  CHECK_STATUS(mvtap_track(model, &s, &o, tr, vis, conf), MVTAP_ERR_ARGUMENT);
  s = fx.scene;
  s.queries = NULL;
  CHECK_STATUS(mvtap_track(model, &s, &o, tr, vis, conf), MVTAP_ERR_ARGUMENT);
  /* Zero sizes. */
  s = fx.scene;
  s.points = 0;
  CHECK_STATUS(mvtap_track(model, &s, &o, tr, vis, conf), MVTAP_ERR_ARGUMENT);
  s = fx.scene;
  s.views = 0;
  CHECK_STATUS(mvtap_track(klt, &s, &o, tr, vis, conf), MVTAP_ERR_ARGUMENT);
  s = fx.scene;
  s.frames = 0xFFFFFFFFu;
  s.height = 0xFFFFFFFFu;
  s.width = 0xFFFFFFFFu;
  CHECK_STATUS(mvtap_track(model, &s, &o, tr, vis, conf), MVTAP_ERR_ARGUMENT);
  /* Bad options. */
  o.iters = 0;
  CHECK_STATUS(mvtap_track(model, &fx.scene, &o, tr, vis, conf), MVTAP_ERR_ARGUMENT);
  mvtap_options_default(&o);
  o.resolution = 3;
  CHECK_STATUS(mvtap_track(model, &fx.scene, &o, tr, vis, conf), MVTAP_ERR_ARGUMENT);
  o.resolution = MVTAP_RESOLUTION_FIXED;
  CHECK_STATUS(mvtap_track(model, &fx.scene, &o, tr, vis, conf), MVTAP_ERR_ARGUMENT);
  o.height = 66; /* not divisible by the stride: the library's input error */
  o.width = 64;
  CHECK_STATUS(mvtap_track(model, &fx.scene, &o, tr, vis, conf), MVTAP_ERR_INPUT);
  mvtap_options_default(&o);
  o.resolution = MVTAP_RESOLUTION_NATIVE;
  o.precision = 2;
  CHECK_STATUS(mvtap_track(model, &fx.scene, &o, tr, vis, conf), MVTAP_ERR_ARGUMENT);
  CHECK_STATUS(mvtap_track(klt, &fx.scene, &o, tr, vis, conf), MVTAP_ERR_ARGUMENT);
  o.precision = MVTAP_PRECISION_EXACT;

  /* Invalid scenes: the library's validation. */
  s = fx.scene;
  s.queries = queries;
  memcpy(queries, fx.queries.data, fx.queries.count * sizeof(float));
  queries[1] = (float)NAN;
  CHECK_STATUS(mvtap_track(model, &s, &o, tr, vis, conf), MVTAP_ERR_INPUT);
  CHECK_STATUS(mvtap_track(klt, &s, &o, tr, vis, conf), MVTAP_ERR_INPUT);
  memcpy(queries, fx.queries.data, fx.queries.count * sizeof(float));
  queries[0] = (float)fx.scene.frames + 1.0f; /* frame > T */
  CHECK_STATUS(mvtap_track(model, &s, &o, tr, vis, conf), MVTAP_ERR_INPUT);
  CHECK_STATUS(mvtap_track(klt, &s, &o, tr, vis, conf), MVTAP_ERR_INPUT);
  memcpy(queries, fx.queries.data, fx.queries.count * sizeof(float));
  queries[0] = 0.0f;
  queries[1] = (float)fx.scene.width + 10.0f; /* outside the frame */
  CHECK_STATUS(mvtap_track(model, &s, &o, tr, vis, conf), MVTAP_ERR_INPUT);
  s = fx.scene;
  s.intrinsics = NULL;
  s.extrinsics = NULL; /* this model uses the camera embedding */
  CHECK_STATUS(mvtap_track(model, &s, &o, tr, vis, conf), MVTAP_ERR_INPUT);
  s = fx.scene;
  s.extrinsics = NULL; /* one without the other */
  CHECK_STATUS(mvtap_track(model, &s, &o, tr, vis, conf), MVTAP_ERR_INPUT);
  CHECK_STATUS(mvtap_track(klt, &s, &o, tr, vis, conf), MVTAP_ERR_INPUT);

  /* Cancel from the callback: at once, mid-run, and for the klt tracker. */
  o.progress = cancel_at;
  o.user = &at;
  at = 0;
  CHECK_STATUS(mvtap_track(model, &fx.scene, &o, tr, vis, conf), MVTAP_ERR_CANCELLED);
  at = 5;
  CHECK_STATUS(mvtap_track(model, &fx.scene, &o, tr, vis, conf), MVTAP_ERR_CANCELLED);
  at = 0;
  CHECK_STATUS(mvtap_track(klt, &fx.scene, &o, tr, vis, conf), MVTAP_ERR_CANCELLED);
  at = 1;
  CHECK_STATUS(mvtap_track(klt, &fx.scene, &o, tr, vis, conf), MVTAP_ERR_CANCELLED);

  /* Success clears the message; results are sane. */
  o.progress = never;
  o.user = &calls;
  CHECK_STATUS(mvtap_track(model, &fx.scene, &o, tr, vis, conf), MVTAP_OK);
  CHECK(calls > 1);
  CHECK(strcmp(mvtap_last_error(), "") == 0);
  CHECK_STATUS(mvtap_track(model, &fx.scene, NULL, tr2, vis2, conf2), MVTAP_OK); /* defaults: MODEL */
  if (copy) {
    CHECK_STATUS(mvtap_track(copy, &fx.scene, &o, tr2, vis2, conf2), MVTAP_OK);
    CHECK(memcmp(tr, tr2, n * 2 * sizeof(float)) == 0);
    CHECK(memcmp(vis, vis2, n * sizeof(float)) == 0);
    CHECK(memcmp(conf, conf2, n * sizeof(float)) == 0);
  }
  /* The same weights as a Lightning checkpoint (its hyper-parameters give
   * the same configuration): bit-identical results. */
  {
    MvtapTracker *ck = NULL;
    snprintf(path, sizeof path, "%s/checkpoint.ckpt", argv[1]);
    CHECK_STATUS(mvtap_tracker_open(path, &ck), MVTAP_OK);
    if (ck) {
      CHECK_STATUS(mvtap_track(ck, &fx.scene, &o, tr2, vis2, conf2), MVTAP_OK);
      CHECK(memcmp(tr, tr2, n * 2 * sizeof(float)) == 0);
      CHECK(memcmp(vis, vis2, n * sizeof(float)) == 0);
      CHECK(memcmp(conf, conf2, n * sizeof(float)) == 0);
      mvtap_tracker_free(ck);
    }
    /* A bare state dict: opens (configuration inferred from the shapes with
     * the released defaults, so its answers differ). */
    snprintf(path, sizeof path, "%s/checkpoint.pth", argv[1]);
    ck = NULL;
    CHECK_STATUS(mvtap_tracker_open(path, &ck), MVTAP_OK);
    mvtap_tracker_free(ck);
  }
  for (i = 0; i < n; i++) {
    CHECK(isfinite(tr[2 * i]) && isfinite(tr[2 * i + 1]));
    CHECK(vis[i] >= 0.0f && vis[i] <= 1.0f && conf[i] >= 0.0f && conf[i] <= 1.0f);
  }

  /* FAST: accepted, and within a pixel of EXACT (bf16 operands; equal
   * where the CPU has no bf16 unit). */
  o.precision = MVTAP_PRECISION_FAST;
  CHECK_STATUS(mvtap_track(model, &fx.scene, &o, tr2, vis2, conf2), MVTAP_OK);
  for (i = 0; i < n * 2; i++) CHECK(isfinite(tr2[i]) && fabsf(tr2[i] - tr[i]) <= 1.0f);
  o.precision = MVTAP_PRECISION_EXACT;

  /* The weight-free tracker: with cameras (triangulated) and without. */
  CHECK_STATUS(mvtap_track(klt, &fx.scene, &o, tr, vis, conf), MVTAP_OK);
  s = fx.scene;
  s.intrinsics = NULL;
  s.extrinsics = NULL;
  CHECK_STATUS(mvtap_track(klt, &s, NULL, tr2, vis2, conf2), MVTAP_OK);
  for (i = 0; i < n * 2; i++) CHECK(isfinite(tr[i]) && isfinite(tr2[i]));

  mvtap_tracker_free(model);
  mvtap_tracker_free(klt);
  mvtap_tracker_free(copy);
  free(tr);
  free(vis);
  free(conf);
  free(tr2);
  free(vis2);
  free(conf2);
  free(queries);
  fixture_free(&fx);
  if (failures) {
    fprintf(stderr, "%d check(s) failed\n", failures);
    return 1;
  }
  printf("errors: all checks passed\n");
  return 0;
}
