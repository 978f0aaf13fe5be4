/*
 * fixture.h - loads a scene npz (video, queries, intrinsics, extrinsics)
 * into an MvtapScene. Shared by the example and the C tests.
 */
#ifndef MVTAP_EXAMPLE_FIXTURE_H
#define MVTAP_EXAMPLE_FIXTURE_H

#include "mvtap.h"
#include "npz.h"

typedef struct Fixture {
  NpyArray video, queries, intrinsics, extrinsics;
  MvtapScene scene; /* points into the arrays above */
} Fixture;

/* 0 on success, else -1 with a message in err. */
int fixture_load(const char *input_npz, Fixture *f, char *err, size_t errlen);

void fixture_free(Fixture *f);

#endif
