"""Whether running the network on several versions of each query (for example the image zoomed
by a few percent, `transform_bench.py --zoom`) and keeping one pose per pair would register more
pairs: reads the `glass eval --pairs-csv` files of the same split, one per version, and prints
the RR of each version, of the best version per pair (an oracle: any version registered), and of
the version a rule picks without the truth (most PnP inliers; highest share of PnP inliers among
the correspondences). RR as `glass eval` reports it: the mean over scenes of each scene's share
of pairs with RMSE < 0.1 m (and, beside it, the share of all pairs).

    python3 scripts/studies/analysis/pick_pose.py NAME=PAIRS.csv NAME=PAIRS.csv ...    (the first: the baseline)
"""

import argparse
import csv
from collections import defaultdict


def read(path):
    with open(path) as f:
        return list(csv.DictReader(f))


def number(text):
    return float(text) if text else -1.0


def recall(rows, registered):
    """(mean over scenes, share of all pairs) of `registered[i]` over `rows`, in %."""
    by_scene = defaultdict(list)
    for row, ok in zip(rows, registered):
        by_scene[row["scene"]].append(ok)
    scene_mean = sum(sum(v) / len(v) for v in by_scene.values()) / len(by_scene)
    return 100 * scene_mean, 100 * sum(registered) / len(registered)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("versions", nargs="+", metavar="NAME=PAIRS.csv")
    args = ap.parse_args()
    names, tables = [], []
    for item in args.versions:
        name, sep, path = item.partition("=")
        if not sep:
            raise SystemExit(f"{item}: expected NAME=PAIRS.csv")
        names.append(name)
        tables.append(read(path))
    base = tables[0]
    for name, rows in zip(names, tables):
        if [(r["image_file"], r["cloud_file"]) for r in rows] != [(r["image_file"], r["cloud_file"]) for r in base]:
            raise SystemExit(f"{name}: its rows are not the pairs of {names[0]}, in order")
    ok = [[r["registered"] == "1" for r in rows] for rows in tables]
    for name, registered in zip(names, ok):
        print("%-28s RR %5.1f %% (of all pairs %5.1f %%)" % ((name,) + recall(base, registered)))
    n = len(base)
    oracle = [any(v[i] for v in ok) for i in range(n)]
    print("%-28s RR %5.1f %% (of all pairs %5.1f %%)" % (("best version (oracle)",) + recall(base, oracle)))
    rules = {
        "most PnP inliers": lambda r: number(r["pnp_inliers"]),
        "largest inlier share": lambda r: number(r["pnp_inliers"]) / max(1.0, number(r["correspondences"])),
    }
    for rule, key in rules.items():
        picked = [ok[max(range(len(tables)), key=lambda j: key(tables[j][i]))][i] for i in range(n)]
        print("%-28s RR %5.1f %% (of all pairs %5.1f %%)" % ((f"picked by {rule}",) + recall(base, picked)))


if __name__ == "__main__":
    main()
