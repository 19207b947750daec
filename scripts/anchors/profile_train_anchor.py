#!/usr/bin/env python3
"""Where the PyTorch anchor's training step spends its time: torch.profiler over STEPS training
steps of pytorch_matr.py's `--train` step (forward, losses, backward, Adam) after two warm-up
steps, on one thread; prints the ops by self CPU time (totals over the STEPS steps).

Usage: profile_train_anchor.py DIR [--steps 3] [--rows 35]
DIR is an anchor input folder of `glass bench train` (scripts/studies/profile-anchor-train.sh keeps one).
"""

import argparse
import json
import os
import sys

import numpy as np
import torch
from safetensors.torch import load_file

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import pytorch_matr as pm  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dir")
    ap.add_argument("--steps", type=int, default=3)
    ap.add_argument("--rows", type=int, default=35)
    args = ap.parse_args()
    torch.set_num_threads(1)
    d = args.dir
    cfg = json.load(open(os.path.join(d, "config.json")))
    model = pm.Model(cfg)
    model.load_state_dict(load_file(os.path.join(d, "weights.safetensors")), strict=True)
    model.train()
    load = lambda n: torch.from_numpy(np.load(os.path.join(d, f"{n}.npy")))
    p = [load(f"points_{i}") for i in range(4)]
    nb = [load(f"neighbors_{i}") for i in range(4)]
    sub = [load(f"subsampling_{i}") for i in range(3)]
    up = [load(f"upsampling_{i}") for i in range(3)]
    ones = torch.ones(p[0].shape[0], cfg["point_backbone"]["in"])
    forward, loss, opt = pm.train_step_fns(cfg, model, d, load("image"), ones, p, nb, sub, up)

    def step():
        c_loss, f_loss = loss(forward())
        (c_loss + f_loss).backward()
        opt.step()
        opt.zero_grad()

    step()
    step()
    with torch.profiler.profile(activities=[torch.profiler.ProfilerActivity.CPU]) as prof:
        for _ in range(args.steps):
            step()
    print(f"{args.steps} training steps of {d} ({cfg['patches']['width']}x{cfg['patches']['height']} image, "
          f"{p[0].shape[0]} points), one thread:")
    print(prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=args.rows, max_name_column_width=60))


if __name__ == "__main__":
    main()
