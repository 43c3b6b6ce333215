"""Writes the selection split of a training annotation file: its records of the eight held-out
training scans, the first eight in SHA-256 order of their ids (`aigen_data::selection`, which
the trainers hold out: neither the shipped speakers nor the critic trained on them).
    python3 experiments/selection.py TRAIN.json OUT.json [EXPECTED_RECORDS]
EXPECTED_RECORDS (REVERIE data_v2: 428) is checked when given."""
import hashlib
import json
import sys

records = json.load(open(sys.argv[1]))
scans = sorted({r["scan"] for r in records}, key=lambda s: hashlib.sha256(s.encode()).hexdigest())[:8]
kept = [r for r in records if r["scan"] in scans]
if len(sys.argv) > 3:
    assert len(kept) == int(sys.argv[3]), (len(kept), sys.argv[3])
json.dump(kept, open(sys.argv[2], "w"))
