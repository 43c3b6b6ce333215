"""Markdown tables of the shipped speakers for docs/results.md, from experiments/speakers/*/.
Usage: python3 experiments/speakers/tables.py > /tmp/tables.md   (standard library only)"""
import json
import os

HERE = os.path.dirname(os.path.abspath(__file__))
PAPER = {  # AIGeN, Rawal et al. 2024, Table 1 (images + detections), REVERIE
    "val_seen": (0.484, 0.228, 0.465, 0.890, 0.329),
    "val_unseen": (0.421, 0.179, 0.393, 0.486, 0.228),
}
HUMAN = {  # leave-one-out, docs/metrics-protocol.md (one reference fewer)
    ("reverie", "val_seen"): (0.643, 0.310, 0.293, 0.599, 1.398),
    ("reverie", "val_unseen"): (0.582, 0.267, 0.256, 0.518, 1.057),
    ("r2r", "val_seen"): (0.551, 0.145, 0.206, 0.385, 0.333),
    ("r2r", "val_unseen"): (0.544, 0.143, 0.205, 0.387, 0.318),
}


def load(name, file):
    path = os.path.join(HERE, name, file)
    return json.load(open(path)) if os.path.exists(path) else None


def fmt(ev, key):
    m = ev["metrics"].get(key, {})
    return f"{m['corpus']:.3f}" if m.get("status") == "available" else "-"


def row(label, ev):
    d = ev["diversity"]
    return (f"| {label} | {fmt(ev, 'Bleu_1')} | {fmt(ev, 'Bleu_4')} | {fmt(ev, 'METEOR')} | "
            f"{fmt(ev, 'ROUGE_L')} | {fmt(ev, 'CIDEr')} | {d['mean_length']:.1f} | "
            f"{d['distinct_unigrams']} | {d['div2']:.3f} |")


def long_outputs(name, split):
    preds = load(name, f"{split}_predictions.json")
    if preds is None:
        return "-"
    return str(sum(len(p["instruction"].split()) > 40 for p in preds))


HEAD = ("| model | BLEU-1 | BLEU-4 | METEOR | ROUGE-L | CIDEr-D | length | unigrams | Div-2 |\n"
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|")

for dataset, names in [("reverie", ["reverie-benchmark", "reverie-known-goal"]), ("r2r", ["r2r"])]:
    for split in ["val_unseen", "val_seen"]:
        print(f"\n**{dataset.upper() if dataset == 'r2r' else 'REVERIE'} {split}**\n")
        print(HEAD)
        for name in names:
            ev = load(name, f"{split}_eval.json")
            if ev is None:
                continue
            label = {"reverie-benchmark": "**benchmark**: `models/reverie-speaker`",
                     "reverie-known-goal": "known goal: `models/reverie-speaker-known-goal`",
                     "r2r": "`models/r2r-speaker`"}[name]
            grouping = "by `id`" if dataset == "reverie" else "by `path_id`"
            print(row(f"{label}, refs {grouping}", ev))
            pooled = load(name, f"path_pooled_{split}_eval.json")
            if pooled is not None:
                print(row(f"{label}, refs pooled by `path_id`", pooled))
        if dataset == "reverie":
            p = PAPER[split]
            print(f"| AIGeN paper (benchmark, images + detections) | {p[0]:.3f} | - | {p[1]:.3f} | "
                  f"{p[2]:.3f} | {p[3]:.3f} | - | - | - |")
        gt = os.path.join(HERE, "..", dataset, f"gt_{split}_eval.json")
        if os.path.exists(gt):
            d = json.load(open(gt))["diversity"]
            print(f"| ground truth (first instruction per item; `experiments/ground_truth.sh`) | - | - | - | - | - | "
                  f"{d['mean_length']:.1f} | {d['distinct_unigrams']} | {d['div2']:.3f} |")
        h = HUMAN[(dataset, split)]
        print(f"| human (leave-one-out, refs by `{'id' if dataset == 'reverie' else 'path_id'}`) | "
              f"{h[0]:.3f} | {h[1]:.3f} | {h[2]:.3f} | {h[3]:.3f} | {h[4]:.3f} | - | - | - |")
        outs = ", ".join(f"{n} {long_outputs(n, split)}" for n in names)
        print(f"\nOutputs over 40 words: {outs}.")
