#!/usr/bin/env python3
"""Runs a Hugging Face Mask2Former panoptic checkpoint (ADE20K: facebook/mask2former-swin-large-
ade-panoptic) over each viewpoint's 36 views and writes aigen's detections file: JSON lines, one
per viewpoint, flat layout (docs/formats.md, "Detections"), one box per panoptic segment:
    {"scanvp": "<scan>_<vp>", "bboxes": [{"view_id", "obj_id", "class", "name", "xyxy", "score",
     "depth" (with --depth)}]}

Pinned versions (scripts/requirements/detect.txt):
    python 3.11, torch==2.13.0, transformers==5.27.1, scipy==1.17.1, numpy==2.3.4, pillow==12.0.0
Run:  "$(scripts/dev.sh venv detect)" scripts/detect/detect_mask2former.py --images IMAGES \
          --model facebook/mask2former-swin-large-ade-panoptic --out det.jsonl \
          [--depth DEPTH] [--scans SCAN ...] [--device cuda] [--batch-size 12]
Test: "$(scripts/dev.sh venv detect)" -m pytest -q scripts/detect

Resumable: viewpoints already in --out are skipped; each finished viewpoint is appended and
flushed as one line, so an interrupted run loses at most the viewpoint in progress (a torn last
line is cut off on the next run). Order is deterministic: scans, then viewpoints, sorted by name;
views 0..35.
"""
import argparse
import json
import os
import sys

import numpy as np
from PIL import Image

VIEWS = 36


class DetectError(Exception):
    pass


def parse_args(argv):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--images", required=True, help="<DIR>/<scan>/<viewpoint>_rgb/<ix>.jpg")
    p.add_argument("--model", required=True, help="Hugging Face checkpoint directory or hub name")
    p.add_argument("--out", required=True, help="output .jsonl (appended to; resumable)")
    p.add_argument("--depth", help="<DIR>/<scan>/<viewpoint>_depth/<ix>.png, 16-bit millimetres")
    p.add_argument("--scans", nargs="+", help="only these scans (default: every scan in --images)")
    p.add_argument("--device", default="cpu", choices=["cpu", "cuda"])
    p.add_argument("--batch-size", type=int, default=6)
    p.add_argument("--threshold", type=float, default=0.5,
                   help="post_process_panoptic_segmentation's query score threshold")
    p.add_argument("--label-names", default="first-synonym", choices=["first-synonym", "as-is"],
                   help="id2label names cut at the first comma (ADE's 'sofa, couch, lounge' -> "
                        "'sofa'), or kept whole")
    args = p.parse_args(argv)
    if args.batch_size < 1:
        p.error("--batch-size must be at least 1")
    return args


def find_viewpoints(images, scans):
    """(scan, viewpoint) pairs under `images`, sorted by name."""
    if not os.path.isdir(images):
        raise DetectError(f"{images}: no such image directory")
    names = sorted(scans) if scans else sorted(
        s for s in os.listdir(images) if os.path.isdir(os.path.join(images, s)))
    found = []
    for scan in names:
        d = os.path.join(images, scan)
        if not os.path.isdir(d):
            raise DetectError(f"{d}: no such scan directory (--scans {scan})")
        for entry in sorted(os.listdir(d)):
            if not (entry.endswith("_rgb") and os.path.isdir(os.path.join(d, entry))):
                continue
            vp = entry[:-len("_rgb")]
            # "<scan>_<vp>" is split at its last underscore, so a viewpoint id may hold none.
            if not vp or "_" in vp:
                raise DetectError(f"{os.path.join(d, entry)}: viewpoint id must be non-empty "
                                  "without '_'")
            found.append((scan, vp))
    return found


def read_done(out):
    """scanvp ids already in `out`. A torn last line (a run killed mid-write) is cut off."""
    done = set()
    if not os.path.exists(out):
        return done
    with open(out, "rb") as f:
        data = f.read()
    lines = data.splitlines(keepends=True)
    good = 0  # bytes of complete, parsed lines
    for n, line in enumerate(lines, 1):
        if line.strip():
            try:
                done.add(json.loads(line)["scanvp"])
            except (ValueError, KeyError, TypeError) as e:
                if n == len(lines) and not line.endswith(b"\n"):
                    print(f"[detect] {out}: dropping a torn last line", file=sys.stderr)
                    with open(out, "r+b") as f:
                        f.truncate(good)
                    return done
                raise DetectError(f"{out}:{n}: not a detections line ({e})") from None
        good += len(line)
    if data and not data.endswith(b"\n"):  # complete but unterminated: end it before appending
        with open(out, "ab") as f:
            f.write(b"\n")
    return done


def view_paths(root, scan, vp, kind, ext):
    return [os.path.join(root, scan, f"{vp}_{kind}", f"{ix}.{ext}") for ix in range(VIEWS)]


def check_exist(paths, what):
    for path in paths:
        if not os.path.isfile(path):
            raise DetectError(f"{path}: missing {what} (each viewpoint needs views 0..35)")


def load_rgb(path):
    try:
        with Image.open(path) as im:
            return im.convert("RGB")
    except (OSError, ValueError) as e:
        raise DetectError(f"{path}: unreadable image ({e})") from None


