"""Summarises experiments/critic/filters.sh: what each filter keeps of the 10K generated
instructions (and how the two agree), and the followers trained on each pool (val_unseen).
Usage: python3 filters_table.py WORK  (JSON to stdout)."""
import json
import statistics
import sys
from pathlib import Path


def ids(path):
    return {json.loads(l)["id"] for l in open(path) if l.strip()}


def main(work):
    w = Path(work)
    gen = [json.loads(l) for l in open(w / "gen10k.jsonl") if l.strip()]
    checks = {c["id"]: c for c in map(json.loads, open(w / "srdf_checks.jsonl"))}
    pools = {"all": {g["id"] for g in gen}, "srdf": ids(w / "srdf.jsonl"),
             "critic": ids(w / "critic.jsonl"), "union": ids(w / "union.jsonl")}
    score = {g["id"]: g["score"] for g in gen}
    filters = {}
    for name, kept in pools.items():
        filters[name] = {
            "kept": len(kept),
            "mean_critic_score": round(statistics.mean(score[i] for i in kept), 4) if kept else None,
            "mean_ndtw": round(statistics.mean(checks[i]["ndtw"] for i in kept), 4) if kept else None,
            "walk_success": round(statistics.mean(checks[i]["success"] for i in kept), 4) if kept else None,
        }
    filters["both"] = {"kept": len(pools["srdf"] & pools["critic"])}
    runs = {}
    for run in sorted(w.glob("*-s[0-9]*")):
        ev = run / "val_unseen_eval.json"
        if not run.is_dir() or not ev.exists():
            continue
        s = json.load(open(ev))["summary"]
        pool, seed = run.name.rsplit("-s", 1)
        t = w / f"{run.name}.time.json"
        runs.setdefault(pool, {})[seed] = {
            **{k: round(100 * s[k], 2) for k in ("SR", "SPL", "OSR", "RGS", "RGSPL") if k in s},
            "time": json.load(open(t)) if t.exists() else None,
        }
    times = {n: json.load(open(w / f"{n}.time.json")) for n in ("generate", "srdf") if (w / f"{n}.time.json").exists()}
    print(json.dumps({"filters": filters, "followers_val_unseen": runs, "times": times}, indent=1))


main(sys.argv[1])
