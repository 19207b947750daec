#!/usr/bin/env bash
# The tables of the 7-Scenes-protocol runs (scripts/recipes/protocol-train.sh) at one epoch, each with the
# identity pose and the oracle (the ground-truth pairs through the same PnP-RANSAC) beside it:
#   bash scripts/recipes/protocol-eval.sh [WORK_DIR] [EPOCH]     (default runs/, the last finished epoch)
# 1. synthetic, held-out walk 3 of the training rooms: the paper's one query per fragment
#    (proto-synth, test) and every 5th frame (proto-synth-q5, test), GLASS and its baseline;
# 2. synthetic, rooms never seen: 4 rooms of seed 5000 (rendered and prepared here once);
# 3. Red Kitchen frames 600-699: every 5th frame (proto-rk-q5, val) and one query per fragment
#    (proto-rk, val, the paper's count);
# 4. the shared-tour rooms (t-tour-glass, t-tour-matr at TOUR_EPOCH, default their last epoch):
#    held-out walk 3 with one query per fragment (proto-tour, test) and the rooms never seen;
#    the same for t-tour-glass-c at TOUR_C_EPOCH (default its last; epoch N is the schedule's 5+N)
#    and for t-tour-glass-ft at FT_EPOCH (default its last; to WORK/eval-tour-ft-EPOCH/), and for
#    t-tour-glass-tight / t-tour-glass-plain at TIGHT_EPOCH / PLAIN_EPOCH (to
#    WORK/eval-tour-tight-EPOCH/, WORK/eval-tour-plain-EPOCH/), and for t-tour-glass-zoom /
#    t-tour-glass-nozoom at ZOOM_EPOCH / NOZOOM_EPOCH (to WORK/eval-tour-zoom-EPOCH/, ...), and
#    for t-tour-glass-s1 / t-tour-glass-256 at S1_EPOCH / R256_EPOCH, and for t-tour6-glass-lr /
#    t-tour6-glass-lr2 at TOUR6_EPOCH / TOUR6_LR2_EPOCH, and for t-tour6-glass-c /
#    t-tour14-glass-c at TOUR6_C_EPOCH / TOUR14_C_EPOCH (trained at stride 2, scored at it);
# 5. t-rk-glass-c at RK_C_EPOCH (default its last; epoch N is the schedule's 34+N) as in 3.
# Reports go to WORK/eval-EPOCH/<run>-<data>.{txt,json} (the tour runs' to WORK/eval-tour-EPOCH/,
# t-tour-glass-c's to WORK/eval-tour-c-EPOCH/, t-rk-glass-c's to WORK/eval-rk-c-EPOCH/).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
cd "$ROOT"
source scripts/env.sh
glass_need_release_binary
WORK="${1:-runs}"
last_epoch() { if [ -f "$WORK/$1/log.csv" ]; then tail -n 1 "$WORK/$1/log.csv" | cut -d, -f1; else echo 0; fi; }
EPOCH="${2:-$(last_epoch t-synth-glass)}"
PREP=(--voxel-m 0.05 --overlap-tolerance-m 0.075)
[ -d "$WORK/synth-heldout" ] || nice "$GLASS" synth --out "$WORK/synth-heldout" --scenes 4 --seed 5000
[ -f "$WORK/proto-new-rooms/metadata/test.pkl" ] || nice "$GLASS" prepare 7scenes --raw "$WORK/synth-heldout" --out "$WORK/proto-new-rooms" "${PREP[@]}"
out="$WORK/eval-$EPOCH"
mkdir -p "$out"
ev() { # RUN DATA SPLIT [EPOCH]
    local epoch="${4:-$EPOCH}"
    local weights="$WORK/$1/$(printf 'epoch-%03d.safetensors' "$epoch")"
    [ -f "$weights" ] || { echo "no $weights"; return; }
    "$GLASS" eval --weights "$weights" --data "$WORK/$2" --split "$3" --oracle --threads 1 \
        --json "$out/$1-$2-$3.json" > "$out/$1-$2-$3.txt" 2>&1
    echo "== $1 epoch $epoch on $2 ($3)"; grep -E "^\| (Registration Recall|Inlier Ratio)|identity|oracle|pairs of split" "$out/$1-$2-$3.txt"
}
for run in t-synth-glass t-synth-matr; do
    ev "$run" proto-synth test
    ev "$run" proto-synth-q5 test
    ev "$run" proto-new-rooms all
done
rk_epoch="${RK_EPOCH:-$(last_epoch t-rk-glass)}"
ev t-rk-glass proto-rk-q5 val "$rk_epoch"
ev t-rk-glass proto-rk val "$rk_epoch"
tour_epoch="${TOUR_EPOCH:-$(last_epoch t-tour-glass)}"
if [ "$tour_epoch" != 0 ]; then
    out="$WORK/eval-tour-$tour_epoch"
    mkdir -p "$out"
    for run in t-tour-glass t-tour-matr; do
        ev "$run" proto-tour test "$tour_epoch"
        ev "$run" proto-new-rooms all "$tour_epoch"
    done
fi
# A continued shared-tour run at EPOCH (0: not run): held-out walk 3 and the rooms never seen,
# reports to WORK/eval-tour-TAG-EPOCH/.
tour_run() { # RUN TAG EPOCH
    [ "$3" != 0 ] || return 0
    out="$WORK/eval-tour-$2-$3"
    mkdir -p "$out"
    ev "$1" proto-tour test "$3"
    ev "$1" proto-new-rooms all "$3"
}
tour_run t-tour-glass-c c "${TOUR_C_EPOCH:-$(last_epoch t-tour-glass-c)}"
tour_run t-tour-glass-ft ft "${FT_EPOCH:-$(last_epoch t-tour-glass-ft)}"
tour_run t-tour-glass-tight tight "${TIGHT_EPOCH:-$(last_epoch t-tour-glass-tight)}"
tour_run t-tour-glass-plain plain "${PLAIN_EPOCH:-$(last_epoch t-tour-glass-plain)}"
tour_run t-tour-glass-zoom zoom "${ZOOM_EPOCH:-$(last_epoch t-tour-glass-zoom)}"
tour_run t-tour-glass-nozoom nozoom "${NOZOOM_EPOCH:-$(last_epoch t-tour-glass-nozoom)}"
tour_run t-tour-glass-s1 s1 "${S1_EPOCH:-$(last_epoch t-tour-glass-s1)}"
tour_run t-tour-glass-256 256 "${R256_EPOCH:-$(last_epoch t-tour-glass-256)}"
tour_run t-tour6-glass-lr tour6 "${TOUR6_EPOCH:-$(last_epoch t-tour6-glass-lr)}"
tour_run t-tour6-glass-lr2 tour6-lr2 "${TOUR6_LR2_EPOCH:-$(last_epoch t-tour6-glass-lr2)}"
tour_run t-tour6-glass-c tour6-c "${TOUR6_C_EPOCH:-$(last_epoch t-tour6-glass-c)}"
tour_run t-tour14-glass-c tour14-c "${TOUR14_C_EPOCH:-$(last_epoch t-tour14-glass-c)}"
rk_c_epoch="${RK_C_EPOCH:-$(last_epoch t-rk-glass-c)}"
if [ "$rk_c_epoch" != 0 ]; then
    out="$WORK/eval-rk-c-$rk_c_epoch"
    mkdir -p "$out"
    ev t-rk-glass-c proto-rk-q5 val "$rk_c_epoch"
    ev t-rk-glass-c proto-rk val "$rk_c_epoch"
fi
