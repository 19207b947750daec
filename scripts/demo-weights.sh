#!/usr/bin/env bash
# How the bundled demo weights (crates/glass/assets/demo-tiny-glass.safetensors) and the README's
# miniature ablation table are made, on a CPU machine:
#   bash scripts/demo-weights.sh [WORK_DIR] [EPOCHS]     (default runs/, 20 epochs)
# 1. 12 training rooms (seed 1000) -> benchmark (89 train / 71 val / 67 test pairs);
# 2. 4 held-out rooms (seed 5000: scenes and seeds never used in training) -> benchmark;
# 3. tiny-glass and the tiny baseline (LGE and GDC off) trained the same way, side by side,
#    one libtorch thread each (--resume continues an interrupted run exactly);
# 4. glass eval of both on every held-out pair and on the real Red Kitchen pairs.
# Every step resumes or is skipped when its output exists, so a rerun continues.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
source scripts/env.sh
glass_need_rust
glass_need_torch
WORK="${1:-runs}"
EPOCHS="${2:-20}"
SHARED="${GLASS_SHARED_DIR:-$ROOT/../shared}"
cargo build --release -p glass
GLASS="$ROOT/target/release/glass"
mkdir -p "$WORK"

[ -d "$WORK/synth-train" ] || "$GLASS" synth --out "$WORK/synth-train" --scenes 12 --seed 1000
"$GLASS" prepare 7scenes --raw "$WORK/synth-train" --out "$WORK/synth-train-prepared"
[ -d "$WORK/synth-heldout" ] || "$GLASS" synth --out "$WORK/synth-heldout" --scenes 4 --seed 5000
"$GLASS" prepare 7scenes --raw "$WORK/synth-heldout" --out "$WORK/synth-heldout-prepared"
# The real frames 0-99 of Red Kitchen in the 7-Scenes raw layout (one sequence).
if [ ! -d "$WORK/real-raw/redkitchen/seq-01" ]; then
    mkdir -p "$WORK/real-raw/redkitchen/seq-01"
    cp "$SHARED"/data/real/7scenes-redkitchen/frame-0000[0-9][0-9].* "$WORK/real-raw/redkitchen/seq-01/"
    printf 'sequence1\n' > "$WORK/real-raw/redkitchen/TrainSplit.txt"
    : > "$WORK/real-raw/redkitchen/TestSplit.txt"
fi
"$GLASS" prepare 7scenes --raw "$WORK/real-raw" --out "$WORK/real-prep"

train() {
    local config="$1" out="$WORK/t$EPOCHS-$1"
    local resume=()
    [ -f "$out/train_state.safetensors" ] && resume=(--resume)
    "$GLASS" train --config "$config" --data "$WORK/synth-train-prepared" --out "$out" \
        --epochs "$EPOCHS" --lr 1e-3 --threads 1 "${resume[@]}"
}
train tiny-glass > "$WORK/t$EPOCHS-tiny-glass.log" 2>&1 &
train tiny > "$WORK/t$EPOCHS-tiny.log" 2>&1 &
wait

for config in tiny-glass tiny; do
    w="$WORK/t$EPOCHS-$config/last.safetensors"
    "$GLASS" eval --weights "$w" --data "$WORK/synth-heldout-prepared" --split all \
        --json "$WORK/eval-heldout-$config.json" | tee "$WORK/eval-heldout-$config.md"
    "$GLASS" eval --weights "$w" --data "$WORK/real-prep" --split all \
        --json "$WORK/eval-real-$config.json" | tee "$WORK/eval-real-$config.md"
done
echo "bundle: cp $WORK/t$EPOCHS-tiny-glass/last.safetensors crates/glass/assets/demo-tiny-glass.safetensors"
