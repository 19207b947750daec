#!/usr/bin/env bash
# The miniature ablation of the README: the demo model (runs/d5-tiny-glass) and its baseline
# (runs/d5-tiny, LGE and GDC off), both after the same EPOCH, evaluated with glass eval on every
# held-out synthetic pair (runs/p5-heldout) and every real Red Kitchen pair (runs/p5-real); all
# of them made by scripts/demo-weights.sh, whose runs keep each epoch's weights.
#   bash scripts/ablation-eval.sh [WORK_DIR] [EPOCH]   (default runs/, the last epoch both have)
# GLASS_DEVICE=cuda runs the network on a GPU. Writes WORK_DIR/evals/d5-<model>-e<EPOCH>-{heldout,real}.{md,json} and prints the tables.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
source scripts/env.sh
glass_need_release_binary
WORK="${1:-runs}"
last_epoch() { tail -n 1 "$WORK/d5-$1/log.csv" | cut -d, -f1; }
if [ -n "${2:-}" ]; then
    EPOCH="$2"
else
    a="$(last_epoch tiny-glass)" b="$(last_epoch tiny)"
    EPOCH=$((a < b ? a : b))
fi
mkdir -p "$WORK/evals"
for model in tiny-glass tiny; do
    weights="$WORK/d5-$model/epoch-$(printf %03d "$EPOCH").safetensors"
    if [ ! -f "$weights" ]; then
        echo "error: $weights is missing (train with --keep-epochs up to epoch $EPOCH)" >&2
        exit 2
    fi
    for set in heldout real; do
        name="$WORK/evals/d5-$model-e$EPOCH-$set"
        "$GLASS" eval --weights "$weights" --data "$WORK/p5-$set" --split all --json "$name.json" \
            --device "${GLASS_DEVICE:-cpu}" \
            > "$name.md"
        echo "## $model after $EPOCH epochs, $set pairs"
        cat "$name.md"
    done
done
