"""The mean of several glass checkpoints of one run (stochastic weight averaging along a
trajectory): every floating-point tensor averaged, integer tensors (buffers such as counts)
taken from the last file, the last file's metadata (its config) kept. All files must hold the
same tensor names and shapes.

    ~/.cache/glass/torch-2.13.0/bin/python scripts/analysis/average_weights.py OUT.safetensors \\
        IN1.safetensors IN2.safetensors ...      (a Python with torch and safetensors)
"""

import argparse
import os

import torch
from safetensors import safe_open
from safetensors.torch import save_file


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out")
    ap.add_argument("inputs", nargs="+")
    args = ap.parse_args()
    total, metadata, last = None, None, None
    for path in args.inputs:
        with safe_open(path, "pt") as f:
            tensors = {k: f.get_tensor(k) for k in f.keys()}
            metadata = f.metadata()
        if total is None:
            total = {k: v.double() if v.is_floating_point() else v for k, v in tensors.items()}
        else:
            if tensors.keys() != total.keys() or any(tensors[k].shape != total[k].shape for k in tensors):
                raise SystemExit(f"{path}: other tensors than {args.inputs[0]}")
            for k, v in tensors.items():
                if v.is_floating_point():
                    total[k] += v.double()
        last = tensors
    out = {k: (v / len(args.inputs)).to(last[k].dtype) if last[k].is_floating_point() else last[k]
           for k, v in total.items()}
    tmp = args.out + ".tmp"
    save_file(out, tmp, metadata=metadata)
    os.replace(tmp, args.out)
    print(f"{args.out}: the mean of {len(args.inputs)} checkpoints ({len(out)} tensors)")


if __name__ == "__main__":
    main()
