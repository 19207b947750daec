#!/usr/bin/env bash
# The training runs of the 7-Scenes protocol (data: scripts/recipes/protocol-data.sh), side by side with
# one libtorch thread each (bit-reproducible; --resume continues exactly), every epoch's weights
# kept (--keep-epochs) for the learning curves:
#   WORK/t-synth-glass   configs/demo-tiny-glass.toml on the synthetic rooms (walks 1-2)
#   WORK/t-synth-matr    its baseline configs/demo-tiny.toml (LGE and GDC off), the same way
#   WORK/t-rk-glass      configs/demo-tiny-glass.toml on the real Red Kitchen frames 0-599
#   WORK/t-tour-glass    configs/demo-tiny-glass.toml on the shared-tour rooms (walks 1-2), in
#                        epochs of 1,500 pairs (--epoch-pairs: each a new shuffle of all)
#   WORK/t-tour-matr     its baseline configs/demo-tiny.toml, the same way
#   WORK/t-tour-glass-c  (only when named in RUNS) t-tour-glass continued from the bundled
#                        synthetic model (its epoch 5, whose train state was lost): --init with
#                        epoch 6's lr (1e-3 x 0.95^5) and seed 7356 (pair orders other than
#                        epochs 1-5's); its epoch N is epoch 5 + N of the schedule
#   WORK/t-rk-glass-c    (only when named in RUNS) t-rk-glass continued the same way from the
#                        bundled Red Kitchen model (its epoch 34): lr 1.7491e-4 (about epoch
#                        35's, 1e-3 x 0.95^34 = 1.7482e-4), seed 7357
#   WORK/t-tour-glass-ft (only when named in RUNS; EPOCHS=8) a low-lr fine-tune of the synthetic
#                        model bundled by commit 7ce2415 (t-tour-glass-c epoch 16): --init, lr
#                        1.2e-4 decayed x0.8 per epoch, seed 7401
#   WORK/t-tour-glass-tight (only when named in RUNS) the model bundled by commit 0e2dd1c
#                        (t-tour-glass-ft epoch 4) fine-tuned with tighter fine-loss radii
#                        (configs/demo-tiny-glass-tight.toml): --init, lr 1.2e-4 x0.8, seed 7402
#   WORK/t-tour-glass-plain (only when named in RUNS) the same start, lr and seed with the demo
#                        config's radii: the plain recipe on the same steps
#   WORK/t-tour-glass-zoom (only when named in RUNS) the model bundled by commit fdd9517
#                        (t-tour-glass-tight epoch 6) fine-tuned with the image zoom
#                        (--image-zoom 1.2: each training image zoomed by a seeded factor in
#                        [1/1.2, 1.2], zoomed-out ones in a border of their mean colour; commit
#                        b1f48a1 ran it with black borders): --init, the tight config, lr 5e-5
#                        x0.8, seed 7403 (EPOCHS=12 as docs/experiments.md reports it)
#   WORK/t-tour-glass-nozoom (only when named in RUNS) the same start, lr and seed without the
#                        zoom: the plain recipe on the same steps
#   WORK/t-tour-glass-s1 (only when named in RUNS) the same start, lr and seed at a pixel stride
#                        of 1 in the image patches (configs/demo-tiny-glass-tight-s1.toml):
#                        t-tour-glass-nozoom is its plain recipe on the same steps; its
#                        epoch 0 (the start's weights with the stride-1 config) is the bundled
#                        synthetic model (EPOCHS=1 makes it)
#   WORK/t-tour-glass-256 (only when named in RUNS) the same start at a 256x192 network image
#                        (configs/demo-tiny-glass-256.toml, the same 12x16 patch grid): the
#                        image backbone relearns the scale, lr 2e-4 x0.9, seed 7404
#   WORK/t-tour-glass-256-lr4 (only when named in RUNS) the same at lr 4e-4 x0.9, seed 7405
#   WORK/t-tour-glass-rot (only when named in RUNS) t-tour-glass-nozoom's start, config, lr and
#                        seed with 3x the cloud perturbation (--augment-scale 0.3: rotations up
#                        to 31 deg about the centroid): t-tour-glass-nozoom is its plain recipe
#   WORK/t-tour6-glass (only when named in RUNS) t-tour-glass-nozoom's start, config, lr and seed
#                        on the rooms with 6 training walks (proto-tour6-q5: walks 1, 2, 4-7;
#                        walk 3 held out as before): t-tour-glass-nozoom is its plain recipe
#   WORK/t-tour6-glass-lr (only when named in RUNS) the same at lr 1.2e-4 x0.8
#   WORK/t-tour6-glass-lr2 (only when named in RUNS) the same at lr 2e-4 x0.85
#   WORK/t-tour6-glass-c (only when named in RUNS) t-tour6-glass-lr's epoch 10 (15,000 steps, lr
#                        down to 1.6e-5) taken on with --init at lr 1e-4 x0.9, seed 7406
#   WORK/t-tour14-glass-c (only when named in RUNS) the same on 13 training walks (proto-tour14-q5:
#                        walks 1, 2, 4-14; walk 3 held out): t-tour6-glass-c is its plain recipe
#   WORK/t-tour14-glass-d (only when named in RUNS) the model bundled by commit b173d21 (the mean
#                        of t-tour14-glass-c epochs 4-8) taken on: --init, lr 5e-5 x0.9, seed 7407
#   WORK/t-tour14-glass-e (only when named in RUNS) the same start at a constant lr 1e-4
#                        (--lr-decay 1.0), seed 7408: its epochs are for averaging (for the bundle
#                        of commit 6bc65e2 it went on to epoch 24 with EPOCHS=30, stopped there;
#                        for the next bundle on to epoch 38 with EPOCHS=40)
#   WORK/t-tour14-glass-f (only when named in RUNS) the model bundled by commit f87f507 (the mean
#                        of t-tour14-glass-d and -e epochs 4-8) at a constant lr 1e-4, seed 7409:
#                        its epochs are for averaging, with t-tour14-glass-e's continued (to
#                        epoch 16 for commit 6bc65e2's bundle, to 30 for the next)
# lr 1e-3 (x0.95 per epoch), validation on 40 pairs of the held-out walk / frames 600-699.
#   bash scripts/recipes/protocol-train.sh [WORK_DIR] [EPOCHS]    (default runs/, 60 epochs or $EPOCHS; reruns resume)
#   RUNS="t-tour-glass t-tour-matr" bash scripts/recipes/protocol-train.sh    (only those runs)
#   GLASS_DEVICE=cuda bash scripts/recipes/protocol-train.sh       (on a GPU)
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
cd "$ROOT"
source scripts/env.sh
glass_need_release_binary
WORK="${1:-runs}"
EPOCHS="${2:-${EPOCHS:-60}}"
RUNS="${RUNS:-t-synth-glass t-synth-matr t-rk-glass t-tour-glass t-tour-matr}"
train() { # RUN CONFIG DATA [ARGS...]; LR (default 1e-3) and INIT (weights of a fresh run)
    local run="$1" config="$2" data="$3" start=()
    shift 3
    case " $RUNS " in *" $run "*) ;; *) return 0 ;; esac
    if [ -f "$WORK/$run/train_state.safetensors" ]; then
        start=(--resume)
    elif [ -n "${INIT:-}" ]; then
        start=(--init "$INIT")
    fi
    "$GLASS" train --config "configs/$config.toml" --data "$WORK/$data" --out "$WORK/$run" \
        --epochs "$EPOCHS" --lr "${LR:-1e-3}" --threads 1 --max-val-pairs 40 --keep-epochs \
        --device "${GLASS_DEVICE:-cpu}" "$@" "${start[@]}" >> "$WORK/$run.log" 2>&1
}
train t-synth-glass demo-tiny-glass proto-synth-q5 &
train t-synth-matr demo-tiny proto-synth-q5 &
train t-rk-glass demo-tiny-glass proto-rk-q5 &
train t-tour-glass demo-tiny-glass proto-tour-q5 --epoch-pairs 1500 &
train t-tour-matr demo-tiny proto-tour-q5 --epoch-pairs 1500 &
# A bundled file as a commit had it, the start of a continued run named in RUNS.
from_git() { # RUN COMMIT PATH OUT
    case " $RUNS " in *" $1 "*) ;; *) return 0 ;; esac
    [ -f "$4" ] && return 0
    mkdir -p "$(dirname "$4")"
    git show "$2:$3" > "$4.tmp"
    mv "$4.tmp" "$4"
}
# The bundled synthetic model as commit e02e665 bundled it (t-tour-glass epoch 5).
tour5="$WORK/t-tour-glass-epoch-005.safetensors"
from_git t-tour-glass-c e02e665 crates/glass/assets/demo-tiny-glass.safetensors "$tour5"
LR=7.7378e-4 INIT="$tour5" \
    train t-tour-glass-c demo-tiny-glass proto-tour-q5 --epoch-pairs 1500 --seed 7356 &
