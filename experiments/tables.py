"""Markdown tables for docs/results.md from the experiments' summaries (stdlib only).

    python3 experiments/tables.py            # after the experiment scripts have run
Reads experiments/{reverie,r2r}/summary.json, experiments/reverie/ablations/*/summary.json,
the runs' log.jsonl (validation curves) and experiments/*/gt_*_eval.json (ground truth's
diversity, written by experiments/ground_truth.sh).
"""
import json
import os
import sys

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
RUNS = os.environ.get("RUNS", os.path.join(ROOT, "experiments", "runs"))
METRICS = ["Bleu_1", "Bleu_4", "METEOR", "ROUGE_L", "CIDEr", "SPICE"]
HEAD = ["BLEU-1", "BLEU-4", "METEOR", "ROUGE-L", "CIDEr", "SPICE"]
# AIGeN (Rawal et al. 2024), Table "description_ablation" (REVERIE; no BLEU-4 reported).
PAPER = {
    "val_seen": {"Bleu_1": 0.484, "METEOR": 0.228, "ROUGE_L": 0.465, "CIDEr": 0.890, "SPICE": 0.329},
    "val_unseen": {"Bleu_1": 0.421, "METEOR": 0.179, "ROUGE_L": 0.393, "CIDEr": 0.486, "SPICE": 0.228},
}
PAPER_NO_DET = {
    "val_seen": {"Bleu_1": 0.409, "METEOR": 0.188, "ROUGE_L": 0.416, "CIDEr": 0.358, "SPICE": 0.196},
    "val_unseen": {"Bleu_1": 0.357, "METEOR": 0.141, "ROUGE_L": 0.347, "CIDEr": 0.132, "SPICE": 0.123},
}
# Human leave-one-out ceiling, docs/metrics-protocol.md.
HUMAN = {
    ("reverie", "val_seen"): {"Bleu_1": 0.643, "Bleu_4": 0.310, "METEOR": 0.293, "ROUGE_L": 0.599, "CIDEr": 1.398},
    ("reverie", "val_unseen"): {"Bleu_1": 0.582, "Bleu_4": 0.267, "METEOR": 0.256, "ROUGE_L": 0.518, "CIDEr": 1.057},
    ("r2r", "val_seen"): {"Bleu_1": 0.551, "Bleu_4": 0.145, "METEOR": 0.206, "ROUGE_L": 0.385, "CIDEr": 0.333},
    ("r2r", "val_unseen"): {"Bleu_1": 0.544, "Bleu_4": 0.143, "METEOR": 0.205, "ROUGE_L": 0.387, "CIDEr": 0.318},
}


LABELS = {
    "full-500": "full model, 500 steps (ablations' reference)",
    "no-objects": "w/o object names, 500 steps",
    "no-geometry": "w/o geometry, 500 steps",
    "final-objects": "final-panorama objects only, 500 steps",
    "no-adversarial": "w/o adversarial stage (main's MLE stage)",
}


def label(name):
    return LABELS.get(name, name)


def load(path):
    with open(path) as f:
        return json.load(f)


def fmt(v, digits=3):
    return "-" if v is None else f"{v:.{digits}f}"


def corpus(ev, name):
    m = ev["metrics"].get(name)
    if not m or m.get("status") != "available":
        return None
    return m["corpus"]


def row(label, values):
    return "| " + label + " | " + " | ".join(values) + " |"


def metric_table(dataset, split, rows):
    out = [f"**{dataset.upper()} {split}**", "", row("model", HEAD), "|---" + "|---:" * len(HEAD) + "|"]
    for label, ev in rows:
        out.append(row(label, [fmt(corpus(ev, m)) for m in METRICS]))
    if dataset == "reverie":
        out.append(row("AIGeN paper (images + detections)", [fmt(PAPER[split].get(m)) for m in METRICS]))
        out.append(row("AIGeN paper w/o detections", [fmt(PAPER_NO_DET[split].get(m)) for m in METRICS]))
    out.append(row("human (leave-one-out)", [fmt(HUMAN[(dataset, split)].get(m)) for m in METRICS]))
    return "\n".join(out)


