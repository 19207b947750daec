#!/usr/bin/env bash
# Where the PyTorch reference's matr-small training step spends its time (the anchor of
# `glass bench train`'s train_step_matr_small line): keeps the input folder that the bench hands
# its anchor, then runs scripts/anchors/profile_train_anchor.py on it (torch.profiler, one thread,
# ops by self CPU time over 3 steps).
#   bash scripts/studies/profile-anchor-train.sh [ROWS]      (default 35 rows)
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
cd "$ROOT"
source scripts/env.sh
glass_need_release_binary
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
# The bench calls PYTHON SCRIPT INPUT_DIR ...: this stand-in copies INPUT_DIR, then runs it.
cat > "$work/python" <<WRAPPER
#!/usr/bin/env bash
cp -r "\$2" "$work/input-\$(date +%s%N)"
exec "$GLASS_TORCH_VENV/bin/python" "\$@"
WRAPPER
chmod +x "$work/python"
"$GLASS" bench train --steps 1 --python "$work/python" > /dev/null
# The matr-small input is the one with the 640-pixel-wide image.
input="$("$GLASS_TORCH_VENV/bin/python" - "$work" <<'PICK'
import glob, json, sys
dirs = sorted(glob.glob(sys.argv[1] + "/input-*"))
print(max(dirs, key=lambda d: json.load(open(d + "/config.json"))["patches"]["width"]))
PICK
)"
"$GLASS_TORCH_VENV/bin/python" scripts/anchors/profile_train_anchor.py "$input" --rows "${1:-35}"
