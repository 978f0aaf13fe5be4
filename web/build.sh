#!/usr/bin/env bash
# Builds mvtap for the browser into web/dist/: two wasm modules (no
# threads, memory maps or files) — mvtap_web.wasm (simd128) and
# mvtap_web_relaxed.wasm (simd128 + relaxed SIMD: fused multiply-add where
# the CPU has it), of which mvtap.js's init() loads the one the browser
# runs —, mvtap.js (the ES module of the JS API), the demo page
# (index.html, app.js, worker.js, style.css) and npz.js.
#
#   bash web/build.sh
#   python3 -m http.server -d web/dist     # then open http://127.0.0.1:8000/
set -euo pipefail
cd "$(dirname "$0")/.."

rustup target add wasm32-unknown-unknown >/dev/null 2>&1 || true
target="${CARGO_TARGET_DIR:-target}"
# The relaxed module builds into its own target directory: the two differ
# only in RUSTFLAGS, which would otherwise rebuild everything on each
# switch.
RUSTFLAGS="-C target-feature=+simd128" \
  cargo build --release --target wasm32-unknown-unknown -p mvtap-web --target-dir "$target"
RUSTFLAGS="-C target-feature=+simd128,+relaxed-simd" \
  cargo build --release --target wasm32-unknown-unknown -p mvtap-web --target-dir "$target/wasm-relaxed"

out=web/dist
rm -rf "$out"
mkdir -p "$out"
python3 web/tools/strip_wasm.py "$target/wasm32-unknown-unknown/release/mvtap_web.wasm" "$out/mvtap_web.wasm"
python3 web/tools/strip_wasm.py "$target/wasm-relaxed/wasm32-unknown-unknown/release/mvtap_web.wasm" "$out/mvtap_web_relaxed.wasm"
cp web/js/mvtap.js web/js/npz.js "$out/"
cp web/site/index.html web/site/app.js web/site/worker.js web/site/style.css "$out/"
echo "web/dist: $(ls "$out" | tr '\n' ' ')"
