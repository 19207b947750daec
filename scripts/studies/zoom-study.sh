#!/usr/bin/env bash
# The image-zoom fine-tune against the plain one (scripts/recipes/protocol-train.sh, runs
# t-tour-glass-zoom and t-tour-glass-nozoom; t-tour-glass-zoom-black is t-tour-glass-zoom as
# commit b1f48a1 ran it, with black borders around its zoomed-out images, when its folder is
# there) on the development split (200 queries of the held-out walk that are not test images,
# scripts/studies/analysis/dev_split.py): each kept epoch's RR and IR at the network's own lens and with
# every query zoomed by 5 % out (in a black border, and in one of the image's mean colour) and
# in (scripts/studies/analysis/transform_bench.py --zoom), beside the start (the bundled model's file at
# commit fdd9517), and the start with `glass eval --lens-focal-px` on the zoomed queries.
# Data: scripts/recipes/protocol-data.sh (SETS=tour is enough).
#   bash scripts/studies/zoom-study.sh [WORK_DIR] [EPOCHS]    (default runs/, epochs "3 6 9 12 15 18")
# Writes WORK/zoom-study/<run>-<epoch>-<lens>.{txt,csv} and prints a line per run and epoch.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
cd "$ROOT"
source scripts/env.sh
glass_need_release_binary
WORK="${1:-runs}"
EPOCHS="${2:-3 6 9 12 15 18}"
OUT="$WORK/zoom-study"
mkdir -p "$OUT"
glass_need_pillow
"$GLASS_TORCH_VENV/bin/python" scripts/studies/analysis/dev_split.py "$WORK/proto-tour-q5" "$WORK/proto-tour" --pairs 200
for z in 0.95 1.05; do
    [ -d "$OUT/dev-zoom-$z" ] ||
        "$GLASS_TORCH_VENV/bin/python" scripts/studies/analysis/transform_bench.py "$WORK/proto-tour-q5" dev \
            "$OUT/dev-zoom-$z" --zoom "$z"
done
[ -d "$OUT/dev-zoom-0.95-mean" ] ||
    "$GLASS_TORCH_VENV/bin/python" scripts/studies/analysis/transform_bench.py "$WORK/proto-tour-q5" dev \
        "$OUT/dev-zoom-0.95-mean" --zoom 0.95 --fill mean
start="$WORK/t-tour-glass-tight-epoch-006.safetensors"
if [ ! -f "$start" ]; then
    git show fdd9517:crates/glass/assets/demo-tiny-glass.safetensors > "$start.tmp"
    mv "$start.tmp" "$start"
fi
score() { # NAME WEIGHTS: RR / IR on the dev split at each lens
    local line="" lens data
    for lens in 1 0.95 0.95-mean 1.05; do
        if [ "$lens" = 1 ]; then data="$WORK/proto-tour-q5"; else data="$OUT/dev-zoom-$lens"; fi
        "$GLASS" eval --weights "$2" --data "$data" --split dev --threads 1 \
            --pairs-csv "$OUT/$1-$lens.csv" > "$OUT/$1-$lens.txt" 2>&1
        line+="$(printf 'zoom %-9s RR %s / IR %s   ' "$lens" \
            "$(grep -E 'Registration Recall' "$OUT/$1-$lens.txt" | awk -F'|' '{print $(NF-1)}' | tr -d ' ')" \
            "$(grep -E 'Inlier Ratio' "$OUT/$1-$lens.txt" | awk -F'|' '{print $(NF-1)}' | tr -d ' ')")"
    done
    printf '%-26s %s\n' "$1" "$line"
}
score start "$start"
for run in t-tour-glass-zoom t-tour-glass-zoom-black t-tour-glass-nozoom; do
    for epoch in $EPOCHS; do
        weights="$WORK/$run/$(printf 'epoch-%03d.safetensors' "$epoch")"
        if [ -f "$weights" ]; then score "$run-$epoch" "$weights"; fi
    done
done
# The lens option on the zoomed queries: each brought back to the training focal length
# (117 px at 128 wide) by a centred crop or a border of its mean colour.
for lens in 0.95 1.05; do
    "$GLASS" eval --weights "$start" --data "$OUT/dev-zoom-$lens" --split dev --threads 1 \
        --lens-focal-px 117 > "$OUT/start-lens-$lens.txt" 2>&1
    printf 'start, zoom %s, --lens-focal-px 117: RR %s / IR %s\n' "$lens" \
        "$(grep -E 'Registration Recall' "$OUT/start-lens-$lens.txt" | awk -F'|' '{print $(NF-1)}' | tr -d ' ')" \
        "$(grep -E 'Inlier Ratio' "$OUT/start-lens-$lens.txt" | awk -F'|' '{print $(NF-1)}' | tr -d ' ')"
done
