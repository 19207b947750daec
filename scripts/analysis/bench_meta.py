"""What the analysis scripts read from a prepared benchmark (`glass prepare` output): a split's
pairs (metadata/<split>.pkl; unpickling needs numpy) and the network image's intrinsics."""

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
