"""A development split for choosing inference settings without touching the test images.

The held-out walk's pairs with every 5th frame a query (BENCH_Q5's test split) include the
paper-protocol test split's images (one query per fragment, BENCH_TEST's test split). This
writes BENCH_Q5/metadata/dev.pkl: N of the other queries (seeded draw, in their split order),
so that `glass eval --split dev` scores settings such as the PnP threshold on images that the
reported test numbers never use (same walk and fragments: the protocol's validation sequence).

    ~/.cache/glass/torch-2.13.0/bin/python scripts/studies/analysis/dev_split.py BENCH_Q5 BENCH_TEST \
        [--pairs 200] [--seed 0]      (a Python with numpy: the pickles hold arrays)

--train-sample N also writes BENCH_Q5/metadata/trainsub.pkl: N training pairs (seeded draw),
for `glass eval --split trainsub`: how the model does on pairs it was trained on, beside dev.
"""

import argparse
import os
import pickle
import random

from bench_meta import split_pairs


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("bench_q5")
    ap.add_argument("bench_test")
    ap.add_argument("--pairs", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--train-sample", type=int, default=0)
    args = ap.parse_args()
    test_images = {p["image_file"] for p in split_pairs(args.bench_test, "test")}
    candidates = [p for p in split_pairs(args.bench_q5, "test") if p["image_file"] not in test_images]
    if len(candidates) < args.pairs:
        raise SystemExit(f"only {len(candidates)} pairs outside the test images, asked for {args.pairs}")
    chosen = sorted(random.Random(args.seed).sample(range(len(candidates)), args.pairs))
    out = os.path.join(args.bench_q5, "metadata", "dev.pkl")
    with open(out + ".tmp", "wb") as f:
        pickle.dump([candidates[i] for i in chosen], f)
    os.replace(out + ".tmp", out)
    print(f"{out}: {args.pairs} of {len(candidates)} pairs whose images are not test images")
    if args.train_sample:
        train = split_pairs(args.bench_q5, "train")
        n = min(args.train_sample, len(train))
        chosen = sorted(random.Random(args.seed).sample(range(len(train)), n))
        out = os.path.join(args.bench_q5, "metadata", "trainsub.pkl")
        with open(out + ".tmp", "wb") as f:
            pickle.dump([train[i] for i in chosen], f)
        os.replace(out + ".tmp", out)
        print(f"{out}: {n} of {len(train)} training pairs")


if __name__ == "__main__":
    main()