# The bundled Red Kitchen model as commit e36a859 bundled it (t-rk-glass epoch 34).
rk34="$WORK/t-rk-glass-epoch-034.safetensors"
from_git t-rk-glass-c e36a859 crates/glass/assets/redkitchen-tiny-glass.safetensors "$rk34"
LR=1.7491e-4 INIT="$rk34" train t-rk-glass-c demo-tiny-glass proto-rk-q5 --seed 7357 &
# The synthetic model as commit 7ce2415 bundled it (t-tour-glass-c epoch 16).
tour21="$WORK/t-tour-glass-c-epoch-016.safetensors"
from_git t-tour-glass-ft 7ce2415 crates/glass/assets/demo-tiny-glass.safetensors "$tour21"
LR=1.2e-4 INIT="$tour21" train t-tour-glass-ft demo-tiny-glass proto-tour-q5 --epoch-pairs 1500 \
    --lr-decay 0.8 --seed 7401 &
# The synthetic model as commit 0e2dd1c bundled it (t-tour-glass-ft epoch 4).
tour25="$WORK/t-tour-glass-ft-epoch-004.safetensors"
for run in t-tour-glass-tight t-tour-glass-plain; do
    from_git "$run" 0e2dd1c crates/glass/assets/demo-tiny-glass.safetensors "$tour25"
