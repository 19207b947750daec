"""A spatially held-out split of one RGB-D track: test blocks whose frames have no training view
within --max-distance-m AND --max-angle-deg (camera centres and optical axes), as a raw 7-Scenes
tree that `glass prepare 7scenes` reads (issue #35: frames 600-699 of the Red Kitchen track sit
0.17 m from a training view at the median, so they test places the model has seen).

    python3 scripts/studies/analysis/spatial_split.py --out RAW_SCENE FRAME_DIR... [--test-frames 100]

Test: whole blocks of --block frames (the fragments `glass prepare` fuses), picked greedily, each
time the block whose frames conflict (lie within both limits) with the fewest frames not yet
held out, until --test-frames are held out. Train: every other frame that conflicts with no test
frame; a frame that does is dropped (it would show the test views). Each contiguous run of
training frames of at least --min-run frames becomes a training sequence (fragments are fused
from consecutive frames), each test block a test sequence. Files are symbolic links. Prints the
counts and, per test frame, the nearest training view within the angle limit.
"""

import argparse
import glob
import os
import re

import numpy as np


def frames(dirs):
    found = {}
    for d in dirs:
        for pose in glob.glob(os.path.join(d, "frame-*.pose.txt")):
            n = int(re.search(r"frame-(\d+)\.pose\.txt$", pose).group(1))
            found[n] = (d, np.loadtxt(pose).reshape(4, 4))
    if not found:
        raise SystemExit(f"no frame-*.pose.txt under {dirs}")
    numbers = sorted(found)
    return numbers, [found[n][0] for n in numbers], np.stack([found[n][1] for n in numbers])


def conflicts(poses, max_distance_m, max_angle_deg):
    """(N, N) bool: views i and j within both limits (camera-to-world poses)."""
    centres, axes = poses[:, :3, 3], poses[:, :3, 2]
    axes = axes / np.linalg.norm(axes, axis=1, keepdims=True)
    near = np.linalg.norm(centres[:, None] - centres[None], axis=2) < max_distance_m
    along = axes @ axes.T > np.cos(np.radians(max_angle_deg))
    return near & along


def runs(indices):
    """Maximal runs of consecutive integers in a sorted list."""
    out, start = [], None
    for a, b in zip([None] + indices, indices + [None]):
        if a is None or b is None or b != a + 1:
            if b is not None and (a is None or b != a + 1):
                start = b
            if a is not None and (b is None or b != a + 1):
                out.append(list(range(start, a + 1)))
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("frame_dirs", nargs="+")
    ap.add_argument("--out", required=True, help="the raw scene folder to write (created)")
    ap.add_argument("--intrinsics", help="camera-intrinsics.txt to copy (default: the first folder's)")
    ap.add_argument("--block", type=int, default=25)
    ap.add_argument("--test-frames", type=int, default=100)
    ap.add_argument("--max-distance-m", type=float, default=0.5)
    ap.add_argument("--max-angle-deg", type=float, default=30.0)
    ap.add_argument("--min-run", type=int, default=25)
    args = ap.parse_args()
    if os.path.exists(args.out):
        raise SystemExit(f"--out {args.out}: exists; remove it or name another folder")
    numbers, dirs, poses = frames(args.frame_dirs)
    n = len(numbers)
    clash = conflicts(poses, args.max_distance_m, args.max_angle_deg)
    blocks = [list(range(s, min(s + args.block, n))) for s in range(0, n, args.block)]
    blocks = [b for b in blocks if len(b) == args.block]
    test, lost = set(), np.zeros(n, bool)
    while len(test) < args.test_frames:
        best, best_cost = None, None
        for k, b in enumerate(blocks):
            if b[0] in test:
                continue
            new_lost = clash[b].any(axis=0) & ~lost
            cost = int(new_lost.sum())
            if best_cost is None or cost < best_cost:
                best, best_cost = k, cost
        if best is None:
            raise SystemExit("not enough blocks for --test-frames")
        test.update(blocks[best])
        lost |= clash[blocks[best]].any(axis=0)
    train = [i for i in range(n) if not lost[i] and i not in test]
    train_runs = [r for r in runs(train) if len(r) >= args.min_run]
    test_runs = runs(sorted(test))
    kept = [i for r in train_runs for i in r]
    os.makedirs(args.out)
    intrinsics = args.intrinsics or os.path.join(args.frame_dirs[0], "camera-intrinsics.txt")
    with open(intrinsics) as src, open(os.path.join(args.out, "camera-intrinsics.txt"), "w") as dst:
        dst.write(src.read())
    seqs = [(r, "train") for r in train_runs] + [(r, "test") for r in test_runs]
    for s, (r, _) in enumerate(seqs, start=1):
        seq = os.path.join(args.out, f"seq-{s:02d}")
        os.makedirs(seq)
        for i in r:
            for kind in ("color.jpg", "color.png", "depth.png", "pose.txt"):
                src = os.path.join(dirs[i], f"frame-{numbers[i]:06d}.{kind}")
                if os.path.exists(src):
                    os.symlink(os.path.realpath(src), os.path.join(seq, os.path.basename(src)))
    for split, name in (("train", "TrainSplit.txt"), ("test", "TestSplit.txt")):
        with open(os.path.join(args.out, name), "w") as f:
            f.writelines(f"sequence{s}\n" for s, (_, kind) in enumerate(seqs, start=1) if kind == split)
    centres, axes = poses[:, :3, 3], poses[:, :3, 2]
    held = sorted(test)
    cos = axes[held] @ axes[kept].T
    dist = np.linalg.norm(centres[held][:, None] - centres[kept][None], axis=2)
    dist[cos < np.cos(np.radians(args.max_angle_deg))] = np.inf
    nearest = np.sort(dist.min(axis=1))
    fmt = lambda x: f"{x:.3f}" if np.isfinite(x) else "none"
    print(f"{n} frames: {len(held)} test in {len(test_runs)} blocks "
          f"(frames {', '.join(f'{numbers[r[0]]}-{numbers[r[-1]]}' for r in test_runs)}), "
          f"{len(kept)} train in {len(train_runs)} runs, {n - len(held) - len(kept)} dropped")
    print(f"nearest training view within {args.max_angle_deg:g} deg of a test frame: min {fmt(nearest[0])}, "
          f"median {fmt(nearest[len(nearest) // 2])} m (limit {args.max_distance_m} m)")
    assert nearest[0] >= args.max_distance_m, "a test frame has a training view within both limits"


if __name__ == "__main__":
    main()
