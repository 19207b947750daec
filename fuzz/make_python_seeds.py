#!/usr/bin/env python3
"""Seeds written by Python's own writers (pickle, numpy.save), for `fuzz/seeds/`.

    python3 fuzz/make_python_seeds.py fuzz/seeds

Needs numpy (the torch venv of scripts/env.sh has it). The Rust-made seeds come from
`cargo run -p glass-fuzz --example make_seeds -- fuzz/seeds`.
"""
import io
import os
import pickle
import sys

import numpy as np

out = sys.argv[1] if len(sys.argv) > 1 else "fuzz/seeds"


def write(target, name, data):
    os.makedirs(os.path.join(out, target), exist_ok=True)
    with open(os.path.join(out, target, name), "wb") as f:
        f.write(data)


def pose(angle, t):
    c, s = np.cos(angle), np.sin(angle)
    m = np.eye(4)
    m[:3, :3] = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
    m[:3, 3] = t
    return m


# 2D3D-MATR metadata: a list of dicts, the keys of glass_data::matr::METADATA_KEYS.
entries = [
    {
        "scene_name": "redkitchen",
        "image_file": f"redkitchen/seq-01/frame-{i:06d}.color.png",
        "depth_file": f"redkitchen/seq-01/frame-{i:06d}.depth.png",
        "cloud_file": "redkitchen/seq-01/cloud_bin_0.npy",
        "overlap": 0.4 + 0.1 * i,
        "cloud_to_image": pose(0.1 * i, [0.3, -0.1 * i, 1.5]),
    }
    for i in range(2)
]
for protocol in (2, 3, 4, 5):
    write("pickle_metadata", f"metadata_p{protocol}.pkl", pickle.dumps(entries, protocol=protocol))
write("pickle_metadata", "metadata_p0.pkl", pickle.dumps(entries[:1], protocol=0))
write("pickle_metadata", "empty_list.pkl", pickle.dumps([], protocol=4))
fortran = dict(entries[0], cloud_to_image=np.asfortranarray(entries[0]["cloud_to_image"]))
write("pickle_metadata", "fortran_f4.pkl",
      pickle.dumps([dict(fortran, cloud_to_image=fortran["cloud_to_image"].astype(">f4"))], protocol=4))


def npy(array):
    buf = io.BytesIO()
    np.save(buf, array)
    return buf.getvalue()


points = np.arange(12, dtype=np.float32).reshape(4, 3) / 7.0
write("npy", "cloud_4x3_f4.npy", npy(points))
write("npy", "cloud_4x3_f8.npy", npy(points.astype(np.float64)))
write("npy", "cloud_4x3_f4_fortran.npy", npy(np.asfortranarray(points)))
write("npy", "cloud_4x3_f4_big_endian.npy", npy(points.astype(">f4")))
write("npy", "pseudo_depth_6x8_f4.npy", npy(np.linspace(0.5, 3.0, 48, dtype=np.float32).reshape(6, 8)))
