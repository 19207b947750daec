#!/usr/bin/env bash
# Finer pixels for fine matching (scripts/recipes/protocol-train.sh: t-tour-glass-s1 at pixel stride 1
# in the image patches; t-tour-glass-256 and t-tour-glass-256-lr4 at a 256x192 network image,
# lr 2e-4 and 4e-4; t-tour-glass-nozoom is t-tour-glass-s1's plain recipe on the same steps) on
# the development split (200 queries of the held-out walk that are not test images,
# scripts/studies/analysis/dev_split.py): each kept epoch's RR, IR and FMR at the network's own pixel
# stride, the plain run also at stride 1 (`glass eval --patch-stride 1`), the 256x192 runs also
# at a 16 px PnP threshold (the 8 px of 128x96 in angle), beside the start (the bundled model's
# file at commit fdd9517) at both strides and at stride 1 with other PnP thresholds and coarse
# pairs. Epoch 0 of a run is its start in the run's config ("0" in EPOCHS: the bundled weights
# at 256x192 without training).
# Then the weight averages (`glass average`) of the 256x192 run's epochs
# 14-30 (own stride) and of the no-zoom run's epochs 5-14 (at stride 1), once those epochs exist.
# Data: scripts/recipes/protocol-data.sh (SETS=tour is enough).
#   bash scripts/studies/resolution-study.sh [WORK_DIR] [EPOCHS]    (default runs/, epochs "3 6 9 12")
# Writes WORK/resolution-study/<run>-<epoch>-<setting>.{txt,csv}, prints a line per run and epoch.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
cd "$ROOT"
source scripts/env.sh
source scripts/recipes/protocol-lib.sh
glass_need_release_binary
WORK="${1:-runs}"
EPOCHS="${2:-3 6 9 12}"
OUT="$WORK/resolution-study"
mkdir -p "$OUT"
"$GLASS_TORCH_VENV/bin/python" scripts/studies/analysis/dev_split.py "$WORK/proto-tour-q5" "$WORK/proto-tour" --pairs 200
start="$WORK/t-tour-glass-tight-epoch-006.safetensors"
if [ ! -f "$start" ]; then
    git show fdd9517:crates/glass/assets/demo-tiny-glass.safetensors > "$start.tmp"
    mv "$start.tmp" "$start"
fi
score() { # NAME WEIGHTS SETTING [EVAL ARGS...]: RR / IR / FMR on the dev split
    local name="$1" weights="$2" setting="$3" report
    shift 3
    report="$OUT/$name-$setting.txt"
    "$GLASS" eval --weights "$weights" --data "$WORK/proto-tour-q5" --split dev --threads 1 \
        --pairs-csv "$OUT/$name-$setting.csv" "$@" > "$report" 2>&1
    printf '%-26s %-10s RR %s / IR %s / FMR %s\n' "$name" "$setting" \
        "$(report_mean "$report" 'Registration Recall')" "$(report_mean "$report" 'Inlier Ratio')" \
        "$(report_mean "$report" 'Feature Matching')"
}
score start "$start" own
score start "$start" stride1 --patch-stride 1
for px in 6 12; do score start "$start" "stride1-px$px" --patch-stride 1 --pnp-threshold-px "$px"; done
score start "$start" stride1-c64 --patch-stride 1 --coarse-correspondences 64
for run in t-tour-glass-nozoom t-tour-glass-s1 t-tour-glass-256 t-tour-glass-256-lr4; do
    for epoch in $EPOCHS; do
        weights="$WORK/$run/$(printf 'epoch-%03d.safetensors' "$epoch")"
        [ -f "$weights" ] || continue
        score "$run-$epoch" "$weights" own
        case "$run" in
            t-tour-glass-nozoom) score "$run-$epoch" "$weights" stride1 --patch-stride 1 ;;
            t-tour-glass-256*) score "$run-$epoch" "$weights" pnp16px --pnp-threshold-px 16 ;;
        esac
    done
done
swa() { # NAME RUN FIRST LAST [EVAL ARGS...]: the mean of those epochs' weights, scored
    local name="$1" run="$2" first="$3" last="$4"
    shift 4
    average_epochs "$GLASS" "$WORK" "$WORK/$name.safetensors" "$run:$first-$last" || return 0
    score "$name" "$WORK/$name.safetensors" "$@"
}
swa t-tour-glass-256-swa-14-30 t-tour-glass-256 14 30 own
swa t-tour-glass-nozoom-swa-5-14 t-tour-glass-nozoom 5 14 stride1 --patch-stride 1
