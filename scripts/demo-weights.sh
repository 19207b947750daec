#!/usr/bin/env bash
# How the bundled demo weights (crates/glass/assets/demo-tiny-glass.safetensors) and the README's
# miniature ablation table are made, on a CPU machine:
#   bash scripts/demo-weights.sh [WORK_DIR] [EPOCHS]     (default runs/, 20 epochs)
#   GLASS_DEVICE=cuda bash scripts/demo-weights.sh        (train and evaluate on a GPU)
# 1. 28 training rooms (12 of seed 1000, 16 of seed 2000), all three walks of each in the train
#    split (walks 1-2 train, walk 3 val) -> one benchmark at 5 cm voxels (468 train / 244 val pairs);
# 2. 4 held-out rooms (seed 5000: scenes and seeds never used in training) and the real Red Kitchen
#    frames 0-99 -> benchmarks prepared the same way;
# 3. configs/demo-tiny-glass.toml (tiny-glass at 5 cm) and its baseline configs/demo-tiny.toml
#    (LGE and GDC off) trained the same way, side by side, one libtorch thread each (--resume
#    continues exactly), keeping every epoch's weights (--keep-epochs);
# 4. glass eval of both at the last epoch on every held-out pair and on the real pairs
#    (scripts/ablation-eval.sh, which also compares the runs at an earlier epoch).
# Every step resumes or is skipped when its output exists, so a rerun continues.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
source scripts/env.sh
WORK="${1:-runs}"
EPOCHS="${2:-20}"
SHARED="${GLASS_SHARED_DIR:-$ROOT/../shared}"
glass_need_release_binary
# The demo config's stage-0 voxel, and the radius within which a pixel and a point overlap.
PREP=(--voxel-m 0.05 --overlap-tolerance-m 0.075)
mkdir -p "$WORK"

[ -d "$WORK/synth-train" ] || "$GLASS" synth --out "$WORK/synth-train" --scenes 12 --seed 1000
[ -d "$WORK/synth-train2" ] || "$GLASS" synth --out "$WORK/synth-train2" --scenes 16 --seed 2000
# One raw tree of all 28 rooms (links to the renders) whose TrainSplit lists every walk, so that
# prepare gives walks 1-2 as train and walk 3 as val (the held-out rooms are the test data).
all="$WORK/synth-train-all"
link_rooms() { # RENDER_DIR NAME_PREFIX
    local room
    for room in "$1"/synth-*/; do
        room="${room%/}"
        local dest="$all/$2$(basename "$room")"
        mkdir -p "$dest"
        for walk in "$room"/seq-*; do ln -sfn "$(realpath "$walk")" "$dest/$(basename "$walk")"; done
        cp "$room/camera-intrinsics.txt" "$dest/"
        printf 'sequence1\nsequence2\nsequence3\n' > "$dest/TrainSplit.txt"
        : > "$dest/TestSplit.txt"
    done
}
link_rooms "$WORK/synth-train" ""
link_rooms "$WORK/synth-train2" "s2-"
"$GLASS" prepare 7scenes --raw "$all" --out "$WORK/p5-train" "${PREP[@]}"
[ -d "$WORK/synth-heldout" ] || "$GLASS" synth --out "$WORK/synth-heldout" --scenes 4 --seed 5000
"$GLASS" prepare 7scenes --raw "$WORK/synth-heldout" --out "$WORK/p5-heldout" "${PREP[@]}"
# The real frames 0-99 of Red Kitchen in the 7-Scenes raw layout (one sequence).
if [ ! -d "$WORK/real-raw/redkitchen/seq-01" ]; then
    mkdir -p "$WORK/real-raw/redkitchen/seq-01"
    cp "$SHARED"/data/real/7scenes-redkitchen/frame-0000[0-9][0-9].* "$WORK/real-raw/redkitchen/seq-01/"
    printf 'sequence1\n' > "$WORK/real-raw/redkitchen/TrainSplit.txt"
    : > "$WORK/real-raw/redkitchen/TestSplit.txt"
fi
"$GLASS" prepare 7scenes --raw "$WORK/real-raw" --out "$WORK/p5-real" "${PREP[@]}"

train() {
    local config="$1" out="$WORK/d5-$1"
    local resume=()
    [ -f "$out/train_state.safetensors" ] && resume=(--resume)
    "$GLASS" train --config "configs/demo-$config.toml" --data "$WORK/p5-train" --out "$out" \
        --epochs "$EPOCHS" --lr 1e-3 --threads 1 --max-val-pairs 60 --keep-epochs \
        --device "${GLASS_DEVICE:-cpu}" "${resume[@]}"
}
train tiny-glass > "$WORK/d5-tiny-glass.log" 2>&1 &
train tiny > "$WORK/d5-tiny.log" 2>&1 &
wait

bash scripts/ablation-eval.sh "$WORK" "$EPOCHS"
echo "bundle: cp $WORK/d5-tiny-glass/last.safetensors crates/glass/assets/demo-tiny-glass.safetensors"
