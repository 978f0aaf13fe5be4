/* fixture.c - see fixture.h. */
#include "fixture.h"

#include <stdio.h>
#include <string.h>

int fixture_load(const char *input_npz, Fixture *f, char *err, size_t errlen) {
  memset(f, 0, sizeof *f);
  if (npz_read(input_npz, "video", "|u1", &f->video, err, errlen) != 0 ||
      npz_read(input_npz, "queries", "<f4", &f->queries, err, errlen) != 0 ||
      npz_read(input_npz, "intrinsics", "<f4", &f->intrinsics, err, errlen) != 0 ||
      npz_read(input_npz, "extrinsics", "<f4", &f->extrinsics, err, errlen) != 0) {
    fixture_free(f);
    return -1;
  }
  if (f->video.ndim != 5 || f->video.shape[4] != 3 || f->queries.ndim != 3 ||
      f->queries.shape[0] != f->video.shape[0] || f->queries.shape[2] != 3) {
    snprintf(err, errlen, "%s: video is not (V,T,H,W,3) or queries not (V,N,3)", input_npz);
    fixture_free(f);
    return -1;
  }
  f->scene.views = (uint32_t)f->video.shape[0];
  f->scene.frames = (uint32_t)f->video.shape[1];
  f->scene.height = (uint32_t)f->video.shape[2];
  f->scene.width = (uint32_t)f->video.shape[3];
  f->scene.points = (uint32_t)f->queries.shape[1];
  f->scene.video = (const uint8_t *)f->video.data;
  f->scene.queries = (const float *)f->queries.data;
  f->scene.intrinsics = (const float *)f->intrinsics.data;
  f->scene.extrinsics = (const float *)f->extrinsics.data;
  return 0;
}

void fixture_free(Fixture *f) {
  npy_free(&f->video);
  npy_free(&f->queries);
  npy_free(&f->intrinsics);
  npy_free(&f->extrinsics);
}
