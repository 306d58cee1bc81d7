#!/usr/bin/env bash
# The hostile-input table of the README's "Reliability" section: each case of issue 11 (and its
# neighbours) run once against the release binary, with wall time, peak resident memory and exit code.
#
#   cargo build --release && scripts/hostile.sh > hostile.md
#
# Needs GNU time (/usr/bin/time) for the peak memory. Cases are made in a temporary directory from
# tests/data/hostile/ and the binary's own synthetic motions; nothing outside it is touched.
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/.." && pwd)
B=${B:-$ROOT/target/release/strainmatch}
H=$ROOT/tests/data/hostile
T=$(mktemp -d)
trap 'rm -rf "$T"' EXIT
cd "$T"

"$B" synth motion bend-middle -o src --frames 20 --around 8 --rings 9 > /dev/null 2>&1
"$B" synth motion bend-two -o src2 --frames 20 --around 8 --rings 9 > /dev/null 2>&1
"$B" library build src src2 -o lib.json > /dev/null 2>&1

# A sequence directory NAME holding FILE as frames 0 and 1.
seq_of() { mkdir -p "$1"; cp "$2" "$1/0000.${2##*.}"; cp "$2" "$1/0001.${2##*.}"; }
# A library edited by a Python expression on `d`.
lib_with() { python3 -c "import json,sys; d=json.load(open('lib.json')); $2; json.dump(d, open('$1','w'))"; }

echo "| case | command | time (s) | peak memory (MB) | exit |"
echo "|---|---|---:|---:|---:|"
run() {
    local case=$1; shift
    /usr/bin/time -f '%e %M %x' -o tm.txt timeout 120 "$@" > /dev/null 2> err.txt || true
    local secs kb rc
    read -r secs kb rc < <(tail -1 tm.txt)
    printf '| %s | `%s` | %s | %s | %s |\n' "$case" "$(echo "$*" | sed "s#$B#strainmatch#; s#$H/##g")" "$secs" \
        "$(awk -v k="$kb" 'BEGIN { printf "%.0f", k / 1024 }')" "$rc"
}

seq_of dup "$H/dup_faces_10k.obj"
run "10,000 faces on one edge" "$B" segment dup
python3 - <<'PY'
import math, os
os.makedirs("poly", exist_ok=True)
n = 2_000_000
with open("poly/0000.obj", "w") as f:
    f.writelines(f"v {math.cos(i*1e-6)} {math.sin(i*1e-6)} 0\n" for i in range(n))
    f.write("f " + " ".join(str(i) for i in range(1, n + 1)) + "\n")
PY
run "one 2M-vertex polygon" "$B" segment poly
mkdir g; cp src/0000.obj g/; cp src/0001.obj g/99999999999.obj
run "3.3e9 s resample gap" "$B" segment g --set resample.fps=30
run "resample.fps = 1e308" "$B" replay src --set resample.fps=1e308 --events e.jsonl
mkdir z; cp src/0000.obj src/0001.obj z/; ln -s /dev/zero z/0002.obj
run "symlink to /dev/zero" "$B" replay z --events e.jsonl
mkdir f; cp src/0000.obj src/0001.obj f/; mkfifo fifo; ln -s "$T/fifo" f/0002.obj
run "symlink to a FIFO" "$B" replay f --events e.jsonl
for c in truncated_z bom index_overflow negative_index nan nul long_line; do
    seq_of "s_$c" "$H/$c.obj"; run "OBJ $c" "$B" replay "s_$c" --events e.jsonl
done
for c in ply_huge_count ply_binary_huge_faces ply_bom; do
    seq_of "s_$c" "$H/$c.ply"; run "PLY $c" "$B" segment "s_$c"
done
mkdir p; cp "$H/huge_header.pc2" p/anim.pc2; printf 'v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n' > p/anim.obj
run "PC2 header of 2^31 points and samples" "$B" replay p/anim.pc2 --events e.jsonl
run "BVH OFFSET 1e300" "$B" synth skin --bvh "$H/bvh_offset_1e300.bvh" -o sk1
run "BVH CHANNELS 99" "$B" synth skin --bvh "$H/bvh_channels_99.bvh" -o sk2
lib_with huge.json "d['centres'][0][0] = 1e308"
run "library centres of 1e308" "$B" replay src --library huge.json --events e.jsonl
lib_with norefs.json "d['references'] = []"
run "library without references" "$B" replay src --library norefs.json --events e.jsonl
lib_with exact.json "d['ged'] = {'method': 'exact'}"
run "library edited to exact GED" "$B" replay src --library exact.json --events e.jsonl
