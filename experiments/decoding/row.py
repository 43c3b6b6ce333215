"""One row of experiments/decoding/run.sh: an `aigen eval --json` report's CIDEr-D, text block
(model and human) and, when measured, grounding, with the decoding's flags, time and load."""
import json
import sys

report, split, name, flags, t0, t1, load = sys.argv[1:8]
r = json.load(open(report))


def text_row(t):
    return {
        "distinct_per_item": t["distinct_per_item"],
        "distinct_per_path": t["distinct_per_path"],
        "top20_share": t["top_k_share"],
        "opening": t["opening"]["text"],
        "opening_share": t["opening"]["share"],
        "repeated": t["repeated_content_words"],
        "unknown": t["unknown_words"],
        "garbled": t["garbled"],
        "over_produced": t["over_produced"],
        "top_outputs": [[c["text"], c["count"]] for c in t["top_k"][:3]],
    }


row = {
    "split": split,
    "name": name,
    "flags": flags,
    "cider_d": r["metrics"]["CIDEr"]["corpus"],
    "seconds": round(float(t1) - float(t0), 1),
    "load": float(load),
    "text": text_row(r["text"]["model"]),
    "human": text_row(r["text"]["human"]),
}
if "grounding" in r:
    g = r["grounding"]["model"]
    row["off_path"] = g["off_path"]["per_mention"]
    row["recitation"] = g["recitation"]
    if g.get("target"):
        row["target_named"] = g["target"]["per_item"]
print(json.dumps(row))
