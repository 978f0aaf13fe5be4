/* check.h - tiny assertion helpers for the C tests. */
#ifndef MVTAP_TEST_CHECK_H
#define MVTAP_TEST_CHECK_H

#include <stdio.h>
#include <string.h>

#include "mvtap.h"

static int failures = 0;

#define CHECK(cond)                                                   \
  do {                                                                \
    if (!(cond)) {                                                    \
      fprintf(stderr, "%s:%d: CHECK failed: %s\n", __FILE__, __LINE__, #cond); \
      failures++;                                                     \
    }                                                                 \
  } while (0)

/* The call returns `want` and, for errors, leaves a message. */
#define CHECK_STATUS(call, want)                                      \
  do {                                                                \
    MvtapStatus got_ = (call);                                        \
    if (got_ != (want)) {                                             \
      fprintf(stderr, "%s:%d: %s returned %d, expected %d (%s): %s\n", __FILE__, __LINE__, \
              #call, (int)got_, (int)(want), #want, mvtap_last_error()); \
      failures++;                                                     \
    } else if ((want) != MVTAP_OK && mvtap_last_error()[0] == '\0') { \
      fprintf(stderr, "%s:%d: %s: no error message\n", __FILE__, __LINE__, #call); \
      failures++;                                                     \
    } else if ((want) == MVTAP_OK && mvtap_last_error()[0] != '\0') { \
      fprintf(stderr, "%s:%d: %s: message after success: %s\n", __FILE__, __LINE__, #call, \
              mvtap_last_error());                                    \
      failures++;                                                     \
    } else {                                                          \
      printf("ok  %-70s %s\n", #call, mvtap_last_error());            \
    }                                                                 \
  } while (0)

#endif