def load_depth_mm(path, size):
    try:
        with Image.open(path) as im:
            mode, depth = im.mode, np.asarray(im)
    except (OSError, ValueError) as e:
        raise DetectError(f"{path}: unreadable depth image ({e})") from None
    if not mode.startswith("I"):  # "I;16" (or "I" from some encoders); 8-bit would be wrong
        raise DetectError(f"{path}: depth must be a 16-bit PNG in millimetres, got mode {mode}")
    if depth.shape != (size[1], size[0]):
        raise DetectError(f"{path}: depth is {depth.shape[1]}x{depth.shape[0]}, "
                          f"the view is {size[0]}x{size[1]}")
    return depth


def label_name(id2label, label, mode):
    name = id2label[label]
    return name.split(",")[0].strip() if mode == "first-synonym" else name


def view_boxes(ix, result, id2label, mode, depth_mm):
    """One box per segment of one view's panoptic result."""
    seg = result["segmentation"].cpu().numpy()
    boxes = []
    for info in result["segments_info"]:
        sid = info["id"]
        # Segment ids count 1, 2, ... within a view (0 = no segment); 1000*view + id keeps
        # obj_ids unique within the viewpoint, as aigen's per-view layout defines them.
        if not 0 < sid < 1000:
            raise DetectError(f"view {ix}: segment id {sid} outside 1..999")
        ys, xs = np.nonzero(seg == sid)
        box = {"view_id": ix, "obj_id": 1000 * ix + sid, "class": info["label_id"],
               "name": label_name(id2label, info["label_id"], mode),
               "xyxy": [int(xs.min()), int(ys.min()), int(xs.max()) + 1, int(ys.max()) + 1],
               "score": float(info["score"])}
        if depth_mm is not None:
            d = depth_mm[ys, xs]
            d = d[d > 0]  # 0 = no depth reading
            if d.size:  # a segment without any reading has no depth (aigen counts it)
                box["depth"] = round(float(np.median(d)) / 1000.0, 4)
        boxes.append(box)
    return boxes


def main(argv=None):
    args = parse_args(argv)
    pairs = find_viewpoints(args.images, args.scans)
    done = read_done(args.out)
    todo = [(s, v) for s, v in pairs if f"{s}_{v}" not in done]
    # Missing files fail now, before the model loads, not hours into a run.
    for scan, vp in todo:
        check_exist(view_paths(args.images, scan, vp, "rgb", "jpg"), "view image")
        if args.depth:
            check_exist(view_paths(args.depth, scan, vp, "depth", "png"), "depth image")
    print(f"[detect] {len(pairs)} viewpoints, {len(pairs) - len(todo)} already in {args.out}, "
          f"{len(todo)} to do", file=sys.stderr)
    if not todo:
        return

    import torch
    from transformers import AutoImageProcessor, Mask2FormerForUniversalSegmentation
    if args.device == "cuda" and not torch.cuda.is_available():
        raise DetectError("--device cuda: no CUDA device visible to torch")
    model = Mask2FormerForUniversalSegmentation.from_pretrained(args.model).to(args.device).eval()
    # The PIL backend: the pins install no torchvision, and the backend is then the same
    # wherever the script runs (the torchvision one resizes slightly differently).
    processor = AutoImageProcessor.from_pretrained(args.model, backend="pil")
    id2label = model.config.id2label

    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    total = 0
    with open(args.out, "a", encoding="utf-8") as out:
        for n, (scan, vp) in enumerate(todo, 1):
            views = [load_rgb(p) for p in view_paths(args.images, scan, vp, "rgb", "jpg")]
            depths = ([load_depth_mm(p, im.size) for p, im in
                       zip(view_paths(args.depth, scan, vp, "depth", "png"), views)]
                      if args.depth else [None] * VIEWS)
            boxes = []
            for start in range(0, VIEWS, args.batch_size):
                batch = views[start:start + args.batch_size]
                inputs = processor(images=batch, return_tensors="pt").to(args.device)
                with torch.inference_mode():
                    outputs = model(**inputs)
                # No label is fused (label_ids_to_fuse empty): each segment is its own box.
                results = processor.post_process_panoptic_segmentation(
                    outputs, threshold=args.threshold, label_ids_to_fuse=set(),
                    target_sizes=[(im.height, im.width) for im in batch])
                for k, result in enumerate(results):
                    ix = start + k
                    boxes += view_boxes(ix, result, id2label, args.label_names, depths[ix])
            out.write(json.dumps({"scanvp": f"{scan}_{vp}", "bboxes": boxes},
                                 separators=(",", ":")) + "\n")
            out.flush()
            total += len(boxes)
            print(f"[detect] {n}/{len(todo)} {scan}_{vp}: {len(boxes)} boxes", file=sys.stderr)
    print(f"[detect] wrote {len(todo)} viewpoints, {total} boxes to {args.out}", file=sys.stderr)


if __name__ == "__main__":
    try:
        main()
    except DetectError as e:
        print(f"error: {e}", file=sys.stderr)
        sys.exit(2)
