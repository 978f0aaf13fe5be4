/*
 * track.c - the mvtap C API end to end: load weights, read a fixture's
 * scene, track it, and compare with the fixture's expected results.
 *
 *   track WEIGHTS INPUT.npz EXPECTED.npz
 *
 * e.g. track fixtures/mvtap_tiny/weights.safetensors \
 *            fixtures/mvtap_tiny/input.npz fixtures/mvtap_tiny/expected.npz
 *
 * Prints the worst absolute differences; exits 1 when they exceed the
 * golden tolerances of fixtures/README.md (2e-3 px for tracks, 2e-4 for
 * visibility and confidence), 2 on any error.
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>

#include "fixture.h"
#include "mvtap.h"
#include "npz.h"

#define TRACKS_TOL 2e-3
#define PROB_TOL 2e-4

typedef struct Count {
  uint32_t calls, done, total;
} Count;

static int32_t on_progress(void *user, uint32_t done, uint32_t total) {
  Count *c = (Count *)user;
  c->calls++;
  c->done = done;
  c->total = total;
  return 0; /* non-zero would cancel */
}

static double worst(const float *got, const float *want, size_t n) {
  double w = 0.0;
  size_t i;
  for (i = 0; i < n; i++) {
    double d = fabs((double)got[i] - (double)want[i]);
    if (!(d <= w)) w = d; /* NaN propagates */
  }
  return w;
}

int main(int argc, char **argv) {
  char err[512];
  Fixture fx;
  NpyArray exp_tracks, exp_vis, exp_conf;
  MvtapTracker *tracker = NULL;
  MvtapOptions options;
  Count count = {0, 0, 0};
  float *tracks, *vis, *conf;
  size_t n;
  MvtapStatus st;
  double dt, dv, dc;
  int rc;

  if (argc != 4) {
    fprintf(stderr, "usage: %s WEIGHTS INPUT.npz EXPECTED.npz\n", argv[0]);
    return 2;
  }
  printf("mvtap %s\n", mvtap_version());
  if (fixture_load(argv[2], &fx, err, sizeof err) != 0) {
    fprintf(stderr, "%s\n", err);
    return 2;
  }
  if (npz_read(argv[3], "tracks", "<f4", &exp_tracks, err, sizeof err) != 0 ||
      npz_read(argv[3], "visibility", "<f4", &exp_vis, err, sizeof err) != 0 ||
      npz_read(argv[3], "confidence", "<f4", &exp_conf, err, sizeof err) != 0) {
    fprintf(stderr, "%s\n", err);
    return 2;
  }
  n = (size_t)fx.scene.views * fx.scene.frames * fx.scene.points;
  if (exp_tracks.count != n * 2 || exp_vis.count != n || exp_conf.count != n) {
    fprintf(stderr, "%s: expected arrays do not match the scene's V*T*N = %zu\n", argv[3], n);
    return 2;
  }

  st = mvtap_tracker_open(argv[1], &tracker);
  if (st != MVTAP_OK) {
    fprintf(stderr, "mvtap_tracker_open: status %d: %s\n", (int)st, mvtap_last_error());
    return 2;
  }
  mvtap_options_default(&options);
  options.resolution = MVTAP_RESOLUTION_NATIVE; /* the fixtures' answers are at native size */
  options.progress = on_progress;
  options.user = &count;

  tracks = (float *)malloc(n * 2 * sizeof *tracks);
  vis = (float *)malloc(n * sizeof *vis);
  conf = (float *)malloc(n * sizeof *conf);
  if (!tracks || !vis || !conf) {
    fprintf(stderr, "out of memory\n");
    return 2;
  }
  st = mvtap_track(tracker, &fx.scene, &options, tracks, vis, conf);
  if (st != MVTAP_OK) {
    fprintf(stderr, "mvtap_track: status %d: %s\n", (int)st, mvtap_last_error());
    return 2;
  }
  dt = worst(tracks, (const float *)exp_tracks.data, n * 2);
  dv = worst(vis, (const float *)exp_vis.data, n);
  dc = worst(conf, (const float *)exp_conf.data, n);
  printf("scene: %u views, %u frames, %ux%u, %u points; progress: %u calls, %u/%u\n",
         fx.scene.views, fx.scene.frames, fx.scene.height, fx.scene.width, fx.scene.points,
         count.calls, count.done, count.total);
  printf("worst |tracks - expected| = %.3g px (tolerance %.0e)\n", dt, TRACKS_TOL);
  printf("worst |visibility - expected| = %.3g (tolerance %.0e)\n", dv, PROB_TOL);
  printf("worst |confidence - expected| = %.3g (tolerance %.0e)\n", dc, PROB_TOL);
  rc = (dt <= TRACKS_TOL && dv <= PROB_TOL && dc <= PROB_TOL && count.done == count.total) ? 0 : 1;
  printf("%s\n", rc == 0 ? "OK: within the golden tolerances" : "FAIL: outside the golden tolerances");

  free(tracks);
  free(vis);
  free(conf);
  mvtap_tracker_free(tracker);
  npy_free(&exp_tracks);
  npy_free(&exp_vis);
  npy_free(&exp_conf);
  fixture_free(&fx);
  return rc;
}