done
LR=1.2e-4 INIT="$tour25" train t-tour-glass-tight demo-tiny-glass-tight proto-tour-q5 \
    --epoch-pairs 1500 --lr-decay 0.8 --seed 7402 &
LR=1.2e-4 INIT="$tour25" train t-tour-glass-plain demo-tiny-glass proto-tour-q5 \
    --epoch-pairs 1500 --lr-decay 0.8 --seed 7402 &
# The synthetic model as commit fdd9517 bundled it (t-tour-glass-tight epoch 6).
tight6="$WORK/t-tour-glass-tight-epoch-006.safetensors"
for run in t-tour-glass-zoom t-tour-glass-nozoom t-tour-glass-s1 t-tour-glass-256 \
    t-tour-glass-256-lr4 t-tour-glass-rot; do
    from_git "$run" fdd9517 crates/glass/assets/demo-tiny-glass.safetensors "$tight6"
done
LR=5e-5 INIT="$tight6" train t-tour-glass-zoom demo-tiny-glass-tight proto-tour-q5 \
    --epoch-pairs 1500 --lr-decay 0.8 --seed 7403 --image-zoom 1.2 &
LR=5e-5 INIT="$tight6" train t-tour-glass-nozoom demo-tiny-glass-tight proto-tour-q5 \
    --epoch-pairs 1500 --lr-decay 0.8 --seed 7403 &
LR=5e-5 INIT="$tight6" train t-tour-glass-s1 demo-tiny-glass-tight-s1 proto-tour-q5 \
    --epoch-pairs 1500 --lr-decay 0.8 --seed 7403 &
LR=2e-4 INIT="$tight6" train t-tour-glass-256 demo-tiny-glass-256 proto-tour-q5 \
    --epoch-pairs 1500 --lr-decay 0.9 --seed 7404 &
