"""Sample instructions for docs/results.md: the best, median and worst items by per-item CIDEr-D,
with their trajectory (scan, path length, target object and its name from REVERIE's boxes) and
the human references (stdlib only).

    python3 experiments/samples.py RUN_DIR SPLIT ANNOTATIONS [BBOXES] [--n 3]
e.g. python3 experiments/samples.py experiments/runs/reverie-main val_unseen \
        $AIGEN_DATA/REVERIE/REVERIE_val_unseen.json $AIGEN_DATA/REVERIE/BBoxes.json
"""
import json
import sys


def main():
    args = [a for a in sys.argv[1:] if not a.startswith("--")]
    n = 3
    if "--n" in sys.argv:
        n = int(sys.argv[sys.argv.index("--n") + 1])
        args.remove(str(n))
    run, split, ann = args[:3]
    boxes = json.load(open(args[3])) if len(args) > 3 else {}
    ev = json.load(open(f"{run}/{split}_eval.json"))
    keys, cider = ev["keys"], ev["metrics"]["CIDEr"]["per_item"]
    gen = {}
    for line in open(f"{run}/{split}.jsonl"):
        r = json.loads(line)
        gen[r["id"]] = r
    refs = {}
    for it in json.load(open(ann)):
        refs[str(it.get("id", it.get("path_id")))] = it
    order = sorted(range(len(keys)), key=lambda i: cider[i])
    picks = [("worst", order[:n]), ("median", order[len(order) // 2 - n // 2: len(order) // 2 - n // 2 + n]),
             ("best", order[-n:][::-1])]

    def target_name(g):
        if not g.get("objid"):
            return None
        end = g["path"][-1]
        obj = boxes.get(f"{g['scan']}_{end}", {}).get(str(g["objid"]))
        return obj.get("name") if obj else None

    for label, idx in picks:
        print(f"**{label} by CIDEr-D**\n")
        for i in idx:
            k = keys[i]
            g, it = gen[k], refs[k]
            name = target_name(g)
            print(f"- `{k}` scan `{g['scan']}`, {len(g['path'])} viewpoints, {it.get('distance', 0):.1f} m"
                  + (f", target object {g['objid']} ({name})" if name else "")
                  + f", CIDEr-D {cider[i]:.3f}")
            print(f"  - aigen: \"{g['instruction']}\"")
            for r in it["instructions"]:
                print(f"  - human: \"{r.strip()}\"")
        print()


if __name__ == "__main__":
    main()
