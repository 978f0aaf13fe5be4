/* npz.c - see npz.h. */
#include "npz.h"

#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

unsigned char *read_file(const char *path, size_t *len) {
  FILE *f = fopen(path, "rb");
  unsigned char *buf = NULL;
  long size;
  if (!f) return NULL;
  if (fseek(f, 0, SEEK_END) != 0 || (size = ftell(f)) < 0 || fseek(f, 0, SEEK_SET) != 0) {
    fclose(f);
    return NULL;
  }
  buf = (unsigned char *)malloc(size > 0 ? (size_t)size : 1);
  if (buf && fread(buf, 1, (size_t)size, f) != (size_t)size) {
    free(buf);
    buf = NULL;
  }
  fclose(f);
  if (buf) *len = (size_t)size;
  return buf;
}

static uint32_t le16(const unsigned char *p) { return (uint32_t)p[0] | (uint32_t)p[1] << 8; }
static uint32_t le32(const unsigned char *p) { return le16(p) | le16(p + 2) << 16; }
static uint64_t le64(const unsigned char *p) { return (uint64_t)le32(p) | (uint64_t)le32(p + 4) << 32; }

/* Parses an .npy member of `len` bytes into `out`. */
static int parse_npy(const unsigned char *p, size_t len, const char *dtype, NpyArray *out,
                     char *err, size_t errlen) {
  size_t hstart, hlen, item, i;
  char header[1024];
  const char *d, *s;
  if (len < 10 || memcmp(p, "\x93NUMPY", 6) != 0) {
    snprintf(err, errlen, "not an .npy array");
    return -1;
  }
  if (p[6] == 1) {
    hlen = le16(p + 8);
    hstart = 10;
  } else if (len >= 12) {
    hlen = le32(p + 8);
    hstart = 12;
  } else {
    snprintf(err, errlen, "truncated .npy header");
    return -1;
  }
  if (hlen >= sizeof header || hstart + hlen > len) {
    snprintf(err, errlen, ".npy header of %zu bytes", hlen);
    return -1;
  }
  memcpy(header, p + hstart, hlen);
  header[hlen] = '\0';
  d = strstr(header, "'descr': '");
  if (!d || strncmp(d + 10, dtype, strlen(dtype)) != 0 || d[10 + strlen(dtype)] != '\'') {
    snprintf(err, errlen, "dtype is not %s: %s", dtype, header);
    return -1;
  }
  if (!strstr(header, "'fortran_order': False")) {
    snprintf(err, errlen, "Fortran order is not supported");
    return -1;
  }
  s = strstr(header, "'shape': (");
  if (!s) {
    snprintf(err, errlen, "no shape: %s", header);
    return -1;
  }
  s += 10;
  memset(out, 0, sizeof *out);
  strcpy(out->dtype, dtype);
  out->count = 1;
  while (*s && *s != ')') {
    char *end;
    unsigned long v = strtoul(s, &end, 10);
    if (end == s || out->ndim == NPY_MAX_DIMS) {
      snprintf(err, errlen, "bad shape: %s", header);
      return -1;
    }
    out->shape[out->ndim++] = (size_t)v;
    out->count *= (size_t)v;
    s = end;
    while (*s == ',' || *s == ' ') s++;
  }
  item = strcmp(dtype, "|u1") == 0 ? 1 : 4;
  if (out->count * item > len - hstart - hlen) {
    snprintf(err, errlen, "array data truncated");
    return -1;
  }
  out->data = malloc(out->count * item > 0 ? out->count * item : 1);
  if (!out->data) {
    snprintf(err, errlen, "out of memory");
    return -1;
  }
  memcpy(out->data, p + hstart + hlen, out->count * item);
  if (item == 4) {
    /* Little-endian in the file; swap on a big-endian host. */
    const uint32_t one = 1;
    if (*(const unsigned char *)&one == 0) {
      uint32_t *w = (uint32_t *)out->data;
      for (i = 0; i < out->count; i++) w[i] = le32((const unsigned char *)&w[i]);
    }
  }
  return 0;
}

int npz_read(const char *path, const char *name, const char *dtype, NpyArray *out,
             char *err, size_t errlen) {
  size_t len = 0, pos = 0, want = strlen(name);
  unsigned char *z = read_file(path, &len);
  int rc = -1;
  memset(out, 0, sizeof *out);
  if (!z) {
    snprintf(err, errlen, "%s: cannot read", path);
    return -1;
  }
  snprintf(err, errlen, "%s: no array `%s`", path, name);
  while (pos + 30 <= len && le32(z + pos) == 0x04034b50u) {
    const unsigned char *h = z + pos;
    uint32_t flags = le16(h + 6), method = le16(h + 8);
    uint64_t csize = le32(h + 18), usize = le32(h + 22);
    size_t nlen = le16(h + 26), xlen = le16(h + 28), x = 0;
    const unsigned char *fname = h + 30, *extra = fname + nlen;
    if (pos + 30 + nlen + xlen > len) break;
    while (x + 4 <= xlen) { /* zip64 extended information */
      uint32_t id = le16(extra + x), sz = le16(extra + x + 2);
      const unsigned char *f = extra + x + 4;
      if (x + 4 + sz > xlen) break;
      if (id == 1) {
        if (usize == 0xFFFFFFFFu && sz >= 8) { usize = le64(f); f += 8; sz -= 8; }
        if (csize == 0xFFFFFFFFu && sz >= 8) { csize = le64(f); }
      }
      x += 4 + (size_t)le16(extra + x + 2);
    }
    if (flags & 8) {
      snprintf(err, errlen, "%s: zip data descriptors are not supported", path);
      break;
    }
    if (csize > len - (pos + 30 + nlen + xlen)) {
      snprintf(err, errlen, "%s: truncated archive", path);
      break;
    }
    if (nlen == want + 4 && memcmp(fname, name, want) == 0 && memcmp(fname + want, ".npy", 4) == 0) {
      if (method != 0 || csize != usize) {
        snprintf(err, errlen, "%s: `%s` is compressed (use np.savez, not savez_compressed)", path, name);
        break;
      }
      if (parse_npy(extra + xlen, (size_t)csize, dtype, out, err, errlen) == 0) rc = 0;
      break;
    }
    pos += 30 + nlen + xlen + (size_t)csize;
  }
  free(z);
  return rc;
}

void npy_free(NpyArray *a) {
  free(a->data);
  a->data = NULL;
}
