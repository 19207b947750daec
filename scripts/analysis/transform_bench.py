"""A copy of one split of a prepared benchmark with every cloud moved by a rigid transform, the
ground truth moved with it (points T p, cloud_to_image G T^-1): the same registration problem in
another cloud frame, for testing what the network's matches depend on.

    --offset X,Y,Z    every cloud translated by this many metres (e.g. half a voxel: the grid
                      subsampling then falls elsewhere on the same surfaces)
    --pose-csv F      each pair's cloud moved into the camera frame of the pose that
                      `glass eval --pairs-csv F` estimated for it (its cloud_to_camera column;
                      pairs without a pose stay put): a second pass starting at the first pose

Images and depths are linked, not copied; the clouds are written per pair. Then
`glass eval --data OUT --split SPLIT` scores the moved pairs, and because the ground truth moved
with the cloud its RR is that of the composed pose.

    ~/.cache/glass/torch-2.13.0/bin/python scripts/analysis/transform_bench.py BENCH SPLIT OUT \\
        (--offset X,Y,Z | --pose-csv PAIRS.csv)      (a Python with numpy)
"""

import argparse
import csv
import os
import pickle

import numpy as np

from bench_meta import split_pairs


def link(src, dst):
    os.makedirs(os.path.dirname(dst), exist_ok=True)
    if not os.path.lexists(dst):
        os.symlink(os.path.abspath(src), dst)


def pose_of_row(row):
    """The 4x4 cloud_to_camera of a `--pairs-csv` row, or the identity without a pose."""
    t = np.eye(4)
    if row.get("cloud_to_camera"):
        t[:3, :] = np.array([float(x) for x in row["cloud_to_camera"].split()]).reshape(3, 4)
    return t


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("bench")
    ap.add_argument("split")
    ap.add_argument("out")
    how = ap.add_mutually_exclusive_group(required=True)
    how.add_argument("--offset")
    how.add_argument("--pose-csv")
    args = ap.parse_args()
    if os.path.exists(args.out):
        raise SystemExit(f"{args.out} exists: give a new folder")
    pairs = split_pairs(args.bench, args.split)
    if args.offset:
        offset = np.array([float(x) for x in args.offset.split(",")])
        if offset.shape != (3,):
            raise SystemExit(f"--offset {args.offset}: expected three numbers X,Y,Z")
        moves = [np.eye(4) for _ in pairs]
        for m in moves:
            m[:3, 3] = offset
    else:
        with open(args.pose_csv) as f:
            rows = list(csv.DictReader(f))
        if len(rows) != len(pairs) or any(r["cloud_file"] != p["cloud_file"] for r, p in zip(rows, pairs)):
            raise SystemExit(f"{args.pose_csv}: its rows are not the {len(pairs)} pairs of split {args.split}")
        moves = [pose_of_row(r) for r in rows]
    moved = []
    for i, (pair, move) in enumerate(zip(pairs, moves)):
        for key in ("image_file", "depth_file"):
            link(os.path.join(args.bench, "data", pair[key]), os.path.join(args.out, "data", pair[key]))
        points = np.load(os.path.join(args.bench, "data", pair["cloud_file"]))
        cloud_file = pair["cloud_file"].replace(".npy", f"_pair{i:05d}.npy")
        np.save(os.path.join(args.out, "data", cloud_file),
                (points @ move[:3, :3].T + move[:3, 3]).astype(points.dtype))
        q = dict(pair)
        q["cloud_file"] = cloud_file
        q["cloud_to_image"] = (pair["cloud_to_image"] @ np.linalg.inv(move)).astype(pair["cloud_to_image"].dtype)
        moved.append(q)
    for scene in sorted({p["scene_name"] for p in pairs}):
        link(os.path.join(args.bench, "data", scene, "camera-intrinsics.txt"),
             os.path.join(args.out, "data", scene, "camera-intrinsics.txt"))
    os.makedirs(os.path.join(args.out, "metadata"))
    with open(os.path.join(args.out, "metadata", f"{args.split}.pkl"), "wb") as f:
        pickle.dump(moved, f)
    for name in ("manifest.json", "prepare-settings.json"):
        if os.path.exists(os.path.join(args.bench, name)):
            link(os.path.join(args.bench, name), os.path.join(args.out, name))
    print(f"{len(moved)} pairs of split {args.split} written to {args.out}")


if __name__ == "__main__":
    main()
