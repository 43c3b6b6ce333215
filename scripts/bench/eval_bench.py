#!/usr/bin/env python3
"""Helper of scripts/bench/eval_bench.sh (`aigen eval` vs pycocoevalcap 1.2).

  make DATA OUT     builds OUT/bench_refs.json ({id: [refs]}) and OUT/bench_preds.json
                    ({id: text}): 5,000 R2R paths (train + val_unseen, seeded sample), each path's
                    other 2-3 instructions as references, the candidate one of its instructions
                    lightly shuffled (a few adjacent words swapped), so scores are realistic.
  toolkit OUT [--meteor]
                    scores them with pycocoevalcap as coco-caption does (PTB tokenizer on the
                    references and on the candidates, then Bleu(4), [Meteor], Rouge, Cider),
                    timed from imports to scores; prints one JSON line.
  summary JSON      prints an `aigen eval --json` report's corpus scores as one JSON line.

Pinned versions: python 3.11, pycocoevalcap==1.2 (numpy 2.x), OpenJDK 17 for its jars
(scripts/requirements/metrics.txt; eval_bench.sh runs it in `scripts/dev.sh venv metrics`).
"""
import json
import random
import sys
import time


def make(data, out):
    paths = []
    for split in ("train", "val_unseen"):
        with open(f"{data}/R2R/R2R_{split}.json") as f:
            paths += json.load(f)
    rng = random.Random(20260613)
    paths = [p for p in paths if len(p["instructions"]) >= 3]
    picked = rng.sample(paths, 5000)
    refs, preds = {}, {}
    for i, p in enumerate(picked):
        instr = list(p["instructions"])
        cand = instr.pop(rng.randrange(len(instr)))
        words = cand.split()
        for _ in range(max(1, len(words) // 15)):
            if len(words) > 1:
                j = rng.randrange(len(words) - 1)
                words[j], words[j + 1] = words[j + 1], words[j]
        key = f"b{i}"
        refs[key] = instr
        preds[key] = " ".join(words)
    with open(f"{out}/bench_refs.json", "w") as f:
        json.dump(refs, f)
    with open(f"{out}/bench_preds.json", "w") as f:
        json.dump(preds, f)
    print(f"{len(refs)} items, {sum(map(len, refs.values()))} references")


def toolkit(out, meteor):
    t0 = time.time()
    from importlib.metadata import version

    if version("pycocoevalcap") != "1.2":
        sys.exit(f"pycocoevalcap {version('pycocoevalcap')} installed, the benchmark pins 1.2")
    from pycocoevalcap.bleu.bleu import Bleu
    from pycocoevalcap.cider.cider import Cider
    from pycocoevalcap.rouge.rouge import Rouge
    from pycocoevalcap.tokenizer.ptbtokenizer import PTBTokenizer

    with open(f"{out}/bench_refs.json") as f:
        refs = json.load(f)
    with open(f"{out}/bench_preds.json") as f:
        preds = json.load(f)

    def clean(s):
        return s.replace("\r", " ").replace("\n", " ")

    tok = PTBTokenizer()
    gts = tok.tokenize({k: [{"caption": clean(r)} for r in v] for k, v in refs.items()})
    res = tok.tokenize({k: [{"caption": clean(preds[k])}] for k in refs})
    scores = {}
    b, _ = Bleu(4).compute_score(gts, res, verbose=0)
    scores.update({f"Bleu_{i + 1}": v for i, v in enumerate(b)})
    if meteor:
        from pycocoevalcap.meteor.meteor import Meteor

        scores["METEOR"] = Meteor().compute_score(gts, res)[0]
    scores["ROUGE_L"] = float(Rouge().compute_score(gts, res)[0])
    scores["CIDEr"] = float(Cider().compute_score(gts, res)[0])
    scores["seconds"] = round(time.time() - t0, 2)
    print(json.dumps(scores))


def summary(path):
    with open(path) as f:
        report = json.load(f)
    out = {}
    for name, m in report["metrics"].items():
        out[name] = m["corpus"] if m["status"] == "available" else None
        if m["status"] == "available":
            out[f"{name}_engine"] = m["engine"]
    print(json.dumps(out))


if __name__ == "__main__":
    cmd = sys.argv[1]
    if cmd == "make":
        make(sys.argv[2], sys.argv[3])
    elif cmd == "toolkit":
        toolkit(sys.argv[2], "--meteor" in sys.argv[3:])
    elif cmd == "summary":
        summary(sys.argv[2])
    else:
        sys.exit(__doc__)
