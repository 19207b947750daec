#!/usr/bin/env bash
# Inference settings of the synthetic model, chosen on a development split that the reported
# test numbers never use: 200 queries of the held-out walk whose images are not test images
# (scripts/studies/analysis/dev_split.py), scored with `glass eval` at each setting (PnP threshold,
# coarse pairs, pose-guided re-matching), then how far the matches are from the truth
# (scripts/studies/analysis/match_errors.py) and how they are laid out within a pair: offset, zoom, what
# they depend on (scripts/studies/analysis/match_bias.py, transform_bench.py: half-voxel and 30 cm
# offsets of the clouds, a second pass, queries zoomed by 5 %; pick_pose.py). Data:
# scripts/recipes/protocol-data.sh. The settings and match-error numbers are the previous
# bundle's (`git show 0e2dd1c:crates/glass/assets/demo-tiny-glass.safetensors > F`); its offset,
# zoom and second-pass numbers are the bundled model's (the default WEIGHTS).
#   bash scripts/studies/dev-sweep.sh [WEIGHTS] [WORK_DIR]    (default: the bundled synthetic model, runs/)
# Writes WORK/dev-sweep/<setting>.{txt,json,csv} and prints one line per setting: IR, FMR, RR.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
cd "$ROOT"
source scripts/env.sh
glass_need_release_binary
WEIGHTS="${1:-crates/glass/assets/demo-tiny-glass.safetensors}"
WORK="${2:-runs}"
OUT="$WORK/dev-sweep"
mkdir -p "$OUT"
"$GLASS_TORCH_VENV/bin/python" scripts/studies/analysis/dev_split.py "$WORK/proto-tour-q5" "$WORK/proto-tour" --pairs 200
setting() { # NAME [EVAL ARGS...]; DATA (default WORK/proto-tour-q5) the benchmark
    local name="$1"
    shift
    "$GLASS" eval --weights "$WEIGHTS" --data "${DATA:-$WORK/proto-tour-q5}" --split dev --threads 1 \
        --json "$OUT/$name.json" --pairs-csv "$OUT/$name.csv" "$@" > "$OUT/$name.txt" 2>&1
    printf '%-16s IR / FMR / RR (%%): %s\n' "$name" \
        "$(grep -E 'Inlier Ratio|Feature Matching|Registration Recall' "$OUT/$name.txt" |
            awk -F'|' '{printf "%s ", $(NF-1)}')"
}
setting px8-c32
for px in 4 6 12; do setting "px$px-c32" --pnp-threshold-px "$px"; done
setting px8-c64 --coarse-correspondences 64
setting g1-r4 --guided-rounds 1 --guided-radius-px 4
setting g2-r2 --guided-rounds 2 --guided-radius-px 2
setting g2-r4 --guided-rounds 2 --guided-radius-px 4
setting g2-r6 --guided-rounds 2 --guided-radius-px 6
setting g2-r4-s0.6 --guided-rounds 2 --guided-radius-px 4 --guided-score-threshold 0.6
# How far the matches are from the truth (60 pairs' dumps) and how the unregistered pairs miss.
"$GLASS" eval --weights "$WEIGHTS" --data "$WORK/proto-tour-q5" --split dev --threads 1 \
    --max-pairs 60 --dump-correspondences "$OUT/dump" > "$OUT/dump.txt" 2>&1
"$GLASS_TORCH_VENV/bin/python" scripts/studies/analysis/match_errors.py "$WORK/proto-tour-q5" dev "$OUT/dump" \
    --pairs-csv "$OUT/px8-c32.csv"
# Offset and zoom of each pair's matches (PnP inliers), and whether the ground truth itself is
# offset (the query depth against the truth's projection; Pillow reads the 16-bit PNGs).
glass_need_pillow
"$GLASS_TORCH_VENV/bin/python" scripts/studies/analysis/match_bias.py "$WORK/proto-tour-q5" dev "$OUT/dump" \
    --inliers --pairs-csv "$OUT/px8-c32.csv" --depth-check 10
# The same pairs with every cloud translated by about half a voxel (the grid subsampling falls
# elsewhere): do the offsets move?
rm -rf "$OUT/shifted"
"$GLASS_TORCH_VENV/bin/python" scripts/studies/analysis/transform_bench.py "$WORK/proto-tour-q5" dev "$OUT/shifted" \
    --offset 0.025,0.0125,0.0375
"$GLASS" eval --weights "$WEIGHTS" --data "$OUT/shifted" --split dev --threads 1 \
    --max-pairs 60 --dump-correspondences "$OUT/shifted-dump" > "$OUT/shifted-dump.txt" 2>&1
"$GLASS_TORCH_VENV/bin/python" scripts/studies/analysis/match_bias.py "$WORK/proto-tour-q5" dev "$OUT/dump" \
    --inliers --compare "$OUT/shifted" "$OUT/shifted-dump"
# A second pass: every cloud moved into the camera frame of its first pose, matched again.
rm -rf "$OUT/second-pass"
"$GLASS_TORCH_VENV/bin/python" scripts/studies/analysis/transform_bench.py "$WORK/proto-tour-q5" dev "$OUT/second-pass" \
    --pose-csv "$OUT/px8-c32.csv"
DATA="$OUT/second-pass" setting second-pass
# Through another lens: every query zoomed by 5 % (in and out) about its centre, the intrinsics
# with it; and would keeping, per pair, the pose of one of the three versions help?
for z in 0.95 1.05; do
    rm -rf "$OUT/zoom-$z"
    "$GLASS_TORCH_VENV/bin/python" scripts/studies/analysis/transform_bench.py "$WORK/proto-tour-q5" dev "$OUT/zoom-$z" --zoom "$z"
    DATA="$OUT/zoom-$z" setting "zoom-$z"
done
# The zoom-out's border in the image's mean colour or its edge pixels instead of black.
for fill in mean edge; do
    rm -rf "$OUT/zoom-0.95-$fill"
    "$GLASS_TORCH_VENV/bin/python" scripts/studies/analysis/transform_bench.py "$WORK/proto-tour-q5" dev \
        "$OUT/zoom-0.95-$fill" --zoom 0.95 --fill "$fill"
    DATA="$OUT/zoom-0.95-$fill" setting "zoom-0.95-$fill"
done
"$GLASS_TORCH_VENV/bin/python" scripts/studies/analysis/pick_pose.py native="$OUT/px8-c32.csv" \
    zoom-0.95="$OUT/zoom-0.95.csv" zoom-1.05="$OUT/zoom-1.05.csv"
# Clouds translated by 10-30 cm: does the network lean on where the cloud sits in its frame?
for offset in 0.1,0,0 0.3,0,0 0,0,0.3; do
    rm -rf "$OUT/offset-$offset"
    "$GLASS_TORCH_VENV/bin/python" scripts/studies/analysis/transform_bench.py "$WORK/proto-tour-q5" dev "$OUT/offset-$offset" \
        --offset "$offset"
    DATA="$OUT/offset-$offset" setting "offset-$offset"
done
