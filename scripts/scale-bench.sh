#!/usr/bin/env bash
# Scaling measurements of docs/scaling.md: a synthetic library of N references made with `synth motion`
# (variants of kind, speed, phase, noise and amplitude), then `library build` and `similarity` on
#   1 worker with one rayon thread (the serial baseline), 1 worker with rayon's default threads (today),
#   2 worker threads in one process, and 2 processes × 1 worker over localhost,
# each time checking the output is byte-identical to the first, and printing wall time and the bytes the
# workers exchanged (from the `cluster worker ...` lines on stderr).
#
# Run from the repository root: scripts/scale-bench.sh [N] (default 96). Environment: OUT (default
# target/scale), FRAMES (frames per reference, default 40), EXTRA (more `--set` words for every command,
# e.g. "--set codebook.prototype_cap=0"), COMMANDS (default "library similarity"). The references are PC2
# point caches (one NAME.pc2 with its NAME.obj), so 2,000 of them take 0.5 GB rather than 80,000 OBJ files.
set -euo pipefail

N=${1:-96}
OUT=${OUT:-target/scale}
FRAMES=${FRAMES:-40}
EXTRA=${EXTRA:-}
COMMANDS=${COMMANDS:-library similarity}
BIN=target/release/strainmatch

cargo build --release --quiet
mkdir -p "$OUT"
LIB="$OUT/lib-$N"
if [ ! -d "$LIB" ]; then
  mkdir -p "$LIB"
  kinds=(bend-middle bend-two bend-both twist rigid)
  for ((i = 0; i < N; i++)); do
    kind=${kinds[$((i % ${#kinds[@]}))]}
    v=$((i / ${#kinds[@]}))
    speed=$(awk -v v="$v" 'BEGIN { printf "%.2f", 0.75 + 0.25 * (v % 4) }')
    phase=$(awk -v v="$v" 'BEGIN { printf "%.2f", 0.1 * (v % 7) }')
    noise=$(awk -v v="$v" 'BEGIN { printf "%.4f", 0.001 * (v % 3) }')
    amplitude=$(awk -v v="$v" 'BEGIN { printf "%.2f", 0.8 + 0.1 * (v % 5) }')
    "$BIN" synth motion "$kind" --out "$LIB" --name "$(printf '%04d' "$i")-$kind" --format pc2 \
      --frames "$FRAMES" --speed "$speed" --phase "$phase" --noise "$noise" --seed "$((i + 1))" \
      --amplitude "$amplitude" >/dev/null
  done
fi
mapfile -t SEQS < <(find "$LIB" -mindepth 1 -maxdepth 1 -name '*.pc2' | sort)
echo "scale-bench: $N references ($FRAMES frames each) under $LIB" >&2

port() { python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])'; }

# run NAME OUTFILE COMMAND...: one shape of one command; prints wall seconds and exchanged bytes.
measure() {
  local name=$1 shape=$2 out=$3
  shift 3
  local t0 t1 bytes
  case $shape in
  serial) t0=$(date +%s.%N); RAYON_NUM_THREADS=1 "$BIN" "$@" "$out.$name" 2>"$OUT/$name.err" >/dev/null ;;
  rayon) t0=$(date +%s.%N); "$BIN" "$@" "$out.$name" 2>"$OUT/$name.err" >/dev/null ;;
  threads) t0=$(date +%s.%N); "$BIN" "$@" "$out.$name" --workers 2 2>"$OUT/$name.err" >/dev/null ;;
  processes)
    local hosts="$OUT/hosts"
    printf '127.0.0.1:%s\n127.0.0.1:%s\n' "$(port)" "$(port)" >"$hosts"
    t0=$(date +%s.%N)
    RAYON_NUM_THREADS=1 "$BIN" "$@" "$out.$name" --processes 2 --process 1 --hostfile "$hosts" \
      2>"$OUT/$name.err1" >/dev/null &
    RAYON_NUM_THREADS=1 "$BIN" "$@" "$out.$name" --processes 2 --process 0 --hostfile "$hosts" \
      2>"$OUT/$name.err" >/dev/null
    wait
    cat "$OUT/$name.err1" >>"$OUT/$name.err"
    ;;
  esac
  t1=$(date +%s.%N)
  bytes=$(awk '/^cluster worker/ { b += $8; p += $14 } END { printf "%d bytes to workers, %d to processes", b, p }' \
    "$OUT/$name.err")
  printf '%-28s %7.2f s   %s\n' "$name" "$(echo "$t1 - $t0" | bc)" "$bytes"
}

if [[ " $COMMANDS " == *" library "* ]]; then
  for shape in serial rayon threads processes; do
    # shellcheck disable=SC2086 # EXTRA is words on purpose
    measure "library-$shape" "$shape" "$OUT/lib.json" library build "${SEQS[@]}" $EXTRA -o
  done
  for shape in rayon threads processes; do
    cmp "$OUT/lib.json.library-serial" "$OUT/lib.json.library-$shape" || echo "scale-bench: library-$shape DIFFERS" >&2
  done
fi
if [[ " $COMMANDS " == *" similarity "* ]]; then
  for shape in serial rayon threads processes; do
    # shellcheck disable=SC2086
    measure "similarity-$shape" "$shape" "$OUT/m.csv" similarity "${SEQS[@]}" $EXTRA -o
  done
  for shape in rayon threads processes; do
    cmp "$OUT/m.csv.similarity-serial" "$OUT/m.csv.similarity-$shape" || echo "scale-bench: similarity-$shape DIFFERS" >&2
  done
fi