LR=4e-4 INIT="$tight6" train t-tour-glass-256-lr4 demo-tiny-glass-256 proto-tour-q5 \
    --epoch-pairs 1500 --lr-decay 0.9 --seed 7405 &
LR=5e-5 INIT="$tight6" train t-tour-glass-rot demo-tiny-glass-tight proto-tour-q5 \
    --epoch-pairs 1500 --lr-decay 0.8 --seed 7403 --augment-scale 0.3 &
# More training walks of the same rooms (SETS=tour6 bash scripts/recipes/protocol-data.sh).
for run in t-tour6-glass t-tour6-glass-lr t-tour6-glass-lr2; do
    from_git "$run" fdd9517 crates/glass/assets/demo-tiny-glass.safetensors "$tight6"
done
LR=5e-5 INIT="$tight6" train t-tour6-glass demo-tiny-glass-tight proto-tour6-q5 \
    --epoch-pairs 1500 --lr-decay 0.8 --seed 7403 &
LR=1.2e-4 INIT="$tight6" train t-tour6-glass-lr demo-tiny-glass-tight proto-tour6-q5 \
    --epoch-pairs 1500 --lr-decay 0.8 --seed 7403 &
LR=2e-4 INIT="$tight6" train t-tour6-glass-lr2 demo-tiny-glass-tight proto-tour6-q5 \
    --epoch-pairs 1500 --lr-decay 0.85 --seed 7403 &
# t-tour6-glass-lr's epoch 10 taken on at a higher, slower-decaying lr: on the 6 training walks
# (t-tour6-glass-c) and on 13 (t-tour14-glass-c, SETS=tour14 bash scripts/recipes/protocol-data.sh).
# Its weights are those commit 02ea577 bundled (with the stride-1 config, which holds no weight),
# so a machine without t-tour6-glass-lr's run folder starts from the bundle.
lr10="$WORK/t-tour6-glass-lr/epoch-010.safetensors"
[ -f "$lr10" ] || lr10="$WORK/t-tour6-glass-lr-epoch-010.safetensors"
for run in t-tour6-glass-c t-tour14-glass-c; do
    from_git "$run" 02ea577 crates/glass/assets/demo-tiny-glass.safetensors "$lr10"
done
LR=1e-4 INIT="$lr10" train t-tour6-glass-c demo-tiny-glass-tight \
    proto-tour6-q5 --epoch-pairs 1500 --lr-decay 0.9 --seed 7406 &
LR=1e-4 INIT="$lr10" train t-tour14-glass-c demo-tiny-glass-tight \
    proto-tour14-q5 --epoch-pairs 1500 --lr-decay 0.9 --seed 7406 &
# The model commit b173d21 bundled (the mean of t-tour14-glass-c epochs 4-8) taken on with the
# 13 training walks: at t-tour14-glass-c's last lr, decayed (t-tour14-glass-d), and at a
# constant lr whose epochs are averaged afterwards (t-tour14-glass-e).
avg48="$WORK/t-tour14-glass-c-avg-4-8.safetensors"
for run in t-tour14-glass-d t-tour14-glass-e; do
    from_git "$run" b173d21 crates/glass/assets/demo-tiny-glass.safetensors "$avg48"
done
LR=5e-5 INIT="$avg48" train t-tour14-glass-d demo-tiny-glass-tight \
    proto-tour14-q5 --epoch-pairs 1500 --lr-decay 0.9 --seed 7407 &
LR=1e-4 INIT="$avg48" train t-tour14-glass-e demo-tiny-glass-tight \
    proto-tour14-q5 --epoch-pairs 1500 --lr-decay 1.0 --seed 7408 &
# The pooled mean of both runs' epochs 4-8 (commit f87f507's bundle) taken on at the constant lr.
de48="$WORK/t-tour14-glass-de-avg-4-8.safetensors"
from_git t-tour14-glass-f f87f507 crates/glass/assets/demo-tiny-glass.safetensors "$de48"
LR=1e-4 INIT="$de48" train t-tour14-glass-f demo-tiny-glass-tight \
    proto-tour14-q5 --epoch-pairs 1500 --lr-decay 1.0 --seed 7409 &
wait
