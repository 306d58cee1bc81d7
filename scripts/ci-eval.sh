#!/usr/bin/env bash
# Retrieval quality on real data (issue 6, DESIGN §2.9): prepares the evaluation set under
# target/eval-data/ from ../shared/data, then runs `strainmatch eval` with the defaults and with
# `--set preset=paper`, writing text, JSON and heat maps under target/eval/.
#
# Run from the repository root (by .ci/run, only when ../shared/data exists). It fails only on a real
# error (a command that cannot run); quality numbers never fail it. The skinned Bandai Namco output is
# CC BY-NC 4.0 data: it stays under target/ and is never committed.
#
# Environment: DATA (default ../shared/data), EVAL_DATA (target/eval-data), EVAL_OUT (target/eval),
# EVERY (keep every EVERY-th BVH frame, default 2), EXTRA_SETTINGS (a file of lines "name|--set a=b ...":
# more settings to evaluate, for the remedy table of docs/results.md).
set -euo pipefail

DATA=${DATA:-../shared/data}
EVAL_DATA=${EVAL_DATA:-target/eval-data}
EVAL_OUT=${EVAL_OUT:-target/eval}
EVERY=${EVERY:-2}
BIN=target/release/strainmatch

if [ ! -d "$DATA" ]; then
  echo "ci-eval: $DATA not found; nothing to evaluate" >&2
  exit 0
fi

cargo build --release --quiet

