#!/usr/bin/env bash
# What model.center_features does to fitting one image-cloud pair (no augmentation, constant lr
# 1e-3, 200 steps): the demo baseline config (configs/demo-tiny.toml) as it is and with the
# features centred; prints the coarse / fine circle losses every 25 steps of both (about 3
# minutes on 2 cores).
#   bash scripts/studies/overfit-centering.sh [WORK_DIR]     (default: a temporary folder)
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
cd "$ROOT"
source scripts/env.sh
glass_need_release_binary
WORK="${1:-$(mktemp -d)}"
mkdir -p "$WORK"
# One clean room, one walk of 50 frames: two fragments, one pair (overlap 0.87).
[ -d "$WORK/raw" ] || "$GLASS" synth --out "$WORK/raw" --scenes 1 --frames 50 --sequences 1 --seed 77 --clean
"$GLASS" prepare 7scenes --raw "$WORK/raw" --out "$WORK/prepared" --voxel-m 0.05 --overlap-tolerance-m 0.075 > /dev/null
{ printf '[model]\ncenter_features = true\n\n'; grep -v '^#' configs/demo-tiny.toml; } > "$WORK/centred.toml"
# One libtorch thread each, side by side: bit-reproducible, and the two runs share the 2 cores.
fit() { # VARIANT CONFIG
    "$GLASS" train --config "$2" --data "$WORK/prepared" --out "$WORK/$1" --force \
        --epochs 200 --lr 1e-3 --lr-decay 1 --threads 1 --no-augment > "$WORK/$1.log" 2>&1
}
fit plain configs/demo-tiny.toml &
fit centred "$WORK/centred.toml" &
wait
for variant in plain centred; do
    printf '%-8s' "$variant"
    awk -F, 'NR > 1 && $1 % 25 == 0 { printf "  %d: %.3f / %.3f", $1, $5, $6 } END { print "" }' \
        "$WORK/$variant/log.csv"
done
echo "(step: coarse / fine loss; one step per epoch)"
