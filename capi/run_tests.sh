#!/usr/bin/env bash
# Builds libmvtap, compiles the C example and the C tests against
# capi/include/mvtap.h, runs them on the tiny fixture, and runs the example
# under valgrind (no invalid reads or writes). Called by .ci/run.
#
#   capi/run_tests.sh            # everything
#   MVTAP_NO_VALGRIND=1 capi/run_tests.sh   # skip valgrind
set -euo pipefail
cd "$(dirname "$0")/.."

CC=${CC:-cc}
CXX=${CXX:-c++}
TARGET=${CARGO_TARGET_DIR:-target}
LIB="$TARGET/release/libmvtap.a"
OUT="$TARGET/capi"
FIXTURE=fixtures/mvtap_tiny
CFLAGS=(-std=c99 -Wall -Wextra -Werror -pedantic -O1 -g -Icapi/include -Icapi/examples)
LIBS=("$LIB" -lpthread -ldl -lm)

cargo build --release -p mvtap-capi
mkdir -p "$OUT"

echo "== the header alone, as C99 and as C++"
echo '#include "mvtap.h"' | "$CC" -std=c99 -Wall -Wextra -Werror -pedantic -Icapi/include -x c -fsyntax-only -
echo '#include "mvtap.h"' | "$CXX" -x c++ -Wall -Wextra -Werror -pedantic -Icapi/include -fsyntax-only -

echo "== compile"
HELPERS=(capi/examples/fixture.c capi/examples/npz.c)
"$CC" "${CFLAGS[@]}" capi/examples/track.c "${HELPERS[@]}" "${LIBS[@]}" -o "$OUT/track"
"$CC" "${CFLAGS[@]}" capi/tests/errors.c "${HELPERS[@]}" "${LIBS[@]}" -o "$OUT/errors"
"$CC" "${CFLAGS[@]}" capi/tests/threads.c "${HELPERS[@]}" "${LIBS[@]}" -o "$OUT/threads"
"$CC" "${CFLAGS[@]}" capi/tests/soak.c "${HELPERS[@]}" "${LIBS[@]}" -o "$OUT/soak"
"$CC" "${CFLAGS[@]}" capi/tests/online.c "${HELPERS[@]}" "${LIBS[@]}" -o "$OUT/online"

echo "== the example on $FIXTURE"
"$OUT/track" "$FIXTURE/weights.safetensors" "$FIXTURE/input.npz" "$FIXTURE/expected.npz"
echo "== error paths"
"$OUT/errors" "$FIXTURE" > "$OUT/errors.log" || { cat "$OUT/errors.log"; exit 1; }
tail -n 1 "$OUT/errors.log"
echo "== one tracker, two threads"
"$OUT/threads" "$FIXTURE"
echo "== online streams (pushed frame by frame == mvtap_track bit for bit)"
"$OUT/online" "$FIXTURE" > "$OUT/online.log" || { cat "$OUT/online.log"; exit 1; }
tail -n 1 "$OUT/online.log"

# The same C programs under AddressSanitizer and UndefinedBehaviorSanitizer
# (clang, Debian's libclang-rt): out-of-bounds or use-after-free on the C
# side of the boundary and undefined behaviour in the C code fail the run.
# (The Rust library is not instrumented; valgrind below covers its
# accesses. Leaks are left to valgrind, which knows the thread pool's
# statics.)
if [ -z "${MVTAP_NO_SANITIZERS:-}" ]; then
  if ! command -v clang >/dev/null 2>&1; then
    echo "== installing clang (sanitizers)"
    SUDO=""
    [ "$(id -u)" -ne 0 ] && SUDO=sudo
    $SUDO apt-get update -qq && $SUDO apt-get install -y -qq clang >/dev/null
  fi
  SAN=(-fsanitize=address,undefined -fno-sanitize-recover=undefined -fno-omit-frame-pointer)
  for prog in examples/track tests/errors tests/threads tests/soak tests/online; do
    name=$(basename "$prog")
    clang "${CFLAGS[@]}" "${SAN[@]}" "capi/$prog.c" "${HELPERS[@]}" "${LIBS[@]}" -o "$OUT/$name-san"
  done
  export ASAN_OPTIONS=detect_leaks=0:abort_on_error=1 UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1
  echo "== under ASan + UBSan: the example, the error paths, two threads, a 20-clip soak, online"
  "$OUT/track-san" "$FIXTURE/weights.safetensors" "$FIXTURE/input.npz" "$FIXTURE/expected.npz"
  "$OUT/errors-san" "$FIXTURE" > "$OUT/errors-san.log" || { cat "$OUT/errors-san.log"; exit 1; }
  "$OUT/threads-san" "$FIXTURE"
  "$OUT/soak-san" "$FIXTURE" 20
  "$OUT/online-san" "$FIXTURE" > "$OUT/online-san.log" || { cat "$OUT/online-san.log"; exit 1; }
  unset ASAN_OPTIONS UBSAN_OPTIONS
fi

echo "== 200 clips through one tracker (peak RSS after clip 10 and 200)"
"$OUT/soak" "$FIXTURE" 200

if [ -n "${MVTAP_NO_VALGRIND:-}" ]; then
  echo "== valgrind skipped (MVTAP_NO_VALGRIND)"
  exit 0
fi
if ! command -v valgrind >/dev/null 2>&1; then
  echo "== installing valgrind"
  SUDO=""
  [ "$(id -u)" -ne 0 ] && SUDO=sudo
  $SUDO apt-get update -qq && $SUDO apt-get install -y -qq valgrind >/dev/null
fi
echo "== the example under valgrind"
# Invalid reads or writes, uses of uninitialised values and definite leaks
# fail; memory still held by the thread pool's statics at exit does not.
valgrind --error-exitcode=1 --leak-check=full --show-leak-kinds=definite \
  --errors-for-leak-kinds=definite -q \
  "$OUT/track" "$FIXTURE/weights.safetensors" "$FIXTURE/input.npz" "$FIXTURE/expected.npz"
echo "== the online test under valgrind (--quick: error paths, a one-frame stream read back)"
valgrind --error-exitcode=1 --leak-check=full --show-leak-kinds=definite \
  --errors-for-leak-kinds=definite -q "$OUT/online" "$FIXTURE" --quick > "$OUT/online-valgrind.log" \
  || { cat "$OUT/online-valgrind.log"; exit 1; }
echo "== capi: all passed"
