#!/usr/bin/env bash
# Bounded fuzzing for CI: every target for FUZZ_SECONDS (default 20) from
# its seed corpus (fuzz/corpus/<target>/). A crash fails the run and its
# input is kept under fuzz/regressions/<target>/ (commit it with the fix:
# tests/fuzz_regressions.rs replays it on stable).
set -euo pipefail
cd "$(dirname "$0")"
SECONDS_PER=${FUZZ_SECONDS:-20}
# A fixed seed by default, so that a CI run explores what the last one did
# (a crash it finds comes from the change, not from chance); FUZZ_SEED=0
# lets libFuzzer pick one, for longer runs by hand.
SEED=${FUZZ_SEED:-1}
rustup toolchain install nightly --profile minimal >/dev/null 2>&1 || true
command -v cargo-fuzz >/dev/null 2>&1 || cargo install cargo-fuzz --locked
cargo +nightly fuzz build -O
status=0
for target in $(cargo +nightly fuzz list); do
  mkdir -p "corpus/$target" "regressions/$target"
  work=$(mktemp -d)
  echo "== fuzz $target for ${SECONDS_PER}s"
  if ! cargo +nightly fuzz run -O "$target" "$work" "corpus/$target" -- \
      -seed="$SEED" -max_total_time="$SECONDS_PER" -timeout=10 -rss_limit_mb=2048 -malloc_limit_mb=1024 \
      -artifact_prefix="regressions/$target/" >"$work.log" 2>&1; then
    tail -n 40 "$work.log"
    echo "fuzz $target: a crash, hang or over-allocation; input kept under fuzz/regressions/$target/"
    status=1
  fi
  rm -rf "$work" "$work.log"
done
exit $status
