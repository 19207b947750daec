"""A copy of one split of a prepared benchmark with every cloud moved by a rigid transform, the
ground truth moved with it (points T p, cloud_to_image G T^-1), or with every image zoomed: the
same registration problem in another cloud frame or through another lens, for testing what the
network's matches depend on.

    --offset X,Y,Z    every cloud translated by this many metres (e.g. half a voxel: the grid
                      subsampling then falls elsewhere on the same surfaces)
    --pose-csv F      each pair's cloud moved into the camera frame of the pose that
                      `glass eval --pairs-csv F` estimated for it (its cloud_to_camera column;
                      pairs without a pose stay put): a second pass starting at the first pose
    --rotate DEG      every cloud rotated by DEG degrees about its centroid, each about its own
                      random axis (seeded by --seed and the pair's index): the same scene in a
                      cloud frame that no longer shares the camera's orientation
    --zoom Z          every image and depth map zoomed by Z about the image centre (Z > 1 a
                      crop, Z < 1 the image inside a black border; bilinear colour, nearest depth,
                      the same size), the intrinsics with them (f Z, c about the centre): the
                      same pose through a lens of Z times the focal length; clouds unchanged

Images and depths are linked, not copied (written zoomed with --zoom, which needs Pillow);
the clouds are written per pair (linked with --zoom). Then
`glass eval --data OUT --split SPLIT` scores the moved pairs, and because the ground truth moved
with the cloud its RR is that of the composed pose.

    ~/.cache/glass/torch-2.13.0/bin/python scripts/studies/analysis/transform_bench.py BENCH SPLIT OUT \\
        (--offset X,Y,Z | --pose-csv PAIRS.csv | --rotate DEG [--seed S] | --zoom Z)
        (a Python with numpy)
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


def zoom_sources(n, z):
    """Where each of `n` output pixels along an axis samples its input, zoomed by `z` about the
    centre: pixel centres at i + 0.5, input = (output - n / 2) / z + n / 2."""
    return (np.arange(n) + 0.5 - n / 2) / z + n / 2 - 0.5


def zoom_image(rgb, z, fill="black"):
    """`(H, W, 3)` uint8 zoomed by `z` (bilinear); outside the input `fill`: black, the image's
    mean colour, or its edge pixels repeated."""
    h, w = rgb.shape[:2]
    img = np.zeros((h + 2, w + 2, 3), np.float64)
    img[1:-1, 1:-1] = rgb
    if fill == "mean":
        img[0, :] = img[-1, :] = img[:, 0] = img[:, -1] = rgb.reshape(-1, 3).mean(axis=0)
    v = zoom_sources(h, z) + 1
    u = zoom_sources(w, z) + 1
    if fill == "edge":
        v, u = np.clip(v, 1, h), np.clip(u, 1, w)
    v = np.clip(v, 0, h + 1 - 1e-9)
    u = np.clip(u, 0, w + 1 - 1e-9)
    v0, u0 = np.floor(v).astype(int), np.floor(u).astype(int)
    v1, u1 = np.minimum(v0 + 1, h + 1), np.minimum(u0 + 1, w + 1)
    fv, fu = (v - v0)[:, None, None], (u - u0)[None, :, None]
    top = img[v0][:, u0] * (1 - fu) + img[v0][:, u1] * fu
    bottom = img[v1][:, u0] * (1 - fu) + img[v1][:, u1] * fu
    out = top * (1 - fv) + bottom * fv
    if fill == "mean":
        outside = (zoom_sources(h, z)[:, None] < -0.5) | (zoom_sources(h, z)[:, None] > h - 0.5) | \
            (zoom_sources(w, z)[None, :] < -0.5) | (zoom_sources(w, z)[None, :] > w - 0.5)
        out[outside] = rgb.reshape(-1, 3).mean(axis=0)
    return np.clip(np.rint(out), 0, 255).astype(np.uint8)


def zoom_depth(depth, z):
    """`(H, W)` raw depth zoomed by `z` (nearest; outside the input 0 = invalid)."""
    h, w = depth.shape
    v = np.floor(zoom_sources(h, z) + 0.5).astype(int)
    u = np.floor(zoom_sources(w, z) + 0.5).astype(int)
    out = np.zeros_like(depth)
    vi, ui = (v >= 0) & (v < h), (u >= 0) & (u < w)
    out[np.ix_(vi, ui)] = depth[np.ix_(v[vi], u[ui])]
    return out


def zoom_intrinsics(k, w, h, z):
    """The 3x3 intrinsics of a `w x h` image zoomed by `z` about its centre."""
    out = np.array(k, np.float64)
    out[0, 0] *= z
    out[1, 1] *= z
    out[0, 2] = (k[0, 2] + 0.5 - w / 2) * z + w / 2 - 0.5
    out[1, 2] = (k[1, 2] + 0.5 - h / 2) * z + h / 2 - 0.5
    return out


def write_zoomed(bench, out, pairs, z, fill):
    """The split's images, depths and scene intrinsics zoomed by `z`; clouds and metadata as
    they are (the truth does not change: same camera, another lens)."""
    from PIL import Image

    sizes = {}
    for pair in pairs:
        for key, zoom in (("image_file", zoom_image), ("depth_file", zoom_depth)):
            dst = os.path.join(out, "data", pair[key])
            if os.path.exists(dst):
                continue
            os.makedirs(os.path.dirname(dst), exist_ok=True)
            with Image.open(os.path.join(bench, "data", pair[key])) as im:
                if key == "image_file":
                    data = np.asarray(im.convert("RGB"))
                    zoomed = Image.fromarray(zoom(data, z, fill), "RGB")
                    sizes[pair["scene_name"]] = (data.shape[1], data.shape[0])
                else:
                    data = np.asarray(im).astype(np.uint16)
                    zoomed = Image.fromarray(zoom(data, z))
            tmp = dst + ".tmp.png"
            zoomed.save(tmp)
            os.replace(tmp, dst)
        link(os.path.join(bench, "data", pair["cloud_file"]), os.path.join(out, "data", pair["cloud_file"]))
    for scene, (w, h) in sizes.items():
        k = np.loadtxt(os.path.join(bench, "data", scene, "camera-intrinsics.txt"))
        np.savetxt(os.path.join(out, "data", scene, "camera-intrinsics.txt"), zoom_intrinsics(k, w, h, z))
    return list(pairs)


def pose_of_row(row):
    """The 4x4 cloud_to_camera of a `--pairs-csv` row, or the identity without a pose."""
    t = np.eye(4)
    if row.get("cloud_to_camera"):
        t[:3, :] = np.array([float(x) for x in row["cloud_to_camera"].split()]).reshape(3, 4)
    return t


def rotation_about_centroid(bench, pair, degrees, seed, index):
    """The 4x4 rotation by `degrees` about a random axis (seeded by `seed` and `index`) through
    the centroid of the pair's cloud."""
    axis = np.random.default_rng([seed, index]).normal(size=3)
    axis /= np.linalg.norm(axis)
    a = np.radians(degrees)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    r = np.eye(3) + np.sin(a) * k + (1 - np.cos(a)) * k @ k
    centroid = np.load(os.path.join(bench, "data", pair["cloud_file"])).mean(axis=0)
    move = np.eye(4)
    move[:3, :3] = r
    move[:3, 3] = centroid - r @ centroid
    return move


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("bench")
    ap.add_argument("split")
    ap.add_argument("out")
    how = ap.add_mutually_exclusive_group(required=True)
    how.add_argument("--offset")
    how.add_argument("--pose-csv")
    how.add_argument("--rotate", type=float)
    how.add_argument("--zoom", type=float)
    ap.add_argument("--seed", type=int, default=0, help="with --rotate: the seed of the axes")
    ap.add_argument("--fill", choices=("black", "mean", "edge"), default="black",
                    help="with --zoom below 1: what the border around the image shows")
    args = ap.parse_args()
    if os.path.exists(args.out):
        raise SystemExit(f"{args.out} exists: give a new folder")
    pairs = split_pairs(args.bench, args.split)
    if args.zoom is not None:
        if not 0.25 <= args.zoom <= 4:
            raise SystemExit(f"--zoom {args.zoom}: expected a factor in [0.25, 4]")
        finish(args, write_zoomed(args.bench, args.out, pairs, args.zoom, args.fill))
        return
    if args.offset:
        offset = np.array([float(x) for x in args.offset.split(",")])
        if offset.shape != (3,):
            raise SystemExit(f"--offset {args.offset}: expected three numbers X,Y,Z")
        moves = [np.eye(4) for _ in pairs]
        for m in moves:
            m[:3, 3] = offset
    elif args.rotate is not None:
        moves = [rotation_about_centroid(args.bench, p, args.rotate, args.seed, i) for i, p in enumerate(pairs)]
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
    finish(args, moved)


def finish(args, moved):
    """The split's metadata and the benchmark's manifest files beside the written data."""
    os.makedirs(os.path.join(args.out, "metadata"))
    with open(os.path.join(args.out, "metadata", f"{args.split}.pkl"), "wb") as f:
        pickle.dump(moved, f)
    for name in ("manifest.json", "prepare-settings.json"):
        if os.path.exists(os.path.join(args.bench, name)):
            link(os.path.join(args.bench, name), os.path.join(args.out, name))
    print(f"{len(moved)} pairs of split {args.split} written to {args.out}")


if __name__ == "__main__":
    main()
