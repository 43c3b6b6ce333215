#!/usr/bin/env python3
"""pycocoevalcap 1.2 against aigen.coco inside one Python process (docs/benchmarks.md, section
"Python: aigen.coco vs pycocoevalcap 1.2").

    scripts/dev.sh pytest   # builds the release `aigen` wheel into the Python tests' venv
    AIGEN_DATA=../shared/data "$(scripts/dev.sh venv py-tests)" scripts/bench/python_coco_bench.py [--repeats 3]

Needs a Python with pycocoevalcap==1.2 (and java for it), numpy, and the `aigen` wheel
(crates/aigen-py): the venv of `scripts/dev.sh pytest` (or `test`) holds all three. Input:
eval_bench.py's 5,000 R2R-sized items (seeded: 5,000 paths from train + val_unseen, the other 2-3
instructions as references, the candidate one instruction with a few adjacent words swapped).

Each row times, in this process, the PTB tokenizer on the references and on the candidates
(both calls), or one scorer's construction and its compute_score on the tokenized text
(METEOR's construction: pycocoevalcap starts its JVM, aigen loads the tables), or everything
for the four metrics from raw text. The scores of both sides are checked equal (corpus and
per item) before anything is printed. aigen rows are the median of --repeats runs; the
toolkit's run once. The load average (1/5/15 min) is printed on each row.
"""
import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import eval_bench  # noqa: E402


def load():
    return " / ".join(Path("/proc/loadavg").read_text().split()[:3])


def raw_inputs(data):
    import json

    out = tempfile.mkdtemp()
    eval_bench.make(data, out)
    refs = json.loads(Path(out, "bench_refs.json").read_text())
    preds = json.loads(Path(out, "bench_preds.json").read_text())
    def clean(s):
        return s.replace("\r", " ").replace("\n", " ")

    gts = {k: [{"caption": clean(r)} for r in v] for k, v in refs.items()}
    res = {k: [{"caption": clean(preds[k])}] for k in refs}
    return gts, res


def suite(module):
    """The scorers of one implementation, by the toolkit's import paths or aigen.coco."""
    if module == "pycocoevalcap":
        from pycocoevalcap.bleu.bleu import Bleu
        from pycocoevalcap.cider.cider import Cider
        from pycocoevalcap.meteor.meteor import Meteor
        from pycocoevalcap.rouge.rouge import Rouge
        from pycocoevalcap.tokenizer.ptbtokenizer import PTBTokenizer
    else:
        from aigen.coco import Bleu, Cider, Meteor, PTBTokenizer, Rouge
    return dict(PTBTokenizer=PTBTokenizer, Bleu=Bleu, Meteor=Meteor, Rouge=Rouge, Cider=Cider)


def timed(fn):
    t0 = time.perf_counter()
    value = fn()
    return time.perf_counter() - t0, value


def score(classes, name, gts, res):
    scorer = classes[name]()
    if name == "Bleu":
        return scorer.compute_score(gts, res, verbose=0)
    return scorer.compute_score(gts, res)


def tokenize(classes, gts_raw, res_raw):
    tok = classes["PTBTokenizer"]()
    return tok.tokenize(gts_raw), tok.tokenize(res_raw)


def rows(classes, gts_raw, res_raw, metrics):
    """{row: (seconds, value)} for one implementation."""
    out = {}
    out["PTB tokenizer (refs + candidates)"] = timed(lambda: tokenize(classes, gts_raw, res_raw))
    gts, res = out["PTB tokenizer (refs + candidates)"][1]
    for name in metrics:
        out[name] = timed(lambda: score(classes, name, gts, res))

    def everything(with_meteor):
        g, r = tokenize(classes, gts_raw, res_raw)
        return {m: score(classes, m, g, r) for m in metrics if with_meteor or m != "Meteor"}

    out["tokenizer + BLEU + ROUGE-L + CIDEr"] = timed(lambda: everything(False))
    out["tokenizer + all four (METEOR too)"] = timed(lambda: everything(True))
    return out


def same(a, b):
    """Equal floats all the way down (lists, tuples, numpy arrays and scalars)."""
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(same(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple, np.ndarray)):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b))
    return a == b


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    data = os.environ.get("AIGEN_DATA") or sys.exit("set AIGEN_DATA to the data directory holding R2R/")
    gts_raw, res_raw = raw_inputs(data)
    metrics = ["Bleu", "Meteor", "Rouge", "Cider"]
    ours_classes = suite("aigen")
    rows(ours_classes, gts_raw, res_raw, metrics)  # warm-up: page cache, paraphrase cache
    print(f"cpu: {os.cpu_count()} cores; load average before: {load()}")
    theirs = rows(suite("pycocoevalcap"), gts_raw, res_raw, metrics)
    load_theirs = load()
    runs = [rows(ours_classes, gts_raw, res_raw, metrics) for _ in range(args.repeats)]
    load_ours = load()
    for row, (_, value) in theirs.items():
        for run in runs:
            assert same(run[row][1], value), f"{row}: aigen and pycocoevalcap differ"
    print(f"all scores identical (corpus and per item); load after pycocoevalcap {load_theirs}, after aigen {load_ours}")
    print(f"| step ({len(gts_raw)} items) | pycocoevalcap 1.2 | aigen.coco (median of {args.repeats}) | speed-up |")
    print("|---|---:|---:|---:|")
    for row, (t_theirs, _) in theirs.items():
        t_ours = statistics.median(run[row][0] for run in runs)
        label = {"Bleu": "Bleu(4)", "Meteor": "Meteor() + compute_score", "Rouge": "Rouge()", "Cider": "Cider()"}.get(row, row)
        print(f"| {label} | {t_theirs:.2f} s | {t_ours:.3f} s | {t_theirs / t_ours:.0f}x |")


if __name__ == "__main__":
    main()
