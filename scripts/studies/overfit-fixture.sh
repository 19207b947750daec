#!/usr/bin/env bash
# The one-pair learning curves of the training-parity fixture, ours beside the reference's:
# `glass train --overfit-fixture` fits the matr-small pair from the matr-small weights for 300
# Adam updates at lr 1e-3 and at lr 1e-4 (one libtorch thread each, side by side, as the fixture's
# runs were made), then prints the table of docs/experiments.md (coarse / fine loss, PIR and fine IR at steps 0,
# 100, 200, 300, ours and the reference's overfit_lr*.csv).
#   bash scripts/studies/overfit-fixture.sh [WORK_DIR] [STEPS]   (default runs/overfit, 300; ~35 minutes)
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
cd "$ROOT"
source scripts/env.sh
glass_need_release_binary
WORK="${1:-runs/overfit}"
STEPS="${2:-300}"
SHARED="${GLASS_SHARED_DIR:-$ROOT/../shared}"
FIXTURE="$SHARED/data/reference/matr-small-train"
mkdir -p "$WORK"
for lr in 1e-3 1e-4; do
    "$GLASS" train --overfit-fixture "$FIXTURE" --lr "$lr" --steps "$STEPS" --threads 1 \
        --out "$WORK/ours_lr$lr.csv" > "$WORK/lr$lr.log" 2>&1 &
done
wait
"$GLASS_TORCH_VENV/bin/python" scripts/studies/analysis/overfit_table.py "$WORK" "$FIXTURE"
