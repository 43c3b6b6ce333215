#!/usr/bin/env python3
"""Reads an `aigen export --format duet-enc-jsonl` file the way DUET's REVERIE pre-training and
HM3D-AutoVLN's augmentation loaders use it, and fails loudly on anything they would trip over.

What those loaders do with a line, and what is checked here:
- `instr_id` is split on `_` into path id, object id and instruction index (`path_id, objid,
  k = instr_id.split('_')`): exactly three parts, `objid` equal to the line's `objid`, `k` an
  integer, ids unique;
- `instr_encoding` goes straight into the text embedding: a non-empty list of ints starting
  with BERT's [CLS] (101) and ending with [SEP] (102);
- `scan`, `path`, `heading`, `pos_vps` index the navigation graph: every viewpoint is one of
  the scan's included nodes, consecutive path viewpoints are joined by an unobstructed edge,
  the path ends in `pos_vps`, the heading is a finite number;
- the object features are looked up by `<scan>_<viewpoint>` and object id: with
  `--detections`, `objid` is an object listed at every viewpoint of `pos_vps`.

Pinned: Python 3.11, standard library only.
Run:  python3 scripts/check/read_like_duet.py EXPORT.jsonl --connectivity DIR [--detections DIR]
Prints one JSON summary line; exit status 1 with the offending line named on any failure.
"""
import argparse
import json
import math
import os
import sys


def fail(line_no, message):
    sys.exit(f"line {line_no}: {message}")


def load_graph(conn_dir, scan, cache):
    if scan not in cache:
        path = os.path.join(conn_dir, f"{scan}_connectivity.json")
        if not os.path.exists(path):
            return None
        nodes = json.load(open(path))
        included = {n["image_id"] for n in nodes if n["included"]}
        edges = set()
        for i, n in enumerate(nodes):
            for j, ok in enumerate(n["unobstructed"]):
                if ok and n["included"] and nodes[j]["included"]:
                    edges.add((n["image_id"], nodes[j]["image_id"]))
        cache[scan] = (included, edges)
    return cache[scan]


def load_objects(det_dir):
    """obj ids per `<scan>_<viewpoint>` from the merged (else per-view) detection files."""
    out = {}
    for scan in sorted(os.listdir(det_dir)):
        for name in ("view_bboxes_merged_by_3d.jsonl", "view_bboxes.jsonl"):
            path = os.path.join(det_dir, scan, name)
            if os.path.exists(path):
                for text in open(path):
                    item = json.loads(text)
                    boxes = item["bboxes"]
                    if boxes and all(isinstance(b, list) for b in boxes):
                        boxes = [b for view in boxes for b in view]
                    out[item["scanvp"]] = {str(b.get("obj_id")) for b in boxes}
                break
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("export")
    ap.add_argument("--connectivity", required=True)
    ap.add_argument("--detections")
    args = ap.parse_args()
    objects = load_objects(args.detections) if args.detections else None
    graphs, seen, lines, paths = {}, set(), 0, set()
    for line_no, text in enumerate(open(args.export), 1):
        if not text.strip():
            continue
        item = json.loads(text)
        parts = item["instr_id"].split("_")
        if len(parts) != 3:
            fail(line_no, f"instr_id {item['instr_id']!r} does not split into path_id, objid, k")
        path_id, objid, k = parts
        if objid != str(item["objid"]) or not k.isdigit():
            fail(line_no, f"instr_id {item['instr_id']!r} disagrees with objid {item['objid']!r}")
        if item["instr_id"] in seen:
            fail(line_no, f"instr_id {item['instr_id']!r} repeated")
        seen.add(item["instr_id"])
        enc = item["instr_encoding"]
        if not enc or not all(isinstance(t, int) for t in enc) or enc[0] != 101 or enc[-1] != 102:
            fail(line_no, "instr_encoding is not a [CLS] ... [SEP] list of BERT ids")
        graph = load_graph(args.connectivity, item["scan"], graphs)
        if graph is None:
            fail(line_no, f"no connectivity for scan {item['scan']!r}")
        included, edges = graph
        path, pos = item["path"], item["pos_vps"]
        for vp in path + pos:
            if vp not in included:
                fail(line_no, f"viewpoint {vp} is not an included node of {item['scan']}")
        for a, b in zip(path, path[1:]):
            if (a, b) not in edges:
                fail(line_no, f"no unobstructed edge {a} -> {b}")
        if path[-1] not in pos:
            fail(line_no, "the path does not end in pos_vps")
        if not isinstance(item["heading"], (int, float)) or not math.isfinite(item["heading"]):
            fail(line_no, "heading is not a finite number")
        if objects is not None:
            for vp in pos:
                if objid not in objects.get(f"{item['scan']}_{vp}", set()):
                    fail(line_no, f"object {objid} is not listed at {item['scan']}_{vp}")
        lines += 1
        paths.add(path_id)
    print(json.dumps({"lines": lines, "paths": len(paths), "scans": len(graphs)}))


if __name__ == "__main__":
    main()