def diversity_table(rows):
    head = ["sentences", "%novel", "unigrams", "bigrams", "Div-1", "Div-2", "Div-1/sent", "Div-2/sent", "length"]
    out = [row("set", head), "|---" + "|---:" * len(head) + "|"]
    for label, ev in rows:
        d = ev["diversity"]
        novel = d.get("novel")
        out.append(row(label, [str(d["sentences"]), "-" if novel is None else f"{100 * novel:.1f}%",
                               str(d["distinct_unigrams"]), str(d["distinct_bigrams"]),
                               fmt(d["div1"]), fmt(d["div2"]), fmt(d["div1_per_sentence"]),
                               fmt(d["div2_per_sentence"]), f"{d['mean_length']:.1f}"]))
    return "\n".join(out)


def val_curve(run):
    path = os.path.join(RUNS, run, "log.jsonl")
    if not os.path.exists(path):
        return {}
    out = {}
    for line in open(path):
        r = json.loads(line)
        if r.get("event") == "eval":
            out[(r["stage"], r["step"])] = r["val_CIDEr"]
    return out


def main():
    base = os.path.join(ROOT, "experiments")
    sections = []
    for dataset in ["reverie", "r2r"]:
        s_path = os.path.join(base, dataset, "summary.json")
        if not os.path.exists(s_path):
            print(f"(no {s_path})", file=sys.stderr)
            continue
        s = load(s_path)
        abl = []
        adir = os.path.join(base, dataset, "ablations")
        if os.path.isdir(adir):
            for name in sorted(os.listdir(adir)):
                p = os.path.join(adir, name, "summary.json")
                if os.path.exists(p):
                    abl.append((name, load(p)))
        for split in ["val_seen", "val_unseen"]:
            rows = [(f"aigen full, greedy ({s['train_seconds'] / 60:.0f} min training)", s["splits"][split]["eval"])]
            extra = [(os.path.join(base, dataset, d, "summary.json"), lab) for d, lab in [
                ("adversarial-final", "after the adversarial stage (final/), greedy"),
                ("sampling", "aigen full, nucleus sampling p=0.9")]]
            extra = [(load(p), lab) for p, lab in extra if os.path.exists(p)]
            rows += [(lab, e["splits"][split]["eval"]) for e, lab in extra]
            rows += [(f"{label(n)} ({a['train_seconds'] / 60:.0f} min)", a["splits"][split]["eval"]) for n, a in abl]
            sections.append(metric_table(dataset, split, rows))
            gt = os.path.join(base, dataset, f"gt_{split}_eval.json")
            drows = []
            if os.path.exists(gt):
                drows.append(("ground truth (first instruction per item)", load(gt)))
            drows.append(("aigen full, greedy", s["splits"][split]["eval"]))
            drows += [(lab, e["splits"][split]["eval"]) for e, lab in extra]
            drows += [(label(n), a["splits"][split]["eval"]) for n, a in abl]
            sections.append(f"Diversity, {dataset.upper()} {split}:\n\n" + diversity_table(drows))
        if abl:
            curves = {n: val_curve(f"{dataset}-{n}") for n, _ in abl}
            curves["main"] = val_curve(f"{dataset}-main")
            steps = sorted({k for c in curves.values() for k in c})
            head = [f"{st} {sp}" for st, sp in steps]
            lines = [row("run (selection split, CIDEr)", head), "|---" + "|---:" * len(head) + "|"]
            for n, c in curves.items():
                lines.append(row(n, [fmt(c.get(k)) for k in steps]))
            sections.append("Validation CIDEr by step (data_v2 val_seen, the selection split):\n\n" + "\n".join(lines))
    print("\n\n".join(sections))


if __name__ == "__main__":
    main()
