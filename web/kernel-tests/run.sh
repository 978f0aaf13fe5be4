#!/usr/bin/env bash
# The kernels' tests (tests/kernels) under wasm, in node: built for
# wasm32-wasip1 twice, with simd128 (as web/dist/mvtap_web.wasm) and with
# simd128 + relaxed SIMD (as mvtap_web_relaxed.wasm; node 20 runs it with
# --experimental-wasm-relaxed-simd, a node whose engine has it by default
# without), each run through wasi_run.mjs.
#
#   bash web/kernel-tests/run.sh
set -euo pipefail
cd "$(dirname "$0")"

rustup target add wasm32-wasip1 >/dev/null 2>&1 || true
target="${CARGO_TARGET_DIR:-../../target}/wasm-kernel-tests"
# The thread test needs threads (wasm32-wasip1 has none).
skip=(--skip with_level_is_scoped_to_the_thread)
for features in simd128 simd128,relaxed-simd; do
  flags="-C target-feature=+${features//,/,+}"
  node_flags=""
  if [[ $features == *relaxed* ]] && ! node --input-type=module -e \
      "import('$(pwd)/../js/mvtap.js').then((m) => process.exit(m.simdSupport().relaxed ? 0 : 1))"; then
    node_flags="--experimental-wasm-relaxed-simd"
  fi
  echo "kernel tests under wasm32-wasip1 ($features)"
  RUSTFLAGS="$flags" \
  CARGO_TARGET_WASM32_WASIP1_RUNNER="node $node_flags --no-warnings $(pwd)/wasi_run.mjs" \
    cargo test --release --locked --target wasm32-wasip1 --target-dir "$target/$features" \
      --test kernels -- "${skip[@]}"
done
