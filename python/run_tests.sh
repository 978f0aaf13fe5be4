#!/usr/bin/env bash
# The Python package end to end: `pip install ./python` into a fresh venv
# (maturin builds the abi3 extension), then pytest over python/tests. The
# tests compare with the `mvtap` binary, built here first. Ray Data is
# installed for the Ray example's test (skipped, and said so, without it).
set -euo pipefail
cd "$(dirname "$0")/.."
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$PWD/target}"

cargo build --release --bin mvtap
cargo fmt --manifest-path python/Cargo.toml -- --check
cargo clippy --release --manifest-path python/Cargo.toml --all-targets -- -D warnings

work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
python3 -m venv "$work/venv"
py="$work/venv/bin/python"
"$py" -m pip install -q --upgrade pip
"$py" -m pip install -q maturin pytest numpy tqdm
if ! "$py" -m pip install -q "ray[data]"; then
  echo "note: ray could not be installed; the Ray example's test will be skipped"
fi
"$py" -m pip install ./python

# Run from outside the source tree so that the installed package is the
# one imported. pytest exits 5 when it collected no test: that is a
# failure here as much as a failing test is.
set +e
repo="$PWD"
(cd "$work" && "$py" -m pytest "$repo/python/tests" -q -rs -p no:cacheprovider)
rc=$?
set -e
if [ "$rc" -eq 5 ]; then
  echo "pytest collected no tests under python/tests" >&2
fi
exit "$rc"
