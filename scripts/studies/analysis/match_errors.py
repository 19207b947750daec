"""How far the network's matches are from the truth, and how the unregistered pairs miss.

For the first N pairs of SPLIT, reads the correspondences that
`glass eval --split SPLIT --max-pairs N --dump-correspondences DUMP` wrote and prints the share
within 1-12 px of the true projection of their point (pixels of the network image) and the
median; with --pairs-csv (`glass eval --pairs-csv` of any run on the split), the RMSE of the
pairs that did not register, in bands.

    glass eval --weights W --data BENCH --split dev --max-pairs 60 --dump-correspondences DUMP
    ~/.cache/glass/torch-2.13.0/bin/python scripts/studies/analysis/match_errors.py BENCH dev DUMP \
        [--width 128] [--pairs-csv PAIRS.csv]
"""

import argparse
import csv

import numpy as np

from bench_meta import network_intrinsics, read_dump, split_pairs, true_projection


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("bench")
    ap.add_argument("split")
    ap.add_argument("dump")
    ap.add_argument("--width", type=int, default=128)
    ap.add_argument("--pairs-csv")
    args = ap.parse_args()
    pairs = split_pairs(args.bench, args.split)
    k = network_intrinsics(args.bench, args.width)
    errors = []
    for i, pair in enumerate(pairs):
        rows = read_dump(args.dump, i)
        if rows is None:
            break
        if len(rows) == 0:
            continue
        projected = true_projection(k, pair["cloud_to_image"], rows[:, 2:5])
        errors.append(np.linalg.norm(projected - rows[:, :2], axis=1))
    e = np.concatenate(errors)
    shares = ", ".join(f"{100 * (e < t).mean():.1f} % within {t} px" for t in (1, 2, 4, 8, 12))
    print(f"{len(errors)} pairs, {len(e)} matches: median {np.median(e):.2f} px from the true projection; {shares}")
    if args.pairs_csv:
        with open(args.pairs_csv) as f:
            rows = list(csv.DictReader(f))
        failed = [float(r["rmse_m"]) if r["rmse_m"] else float("inf") for r in rows if r["registered"] == "0"]
        bands = [(0.1, 0.2), (0.2, 0.5), (0.5, float("inf"))]
        counts = ", ".join(f"{sum(a <= x < b for x in failed)} at {a}-{b} m" for a, b in bands)
        share = [int(r["pnp_inliers"]) / max(int(r["correspondences"]), 1) for r in rows if r["registered"] == "0"]
        print(f"{len(failed)} of {len(rows)} pairs not registered: RMSE {counts}; "
              f"median share of their matches that are PnP inliers {100 * np.median(share):.1f} %")


if __name__ == "__main__":
    main()
