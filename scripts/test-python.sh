#!/usr/bin/env bash
# The Python package's tests (python/tests, pytest) against the extension module of this
# checkout's workspace build, `lib_loci.so`. It is built here by `cargo build --workspace
# --lib --bins --tests`, which resolves features exactly as `cargo test --workspace` does: after
# the Rust tests it only links cdylibs (seconds), never compiles a dependency a second time.
# `pip install ./python` builds the same crate with maturin (release) for use; these tests
# check the package's code, not that packaging step.
#
# Usage: scripts/test-python.sh [PYTEST_ARGS…]
# Needs python3 (3.9 or later) with venv; pytest and numpy come from PyPI into
# target/python-venv on the first run.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --workspace --lib --bins --tests --locked --quiet
lib="$(cargo metadata --format-version 1 --no-deps | python3 -c 'import json,sys; print(json.load(sys.stdin)["target_directory"])')/debug/lib_loci.so"
if [ ! -f "$lib" ]; then
  echo "error: the build did not make $lib" >&2
  exit 1
fi
venv=target/python-venv
if [ ! -x "$venv/bin/python" ]; then
  python3 -m venv "$venv"
fi
if ! "$venv/bin/python" -c "import pytest, numpy" 2>/dev/null; then
  "$venv/bin/python" -m pip install --quiet "pytest>=7" "numpy>=1.21"
fi
stage="$(mktemp -d)"
trap 'rm -rf "$stage"' EXIT
cp -r python/loci "$stage/loci"
cp "$lib" "$stage/loci/_loci.abi3.so"
# Run from the repository root: python/ holds the unbuilt package, which must not shadow
# the staged one.
PYTHONPATH="$stage" "$venv/bin/python" -m pytest python/tests -q "$@"
