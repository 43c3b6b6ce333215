"""Issue #25, item 5: a two-stage benchmark speaker's first stage, measured on its own.

In the benchmark setting a speaker must decide which object of the final panorama to send a
person to. This chooser sees what a detector gives (the names of the objects visible in the
final panorama, where they are relative to the final heading, their box size, how many views
show them) and nothing about the target. It scores each distinct name by counts on the training
file (naive Bayes over four features, add-one smoothing, no weights fitted to any evaluation
split) and picks the best. The second stage is the known-goal speaker told that name.

Writes, for each split, the trajectories with the chosen name as `obj_name` (the input of
`aigen generate` with the known-goal speaker) and prints how often the choice is the target.

    python3 experiments/grounded/chooser.py DATA_ROOT OUT_DIR
(standard library only)
"""

import json
import math
import os
import sys
from collections import Counter, defaultdict

root, out_dir = sys.argv[1], sys.argv[2]
os.makedirs(out_dir, exist_ok=True)
boxes = json.load(open(os.path.join(root, "REVERIE/BBoxes.json")))
graphs = {}


def positions(scan):
    if scan not in graphs:
        nodes = json.load(open(os.path.join(root, "Matterport3D/connectivity", f"{scan}_connectivity.json")))
        graphs[scan] = {n["image_id"]: (n["pose"][3], n["pose"][7]) for n in nodes}
    return graphs[scan]


def name_of(raw):
    return raw.replace("#", " ").replace("_", " ")


def heading_bin(item):
    """The final heading's view column (30° bins), as the prompt's order uses it."""
    path = item["path"]
    if len(path) < 2:
        h = item["heading"]
    else:
        p = positions(item["scan"])
        (x0, y0), (x1, y1) = p[path[-2]], p[path[-1]]
        h = math.atan2(x1 - x0, y1 - y0)
    return round((h % (2 * math.pi)) / (math.pi / 6)) % 12


def candidates(item):
    """Distinct visible names of the final panorama with their features (detector-like)."""
    objs = boxes.get(f"{item['scan']}_{item['path'][-1]}", {})
    hb = heading_bin(item)
    by_name = {}
    for oid, o in objs.items():
        if not o["visible_pos"]:
            continue
        n = name_of(o["name"])
        offs = min(min((v % 12 - hb) % 12, (hb - v % 12) % 12) for v in o["visible_pos"])
        area = max((b[2] * b[3] for b in o["bbox2d"]), default=0)
        f = by_name.setdefault(n, {"offset": 6, "area": 0, "views": 0, "ids": []})
        f["offset"] = min(f["offset"], offs)
        f["area"] = max(f["area"], area)
        f["views"] = max(f["views"], len(o["visible_pos"]))
        f["ids"].append(oid)
    # Box size as a rank within the panorama (largest first), views in bins.
    ranked = sorted(by_name, key=lambda n: -by_name[n]["area"])
    for r, n in enumerate(ranked):
        by_name[n]["area_rank"] = min(r, 5)
        by_name[n]["views_bin"] = min(by_name[n]["views"] // 3, 4)
    return by_name


def features(f):
    return {"offset": f["offset"], "area_rank": f["area_rank"], "views_bin": f["views_bin"]}


def target_name(item):
    o = boxes.get(f"{item['scan']}_{item['path'][-1]}", {}).get(str(item["objId"]))
    return None if o is None else name_of(o["name"])


# Training counts: per name, how often it is the target when visible; per feature value, the
# same split into target and non-target candidates.
train = json.load(open(os.path.join(root, "REVERIE/data_v2/REVERIE_train.json")))
name_t, name_all = Counter(), Counter()
feat = defaultdict(lambda: [Counter(), Counter()])  # feature -> [target counts, other counts]
n_t = n_o = 0
for item in train:
    tn = target_name(item)
    cands = candidates(item)
    if tn not in cands:
        continue
    for n, f in cands.items():
        is_t = n == tn
        name_all[n] += 1
        name_t[n] += is_t
        n_t += is_t
        n_o += not is_t
        for k, v in features(f).items():
            feat[k][0 if is_t else 1][v] += 1


def score(n, f):
    s = math.log((name_t[n] + 1) / (name_all[n] - name_t[n] + 1))
    for k, v in features(f).items():
        t, o = feat[k]
        s += math.log((t[v] + 1) / (n_t + 7)) - math.log((o[v] + 1) / (n_o + 7))
    return s


def choose(item):
    cands = candidates(item)
    if not cands:
        return None
    return max(sorted(cands), key=lambda n: score(n, cands[n]))


report = {}
for split in ["val_seen", "val_unseen"]:
    items = json.load(open(os.path.join(root, f"REVERIE/REVERIE_{split}.json")))
    right = 0
    out = []
    for item in items:
        c = choose(item)
        right += c is not None and c == target_name(item)
        rec = {"id": item["id"], "scan": item["scan"], "path": item["path"], "heading": item["heading"], "pos_vps": []}
        if c is not None:
            rec["obj_name"] = c
        out.append(rec)
    with open(os.path.join(out_dir, f"{split}_chosen.jsonl"), "w") as f:
        for r in out:
            f.write(json.dumps(r) + "\n")
    report[split] = {"items": len(items), "chosen_is_target": right / len(items)}
    print(f"{split}: the chosen name is the target's in {right}/{len(items)} items ({right / len(items):.3f})")
json.dump(report, open(os.path.join(out_dir, "chooser.json"), "w"), indent=1)
