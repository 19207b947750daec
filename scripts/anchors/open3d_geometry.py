#!/usr/bin/env python3
"""Open3D anchor of `glass bench geometry` (embedded in the binary with include_str!).

Usage: open3d_geometry.py --points CLOUD.npy --runs N --voxel V [--ks 8,30]

CLOUD.npy is an (N, 3) float32 cloud of the wavy height field
z = 0.15 sin 2x cos 3y + 0.05 sin 7x (+ noise). For each workload the median wall time of N runs
(after one untimed warm-up) is measured, in ms; the numpy -> Open3D conversion of the input is
not timed:

  knn_k{k}:     Open3D o3d.core.nns.NearestNeighborSearch (index + knn_search of all points),
                or scipy cKDTree(workers=-1) (build + query) when the Open3D one fails;
  normals_k{k}: PointCloud.estimate_normals(KDTreeSearchParamKNN(k)) on a fresh cloud (the
                numpy -> PointCloud conversion is not timed);
  voxel:        PointCloud.voxel_down_sample(V) (V given as the f64 value of the f32 voxel).

Prints one JSON line: {"open3d": version, "knn_anchor": "open3d-nns"|"scipy",
"knn_k8": ms, ..., "normals_k8": ms, "normals_k8_err_deg": mean angle to the analytic normal
(sign ignored), ..., "voxel": ms, "voxel_count": n}. A workload that cannot run gives null.
"""

import argparse
import json
import sys
import time

import numpy as np


def median_ms(runs, fn, setup=None):
    """Median time of fn(setup()) in ms; setup (untimed) runs before every call."""
    times = []
    for i in range(max(1, runs) + 1):
        arg = setup() if setup else None
        t0 = time.perf_counter()
        fn(arg) if setup else fn()
        if i > 0:
            times.append((time.perf_counter() - t0) * 1e3)
    return float(np.median(times))


def analytic_normals(p):
    x, y = p[:, 0].astype(np.float64), p[:, 1].astype(np.float64)
    fx = 0.3 * np.cos(2 * x) * np.cos(3 * y) + 0.35 * np.cos(7 * x)
    fy = -0.45 * np.sin(2 * x) * np.sin(3 * y)
    n = np.stack([-fx, -fy, np.ones_like(x)], axis=1)
    return n / np.linalg.norm(n, axis=1, keepdims=True)


def mean_err_deg(normals, truth):
    cos = np.abs(np.sum(normals * truth, axis=1)) / np.maximum(np.linalg.norm(normals, axis=1), 1e-300)
    return float(np.degrees(np.arccos(np.clip(cos, 0.0, 1.0))).mean())


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--points", required=True)
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--voxel", type=float, required=True)
    ap.add_argument("--ks", default="8,30")
    args = ap.parse_args()
    ks = [int(k) for k in args.ks.split(",") if k]
    points = np.load(args.points).astype(np.float32)
    points64 = points.astype(np.float64)
    out = {"n_points": int(points.shape[0])}

    try:
        import open3d as o3d
    except ImportError:
        o3d = None
    out["open3d"] = getattr(o3d, "__version__", None)

    # k-NN: Open3D's tensor NNS on CPU, else scipy.
    knn_anchor = None
    if o3d is not None:
        try:
            tensor = o3d.core.Tensor(points)

            def o3d_knn(k):
                nns = o3d.core.nns.NearestNeighborSearch(tensor)
                nns.knn_index()
                idx, _ = nns.knn_search(tensor, k)
                return idx

            o3d_knn(2)
            knn_anchor = ("open3d-nns", o3d_knn)
        except Exception:  # noqa: BLE001 - any failure falls back to scipy
            knn_anchor = None
    if knn_anchor is None:
        try:
            from scipy.spatial import cKDTree

            def scipy_knn(k):
                return cKDTree(points).query(points, k, workers=-1)

            knn_anchor = ("scipy", scipy_knn)
        except ImportError:
            knn_anchor = None
    out["knn_anchor"] = knn_anchor[0] if knn_anchor else None
    for k in ks:
        out[f"knn_k{k}"] = median_ms(args.runs, lambda: knn_anchor[1](k)) if knn_anchor else None

    truth = analytic_normals(points)
    for k in ks:
        if o3d is None:
            out[f"normals_k{k}"] = None
            continue
        holder = {}

        def fresh_cloud():
            return o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points64))

        def normals(pcd):
            pcd.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(knn=k))
            holder["pcd"] = pcd

        out[f"normals_k{k}"] = median_ms(args.runs, normals, setup=fresh_cloud)
        out[f"normals_k{k}_err_deg"] = mean_err_deg(np.asarray(holder["pcd"].normals), truth)

    if o3d is not None:
        pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points64))
        holder = {}

        def voxel():
            holder["down"] = pcd.voxel_down_sample(voxel_size=args.voxel)

        out["voxel"] = median_ms(args.runs, voxel)
        out["voxel_count"] = int(np.asarray(holder["down"].points).shape[0])
    else:
        out["voxel"] = None
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
