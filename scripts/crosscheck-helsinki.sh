#!/usr/bin/env bash
# Recomputes tests/fixtures/helsinki-expected.json with an independent implementation of the
# landmark selection rules (pyosmium, a different PBF decoder), then rebuilds the map with
# `loci` and prints both sets of counts side by side. Needs Python 3 and PyPI access (for
# `osmium`); it is a maintenance step, not part of CI.
set -euo pipefail
cd "$(dirname "$0")/.."
venv="${TMPDIR:-/tmp}/loci-crosscheck-venv"
[ -x "$venv/bin/python" ] || python3 -m venv "$venv"
"$venv/bin/pip" install -q osmium
"$venv/bin/python" tests/fixtures/helsinki_counts.py data/helsinki.osm.pbf > tests/fixtures/helsinki-expected.json
echo "pyosmium: $(cat tests/fixtures/helsinki-expected.json)"
tmp="$(mktemp -d)"
cargo run --release --quiet -- map build data/helsinki.osm.pbf -o "$tmp/h.lmap" 2>/dev/null
echo "loci:     $(cargo run --release --quiet -- map stats "$tmp/h.lmap" --json)"
rm -rf "$tmp"
