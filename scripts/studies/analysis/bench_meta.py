"""What the analysis scripts read from a prepared benchmark (`glass prepare` output): a split's
pairs (metadata/<split>.pkl; unpickling needs numpy) and the network image's intrinsics; and
from `glass eval --dump-correspondences`: a pair's matches and where the truth projects them."""

import glob
import os
import pickle

import numpy as np


def split_pairs(bench, split):
    """The pairs of `split` as a list of dicts (scene_name, image_file, cloud_file, ...)."""
    with open(os.path.join(bench, "metadata", f"{split}.pkl"), "rb") as f:
        return pickle.load(f)


def network_intrinsics(bench, width):
    """The 3x3 intrinsics of the network image `width` pixels wide, scaled from 640 as glass
    does: c' = (c + 0.5) s - 0.5."""
    k = np.loadtxt(sorted(glob.glob(os.path.join(bench, "data", "*", "camera-intrinsics.txt")))[0])
    s = width / 640.0
    return np.array(
        [[k[0, 0] * s, 0, (k[0, 2] + 0.5) * s - 0.5], [0, k[1, 1] * s, (k[1, 2] + 0.5) * s - 0.5], [0, 0, 1]]
    )


def read_dump(dump, index):
    """Pair `index`'s dumped matches, `(M, 7)` u, v, x_m, y_m, z_m, score, pnp_inlier (the
    inlier column NaN without a pose), or None when the dump has no such pair."""
    path = os.path.join(dump, f"pair_{index:05d}.csv")
    if not os.path.exists(path):
        return None
    return np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)


def true_projection(k, cloud_to_image, points):
    """`(M, 2)` pixels (u, v) of cloud `points (M, 3)` under the true pose, intrinsics `k`."""
    cam = points @ cloud_to_image[:3, :3].T + cloud_to_image[:3, 3]
    return project(k, cam)


def project(k, cam):
    """`(M, 2)` pixels (u, v) of camera-frame points `cam (M, 3)`."""
    return cam[:, :2] / cam[:, 2:] * [k[0, 0], k[1, 1]] + [k[0, 2], k[1, 2]]
