#!/usr/bin/env bash
# The data of the 7-Scenes-protocol runs (train and test in the same scenes, on other sequences):
#   bash scripts/recipes/protocol-data.sh [WORK_DIR]      (default runs/)
# Synthetic: 12 rooms of `glass synth --seed 1000` (3 walks of 100 frames each). Walks 1 and 2
# train, walk 3 tests. The raw tree gives every room two scenes of one training sequence each
# (`<room>` with walk 1, `<room>-w2` with walk 2) and walk 3 as the room's TestSplit sequence, so
# that prepare puts walks 1-2 in train and walk 3 in test:
#   WORK/proto-synth-q5   every 5th frame of a block a query image (training pairs; its test
#                         split, walk 3 with 5 queries per block, is the validation during training)
#   WORK/proto-synth      one query per block (the paper's protocol): its test split is the table.
# Synthetic with shared tours: 4 rooms of `glass synth --seed 1000 --shared-tour` (3 walks of 500
# frames that all tour the same stations of their room, so walk 3 views what walks 1-2 viewed,
# as the sequences of one 7-Scenes scene do; scripts/studies/diagnose-synth.sh shows why it matters),
# the same split of walks:
#   WORK/proto-tour-q5    every 5th frame a query (training pairs; val = walk 3)
#   WORK/proto-tour       one query per block: its test split is the table.
# The same 4 rooms with 4 more training walks (`--frames 3500 --sequences 7`: walks 1-3 are the
# same bytes as above, walks 4-7 tour the same stations again), only when SETS names tour6:
#   WORK/proto-tour6-q5   every 5th frame a query; walks 1, 2 and 4-7 train, walk 3 is val and
#                         test (its pairs those of proto-tour-q5's test split)
# With 14 walks (`--frames 7000 --sequences 14`), only when SETS names tour14:
#   WORK/proto-tour14-q5  walks 1, 2 and 4-14 train, walk 3 is val and test
# Real: frames 0-699 of the 7-Scenes Red Kitchen track, frames 0-599 the training sequence and
# 600-699 the validation sequence:
#   WORK/proto-rk-q5      every 5th frame a query (training pairs; val: dozens of pairs)
#   WORK/proto-rk         one query per block (the paper's count, beside it).
# Fragments at 5 cm voxels (the demo configs' stage-0 voxel). Each step is skipped or resumed
# when its output exists. SETS names the data sets to build (default synth, tour and rk):
#   SETS=tour bash scripts/recipes/protocol-data.sh     (only the shared-tour rooms)
#   SETS=tour6 bash scripts/recipes/protocol-data.sh    (the shared-tour rooms with 6 training walks)
#   SETS=tour14 bash scripts/recipes/protocol-data.sh   (the same with 13 training walks)
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
cd "$ROOT"
source scripts/env.sh
source scripts/recipes/protocol-lib.sh
glass_need_release_binary
WORK="${1:-runs}"
SHARED="${GLASS_SHARED_DIR:-$ROOT/../shared}"
PREP=(--voxel-m 0.05 --overlap-tolerance-m 0.075)
mkdir -p "$WORK"

# RAW prepared twice: OUT-q5 (every 5th frame a query; val = test) and OUT (the paper's count).
prepare_walks() { # RAW OUT
    [ -d "$WORK/$2-q5" ] || "$GLASS" prepare 7scenes --raw "$1" --out "$WORK/$2-q5" "${PREP[@]}" --query-every 5
    [ -d "$WORK/$2" ] || "$GLASS" prepare 7scenes --raw "$1" --out "$WORK/$2" "${PREP[@]}"
    cp "$WORK/$2-q5/metadata/test.pkl" "$WORK/$2-q5/metadata/val.pkl"
}
SETS="${SETS:-synth tour rk}"
wanted() { case " $SETS " in *" $1 "*) return 0 ;; *) return 1 ;; esac }
built=()
if wanted synth; then
    [ -d "$WORK/synth-train" ] || "$GLASS" synth --out "$WORK/synth-train" --scenes 12 --seed 1000
    walks_raw "$WORK/synth-train" "$WORK/proto-synth-raw"
    prepare_walks "$WORK/proto-synth-raw" proto-synth
    built+=(proto-synth-q5 proto-synth)
fi
if wanted tour; then
    [ -d "$WORK/tour-train" ] || "$GLASS" synth --out "$WORK/tour-train" --scenes 4 --frames 1500 --seed 1000 --shared-tour
    walks_raw "$WORK/tour-train" "$WORK/proto-tour-raw"
    prepare_walks "$WORK/proto-tour-raw" proto-tour
    built+=(proto-tour-q5 proto-tour)
fi
# The shared-tour rooms rendered with WALKS walks of 500 frames into WORK/SYNTH, prepared as
# WORK/OUT (every 5th frame a query; walk 3 is val and test).
more_walks() { # WALKS SYNTH OUT
    [ -d "$WORK/$2" ] || "$GLASS" synth --out "$WORK/$2" --scenes 4 --frames $(($1 * 500)) --sequences "$1" --seed 1000 --shared-tour
    walks_raw "$WORK/$2" "$WORK/$3-raw"
    [ -d "$WORK/$3-q5" ] || "$GLASS" prepare 7scenes --raw "$WORK/$3-raw" --out "$WORK/$3-q5" "${PREP[@]}" --query-every 5
    cp "$WORK/$3-q5/metadata/test.pkl" "$WORK/$3-q5/metadata/val.pkl"
    built+=("$3-q5")
}
if wanted tour6; then more_walks 7 tour-more proto-tour6; fi
if wanted tour14; then more_walks 14 tour-more14 proto-tour14; fi
if wanted rk; then
    split_track 600 "$WORK/proto-rk-raw/redkitchen" "$SHARED/data/real/7scenes-redkitchen-100-699/camera-intrinsics.txt" \
        "$SHARED/data/real/7scenes-redkitchen" "$SHARED/data/real/7scenes-redkitchen-100-699"
    [ -d "$WORK/proto-rk-q5" ] || "$GLASS" prepare 7scenes --raw "$WORK/proto-rk-raw" --out "$WORK/proto-rk-q5" "${PREP[@]}" --query-every 5
    [ -d "$WORK/proto-rk" ] || "$GLASS" prepare 7scenes --raw "$WORK/proto-rk-raw" --out "$WORK/proto-rk" "${PREP[@]}"
    built+=(proto-rk-q5 proto-rk)
fi
for d in "${built[@]}"; do
    echo "== $d"; head -n 3 "$WORK/$d/summary.txt"
done
