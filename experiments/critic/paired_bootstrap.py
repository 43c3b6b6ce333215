"""Paired bootstrap of the difference in corpus CIDEr-D between two prediction files scored on
the same references (`aigen eval --metrics cider_d --json`): CIDEr-D is the mean of per-item
scores whose document frequencies come from the references alone, so resampling items and
averaging their per-item differences resamples the corpus difference.
    python3 experiments/critic/paired_bootstrap.py A.eval.json B.eval.json [N] [SEED]
prints the observed difference B - A, its 95% interval and the share of resamples with B <= A."""
import json
import random
import sys


def per_item(path):
    report = json.load(open(path))
    return dict(zip(report["keys"], report["metrics"]["CIDEr"]["per_item"]))


def main():
    a, b = per_item(sys.argv[1]), per_item(sys.argv[2])
    n = int(sys.argv[3]) if len(sys.argv) > 3 else 10000
    rng = random.Random(int(sys.argv[4]) if len(sys.argv) > 4 else 0)
    assert a.keys() == b.keys(), "the two reports score different items"
    keys = sorted(a)
    diffs = [b[k] - a[k] for k in keys]
    observed = sum(diffs) / len(diffs)
    means = sorted(
        sum(diffs[rng.randrange(len(diffs))] for _ in diffs) / len(diffs) for _ in range(n)
    )
    print(json.dumps({
        "items": len(keys),
        "changed": sum(d != 0 for d in diffs),
        "difference": observed,
        "ci95": [means[int(0.025 * n)], means[int(0.975 * n) - 1]],
        "p_not_better": sum(m <= 0 for m in means) / n,
    }))


main()
