"""Helpers of frontier.sh (standard library only).
  subset TRAIN OUT     every 8th item of the training file (the fixed diversity subset)
  self-bleu-refs DIR   writes DIR/others-i.json: for each training item, the other four samples
  self-bleu DIR        mean per-item BLEU-4 of sample i against the other four -> DIR/self_bleu.json
  points WORK MODEL    one row per decoding setting (mean and sample std over seeds) as JSON
  table FILE...        the points of several models as Markdown tables and the frontier figure
"""
import json
import statistics
import sys
from pathlib import Path


def load(p):
    return json.loads(Path(p).read_text())


def preds(path):
    return {r["id"]: r["instruction"] for r in load(path)}


def subset(train, out):
    items = load(train)
    Path(out).write_text(json.dumps(items[::8]))


def self_bleu_refs(d):
    d = Path(d)
    samples = [preds(d / f"train_sub-{i}.preds.json") for i in range(5)]
    for i in range(5):
        others = {k: [samples[j][k] for j in range(5) if j != i] for k in samples[i]}
        (d / f"others-{i}.json").write_text(json.dumps(others))


def per_item_bleu4(report):
    m = report["metrics"]["Bleu_4"]
    return m["per_item"]


def self_bleu(d):
    d = Path(d)
    means = []
    for i in range(5):
        items = per_item_bleu4(load(d / f"self-{i}.json"))
        means.append(sum(items) / len(items))
    (d / "self_bleu.json").write_text(json.dumps({"self_bleu4": sum(means) / 5, "per_sample": means}))


def mean_std(xs):
    xs = [x for x in xs if x is not None]
    if not xs:
        return None, None
    return statistics.fmean(xs), (statistics.stdev(xs) if len(xs) > 1 else 0.0)


def points(work, model):
    work = Path(work)
    rows = []
    for s in ["greedy", "t0.5", "t0.7", "t1.0", "p0.8", "p0.9", "p0.95"]:
        sd = work / s
        if not sd.is_dir():
            continue
        val = [load(p) for p in sorted(sd.glob("val_unseen-*.eval.json"))]
        tr = [load(p) for p in sorted(sd.glob("train_sub-[012].eval.json"))]
        full = sd / "train-0.eval.json"
        row = {"setting": s, "seeds": len(val)}
        for key, xs in [
            ("cider", [r["metrics"]["CIDEr"]["corpus"] for r in val]),
            ("val_length", [r["diversity"]["mean_length"] for r in val]),
            ("novel", [r["diversity"]["novel"] for r in tr]),
            ("unigrams", [r["diversity"]["distinct_unigrams"] for r in tr]),
            ("bigrams", [r["diversity"]["distinct_bigrams"] for r in tr]),
            ("div1", [r["diversity"]["div1"] for r in tr]),
            ("div2", [r["diversity"]["div2"] for r in tr]),
            ("train_length", [r["diversity"]["mean_length"] for r in tr]),
        ]:
            row[key], row[key + "_std"] = mean_std(xs)
        if full.exists():
            f = load(full)["diversity"]
            row["full_train"] = {k: f[k] for k in ["novel", "distinct_unigrams", "distinct_bigrams", "div1", "div2", "mean_length"]}
        sb = sd / "self_bleu.json"
        row["self_bleu4"] = load(sb)["self_bleu4"] if sb.exists() else (1.0 if s == "greedy" else None)
        rows.append(row)
    t = work / "time.json"
    print(json.dumps({"model": model, "time": load(t) if t.exists() else None, "points": rows}, indent=1))


def fmt(x, std=None, digits=3):
    if x is None:
        return "-"
    if isinstance(x, float) and x > 50:
        s = f"{x:,.0f}"
    else:
        s = f"{x:.{digits}f}"
    return s + (f" ± {std:.{digits}f}" if std else "")


def table(files):
    print("| model | decoding | CIDEr-D (val_unseen) | length | %novel | unigrams | bigrams | Div-1 | Div-2 | self-BLEU-4 |")
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    for f in files:
        p = load(f)
        name = Path(f).parent.name
        for r in p["points"]:
            print(f"| {name} | {r['setting']} | {fmt(r['cider'], r['cider_std'])} | {fmt(r['val_length'], None, 1)} | "
                  f"{100 * r['novel']:.1f}% | {fmt(r['unigrams'], None, 0)} | {fmt(r['bigrams'], None, 0)} | "
                  f"{fmt(r['div1'])} | {fmt(r['div2'], r['div2_std'])} | {fmt(r['self_bleu4'])} |")


if __name__ == "__main__":
    cmd, args = sys.argv[1], sys.argv[2:]
    {"subset": lambda: subset(*args), "self-bleu-refs": lambda: self_bleu_refs(*args), "self-bleu": lambda: self_bleu(*args),
     "points": lambda: points(*args), "table": lambda: table(args)}[cmd]()
