/*
 * threads.c - one tracker shared by two threads gives bit-identical
 * results, equal to a run on the main thread; error messages are per
 * thread.
 *
 *   threads FIXTURE_DIR     (e.g. fixtures/mvtap_tiny)
 */
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "check.h"
#include "fixture.h"
#include "mvtap.h"

#define RUNS 3

typedef struct Job {
  const MvtapTracker *tracker;
  const MvtapScene *scene;
  size_t n;
  float *tracks, *vis, *conf; /* RUNS results, one after the other */
  MvtapStatus status;
  int message_was_empty;      /* after a failing call on the other thread */
  char error[256];
} Job;

static void *work(void *arg) {
  Job *job = (Job *)arg;
  MvtapOptions o;
  int r;
  mvtap_options_default(&o);
  o.resolution = MVTAP_RESOLUTION_NATIVE;
  job->status = MVTAP_OK;
  for (r = 0; r < RUNS && job->status == MVTAP_OK; r++) {
    job->status = mvtap_track(job->tracker, job->scene, &o, job->tracks + r * job->n * 2,
                              job->vis + r * job->n, job->conf + r * job->n);
  }
  snprintf(job->error, sizeof job->error, "%s", mvtap_last_error());
  job->message_was_empty = mvtap_last_error()[0] == '\0';
  return NULL;
}

static int alloc_job(Job *j, const MvtapTracker *t, const MvtapScene *s, size_t n) {
  memset(j, 0, sizeof *j);
  j->tracker = t;
  j->scene = s;
  j->n = n;
  j->tracks = (float *)malloc(RUNS * n * 2 * sizeof(float));
  j->vis = (float *)malloc(RUNS * n * sizeof(float));
  j->conf = (float *)malloc(RUNS * n * sizeof(float));
  return j->tracks && j->vis && j->conf ? 0 : -1;
}

static void free_job(Job *j) {
  free(j->tracks);
  free(j->vis);
  free(j->conf);
}

/* Two threads share `tracker`; every run must equal the reference. */
static void shared(const char *what, const MvtapTracker *tracker, const MvtapScene *scene) {
  size_t n = (size_t)scene->views * scene->frames * scene->points;
  Job ref, a, b;
  pthread_t ta, tb;
  int r;
  if (alloc_job(&ref, tracker, scene, n) || alloc_job(&a, tracker, scene, n) ||
      alloc_job(&b, tracker, scene, n)) {
    fprintf(stderr, "out of memory\n");
    exit(2);
  }
  work(&ref); /* on the main thread */
  CHECK(ref.status == MVTAP_OK);
  CHECK(pthread_create(&ta, NULL, work, &a) == 0);
  CHECK(pthread_create(&tb, NULL, work, &b) == 0);
  /* An error on this thread meanwhile does not show on the others. */
  CHECK_STATUS(mvtap_track(tracker, NULL, NULL, NULL, NULL, NULL), MVTAP_ERR_ARGUMENT);
  CHECK(pthread_join(ta, NULL) == 0);
  CHECK(pthread_join(tb, NULL) == 0);
  CHECK(a.status == MVTAP_OK && b.status == MVTAP_OK);
  CHECK(a.message_was_empty && b.message_was_empty);
  if (a.status != MVTAP_OK) fprintf(stderr, "%s: thread a: %s\n", what, a.error);
  if (b.status != MVTAP_OK) fprintf(stderr, "%s: thread b: %s\n", what, b.error);
  for (r = 0; r < RUNS; r++) {
    CHECK(memcmp(a.tracks + r * n * 2, ref.tracks, n * 2 * sizeof(float)) == 0);
    CHECK(memcmp(b.tracks + r * n * 2, ref.tracks, n * 2 * sizeof(float)) == 0);
    CHECK(memcmp(a.vis + r * n, ref.vis, n * sizeof(float)) == 0);
    CHECK(memcmp(b.vis + r * n, ref.vis, n * sizeof(float)) == 0);
    CHECK(memcmp(a.conf + r * n, ref.conf, n * sizeof(float)) == 0);
    CHECK(memcmp(b.conf + r * n, ref.conf, n * sizeof(float)) == 0);
  }
  printf("ok  %s: 2 threads x %d runs bit-identical to the main thread's run\n", what, RUNS);
  free_job(&ref);
  free_job(&a);
  free_job(&b);
}

int main(int argc, char **argv) {
  char path[1024], err[512];
  Fixture fx;
  MvtapTracker *model = NULL, *klt = NULL;
  if (argc != 2) {
    fprintf(stderr, "usage: %s FIXTURE_DIR\n", argv[0]);
    return 2;
  }
  snprintf(path, sizeof path, "%s/input.npz", argv[1]);
  if (fixture_load(path, &fx, err, sizeof err) != 0) {
    fprintf(stderr, "%s\n", err);
    return 2;
  }
  snprintf(path, sizeof path, "%s/weights.safetensors", argv[1]);
  CHECK_STATUS(mvtap_tracker_open(path, &model), MVTAP_OK);
  CHECK_STATUS(mvtap_tracker_klt(&klt), MVTAP_OK);
  if (model) shared("model", model, &fx.scene);
  if (klt) shared("klt", klt, &fx.scene);
  mvtap_tracker_free(model);
  mvtap_tracker_free(klt);
  fixture_free(&fx);
  if (failures) {
    fprintf(stderr, "%d check(s) failed\n", failures);
    return 1;
  }
  printf("threads: all checks passed\n");
  return 0;
}
