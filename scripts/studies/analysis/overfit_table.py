#!/usr/bin/env python3
"""The table (docs/experiments.md) of the one-pair learning curves: ours (glass train --overfit-fixture,
WORK/ours_lr{1e-3,1e-4}.csv) beside the reference's (FIXTURE/overfit_lr{1e-3,1e-4}.csv), at the
steps that have the evaluation columns among 0, 100, 200, 300 (and every 25 with --all).

    python3 scripts/studies/analysis/overfit_table.py WORK FIXTURE [--all]
"""

import csv
import os
import sys


def rows(path):
    with open(path) as f:
        return {int(r["step"]): r for r in csv.DictReader(f)}


def cell(r, key, fmt):
    v = r.get(key, "") if r else ""
    return fmt.format(float(v)) if v not in ("", None) else "-"


def main():
    work, fixture = sys.argv[1], sys.argv[2]
    every = 25 if "--all" in sys.argv else 100
    print("| step | lr | coarse loss (ours / ref) | fine loss (ours / ref) | PIR>0 (ours / ref) "
          "| fine IR 5 cm (ours / ref) |")
    print("| ---: | --- | --- | --- | --- | --- |")
    for lr in ["1e-3", "1e-4"]:
        ours = rows(os.path.join(work, f"ours_lr{lr}.csv"))
        ref = rows(os.path.join(fixture, f"overfit_lr{lr}.csv"))
        for step in sorted(s for s in ours if s % every == 0 and ours[s]["eval_num_coarse"] != ""):
            o, r = ours[step], ref.get(step)
            print(f"| {step} | {lr} "
                  f"| {cell(o, 'c_loss', '{:.3f}')} / {cell(r, 'c_loss', '{:.3f}')} "
                  f"| {cell(o, 'f_loss', '{:.3f}')} / {cell(r, 'f_loss', '{:.3f}')} "
                  f"| {cell(o, 'eval_PIR_overlap_gt0', '{:.3f}')} / {cell(r, 'eval_PIR_overlap_gt0', '{:.3f}')} "
                  f"| {cell(o, 'eval_fine_IR_5cm', '{:.3f}')} / {cell(r, 'eval_fine_IR_5cm', '{:.3f}')} |")


if __name__ == "__main__":
    main()
