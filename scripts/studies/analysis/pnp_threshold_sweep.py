"""PnP-RANSAC reprojection thresholds on the correspondences that `glass eval` dumped.

Does a stricter threshold than the paper's 8 px help a network whose images are smaller than
the reference's 640x480? For every pair of a benchmark split, reads the CSV that
`glass eval --dump-correspondences DIR` wrote (pixels of the network image, points of the
fragment), runs cv2.solvePnPRansac (P3P, 50,000 iterations, confidence 0.999) at each
threshold, and counts the pairs within 5 deg / 10 cm and 10 deg / 30 cm of the ground truth.
Also prints the share of correspondences within 2 and 4 px of their true projection.

    glass eval --weights W --data BENCH --split all --dump-correspondences DUMP
    ~/.cache/glass/anchors/bin/python scripts/studies/analysis/pnp_threshold_sweep.py BENCH DUMP \
        [--width 128] [--thresholds 1.5,3,5,8]

BENCH: the prepared benchmark (metadata/*.pkl, data/*/camera-intrinsics.txt); the split order
is train, val, test as `glass eval --split all`. --width: the network image width (the
intrinsics are scaled from 640 as glass does: c' = (c + 0.5) s - 0.5).
"""

import argparse
import os

import cv2
import numpy as np

from bench_meta import network_intrinsics, read_dump, split_pairs, true_projection


def pairs_of(bench):
    """Train, val and test in that order (`glass eval --split all`), those the benchmark has."""
    splits = ("train", "val", "test")
    return [p for split in splits if os.path.exists(os.path.join(bench, "metadata", f"{split}.pkl"))
            for p in split_pairs(bench, split)]


def rotation_error_deg(r_est, r_gt):
    return float(np.degrees(np.arccos(np.clip((np.trace(r_est.T @ r_gt) - 1) / 2, -1, 1))))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("bench")
    ap.add_argument("dump")
    ap.add_argument("--width", type=int, default=128)
    ap.add_argument("--thresholds", default="1.5,3,5,8")
    args = ap.parse_args()
    thresholds = [float(t) for t in args.thresholds.split(",")]
    k = network_intrinsics(args.bench, args.width)
    errors = {t: [] for t in thresholds}
    near = []
    for i, pair in enumerate(pairs_of(args.bench)):
        rows = read_dump(args.dump, i)
        if rows is None or len(rows) < 4:
            continue
        t_gt = pair["cloud_to_image"]
        pixels, points = rows[:, :2], rows[:, 2:5]
        projected = true_projection(k, t_gt, points)
        distance_px = np.linalg.norm(projected - pixels, axis=1)
        near.append(((distance_px < 2).mean(), (distance_px < 4).mean()))
        for t in thresholds:
            ok, rvec, tvec, _ = cv2.solvePnPRansac(
                points.astype(np.float64), pixels.astype(np.float64), k, np.zeros(4),
                iterationsCount=50000, reprojectionError=t, flags=cv2.SOLVEPNP_P3P, confidence=0.999,
            )
            if not ok:
                errors[t].append((180.0, float("inf")))
                continue
            r, _ = cv2.Rodrigues(rvec)
            errors[t].append((rotation_error_deg(r, t_gt[:3, :3]), float(np.linalg.norm(tvec.ravel() - t_gt[:3, 3]))))
    near = np.array(near)
    print(f"{len(near)} pairs; correspondences within 2 px {100 * near[:, 0].mean():.1f} %, within 4 px {100 * near[:, 1].mean():.1f} %")
    for t in thresholds:
        e = np.array(errors[t])
        fine = int(((e[:, 0] < 5) & (e[:, 1] < 0.1)).sum())
        rough = int(((e[:, 0] < 10) & (e[:, 1] < 0.3)).sum())
        print(f"{t:4.1f} px: {fine} pairs within 5 deg / 10 cm, {rough} within 10 deg / 30 cm, "
              f"median RRE {np.median(e[:, 0]):.1f} deg, RTE {np.median(e[:, 1]):.2f} m")


if __name__ == "__main__":
    main()
