/*
 * npz.h - a minimal reader for the fixtures' .npz files (numpy's savez:
 * a zip archive of .npy arrays, stored uncompressed, zip64 headers). Only
 * what the example and the tests need: little-endian float32 and uint8,
 * C order. Not part of the mvtap API.
 */
#ifndef MVTAP_EXAMPLE_NPZ_H
#define MVTAP_EXAMPLE_NPZ_H

#include <stddef.h>

#define NPY_MAX_DIMS 8

typedef struct NpyArray {
  char dtype[8];              /* "<f4" or "|u1" */
  int ndim;
  size_t shape[NPY_MAX_DIMS];
  size_t count;               /* product of the shape */
  void *data;                 /* count elements, malloc'd; free with npy_free */
} NpyArray;

/* Reads array `name` (without ".npy") of the npz file at `path`, checking
 * its dtype is `dtype`. 0 on success; otherwise -1 with a message in
 * err (errlen bytes). */
int npz_read(const char *path, const char *name, const char *dtype, NpyArray *out,
             char *err, size_t errlen);

/* Releases the array's data (a zeroed array is fine). */
void npy_free(NpyArray *a);

/* Reads a whole file into a malloc'd buffer; NULL on failure. */
unsigned char *read_file(const char *path, size_t *len);

#endif
