"""Learning curves of `glass train` runs, with axes and legends, from their log.csv files.

`glass train` draws `curves.png` into each run folder itself (no text: the binary carries no
font); this script draws the figures of docs/ from the same `log.csv` columns: the train
losses (total, coarse, fine) and the validation loss per epoch on the left, the validation
PIR, IR, FMR and RR (%) on the right, one row of panels per run.

    python3 -m venv ~/.cache/glass/plot && ~/.cache/glass/plot/bin/pip install matplotlib
    ~/.cache/glass/plot/bin/python scripts/studies/analysis/plot_curves.py OUT.png \
        "Red Kitchen 0-599 -> 600-699=runs/t-rk-glass/log.csv" \
        "synthetic walks 1-2 -> walk 3=runs/t-synth-glass/log.csv"
"""

import argparse
import csv
import os
import tempfile

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def read_log(path):
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        raise SystemExit(f"{path}: no rows")
    missing = {"epoch", "step", "loss", "coarse", "fine", "val_loss", "val_rr"} - set(rows[0])
    if missing:
        raise SystemExit(f"{path}: not a glass train log.csv (missing {sorted(missing)})")
    return rows


def column(rows, name, scale=1.0):
    out = []
    for r in rows:
        v = r.get(name, "")
        out.append(float(v) * scale if v not in ("", "nan") else float("nan"))
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("out", help="the PNG to write (atomically)")
    ap.add_argument("runs", nargs="+", help="LABEL=PATH/TO/log.csv")
    args = ap.parse_args()
    runs = []
    for spec in args.runs:
        label, sep, path = spec.rpartition("=")
        if not sep:
            raise SystemExit(f"{spec}: expected LABEL=PATH/TO/log.csv")
        runs.append((label, read_log(path)))

    fig, axes = plt.subplots(len(runs), 2, figsize=(11, 3.4 * len(runs)), squeeze=False)
    for (label, rows), (left, right) in zip(runs, axes):
        epoch = column(rows, "epoch")
        steps = int(float(rows[-1]["step"]))
        for name, style in [("loss", "k-"), ("coarse", "C0-"), ("fine", "C2-"), ("val_loss", "C3--")]:
            left.plot(epoch, column(rows, name), style, label=name.replace("_", " "))
        left.set_title(f"{label}: losses ({steps:,} steps)", fontsize=10)
        left.set_xlabel("epoch")
        left.legend(fontsize=8)
        left.grid(alpha=0.3)
        for name, style in [("val_pir", "C0-"), ("val_ir", "C1-"), ("val_fmr", "C2-"), ("val_rr", "k-")]:
            right.plot(epoch, column(rows, name, 100.0), style, marker=".", label=name[4:].upper())
        right.set_title(f"{label}: validation (%)", fontsize=10)
        right.set_xlabel("epoch")
        right.set_ylim(0, 100)
        right.legend(fontsize=8)
        right.grid(alpha=0.3)
    fig.tight_layout()
    directory = os.path.dirname(os.path.abspath(args.out))
    fd, tmp = tempfile.mkstemp(suffix=".png", dir=directory)
    os.close(fd)
    fig.savefig(tmp, dpi=90)
    os.chmod(tmp, 0o644)  # mkstemp's 0600 would follow the rename
    os.replace(tmp, args.out)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