# Links the numbered frame files of $1 (OBJ) into $2, renumbered 0000, 0001, ... starting at frame
# offset $3 (a rotation of the frame order: another start phase of a cyclic motion).
link_frames() {
  local src=$1 dst=$2 offset=${3:-0}
  mkdir -p "$dst"
  local files
  mapfile -t files < <(find "$src" -maxdepth 1 -name '*[0-9].obj' -printf '%f\n' | sort -V)
  local n=${#files[@]} i
  for ((i = 0; i < n; i++)); do
    local f=${files[$(((i + offset) % n))]}
    ln -sf "$(realpath "$src/$f")" "$dst/$(printf '%04d' "$i").obj"
  done
}

prepare() {
  local t0=$SECONDS
  rm -rf "$EVAL_DATA"
  mkdir -p "$EVAL_DATA"
  # Bandai Namco: 4 classes × 15 styles, skinned onto the built-in tube character.
  local class bvh
  for class in walk run dash bow; do
    for bvh in "$DATA"/bandai-namco-motion-1/dataset-1_"${class}"_*.bvh; do
      "$BIN" synth skin --bvh "$bvh" -o "$EVAL_DATA/$class" --every "$EVERY" --format pc2 2>/dev/null
    done
  done
  # Horse gallop, a half-speed copy (every gap interpolated: twice the frames) and another start phase.
  local gallop=$DATA/sumner-horse-gallop
  link_frames "$gallop" "$EVAL_DATA/horse/gallop"
  link_frames "$gallop" "$EVAL_DATA/horse/gallop-phase-half" 24
  local frames
  mapfile -t frames < <(find "$gallop" -maxdepth 1 -name '*[0-9].obj' | sort -V)
  "$BIN" synth interpolate "${frames[@]}" -o "$EVAL_DATA/horse/gallop-half-speed" --frames-per-pose 2 2>/dev/null
  # Distractors (classes of one: candidates for retrieval, never queries).
  link_frames "$DATA/sumner-horse-collapse" "$EVAL_DATA/collapse/horse-collapse"
  link_frames "$DATA/walking-cat/OBJ" "$EVAL_DATA/walking-cat/walking-cat"
  # The cat and lion key poses (Sumner's deformation-transfer poses), interpolated as the paper made
  # its "Head" and "Face_1": one class of interpolated key-pose sequences.
  local animal
  for animal in cat lion; do
    mapfile -t frames < <(find "$DATA/sumner-$animal-poses" -maxdepth 1 -name '*[0-9].obj' | sort -V)
    "$BIN" synth interpolate "${frames[@]}" -o "$EVAL_DATA/poses/$animal-poses" --frames-per-pose 10 2>/dev/null
  done
  # Per source (issue 10: each scored on its own, so that a default cannot trade one for another):
  # symlinks into the pooled set, plus the CMU clips of other subjects when present.
  local src=$EVAL_DATA-sources
  rm -rf "$src"
  mkdir -p "$src/bandai" "$src/horse" "$src/poses"
  for class in walk run dash bow; do ln -s "$(realpath "$EVAL_DATA/$class")" "$src/bandai/$class"; done
  for class in horse collapse walking-cat; do ln -s "$(realpath "$EVAL_DATA/$class")" "$src/horse/$class"; done
  for class in poses collapse walking-cat; do ln -s "$(realpath "$EVAL_DATA/$class")" "$src/poses/$class"; done
  if [ -d "$DATA/cmu-mocap-dev" ]; then
    # 120 fps clips: every 8th frame gives the Bandai takes' 15 fps (30 fps, every 2nd).
    local dir
    for dir in "$DATA"/cmu-mocap-dev/*/; do
      class=$(basename "$dir")
      for bvh in "$dir"*.bvh; do
        "$BIN" synth skin --bvh "$bvh" -o "$src/cmu/$class" --every $((EVERY * 4)) --format pc2 2>/dev/null
      done
    done
  fi
  echo "ci-eval: prepared $EVAL_DATA in $((SECONDS - t0)) s" >&2
}

# evaluate NAME [--set ...]: one evaluation, outputs under $EVAL_OUT/NAME.*
evaluate() {
  local name=$1
  shift
  local t0=$SECONDS
  "$BIN" eval "$EVAL_DATA" "$@" --focus walk,run,dash,bow \
    --text "$EVAL_OUT/$name.txt" --json "$EVAL_OUT/$name.json" --heatmap "$EVAL_OUT/$name.png" >/dev/null
  echo "ci-eval: $name in $((SECONDS - t0)) s: $(head -n 3 "$EVAL_OUT/$name.txt" | tail -n 1)" >&2
}

# evaluate_sources NAME [--set ...]: the same settings on each source alone, outputs under
# $EVAL_OUT/NAME-SOURCE.* (text, JSON, heat map, confusion matrix PNG).
evaluate_sources() {
  local name=$1
  shift
  local src
  for src in "$EVAL_DATA"-sources/*/; do
    src=$(basename "$src")
    local out=$EVAL_OUT/$name-$src
    "$BIN" eval "$EVAL_DATA-sources/$src" "$@" --text "$out.txt" --json "$out.json" --heatmap "$out.png" \
      --confusion "$out-confusion.png" >/dev/null
    echo "ci-eval: $name on $src: $(head -n 3 "$out.txt" | tail -n 1)" >&2
  done
}

# invariance NAME [--set ...]: the horse gallop's invariance suite against the collapse and the walking cat.
invariance() {
  local name=$1
  shift
  "$BIN" eval --invariance "$DATA/sumner-horse-gallop" --distractor "$DATA/sumner-horse-collapse" \
    --distractor "$DATA/walking-cat/OBJ" "$@" --text "$EVAL_OUT/$name-invariance.txt" \
    --json "$EVAL_OUT/$name-invariance.json"
  echo "ci-eval: $name invariance: $(grep -c '| yes' "$EVAL_OUT/$name-invariance.txt") of 9 variants above every distractor" >&2
}

prepare
mkdir -p "$EVAL_OUT"
invariance default
invariance paper --set preset=paper
evaluate default --stages
evaluate paper --stages --set preset=paper
evaluate_sources default
evaluate_sources paper --set preset=paper
if [ -n "${EXTRA_SETTINGS:-}" ]; then
  while IFS='|' read -r name sets; do
    [ -z "$name" ] && continue
    # shellcheck disable=SC2086 # the settings are words on purpose
    evaluate "$name" $sets
    # shellcheck disable=SC2086
    evaluate_sources "$name" $sets
  done <"$EXTRA_SETTINGS"
fi
