#!/usr/bin/env bash
# More training walks of the same rooms (scripts/recipes/protocol-train.sh: t-tour6-glass and
# t-tour6-glass-lr on proto-tour6-q5, walks 1, 2 and 4-7; t-tour-glass-nozoom, the same start,
# config, lr and seed on walks 1-2, is t-tour6-glass's plain recipe on the same steps) on the
# development split (200 queries of the held-out walk 3 that are not test images,
# scripts/studies/analysis/dev_split.py) and on 200 training pairs of walks 1-2 (the trainsub split the
# same script draws): each kept epoch's RR / IR / FMR at pixel stride 1 (the bundled model's),
# beside the start (the previous bundle) and the bundled file. The gap between the two splits is
# how much a model has learnt its training views rather than the rooms.
# Data: SETS="tour tour6 tour14" bash scripts/recipes/protocol-data.sh.
#   bash scripts/studies/walks-study.sh [WORK_DIR] [EPOCHS]    (default runs/, epochs "3 6 9 12")
# Writes WORK/walks-study/<run>-<epoch>-<split>.{txt,csv}, prints a line per run, epoch and split,
# then the structure of the start's and the bundle's dev pairs against RR
# (scripts/studies/analysis/structure.py).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
cd "$ROOT"
source scripts/env.sh
source scripts/recipes/protocol-lib.sh
glass_need_release_binary
WORK="${1:-runs}"
EPOCHS="${2:-3 6 9 12}"
OUT="$WORK/walks-study"
mkdir -p "$OUT"
"$GLASS_TORCH_VENV/bin/python" scripts/studies/analysis/dev_split.py "$WORK/proto-tour-q5" "$WORK/proto-tour" \
    --pairs 200 --train-sample 200
score() { # NAME WEIGHTS SPLIT: RR / IR / FMR at pixel stride 1
    local name="$1" weights="$2" split="$3" report
    report="$OUT/$name-$split.txt"
    [ -s "$report" ] ||
        "$GLASS" eval --weights "$weights" --data "$WORK/proto-tour-q5" --split "$split" --threads 1 \
            --patch-stride 1 --pairs-csv "$OUT/$name-$split.csv" > "$report" 2>&1
    printf '%-22s %-9s RR %s / IR %s / FMR %s\n' "$name" "$split" \
        "$(report_mean "$report" 'Registration Recall')" "$(report_mean "$report" 'Inlier Ratio')" \
        "$(report_mean "$report" 'Feature Matching')"
}
# The runs' start: the bundle before the 6-walk model (commit f225991's file; the fdd9517
# weights the runs start from, with the stride-1 config), and the bundled file now.
start="$OUT/start.safetensors"
[ -f "$start" ] || { git show f225991:crates/glass/assets/demo-tiny-glass.safetensors > "$start.tmp" &&
    mv "$start.tmp" "$start"; }
# The bundle's reports are named by its bytes, so that a new bundle is scored afresh.
bundled=crates/glass/assets/demo-tiny-glass.safetensors
bundle="bundle-$(sha256sum "$bundled" | cut -c1-8)"
for split in dev trainsub; do
    score start "$start" "$split"
    score "$bundle" "$bundled" "$split"
done
for run in t-tour-glass-nozoom t-tour6-glass t-tour6-glass-lr t-tour6-glass-lr2 t-tour6-glass-c t-tour14-glass-c \
    t-tour14-glass-d t-tour14-glass-e t-tour14-glass-f; do
    for epoch in $EPOCHS; do
        weights="$WORK/$run/$(printf 'epoch-%03d.safetensors' "$epoch")"
        [ -f "$weights" ] || continue
        for split in dev trainsub; do score "$run-$epoch" "$weights" "$split"; done
    done
done
# Weight averages (`glass average`) of epochs FIRST..LAST of one run or of several runs pooled,
# each run named with its own range as RUN:FIRST-LAST.
average() { # NAME RUN:FIRST-LAST...: the mean of those epochs (once they all exist), scored
    local name="$1"
    shift
    average_epochs "$GLASS" "$WORK" "$OUT/$name.safetensors" "$@" || return 0
    for split in dev trainsub; do score "$name" "$OUT/$name.safetensors" "$split"; done
}
for run in t-tour6-glass-c t-tour14-glass-c; do
    average "$run-avg2-6" "$run:2-6"
    average "$run-avg4-8" "$run:4-8"
