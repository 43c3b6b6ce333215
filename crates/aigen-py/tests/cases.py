"""Inputs shared by the tests and by scripts/fixtures/python_pkg_fixtures.py (which ran the
`aigen` commands on them to make the committed JSON fixtures): one place, so both build the same
sets."""

import json
import os
import random
from pathlib import Path

ROOT = Path(__file__).resolve().parents[3]
FIXTURES = Path(__file__).resolve().parent / "fixtures"
METRICS_FIXTURE = ROOT / "crates" / "aigen-metrics" / "tests" / "fixtures" / "caption_scores.json"

# The human leave-one-out sets of AIGEN_DATA/metrics_reference/pycocoevalcap_golden.
GOLDEN_SETS = {
    "r2r_val_unseen": ("R2R/R2R_val_unseen.json", "path_id", "r2r_val_unseen_loo_scores.json"),
    "reverie_val_seen": ("REVERIE/REVERIE_val_seen.json", "id", "reverie_val_seen_loo_scores.json"),
    "reverie_val_unseen": ("REVERIE/REVERIE_val_unseen.json", "id", "reverie_val_unseen_loo_scores.json"),
}


def clean(text):
    """The protocol's line-break rule (the toolkit's tokenizer would split at a `\\r`)."""
    return text.replace("\r", " ").replace("\n", " ")


def golden_set(data, name):
    """(gts, res) of raw captions in pycocoevalcap's input shape: candidate instructions[0],
    references instructions[1:], for every item with >= 2 instructions."""
    rel, key, _ = GOLDEN_SETS[name]
    gts, res = {}, {}
    for item in json.loads(Path(data, rel).read_text()):
        if len(item["instructions"]) < 2:
            continue
        k = str(item[key])
        res[k] = [{"caption": clean(item["instructions"][0])}]
        gts[k] = [{"caption": clean(r)} for r in item["instructions"][1:]]
    return gts, res


def fixture_set(name):
    """(gts, res) of raw captions from aigen-metrics' committed caption fixture."""
    case = json.loads(METRICS_FIXTURE.read_text())[name]
    gts = {k: [{"caption": clean(r)} for r in case["references"][k]] for k in case["keys"]}
    res = {k: [{"caption": clean(case["candidates"][k])}] for k in case["keys"]}
    return gts, res


PUNCTUATION = [",", ".", "!", "?", "'s", "-", "(", ")", ";", ":", "n't", "\"", "/", "2nd", "10"]


def random_set(seed, vocabulary, items=150):
    """Random candidates and references over real words (some capitalised, some punctuation),
    1-5 references each, ids a mix of ints and strings."""
    rng = random.Random(seed)

    def sentence(lo, hi):
        words = []
        for _ in range(rng.randint(lo, hi)):
            w = rng.choice(PUNCTUATION) if rng.random() < 0.12 else rng.choice(vocabulary)
            words.append(w.capitalize() if rng.random() < 0.1 else w)
        return " ".join(words)

    gts, res = {}, {}
    for i in range(items):
        key = i if i % 3 else f"item_{i}"
        gts[key] = [{"caption": sentence(1, 40)} for _ in range(rng.randint(1, 5))]
        res[key] = [{"caption": sentence(1, 30)}]
    return gts, res


def vocabulary():
    """The words of the committed fixture's references (no AIGEN_DATA needed)."""
    case = json.loads(METRICS_FIXTURE.read_text())
    words = set()
    for c in case.values():
        for t in c["tokenized"].values():
            for r in t["references"]:
                words.update(r.split())
    return sorted(words)


def reverie_predictions(data):
    """DUET-format REVERIE val_seen results from the annotated paths: every instruction walks
    its path; every third stops one viewpoint early; every fourth grounds a wrong object."""
    out = []
    for item in json.loads(Path(data, "REVERIE/REVERIE_val_seen.json").read_text()):
        for k in range(len(item["instructions"])):
            n = len(out)
            path = item["path"][:-1] if n % 3 == 2 and len(item["path"]) > 1 else item["path"]
            out.append({
                "instr_id": f"{item['id']}_{k}",
                "trajectory": [[vp] for vp in path],
                "pred_objid": str(item["objId"]) if n % 4 else "0",
            })
    return out


def eval_predictions(data):
    """`aigen eval` predictions for REVERIE val_seen: each item's first instruction, lightly
    shuffled, keyed by instruction id `<id>_0`."""
    rng = random.Random(19)
    out = []
    for item in json.loads(Path(data, "REVERIE/REVERIE_val_seen.json").read_text()):
        words = item["instructions"][0].split()
        if len(words) > 3:
            j = rng.randrange(len(words) - 1)
            words[j], words[j + 1] = words[j + 1], words[j]
        out.append({"instr_id": f"{item['id']}_0", "instruction": " ".join(words)})
    return out


def data_dir():
    return os.environ.get("AIGEN_DATA") or None
