"""How the network's match errors are laid out within a pair: a per-pair offset and zoom, or
scatter?

For the dumped pairs of SPLIT (`glass eval --dump-correspondences DUMP`), the error of each match
is its pixel minus the true projection of its point (pixels of the network image). Per pair:
the mean error (the pair's offset), the median error with and without that offset, and the
scale of the least-squares affine map from true projections to matched pixels, beside the scale
of the map from true projections to the projections under the identity pose (the cloud's frame
taken as the camera's: how much larger or smaller the cloud looks from its own frame).

    ~/.cache/glass/torch-2.13.0/bin/python scripts/studies/analysis/match_bias.py BENCH SPLIT DUMP \\
        [--width 128] [--inliers] [--pairs-csv PAIRS.csv] [--compare BENCH2 DUMP2] [--depth-check N]
        [--verbose]

--inliers keeps only the matches that PnP-RANSAC kept (the dump's pnp_inlier column), the
ones the pose rests on. --verbose prints a line per pair; --pairs-csv adds its registered flag
and RMSE there and splits the summary into registered and unregistered pairs.
--compare: the same pairs in another benchmark copy (transform_bench.py) and its dump: how much
the offsets agree (correlation per axis).
--depth-check N: for the first N pairs, the full-resolution image shift (within 3 px) that best
agrees the query's depth map with the truth's projection of the cloud: 0 says the ground truth
itself has no offset (needs Pillow for the 16-bit depth PNGs).
"""

import argparse
import csv
import os

import numpy as np

from bench_meta import network_intrinsics, project, read_dump, split_pairs, true_projection


def affine_scale(src, dst):
    """sqrt |det| of the linear part of the least-squares affine map src -> dst."""
    m = np.linalg.lstsq(np.c_[src, np.ones(len(src))], dst, rcond=None)[0]
    return float(np.sqrt(abs(np.linalg.det(m[:2]))))


def pair_stats(bench, split, dump, width, inliers=False):
    k = network_intrinsics(bench, width)
    stats = []
    for i, pair in enumerate(split_pairs(bench, split)):
        rows = read_dump(dump, i)
        if rows is None:
            break
        if inliers and len(rows):
            rows = rows[rows[:, 6] > 0.5]
        if len(rows) < 3:
            stats.append(None)
            continue
        truth = true_projection(k, pair["cloud_to_image"], rows[:, 2:5])
        error = rows[:, :2] - truth
        offset = error.mean(0)
        stats.append({
            "offset": offset,
            "median": float(np.median(np.linalg.norm(error, axis=1))),
            "median_without_offset": float(np.median(np.linalg.norm(error - offset, axis=1))),
            "scale": affine_scale(truth, rows[:, :2]),
            "identity_scale": affine_scale(truth, project(k, rows[:, 2:5])),
        })
    return stats


def depth_shift(bench, pair, radius):
    from PIL import Image

    points = np.load(os.path.join(bench, "data", pair["cloud_file"]))
    depth = np.asarray(Image.open(os.path.join(bench, "data", pair["depth_file"]))).astype(np.float64) / 1000.0
    k = network_intrinsics(bench, depth.shape[1])
    t = pair["cloud_to_image"]
    cam = points @ t[:3, :3].T + t[:3, 3]
    uv = project(k, cam)
    best = None
    for dy in range(-radius, radius + 1):
        for dx in range(-radius, radius + 1):
            u = np.round(uv[:, 0] + dx).astype(int)
            v = np.round(uv[:, 1] + dy).astype(int)
            inside = (u >= 0) & (u < depth.shape[1]) & (v >= 0) & (v < depth.shape[0])
            z = depth[v[inside], u[inside]]
            seen = z > 0
            cost = np.mean(np.minimum(np.abs(z[seen] - cam[inside][seen, 2]), 0.1))
            if best is None or cost < best[0]:
                best = (cost, dx, dy)
    return best[1], best[2]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("bench")
    ap.add_argument("split")
    ap.add_argument("dump")
    ap.add_argument("--width", type=int, default=128)
    ap.add_argument("--inliers", action="store_true")
    ap.add_argument("--pairs-csv")
    ap.add_argument("--compare", nargs=2, metavar=("BENCH2", "DUMP2"))
    ap.add_argument("--depth-check", type=int, default=0)
    ap.add_argument("--verbose", action="store_true")
    args = ap.parse_args()
    stats = pair_stats(args.bench, args.split, args.dump, args.width, args.inliers)
    rows = []
    if args.pairs_csv:
        with open(args.pairs_csv) as f:
            rows = list(csv.DictReader(f))
    kept = [(i, s) for i, s in enumerate(stats) if s is not None]
    offsets = np.array([s["offset"] for _, s in kept])
    scale = np.array([s["scale"] - 1 for _, s in kept])
    identity = np.array([s["identity_scale"] - 1 for _, s in kept])
    if args.verbose:
        for i, s in kept:
            extra = f" registered {rows[i]['registered']} RMSE {rows[i]['rmse_m'] or '-'}" if rows else ""
            print(f"pair {i}: offset ({s['offset'][0]:+.2f}, {s['offset'][1]:+.2f}) px, median error "
                  f"{s['median']:.2f} px ({s['median_without_offset']:.2f} without the offset), scale "
                  f"{s['scale']:.3f}, identity scale {s['identity_scale']:.3f}{extra}")
    print(f"{len(kept)} pairs: mean |offset| {np.linalg.norm(offsets, axis=1).mean():.2f} px; median error "
          f"{np.median([s['median'] for _, s in kept]):.2f} px, {np.median([s['median_without_offset'] for _, s in kept]):.2f} "
          f"without each pair's offset")
    slope = float(scale @ identity / (identity @ identity))
    print(f"zoom: matched/true scale - 1 against identity/true scale - 1: correlation "
          f"{np.corrcoef(scale, identity)[0, 1]:.2f}, slope {slope:.3f} (0: no pull towards the cloud's own frame)")
    if rows:
        failed = [s for i, s in kept if rows[i]["registered"] == "0"]
        ok = [s for i, s in kept if rows[i]["registered"] == "1"]
        for name, group in (("unregistered", failed), ("registered", ok)):
            if group:
                print(f"{name}: {len(group)} pairs, mean |offset| "
                      f"{np.mean([np.linalg.norm(s['offset']) for s in group]):.2f} px, mean |scale - 1| "
                      f"{np.mean([abs(s['scale'] - 1) for s in group]):.3f}")
    if args.compare:
        other = pair_stats(args.compare[0], args.split, args.compare[1], args.width, args.inliers)
        both = [(a["offset"], b["offset"]) for a, b in zip(stats, other) if a is not None and b is not None]
        a = np.array([x for x, _ in both])
        b = np.array([y for _, y in both])
        print(f"against {args.compare[1]}: {len(both)} pairs, offsets correlate {np.corrcoef(a[:, 0], b[:, 0])[0, 1]:.2f} "
              f"(u) and {np.corrcoef(a[:, 1], b[:, 1])[0, 1]:.2f} (v); mean |offset| there "
              f"{np.linalg.norm(b, axis=1).mean():.2f} px")
    if args.depth_check:
        pairs = split_pairs(args.bench, args.split)[: args.depth_check]
        shifts = [depth_shift(args.bench, p, 3) for p in pairs]
        worst = max(max(abs(dx), abs(dy)) for dx, dy in shifts)
        print(f"ground truth against the query depth, {len(shifts)} pairs: best full-resolution shifts "
              f"{sorted(set(shifts))}, at most {worst} px (= {worst * args.width / 640:.1f} network px)")


if __name__ == "__main__":
    main()