done
average t-tour14-glass-d-avg2-6 t-tour14-glass-d:2-6
average t-tour14-glass-d-avg4-8 t-tour14-glass-d:4-8
average t-tour14-glass-e-avg1-6 t-tour14-glass-e:1-6
average t-tour14-glass-e-avg1-8 t-tour14-glass-e:1-8
average t-tour14-glass-e-avg4-8 t-tour14-glass-e:4-8
# Both runs' epochs 4-8 pooled: commit f87f507's bundle (with the stride-1 config).
average t-tour14-glass-de-avg4-8 t-tour14-glass-d:4-8 t-tour14-glass-e:4-8
# t-tour14-glass-e continued at its constant lr to epoch 24, and t-tour14-glass-f (commit
# f87f507's bundle taken on at that lr) to epoch 16: means of their late epochs, alone and
# pooled; e 16-24 with f 10-16 was commit 6bc65e2's bundle (with the stride-1 config).
average t-tour14-glass-e-avg4-15 t-tour14-glass-e:4-15
average t-tour14-glass-e-avg9-15 t-tour14-glass-e:9-15
average t-tour14-glass-e-avg9-19 t-tour14-glass-e:9-19
average t-tour14-glass-e-avg12-19 t-tour14-glass-e:12-19
average t-tour14-glass-e-avg12-24 t-tour14-glass-e:12-24
average t-tour14-glass-e-avg16-24 t-tour14-glass-e:16-24
average t-tour14-glass-f-avg1-7 t-tour14-glass-f:1-7
average t-tour14-glass-f-avg6-11 t-tour14-glass-f:6-11
average t-tour14-glass-f-avg6-16 t-tour14-glass-f:6-16
average t-tour14-glass-f-avg10-16 t-tour14-glass-f:10-16
average t-tour14-glass-ef-avg9-15-1-7 t-tour14-glass-e:9-15 t-tour14-glass-f:1-7
average t-tour14-glass-ef-avg12-24-6-16 t-tour14-glass-e:12-24 t-tour14-glass-f:6-16
average t-tour14-glass-ef-avg16-24-10-16 t-tour14-glass-e:16-24 t-tour14-glass-f:10-16
# Both taken on at the constant lr to e's epoch 38 and f's 30 (commit 25cb78a): means of
# the new epochs, of their later halves, and of everything since e 16 / f 10, alone and pooled.
# e 30-38 with f 22-30 is the bundle since commit 25cb78a (with the stride-1 config).
average t-tour14-glass-e-avg25-38 t-tour14-glass-e:25-38
average t-tour14-glass-e-avg30-38 t-tour14-glass-e:30-38
average t-tour14-glass-f-avg17-30 t-tour14-glass-f:17-30
average t-tour14-glass-f-avg22-30 t-tour14-glass-f:22-30
average t-tour14-glass-ef-avg25-38-17-30 t-tour14-glass-e:25-38 t-tour14-glass-f:17-30
average t-tour14-glass-ef-avg30-38-22-30 t-tour14-glass-e:30-38 t-tour14-glass-f:22-30
average t-tour14-glass-ef-avg16-38-10-30 t-tour14-glass-e:16-38 t-tour14-glass-f:10-30
# What the start's and the bundle's dev failures have in common: RR by the share of the view on
# its three largest planes and by the query image's texture (Pillow reads the images).
glass_need_pillow
for name in start "$bundle"; do
    "$GLASS_TORCH_VENV/bin/python" -c "
import csv, sys, numpy as np
v = np.array([float(r['rmse_m']) for r in csv.DictReader(open(sys.argv[1]))])
print(f'$name dev RMSE (m): median {np.median(v):.3f}, 75th percentile '
      f'{np.percentile(v, 75, method=\"lower\"):.3f}, 90th {np.percentile(v, 90, method=\"lower\"):.3f}')
" "$OUT/$name-dev.csv"
    echo "== $name: dev RR by structure"
    "$GLASS_TORCH_VENV/bin/python" scripts/studies/analysis/structure.py "$WORK/proto-tour-q5" dev \
        "$OUT/$name-dev.csv" --csv "$OUT/$name-dev-structure.csv"
done
