#!/usr/bin/env bash
# The pairs the bundled models' reliability calibrations are fitted and checked on (docs/reliability.md):
#   bash scripts/recipes/reliability-data.sh [WORK_DIR]     (default runs/)
# Each group is a prepared benchmark, scored by scripts/recipes/reliability-fit.sh with `glass eval --pairs-csv`:
#   WORK/proto-tour-q5 test  seen by the synthetic model: walk 3 of its 4 training rooms (every 5th
#                            frame a query; built by scripts/recipes/protocol-data.sh SETS=tour)
#   WORK/proto-rk-q1 val     seen by the Red Kitchen model: frames 600-699 of its track, every frame
#                            a query (the raw tree of protocol-data.sh SETS=rk, prepared here with
#                            --query-every 1: 265 pairs, the 54 of proto-rk-q5's val among them)
#   WORK/rel-new-rooms       8 synthetic rooms of seed 5000, never trained on (one query per block)
#   WORK/rel-sun3d           the SUN3D study room (two runs of 50 frames; every 5th frame a query),
#                            a real scene no model saw, for checking only (its terms: SOURCE.md)
# Each step is skipped when its output exists.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
cd "$ROOT"
source scripts/env.sh
glass_need_release_binary
WORK="${1:-runs}"
SHARED="${GLASS_SHARED_DIR:-$ROOT/../shared}"
PREP=(--voxel-m 0.05 --overlap-tolerance-m 0.075)
mkdir -p "$WORK"

SETS="tour rk" bash scripts/recipes/protocol-data.sh "$WORK"

[ -f "$WORK/proto-rk-q1/metadata/val.pkl" ] ||
    "$GLASS" prepare 7scenes --raw "$WORK/proto-rk-raw" --out "$WORK/proto-rk-q1" "${PREP[@]}" --query-every 1

[ -d "$WORK/rel-synth-new" ] || "$GLASS" synth --out "$WORK/rel-synth-new" --scenes 8 --seed 5000
[ -f "$WORK/rel-new-rooms/metadata/test.pkl" ] ||
    "$GLASS" prepare 7scenes --raw "$WORK/rel-synth-new" --out "$WORK/rel-new-rooms" "${PREP[@]}"

# SUN3D: both runs of frames as the test sequences of one raw 7-Scenes scene.
sun="$SHARED/data/real/sun3d-studyroom-100"
raw="$WORK/rel-sun3d-raw/studyroom"
if [ ! -d "$raw" ]; then
    mkdir -p "$raw"
    cp "$sun/camera-intrinsics.txt" "$raw/camera-intrinsics.txt"
    ln -sfn "$(realpath "$sun/fragment-1-rgbd-frames")" "$raw/seq-01"
    ln -sfn "$(realpath "$sun/fragment-2-rgbd-frames")" "$raw/seq-02"
    : > "$raw/TrainSplit.txt"
    printf 'sequence1\nsequence2\n' > "$raw/TestSplit.txt"
fi
[ -f "$WORK/rel-sun3d/metadata/test.pkl" ] ||
    "$GLASS" prepare 7scenes --raw "$WORK/rel-sun3d-raw" --out "$WORK/rel-sun3d" "${PREP[@]}" \
        --intrinsics "$raw/camera-intrinsics.txt" --query-every 5
for d in rel-new-rooms rel-sun3d; do
    echo "== $d"; head -n 3 "$WORK/$d/summary.txt"
done
