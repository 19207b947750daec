#!/usr/bin/env bash
# Why did the synthetic rooms learn so much slower than the real Red Kitchen track? Controlled
# runs in ONE synthetic room (room 0 of seed 1000), same config and recipe as the kitchen run,
# one libtorch thread each, compared step for step:
#   WORK/d-rk           the Red Kitchen track: frames 0-599 train, 600-699 held out
#   WORK/d-one-room     roaming walks: walks 1-2 (300 frames each) train, walk 3 held out
#   WORK/d-one-walk     one roaming walk of 700 frames split as the kitchen track: 0-599 / 600-699
#   WORK/d-interleaved  the three roaming walks, every 4th block of 25 frames held out
#   WORK/d-tour-room    `glass synth --shared-tour`: walks 1-2 (500 frames each) train, walk 3 held out
# and, for each held-out set, how close its views are to the training views
# (scripts/studies/analysis/view_coverage.py), also per room of the protocol data when it is there.
# Roaming walks of one room look at different walls, so
# their held-out walk is a new view of the room, not a 7-Scenes-like second pass.
#   bash scripts/studies/diagnose-synth.sh [WORK_DIR] [EPOCHS]   (default runs/, 5 epochs)
# Needs WORK/proto-rk-q5 (scripts/recipes/protocol-data.sh). Reruns skip finished steps.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
cd "$ROOT"
source scripts/env.sh
source scripts/recipes/protocol-lib.sh
glass_need_release_binary
WORK="${1:-runs}"
EPOCHS="${2:-5}"
SHARED="${GLASS_SHARED_DIR:-$ROOT/../shared}"
PREP=(--voxel-m 0.05 --overlap-tolerance-m 0.075 --query-every 5)
[ -d "$WORK/proto-rk-q5" ] || { echo "run scripts/recipes/protocol-data.sh first ($WORK/proto-rk-q5 missing)" >&2; exit 2; }
name=synth-000

# FILE's frame into RAW_SEQ_DIR, by symlink.
link() { ln -sfn "$(realpath "$1")" "$2/$(basename "$1")"; }
prepare() { # RAW OUT [test-as-val]
    [ -d "$WORK/$2" ] && return
    "$GLASS" prepare 7scenes --raw "$WORK/$1" --out "$WORK/$2" "${PREP[@]}"
    if [ "${3:-}" = test-as-val ]; then cp "$WORK/$2/metadata/test.pkl" "$WORK/$2/metadata/val.pkl"; fi
}

[ -d "$WORK/one-room" ] || "$GLASS" synth --out "$WORK/one-room" --scenes 1 --frames 900 --sequences 3 --seed 1000
walks_raw "$WORK/one-room" "$WORK/one-room-raw"
prepare one-room-raw one-room-q5 test-as-val

[ -d "$WORK/one-walk" ] || "$GLASS" synth --out "$WORK/one-walk" --scenes 1 --frames 700 --sequences 1 --seed 1000
split_track 600 "$WORK/one-walk-raw/$name" "$WORK/one-walk/$name/camera-intrinsics.txt" "$WORK/one-walk/$name/seq-01"
prepare one-walk-raw one-walk-q5

for w in 1 2 3; do
    d="$WORK/interleaved-raw/$name-w$w"
    mkdir -p "$d/seq-01" "$d/seq-02"
    cp "$WORK/one-room/$name/camera-intrinsics.txt" "$d/"
    printf 'sequence1\nsequence2\n' > "$d/TrainSplit.txt"
    : > "$d/TestSplit.txt"
    for f in "$WORK/one-room/$name/seq-0$w"/frame-*; do
        block=$((10#$(basename "$f" | cut -c7-12) / 25))
        if [ $((block % 4)) -eq 3 ]; then link "$f" "$d/seq-02"; else link "$f" "$d/seq-01"; fi
    done
done
prepare interleaved-raw interleaved-q5

[ -d "$WORK/tour-room" ] || "$GLASS" synth --out "$WORK/tour-room" --scenes 1 --frames 1500 --sequences 3 --seed 1000 --shared-tour
walks_raw "$WORK/tour-room" "$WORK/tour-room-raw"
prepare tour-room-raw tour-room-q5 test-as-val

PY="${GLASS_TORCH_VENV:-$HOME/.cache/glass/torch-2.13.0}/bin/python"
K1="$SHARED/data/real/7scenes-redkitchen" K2="$SHARED/data/real/7scenes-redkitchen-100-699"
R="$WORK/one-room/$name" W="$WORK/one-walk/$name" I="$WORK/interleaved-raw" T="$WORK/tour-room/$name"
"$PY" scripts/studies/analysis/view_coverage.py \
    "Red Kitchen 0-599 -> 600-699" "$K1/frame-*.pose.txt,$K2/frame-*.pose.txt" 0:600 "$K2/frame-*.pose.txt" 600:700 \
    "roaming walks 1-2 -> walk 3" "$R/seq-01/frame-*.pose.txt,$R/seq-02/frame-*.pose.txt" 0:1000 "$R/seq-03/frame-*.pose.txt" 0:1000 \
    "one roaming walk 0-599 -> 600-699" "$W/seq-01/frame-*.pose.txt" 0:600 "$W/seq-01/frame-*.pose.txt" 600:700 \
    "roaming walks, every 4th block held out" "$I/*/seq-01/frame-*.pose.txt" 0:1000 "$I/*/seq-02/frame-*.pose.txt" 0:1000 \
    "shared tour walks 1-2 -> walk 3" "$T/seq-01/frame-*.pose.txt,$T/seq-02/frame-*.pose.txt" 0:1000 "$T/seq-03/frame-*.pose.txt" 0:1000

# The same per room of the protocol data (scripts/recipes/protocol-data.sh), where it is there.
rooms=()
for r in "$WORK"/synth-train/synth-* "$WORK"/tour-train/synth-*; do
    [ -d "$r/seq-03" ] || continue
    rooms+=("$(basename "$(dirname "$r")")/$(basename "$r")" "$r/seq-01/frame-*.pose.txt,$r/seq-02/frame-*.pose.txt" 0:1000 "$r/seq-03/frame-*.pose.txt" 0:1000)
done
[ ${#rooms[@]} -eq 0 ] || "$PY" scripts/studies/analysis/view_coverage.py "${rooms[@]}"

train() { # RUN DATA
    local out="$WORK/$1" resume=()
    [ -f "$out/train_state.safetensors" ] && resume=(--resume)
    "$GLASS" train --config configs/demo-tiny-glass.toml --data "$WORK/$2" --out "$out" \
        --epochs "$EPOCHS" --lr 1e-3 --threads 1 --max-val-pairs 40 "${resume[@]}" >> "$WORK/$1.log" 2>&1
}
train d-rk proto-rk-q5 &
train d-one-room one-room-q5 &
wait
train d-one-walk one-walk-q5 &
train d-interleaved interleaved-q5 &
wait
train d-tour-room tour-room-q5
for run in d-rk d-one-room d-one-walk d-interleaved d-tour-room; do echo "== $run"; cat "$WORK/$run/log.csv"; done
# The roaming room's model on 40 of its training pairs and 40 of its held-out walk: fitted, not learnt.
for split in train test; do
    echo "== d-one-room on one-room-q5 ($split, 40 pairs)"
    "$GLASS" eval --weights "$WORK/d-one-room/last.safetensors" --data "$WORK/one-room-q5" --split "$split" \
        --max-pairs 40 --threads 1 | grep -E "^\| (PIR|Inlier Ratio|Feature Matching|Registration Recall)"
done
