#!/usr/bin/env bash
# The training runs of the 7-Scenes protocol (data: scripts/protocol-data.sh), side by side with
# one libtorch thread each (bit-reproducible; --resume continues exactly), every epoch's weights
# kept (--keep-epochs) for the learning curves:
#   WORK/t-synth-glass   configs/demo-tiny-glass.toml on the synthetic rooms (walks 1-2)
#   WORK/t-synth-matr    its baseline configs/demo-tiny.toml (LGE and GDC off), the same way
#   WORK/t-rk-glass      configs/demo-tiny-glass.toml on the real Red Kitchen frames 0-599
#   WORK/t-tour-glass    configs/demo-tiny-glass.toml on the shared-tour rooms (walks 1-2), in
#                        epochs of 1,500 pairs (--epoch-pairs: each a new shuffle of all)
#   WORK/t-tour-matr     its baseline configs/demo-tiny.toml, the same way
# lr 1e-3 (x0.95 per epoch), validation on 40 pairs of the held-out walk / frames 600-699.
#   bash scripts/protocol-train.sh [WORK_DIR] [EPOCHS]    (default runs/, 60 epochs; reruns resume)
#   RUNS="t-tour-glass t-tour-matr" bash scripts/protocol-train.sh    (only those runs)
#   GLASS_DEVICE=cuda bash scripts/protocol-train.sh       (on a GPU)
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
source scripts/env.sh
glass_need_release_binary
WORK="${1:-runs}"
EPOCHS="${2:-60}"
RUNS="${RUNS:-t-synth-glass t-synth-matr t-rk-glass t-tour-glass t-tour-matr}"
train() { # RUN CONFIG DATA [ARGS...]
    local run="$1" config="$2" data="$3" resume=()
    shift 3
    case " $RUNS " in *" $run "*) ;; *) return 0 ;; esac
    [ -f "$WORK/$run/train_state.safetensors" ] && resume=(--resume)
    "$GLASS" train --config "configs/$config.toml" --data "$WORK/$data" --out "$WORK/$run" \
        --epochs "$EPOCHS" --lr 1e-3 --threads 1 --max-val-pairs 40 --keep-epochs \
        --device "${GLASS_DEVICE:-cpu}" "$@" "${resume[@]}" >> "$WORK/$run.log" 2>&1
}
train t-synth-glass demo-tiny-glass proto-synth-q5 &
train t-synth-matr demo-tiny proto-synth-q5 &
train t-rk-glass demo-tiny-glass proto-rk-q5 &
train t-tour-glass demo-tiny-glass proto-tour-q5 --epoch-pairs 1500 &
train t-tour-matr demo-tiny proto-tour-q5 --epoch-pairs 1500 &
wait
