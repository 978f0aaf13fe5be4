/*
 * soak.c - many clips through one loaded tracker: every result equals the
 * first clip's (the same scene each time), and the peak resident memory
 * after clip 10 and after the last clip agree within 2% (nothing grows
 * per clip). Prints both figures.
 *
 *   soak FIXTURE_DIR CLIPS     (e.g. fixtures/mvtap_tiny 200)
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "check.h"
#include "fixture.h"
#include "mvtap.h"

/* VmHWM (peak resident set) of this process in KiB; 0 where unknown. */
static long peak_rss_kib(void) {
  char line[256];
  long kib = 0;
  FILE *f = fopen("/proc/self/status", "r");
  if (!f) return 0;
  while (fgets(line, sizeof line, f)) {
    if (strncmp(line, "VmHWM:", 6) == 0) kib = strtol(line + 6, NULL, 10);
  }
  fclose(f);
  return kib;
}

int main(int argc, char **argv) {
  char path[1024], err[512];
  Fixture fx;
  MvtapTracker *tracker = NULL;
  MvtapOptions o;
  size_t n;
  long clips, c, after10 = 0, after_all;
  float *tracks, *vis, *conf, *first;
  if (argc != 3 || (clips = strtol(argv[2], NULL, 10)) < 10) {
    fprintf(stderr, "usage: %s FIXTURE_DIR CLIPS (at least 10)\n", argv[0]);
    return 2;
  }
  snprintf(path, sizeof path, "%s/input.npz", argv[1]);
  if (fixture_load(path, &fx, err, sizeof err) != 0) {
    fprintf(stderr, "%s\n", err);
    return 2;
  }
  snprintf(path, sizeof path, "%s/weights.safetensors", argv[1]);
  CHECK_STATUS(mvtap_tracker_open(path, &tracker), MVTAP_OK);
  if (!tracker) return 1;
  mvtap_options_default(&o);
  o.resolution = MVTAP_RESOLUTION_NATIVE;
  n = (size_t)fx.scene.views * fx.scene.frames * fx.scene.points;
  tracks = (float *)malloc(n * 2 * sizeof(float));
  first = (float *)malloc(n * 2 * sizeof(float));
  vis = (float *)malloc(n * sizeof(float));
  conf = (float *)malloc(n * sizeof(float));
  if (!tracks || !first || !vis || !conf) {
    fprintf(stderr, "out of memory\n");
    return 2;
  }
  for (c = 1; c <= clips; c++) {
    if (mvtap_track(tracker, &fx.scene, &o, tracks, vis, conf) != MVTAP_OK) {
      fprintf(stderr, "clip %ld: %s\n", c, mvtap_last_error());
      return 1;
    }
    if (c == 1) memcpy(first, tracks, n * 2 * sizeof(float));
    else if (memcmp(first, tracks, n * 2 * sizeof(float)) != 0) {
      fprintf(stderr, "clip %ld differs from clip 1\n", c);
      return 1;
    }
    if (c == 10) after10 = peak_rss_kib();
  }
  after_all = peak_rss_kib();
  printf("soak: %ld clips, peak RSS after clip 10: %ld KiB, after clip %ld: %ld KiB\n", clips,
         after10, clips, after_all);
  /* Within 2% (where /proc tells). */
  CHECK(after10 == 0 || (after_all - after10) * 50 <= after10);
  mvtap_tracker_free(tracker);
  fixture_free(&fx);
  free(tracks);
  free(first);
  free(vis);
  free(conf);
  if (failures) return 1;
  printf("soak: all checks passed\n");
  return 0;
}
