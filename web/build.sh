#!/usr/bin/env bash
# Builds mvtap for the browser into web/dist/: the wasm (simd128, no
# threads, memory maps or files), mvtap.js (the ES module of the JS API),
# the demo page (index.html, app.js, worker.js, style.css) and npz.js.
#
#   bash web/build.sh
#   python3 -m http.server -d web/dist     # then open http://127.0.0.1:8000/
set -euo pipefail
cd "$(dirname "$0")/.."

rustup target add wasm32-unknown-unknown >/dev/null 2>&1 || true
RUSTFLAGS="-C target-feature=+simd128" \
  cargo build --release --target wasm32-unknown-unknown -p mvtap-web

target="${CARGO_TARGET_DIR:-target}"
out=web/dist
rm -rf "$out"
mkdir -p "$out"
python3 web/tools/strip_wasm.py "$target/wasm32-unknown-unknown/release/mvtap_web.wasm" "$out/mvtap_web.wasm"
cp web/js/mvtap.js web/js/npz.js "$out/"
cp web/site/index.html web/site/app.js web/site/worker.js web/site/style.css "$out/"
echo "web/dist: $(ls "$out" | tr '\n' ' ')"
