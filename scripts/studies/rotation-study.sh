#!/usr/bin/env bash
# How the matches depend on the cloud's frame: the development split (200 queries of the held-out
# walk that are not test images, scripts/studies/analysis/dev_split.py) with every cloud turned about its
# centroid by 10, 20 and 40 degrees, each about its own random axis (scripts/studies/analysis/
# transform_bench.py --rotate, the ground truth turned with it), scored at pixel stride 1 with
# one registration and with `glass eval --passes 2/3` (each pass after the first matches again
# with the cloud moved into the last pose's camera frame), for the bundled synthetic model; and
# the fine-tune with 3x the training clouds' perturbation (scripts/recipes/protocol-train.sh:
# t-tour-glass-rot, --augment-scale 0.3) beside its plain recipe (t-tour-glass-nozoom) after the
# same steps, on the same turned clouds.
# Data: scripts/recipes/protocol-data.sh (SETS=tour is enough).
#   bash scripts/studies/rotation-study.sh [WORK_DIR] [EPOCH]    (default runs/, epoch 6 of the two runs)
# Writes WORK/rotation-study/<model>-<set>-<passes>.txt, prints a line each.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
cd "$ROOT"
source scripts/env.sh
source scripts/recipes/protocol-lib.sh
glass_need_release_binary
WORK="${1:-runs}"
EPOCH="$(printf '%03d' "${2:-6}")"
OUT="$WORK/rotation-study"
mkdir -p "$OUT"
PY="$GLASS_TORCH_VENV/bin/python"
"$PY" scripts/studies/analysis/dev_split.py "$WORK/proto-tour-q5" "$WORK/proto-tour" --pairs 200
for deg in 10 20 40; do
    [ -d "$WORK/dev-rot-$deg" ] ||
        "$PY" scripts/studies/analysis/transform_bench.py "$WORK/proto-tour-q5" dev "$WORK/dev-rot-$deg" --rotate "$deg"
done
score() { # NAME WEIGHTS SET PASSES: RR / IR on the dev split of WORK/SET at stride 1
    local report="$OUT/$1-$3-$4.txt"
    "$GLASS" eval --weights "$2" --data "$WORK/$3" --split dev --threads 1 --patch-stride 1 \
        --passes "$4" > "$report" 2>&1
    printf '%-22s %-14s passes %s  RR %s / IR %s\n' "$1" "$3" "$4" \
        "$(report_mean "$report" 'Registration Recall')" "$(report_mean "$report" 'Inlier Ratio')"
}
sets="proto-tour-q5 dev-rot-10 dev-rot-20 dev-rot-40"
for set in $sets; do
    for passes in 1 2 3; do score bundled crates/glass/assets/demo-tiny-glass.safetensors "$set" "$passes"; done
done
for run in t-tour-glass-rot t-tour-glass-nozoom; do
    weights="$WORK/$run/epoch-$EPOCH.safetensors"
    [ -f "$weights" ] || continue
    for set in proto-tour-q5 dev-rot-20 dev-rot-40; do score "$run-$EPOCH" "$weights" "$set" 1; done
done
