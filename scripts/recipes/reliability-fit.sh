#!/usr/bin/env bash
# Fits and checks the reliability calibration of both bundled models (docs/reliability.md) on the
# pairs of scripts/recipes/reliability-data.sh, and writes each bundle with its calibration:
#   bash scripts/recipes/reliability-fit.sh [WORK_DIR]      (default runs/; OUT=DIR writes the calibrated
#                                                    bundles there instead of crates/glass/assets)
# Per model: `glass eval --pairs-csv` on each group (seen places, unseen rooms, real scenes), then
# `glass calibrate`, which fits on half of each group's pairs (a seeded hash of the pair's files)
# and prints the reliability table of the other half, the pairs it never saw.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
cd "$ROOT"
source scripts/env.sh
glass_need_release_binary
WORK="${1:-runs}"
OUT="${OUT:-crates/glass/assets}"
THREADS="${THREADS:-2}"
REL="$WORK/reliability"
mkdir -p "$REL"

# eval WEIGHTS NAME DATA SPLIT: the pairs CSV REL/MODEL/NAME.csv (kept when there).
score() {
    local weights="$1" model="$2" name="$3" data="$4" split="$5"
    mkdir -p "$REL/$model"
    [ -f "$REL/$model/$name.csv" ] && return 0
    "$GLASS" eval --weights "$weights" --data "$data" --split "$split" --threads "$THREADS" \
        --pairs-csv "$REL/$model/$name.csv" > "$REL/$model/$name.txt"
}

fit_model() { # MODEL BUNDLE SEEN_NAME SEEN_DATA SEEN_SPLIT
    local model="$1" bundle="$2"
    score "$bundle" "$model" "$3" "$4" "$5"
    [ "$3" = tour-walk3 ] || score "$bundle" "$model" tour-walk3 "$WORK/proto-tour-q5" test
    [ "$3" = rk-600-699 ] || score "$bundle" "$model" rk-600-699 "$WORK/proto-rk-q1" val
    score "$bundle" "$model" new-rooms "$WORK/rel-new-rooms" all
    score "$bundle" "$model" sun3d "$WORK/rel-sun3d" all
    local csvs=("$REL/$model/$3.csv")
    for g in tour-walk3 rk-600-699 new-rooms sun3d; do
        [ "$g" = "$3" ] || csvs+=("$REL/$model/$g.csv")
    done
    mkdir -p "$OUT"
    "$GLASS" calibrate --weights "$bundle" --pairs-csv "${csvs[@]}" \
        --out "$OUT/$(basename "$bundle")" --force --json "$REL/$model/calibration.json" |
        tee "$REL/$model/calibration.txt"
}

fit_model synthetic crates/glass/assets/demo-tiny-glass.safetensors tour-walk3 "$WORK/proto-tour-q5" test
fit_model redkitchen crates/glass/assets/redkitchen-tiny-glass.safetensors rk-600-699 "$WORK/proto-rk-q1" val
