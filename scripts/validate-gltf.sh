#!/usr/bin/env bash
# Checks `segment --gltf-out` with the Khronos glTF validator: installs the npm package `gltf-validator`
# under target/gltf-validator (npm and node must be on the machine), writes a labelled GLB of a synthetic
# bend and, when ../shared/data/gltf-fox is there, of the Fox's Walk, and fails on any error or warning.
# Run from the repository root after `cargo build --release` (by .ci/run).
set -euo pipefail
BIN=target/release/strainmatch
OUT=target/gltf-validate
PREFIX=target/gltf-validator
if ! command -v node >/dev/null || ! command -v npm >/dev/null; then
  echo "validate-gltf: node/npm not found; install Node.js to run the Khronos validator" >&2
  exit 1
fi
[ -d "$PREFIX/node_modules/gltf-validator" ] || npm install --silent --no-audit --no-fund --prefix "$PREFIX" gltf-validator@2.0.0-dev.3.10 >&2
rm -rf "$OUT"
mkdir -p "$OUT"
"$BIN" synth motion bend-middle -o "$OUT/bend" --frames 12 >/dev/null 2>&1
"$BIN" segment "$OUT/bend" --events /dev/null --gltf-out "$OUT/bend.glb" 2>/dev/null
files=("$OUT/bend.glb")
if [ -f ../shared/data/gltf-fox/Fox.gltf ]; then
  "$BIN" segment "../shared/data/gltf-fox/Fox.gltf#Walk" --events /dev/null --gltf-out "$OUT/fox-walk.glb" 2>/dev/null
  files+=("$OUT/fox-walk.glb")
fi
NODE_PATH="$PREFIX/node_modules" node scripts/validate-gltf.js "${files[@]}"
