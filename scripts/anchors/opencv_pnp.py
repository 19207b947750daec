#!/usr/bin/env python3
"""OpenCV anchor of `glass bench pnp` (embedded in the binary with include_str!).

Usage: opencv_pnp.py --input CASES.json [--repeats R] [--threads T]

CASES.json (written by the bench): {"intrinsics": {"fx", "fy", "cx", "cy"},
"cases": [{"name", "seed", "points": [[x, y, z], ...], "pixels": [[u, v], ...]}, ...]}
with pixels as (u = column, v = row), i.e. what 2D3D-MATR passes after swapping (h, w).

For every case two calls are timed (median of R calls after one untimed warm-up, in ms; the
numpy conversion of the input is not timed), with cv2.setNumThreads(T) (default 2, the
machine's cores, for a fair comparison with the single-threaded Rust RANSAC):

  opencv_p3p:    the paper's call (2D3D-MATR vision3d/utils/opencv.py):
                 cv2.solvePnPRansac(points, pixels, K, zeros(4, 1), iterationsCount=50000,
                 reprojectionError=8.0, flags=cv2.SOLVEPNP_P3P), confidence 0.99 (default),
                 cv2.setRNGSeed(seed) before each call;
  opencv_magsac: cv2.solvePnPRansac(points, pixels, K, zeros(4, 1), params=UsacParams) with
                 score MAGSAC, LOCAL_OPTIM_SIGMA, uniform sampler, threshold 8 px,
                 confidence 0.999, maxIterations 50000, randomGeneratorState = seed.

Prints one JSON line: {"opencv": version, "threads": T, "results": [{"name", "seed", "method",
"ms", "ok", "cloud_to_camera": 4x4 or null, "inliers": count}, ...]}.
"""

import argparse
import json
import sys
import time

import cv2
import numpy as np


def pose_matrix(rvec, tvec):
    r, _ = cv2.Rodrigues(np.asarray(rvec, dtype=np.float64))
    m = np.eye(4)
    m[:3, :3], m[:3, 3] = r, np.asarray(tvec, dtype=np.float64).ravel()
    return m.tolist()


def paper_p3p(points, pixels, k, seed):
    cv2.setRNGSeed(seed)
    ok, rvec, tvec, inliers = cv2.solvePnPRansac(
        points,
        pixels,
        k,
        np.zeros((4, 1)),
        iterationsCount=50000,
        reprojectionError=8.0,
        flags=cv2.SOLVEPNP_P3P,
    )
    return ok, rvec, tvec, inliers


def usac_magsac(points, pixels, k, seed):
    params = cv2.UsacParams()
    params.threshold = 8.0
    params.confidence = 0.999
    params.maxIterations = 50000
    params.score = cv2.SCORE_METHOD_MAGSAC
    params.loMethod = cv2.LOCAL_OPTIM_SIGMA
    params.sampler = cv2.SAMPLING_UNIFORM
    params.randomGeneratorState = int(seed) & 0x7FFFFFFF
    params.isParallel = False
    ok, _, rvec, tvec, inliers = cv2.solvePnPRansac(points, pixels, k, np.zeros((4, 1)), params=params)
    return ok, rvec, tvec, inliers


METHODS = {"opencv_p3p": paper_p3p, "opencv_magsac": usac_magsac}


def run_case(case, k, method, repeats):
    points = np.ascontiguousarray(np.asarray(case["points"], dtype=np.float64))
    pixels = np.ascontiguousarray(np.asarray(case["pixels"], dtype=np.float64))
    fn = METHODS[method]
    times = []
    result = None
    for i in range(max(1, repeats) + 1):
        t0 = time.perf_counter()
        result = fn(points, pixels, k, case["seed"])
        if i > 0:
            times.append((time.perf_counter() - t0) * 1e3)
    ok, rvec, tvec, inliers = result
    return {
        "name": case["name"],
        "seed": case["seed"],
        "method": method,
        "ms": float(np.median(times)),
        "ok": bool(ok),
        "cloud_to_camera": pose_matrix(rvec, tvec) if ok else None,
        "inliers": 0 if inliers is None else int(len(inliers)),
    }


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--input", required=True)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    cv2.setNumThreads(args.threads)
    with open(args.input) as f:
        spec = json.load(f)
    i = spec["intrinsics"]
    k = np.array([[i["fx"], 0.0, i["cx"]], [0.0, i["fy"], i["cy"]], [0.0, 0.0, 1.0]])
    results = [
        run_case(case, k, method, args.repeats) for case in spec["cases"] for method in METHODS
    ]
    print(json.dumps({"opencv": cv2.__version__, "threads": args.threads, "results": results}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
