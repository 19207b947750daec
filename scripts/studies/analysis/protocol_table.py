"""The tables (docs/experiments.md, docs/training.md) of the 7-Scenes-protocol runs, from the reports `glass eval --json` wrote
(scripts/recipes/protocol-eval.sh): one row per report with the model's means, then the identity pose
and, when the report has it (`--oracle`), the ground-truth pairs through the same PnP-RANSAC.

    python3 scripts/studies/analysis/protocol_table.py "LABEL=runs/eval-34/t-rk-glass-proto-rk-q5-val.json" ...

A report given as "+LABEL=PATH" adds its model row alone (another run on the same pairs).
"""

import argparse
import json


def pct(x):
    return "-" if x is None else f"{100 * x:.1f}"


def num(x, digits):
    return "-" if x is None else f"{x:.{digits}f}"


def row(label, m):
    registered = m.get("registered_pairs")
    errors = f"{num(m.get('rre_median_deg'), 2)} deg / {num(m.get('rte_median_m'), 3)} m"
    if registered is not None:
        errors += f" ({registered} pairs)"
    return (
        f"| {label} | {m['pairs']} | {pct(m.get('pir_min_overlap_0p3'))} | {pct(m.get('inlier_ratio'))} "
        f"| {pct(m.get('feature_matching_recall'))} | {pct(m.get('registration_recall'))} | {errors} |"
    )


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("reports", nargs="+", help="LABEL=PATH/TO/report.json, or +LABEL=PATH for the model row alone")
    args = ap.parse_args()
    print("| pairs | n | PIR (%, paper) | IR (%, 5 cm) | FMR (%) | RR (%) | RRE / RTE median (registered) |")
    print("| --- | ---: | ---: | ---: | ---: | ---: | --- |")
    for spec in args.reports:
        label, sep, path = spec.rpartition("=")
        if not sep:
            raise SystemExit(f"{spec}: expected LABEL=PATH/TO/report.json")
        with open(path) as f:
            report = json.load(f)
        model_only = label.startswith("+")
        label = label.lstrip("+")
        print(row(label, report["mean"]))
        if model_only:
            continue
        identity = report["identity_pose"]
        print(
            f"| {label}: identity pose | {identity['pairs']} | - | - | - | {pct(identity['registration_recall'])} "
            f"| {num(identity['rre_median_deg'], 2)} deg / {num(identity['rte_median_m'], 3)} m (all pairs) |"
        )
        if report.get("oracle"):
            print(row(f"{label}: oracle", report["oracle"]))


if __name__ == "__main__":
    main()
