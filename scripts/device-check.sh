#!/usr/bin/env bash
# The GPU checks of glass in one run (under 8 minutes on one modern GPU), on a machine with CUDA
# and the torch==2.13.0 CUDA wheel that scripts/env.sh installs (its libtorch carries CUDA):
#   bash scripts/device-check.sh [OUT_DIR]          (default: device-check/)
# 1. CUDA against the CPU: the same tiny model and input through `glass bench model` on both
#    devices; the coarse and fine match checksums must agree (fine count within 2 %).
# 2. `glass bench model --config paper-7scenes --device cuda`: the stages, forward_total and
#    register_total (image and cloud in, pose out, PnP-RANSAC on the CPU) as frames per second.
# 3. `glass bench train --device cuda`: steps per second of the demo config.
# Every command's JSON lines go to OUT_DIR/*.jsonl; the summary is printed and written to
# OUT_DIR/summary.txt. Exits 1 when there is no CUDA device or the devices disagree.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
source scripts/env.sh
glass_need_release_binary
OUT="${1:-device-check}"
mkdir -p "$OUT"
start=$(date +%s)
if ! python -c 'import torch, sys; sys.exit(0 if torch.cuda.is_available() else 1)'; then
    echo "device-check: no CUDA device visible to torch here (nvidia-smi: $(nvidia-smi -L 2>&1 | head -1))" >&2
    exit 1
fi
say() { echo "$*" | tee -a "$OUT/summary.txt"; }
: > "$OUT/summary.txt"
say "device: $(nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader | head -1)"

# 1. Parity: the same seeded weights and input on both devices.
for dev in cpu cuda; do
    "$GLASS" bench model --config tiny --device "$dev" --runs 1 --no-anchor --json --threads 2 \
        > "$OUT/parity-$dev.jsonl"
done
parity=$(python - "$OUT" <<'EOF'
import json, sys
out = sys.argv[1]
rows = {d: {r["name"]: r for r in map(json.loads, open(f"{out}/parity-{d}.jsonl"))} for d in ("cpu", "cuda")}
c, g = rows["cpu"]["forward_total"], rows["cuda"]["forward_total"]
same_coarse = (c["coarse_matches"], c["coarse_key_sum"]) == (g["coarse_matches"], g["coarse_key_sum"])
fine_rel = abs(c["fine_matches"] - g["fine_matches"]) / max(c["fine_matches"], 1)
ok = same_coarse and fine_rel <= 0.02
print(f"{'ok' if ok else 'DIFFERENT'}: coarse {c['coarse_matches']} pairs (key sum {c['coarse_key_sum']}) on the CPU, "
      f"{g['coarse_matches']} ({g['coarse_key_sum']}) on CUDA; fine {c['fine_matches']} vs {g['fine_matches']} "
      f"({100 * fine_rel:.2f} %)")
EOF
)
say "1. CUDA vs CPU, tiny model: $parity"

# 2. Paper size on the GPU.
"$GLASS" bench model --config paper-7scenes --device cuda --runs 5 --points 20000 --json \
    > "$OUT/model-paper-cuda.jsonl"
say "2. paper-7scenes on CUDA (20k points, median of 5): $(python - "$OUT" <<'EOF'
import json, sys
rows = {r["name"]: r for r in map(json.loads, open(f"{sys.argv[1]}/model-paper-cuda.jsonl"))}
parts = [f"{n} {rows[n]['ours_ms']:.1f} ms" for n in ("image_backbone", "point_backbone", "transformer", "matching") if n in rows]
f, r = rows["forward_total"]["ours_ms"], rows["register_total"]["ours_ms"]
print(", ".join(parts) + f"; forward_total {f:.1f} ms ({1000 / f:.1f} FPS), register_total {r:.1f} ms ({1000 / r:.1f} FPS end to end)")
EOF
)"

# 3. Training steps on the GPU.
"$GLASS" bench train --device cuda --steps 10 --no-anchor --no-fixture --json > "$OUT/train-cuda.jsonl"
say "3. training, demo config on CUDA (median of 10 steps): $(python - "$OUT" <<'EOF'
import json, sys
rows = {r["name"]: r for r in map(json.loads, open(f"{sys.argv[1]}/train-cuda.jsonl"))}
ms = rows["train_step_demo"]["ours_ms"]
print(f"train_step_demo {ms:.1f} ms = {1000 / ms:.1f} steps/s (sample building on the CPU worker: {rows.get('train_step_demo/sample', {}).get('ours_ms', float('nan')):.1f} ms)")
EOF
)"
say "device-check took $(( $(date +%s) - start )) s"
case "$parity" in ok:*) ;; *) exit 1 ;; esac
