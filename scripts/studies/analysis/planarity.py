"""How planar the fragments of prepared benchmarks are: the share of points whose neighbourhood
is flat, per benchmark, so that synthetic rooms can be compared with the real frames.

For each fragment cloud (`data/<scene>/<seq>/cloud_*.npy`, metres) it samples up to 2,000
points (seeded), takes each one's 16 nearest neighbours in the fragment, and computes the
surface variation l0 / (l0 + l1 + l2) of their covariance (0 on a plane, 1/3 for isotropic
scatter). It prints, per benchmark, the median surface variation and the share of points
under 0.01 (flat) and over 0.05 (edges, corners, clutter).

    ~/.cache/glass/torch-2.13.0/bin/python scripts/studies/analysis/planarity.py runs/proto-synth runs/proto-rk
"""

import argparse
import glob
import os

import numpy as np
import torch


def surface_variation(cloud, samples, k, rng):
    points = torch.from_numpy(cloud.astype(np.float32))
    pick = rng.choice(len(cloud), size=min(samples, len(cloud)), replace=False)
    query = points[torch.from_numpy(pick)]
    dist = torch.cdist(query, points)
    nn = dist.topk(k, largest=False).indices  # (S, k)
    nbrs = points[nn]  # (S, k, 3)
    centred = nbrs - nbrs.mean(dim=1, keepdim=True)
    cov = centred.transpose(1, 2) @ centred / k
    eig = torch.linalg.eigvalsh(cov.double())  # ascending
    return (eig[:, 0] / eig.sum(dim=1).clamp_min(1e-18)).numpy()


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("benchmarks", nargs="+", help="prepared benchmark folders (glass prepare output)")
    ap.add_argument("--samples", type=int, default=2000, help="points sampled per fragment")
    ap.add_argument("--k", type=int, default=16, help="neighbours per point")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    print("| benchmark | fragments | median surface variation | flat (< 0.01) | curved (> 0.05) |")
    print("| --- | ---: | ---: | ---: | ---: |")
    for bench in args.benchmarks:
        files = sorted(glob.glob(os.path.join(bench, "data", "*", "*", "cloud_*.npy")))
        if not files:
            raise SystemExit(f"{bench}: no data/*/*/cloud_*.npy")
        rng = np.random.default_rng(args.seed)
        values = np.concatenate([surface_variation(np.load(f), args.samples, args.k, rng) for f in files])
        print(
            f"| {bench} | {len(files)} | {np.median(values):.4f} | {100 * np.mean(values < 0.01):.1f} % "
            f"| {100 * np.mean(values > 0.05):.1f} % |"
        )


if __name__ == "__main__":
    main()
