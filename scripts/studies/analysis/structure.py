"""How much there is to register a pair on: the planes of the cloud the query sees, and the
texture of the query image, against whether the pair registered.

For each pair of SPLIT, the fragment's points that project into the query image under the true
pose (positive depth, inside the frame) are fitted with up to three planes by seeded RANSAC
(2 cm inliers, each plane on the points the previous ones left): `plane1` is the share of those
points on the largest plane, `plane3` on the three largest together (near 1: the view is a wall,
a corner or a ceiling edge, nothing else). `texture` is the mean absolute Sobel gradient of the
query's grey image (0-255 scale) at the network's 128x96: low on plain painted walls. A
`glass eval --pairs-csv` file of the same split gives each pair's registered flag; the summary
is RR by bins of plane3 and of texture.

    ~/.cache/glass/torch-2.13.0/bin/python scripts/studies/analysis/structure.py BENCH SPLIT PAIRS.csv \\
        [--width 128] [--seed 0] [--csv OUT.csv]
"""

import argparse
import csv
import os

import numpy as np
from PIL import Image

from bench_meta import network_intrinsics, project, split_pairs

INLIER_M = 0.02
ITERATIONS = 300


def visible_points(pair, bench, k, size):
    cloud = np.load(os.path.join(bench, "data", pair["cloud_file"])).astype(np.float64)
    t = np.asarray(pair["cloud_to_image"], dtype=np.float64)
    cam = cloud @ t[:3, :3].T + t[:3, 3]
    cam = cam[cam[:, 2] > 0.1]
    uv = project(k, cam)
    w, h = size
    inside = (uv[:, 0] >= -0.5) & (uv[:, 0] < w - 0.5) & (uv[:, 1] >= -0.5) & (uv[:, 1] < h - 0.5)
    return cam[inside]


def plane_shares(points, rng, planes=3):
    """Cumulative shares of `points` on the 1, 2, ... largest RANSAC planes."""
    left = points
    on = 0
    shares = []
    for _ in range(planes):
        if len(left) < 3:
            shares.append(on / max(len(points), 1))
            continue
        best = None
        for _ in range(ITERATIONS):
            a, b, c = left[rng.choice(len(left), 3, replace=False)]
            n = np.cross(b - a, c - a)
            norm = np.linalg.norm(n)
            if norm < 1e-9:
                continue
            inliers = np.abs((left - a) @ (n / norm)) < INLIER_M
            if best is None or inliers.sum() > best.sum():
                best = inliers
        if best is None:
            shares.append(on / len(points))
            continue
        on += int(best.sum())
        left = left[~best]
        shares.append(on / len(points))
    return shares


def texture(pair, bench, width):
    image = Image.open(os.path.join(bench, "data", pair["image_file"])).convert("L")
    height = round(image.height * width / image.width)
    g = np.asarray(image.resize((width, height), Image.BILINEAR), dtype=np.float64)
    gx = (g[1:-1, 2:] - g[1:-1, :-2]) * 2 + (g[:-2, 2:] - g[:-2, :-2]) + (g[2:, 2:] - g[2:, :-2])
    gy = (g[2:, 1:-1] - g[:-2, 1:-1]) * 2 + (g[2:, :-2] - g[:-2, :-2]) + (g[2:, 2:] - g[:-2, 2:])
    return float(np.mean(np.abs(gx) + np.abs(gy)) / 8.0)


def rr_by(rows, key, edges):
    out = []
    for lo, hi in zip(edges[:-1], edges[1:]):
        sel = [r for r in rows if lo <= r[key] < hi]
        if sel:
            rr = 100.0 * sum(r["registered"] for r in sel) / len(sel)
            out.append(f"{key} [{lo:g}, {hi:g}): {len(sel)} pairs, RR {rr:.1f} %")
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("bench")
    ap.add_argument("split")
    ap.add_argument("pairs_csv")
    ap.add_argument("--width", type=int, default=128)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--csv")
    args = ap.parse_args()
    pairs = split_pairs(args.bench, args.split)
    with open(args.pairs_csv) as f:
        flags = list(csv.DictReader(f))
    if len(flags) != len(pairs):
        raise SystemExit(f"{args.pairs_csv}: {len(flags)} rows, the split has {len(pairs)} pairs")
    k = network_intrinsics(args.bench, args.width)
    size = (args.width, round(480 * args.width / 640))
    rows = []
    for i, (pair, flag) in enumerate(zip(pairs, flags)):
        if flag["image_file"] != pair["image_file"] or flag["cloud_file"] != pair["cloud_file"]:
            raise SystemExit(f"{args.pairs_csv}: row {i} is not the split's pair {i}")
        rng = np.random.default_rng(args.seed + i)
        shares = plane_shares(visible_points(pair, args.bench, k, size), rng)
        rows.append({
            "scene": pair["scene_name"],
            "image_file": pair["image_file"],
            "cloud_file": pair["cloud_file"],
            "plane1": shares[0],
            "plane3": shares[2],
            "texture": texture(pair, args.bench, args.width),
            "registered": flag["registered"] == "1",
        })
    if args.csv:
        with open(args.csv + ".tmp", "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)
        os.replace(args.csv + ".tmp", args.csv)
    for scene in sorted({r["scene"] for r in rows}):
        sel = [r for r in rows if r["scene"] == scene]
        print(f"{scene}: {len(sel)} pairs, median plane1 {np.median([r['plane1'] for r in sel]):.2f}, "
              f"plane3 {np.median([r['plane3'] for r in sel]):.2f}, texture {np.median([r['texture'] for r in sel]):.1f}")
    for line in rr_by(rows, "plane3", [0, 0.7, 0.8, 0.9, 0.95, 1.01]):
        print(line)
    t = sorted(r["texture"] for r in rows)
    edges = [0] + [t[int(len(t) * q)] for q in (0.25, 0.5, 0.75)] + [t[-1] + 1]
    for line in rr_by(rows, "texture", [round(e, 1) for e in edges]):
        print(line)


if __name__ == "__main__":
    main()
