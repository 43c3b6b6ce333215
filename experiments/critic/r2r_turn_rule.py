"""Issue #29: can the route's shape alone tell R2R instructions apart? A rule with no learning:
the longest common subsequence of the instruction's `left`/`right` words and the path's turns
(left or right by more than 30 degrees at each step, from the start heading), over the longer of
the two. ROC-AUC on R2R val_unseen, each path's first instruction against one instruction of
another path in the same scan, of another scan, and itself with left and right exchanged
(one seeded draw each, ties counted half).

    python3 experiments/critic/r2r_turn_rule.py ../shared/data
"""

import json
import math
import random
import re
import sys

DATA = sys.argv[1] if len(sys.argv) > 1 else "../shared/data"
TURN = math.radians(30)
_poses = {}


def positions(scan):
    if scan not in _poses:
        nodes = json.load(open(f"{DATA}/Matterport3D/connectivity/{scan}_connectivity.json"))
        _poses[scan] = {n["image_id"]: (n["pose"][3], n["pose"][7]) for n in nodes}
    return _poses[scan]


def wrap(x):
    return (x + math.pi) % (2 * math.pi) - math.pi


def turns(ep):
    """The path's turns: Matterport headings run clockwise from +y."""
    p, heading, out = positions(ep["scan"]), ep["heading"], []
    for a, b in zip(ep["path"], ep["path"][1:]):
        h = math.atan2(p[b][0] - p[a][0], p[b][1] - p[a][1])
        t = wrap(h - heading)
        heading = h
        if abs(t) > TURN:
            out.append("right" if t > 0 else "left")
    return out


def sides(text):
    return [w for w in re.findall(r"[a-z]+", text.lower()) if w in ("left", "right")]


def lcs(a, b):
    m = [[0] * (len(b) + 1) for _ in range(len(a) + 1)]
    for i, x in enumerate(a):
        for j, y in enumerate(b):
            m[i + 1][j + 1] = m[i][j] + 1 if x == y else max(m[i][j + 1], m[i + 1][j])
    return m[-1][-1]


def score(text, ep):
    a, b = sides(text), turns(ep)
    return 1.0 if not a and not b else lcs(a, b) / max(len(a), len(b))


def auc(pos, neg):
    return sum(1 if p > n else 0.5 if p == n else 0 for p, n in zip(pos, neg)) / len(pos)


def swapped(text):
    return re.sub(r"\b(left|right)\b", lambda m: "right" if m[1] == "left" else "left", text.lower())


eps = json.load(open(f"{DATA}/R2R/R2R_val_unseen.json"))
rng = random.Random(0)
by_scan = {}
for e in eps:
    by_scan.setdefault(e["scan"], []).append(e)
pos, same, other, swap = [], [], [], []
for e in eps:
    text = e["instructions"][0]
    s = score(text, e)
    pos.append(s)
    mates = [o for o in by_scan[e["scan"]] if o["path_id"] != e["path_id"]]
    same.append(score(rng.choice(mates)["instructions"][0], e))
    stranger = rng.choice([o for o in eps if o["scan"] != e["scan"]])
    other.append(score(stranger["instructions"][0], e))
    swap.append(score(swapped(text), e))
print(f"R2R val_unseen, {len(pos)} paths: turn-sequence rule ROC-AUC")
print(f"  same scan, another path: {auc(pos, same):.3f}")
print(f"  another scan:            {auc(pos, other):.3f}")
print(f"  left/right exchanged:    {auc(pos, swap):.3f}")
