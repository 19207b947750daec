"""How close are held-out camera views to training views? For each held-out frame, the nearest
training frame whose optical axis is within --max-angle-deg (default 15): its camera-centre
distance ("none" where no training frame looks that way). Poses are 7-Scenes
`frame-*.pose.txt` files (camera-to-world, 4x4). Groups of five arguments, one table row each:

    python3 scripts/studies/analysis/view_coverage.py LABEL TRAIN_GLOBS LO:HI HELD_OUT_GLOBS LO:HI ...

GLOBS: comma-separated glob patterns; LO:HI: the frame numbers kept, LO <= n < HI
(scripts/studies/diagnose-synth.sh calls it on the Red Kitchen track and the synthetic walks).
"""

import argparse
import glob
import re

import numpy as np


def load(patterns, lo, hi):
    poses = []
    for pattern in patterns.split(","):
        for path in sorted(glob.glob(pattern)):
            n = int(re.search(r"frame-(\d+)", path).group(1))
            if lo <= n < hi:
                poses.append(np.loadtxt(path).reshape(4, 4))
    if not poses:
        raise SystemExit(f"no poses match {patterns} in frames [{lo}, {hi})")
    return np.stack(poses)


def coverage(train, held, max_angle_deg):
    c_train, c_held = train[:, :3, 3], held[:, :3, 3]
    z_train, z_held = train[:, :3, 2], held[:, :3, 2]  # optical axes in the world
    cos = z_held @ z_train.T
    dist = np.linalg.norm(c_held[:, None, :] - c_train[None, :, :], axis=2)
    dist[cos < np.cos(np.radians(max_angle_deg))] = np.inf
    return dist.min(axis=1)


def metres(x):
    """A distance, or "none" where no training view looks the same way."""
    return f"{x:.3f}" if np.isfinite(x) else "none"


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--max-angle-deg", type=float, default=15.0)
    ap.add_argument("runs", nargs="+", help="LABEL TRAIN_GLOBS TRAIN_LO:HI HELD_GLOBS HELD_LO:HI, repeated")
    args = ap.parse_args()
    if len(args.runs) % 5:
        raise SystemExit("give groups of five: LABEL TRAIN_GLOBS LO:HI HELD_GLOBS LO:HI")
    print(f"| data | train frames | held-out frames | nearest training view within {args.max_angle_deg:g} deg: "
          "median / 90th percentile (m) | held-out frames without one within 0.25 m |")
    print("| --- | ---: | ---: | --- | ---: |")
    for i in range(0, len(args.runs), 5):
        label, tg, tr, hg, hr = args.runs[i:i + 5]
        t_lo, t_hi = map(int, tr.split(":"))
        h_lo, h_hi = map(int, hr.split(":"))
        train, held = load(tg, t_lo, t_hi), load(hg, h_lo, h_hi)
        d = np.sort(coverage(train, held, args.max_angle_deg))
        print(f"| {label} | {len(train)} | {len(held)} | {metres(d[len(d) // 2])} / "
              f"{metres(d[int(0.9 * (len(d) - 1))])} | {100 * np.mean(d > 0.25):.0f} % |")


if __name__ == "__main__":
    main()
