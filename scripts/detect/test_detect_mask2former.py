"""Tests of detect_mask2former.py on a tiny random-weight Mask2Former built here (no download:
the project's sandbox cannot fetch weights) and synthetic views (make_fixture.py's builders).

Run:  "$(scripts/dev.sh venv detect)" -m pytest -q scripts/detect
"""
import json
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest
import torch
from PIL import Image

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import make_fixture as mf  # noqa: E402

SCRIPT = mf.SCRIPT
SCAN_A, SCAN_B = mf.SCAN, "00999-synthetic0B"
VPS_A, VPS_B = mf.viewpoint_ids(2), mf.viewpoint_ids(1, "b")
BATCH = 6


def run(*args):
    env = dict(os.environ, HF_HUB_OFFLINE="1", OMP_NUM_THREADS="1")
    return subprocess.run([sys.executable, SCRIPT, "--batch-size", str(BATCH), *args],
                          capture_output=True, text=True, env=env, timeout=600)


def run_ok(*args):
    r = run(*args)
    assert r.returncode == 0, r.stderr
    return r


def read_lines(path):
    with open(path) as f:
        return [json.loads(line) for line in f]


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    root = tmp_path_factory.mktemp("detect")
    model = mf.build_tiny_model(str(root / "model"))
    images, depth = str(root / "images"), str(root / "depth")
    mf.write_views(images, SCAN_A, VPS_A, depth)
    mf.write_views(images, SCAN_B, VPS_B, depth)
    plain = str(root / "plain.jsonl")
    run_ok("--images", images, "--model", model, "--out", plain)
    with_depth = str(root / "depth.jsonl")
    run_ok("--images", images, "--model", model, "--out", with_depth, "--depth", depth)
    return dict(root=root, model=model, images=images, depth=depth, plain=plain,
                with_depth=with_depth)


@pytest.fixture(scope="module")
def direct(data):
    """transformers' own panoptic results for the first viewpoint's 36 views, batched as the
    script batches them (so the numbers match bit for bit)."""
    from transformers import AutoImageProcessor, Mask2FormerForUniversalSegmentation
    torch.set_num_threads(1)
    model = Mask2FormerForUniversalSegmentation.from_pretrained(data["model"]).eval()
    proc = AutoImageProcessor.from_pretrained(data["model"], backend="pil")
    d = os.path.join(data["images"], SCAN_A, f"{min(VPS_A)}_rgb")
    views = [Image.open(os.path.join(d, f"{ix}.jpg")).convert("RGB") for ix in range(36)]
    results = []
    for s in range(0, 36, BATCH):
        batch = views[s:s + BATCH]
        with torch.inference_mode():
            out = model(**proc(images=batch, return_tensors="pt"))
        results += proc.post_process_panoptic_segmentation(
            out, threshold=0.5, label_ids_to_fuse=set(),
            target_sizes=[(im.height, im.width) for im in batch])
    return model.config.id2label, results


def test_lines_and_box_format(data):
    lines = read_lines(data["plain"])
    want = [f"{SCAN_A}_{vp}" for vp in sorted(VPS_A)] + [f"{SCAN_B}_{vp}" for vp in VPS_B]
    assert [line["scanvp"] for line in lines] == want  # one line per viewpoint, sorted
    names = {n.split(",")[0].strip() for n in mf.ADE150}
    nboxes = 0
    for line in lines:
        assert set(line) == {"scanvp", "bboxes"}
        ids = [b["obj_id"] for b in line["bboxes"]]
        assert len(set(ids)) == len(ids)
        assert [b["view_id"] for b in line["bboxes"]] == sorted(b["view_id"] for b in line["bboxes"])
        for b in line["bboxes"]:
            assert set(b) == {"view_id", "obj_id", "class", "name", "xyxy", "score"}
            assert type(b["view_id"]) is int and 0 <= b["view_id"] < 36
            assert type(b["obj_id"]) is int and b["obj_id"] // 1000 == b["view_id"]
            assert 1 <= b["obj_id"] % 1000 < 1000
            assert type(b["class"]) is int and 0 <= b["class"] < 150
            assert b["name"] == mf.ADE150[b["class"]].split(",")[0].strip() and b["name"] in names
            x1, y1, x2, y2 = b["xyxy"]
            assert all(type(v) is int for v in b["xyxy"])
            assert 0 <= x1 < x2 <= mf.WIDTH and 0 <= y1 < y2 <= mf.HEIGHT
            assert isinstance(b["score"], float) and 0.0 <= b["score"] <= 1.0
            nboxes += 1
    assert nboxes > 0  # the tiny model is tuned to produce segments


def test_one_box_per_segment(data, direct):
    id2label, results = direct
    got = read_lines(data["plain"])[0]
    assert got["scanvp"] == f"{SCAN_A}_{min(VPS_A)}"
    expected = []
    for ix, r in enumerate(results):
        seg = r["segmentation"].numpy()
        for info in r["segments_info"]:
            ys, xs = np.nonzero(seg == info["id"])
            expected.append({"view_id": ix, "obj_id": 1000 * ix + info["id"],
                             "class": info["label_id"],
                             "name": id2label[info["label_id"]].split(",")[0].strip(),
                             "xyxy": [xs.min(), ys.min(), xs.max() + 1, ys.max() + 1],
                             "score": info["score"]})
    assert got["bboxes"] == json.loads(json.dumps(expected, default=int))
    per_view = [len(r["segments_info"]) for r in results]
    assert max(per_view) >= 2  # several segments in a view, each its own box


def test_depth(data, direct):
    _, results = direct
    plain, with_depth = read_lines(data["plain"]), read_lines(data["with_depth"])
    assert [line["scanvp"] for line in plain] == [line["scanvp"] for line in with_depth]
    for a, b in zip(plain, with_depth):
        assert [{k: v for k, v in box.items() if k != "depth"} for box in b["bboxes"]] == a["bboxes"]
        for box in b["bboxes"]:
            assert isinstance(box["depth"], float) and 0.5 <= box["depth"] <= 4.95  # depth_mm's range
    for box in with_depth[0]["bboxes"]:  # the median of the segment's non-zero millimetres
        ix = box["view_id"]
        seg = results[ix]["segmentation"].numpy()
        d = mf.depth_mm(ix)[seg == box["obj_id"] % 1000]
        assert box["depth"] == pytest.approx(np.median(d[d > 0]) / 1000, abs=1e-4)


def test_label_names_as_is_and_scans(data):
    out = str(data["root"] / "as_is.jsonl")
    run_ok("--images", data["images"], "--model", data["model"], "--out", out,
           "--label-names", "as-is", "--scans", SCAN_B)
    lines = read_lines(out)
    assert [line["scanvp"] for line in lines] == [f"{SCAN_B}_{VPS_B[0]}"]
    assert lines[0]["bboxes"] == [dict(b, name=mf.ADE150[b["class"]])
                                  for b in read_lines(data["plain"])[2]["bboxes"]]


def test_resume(data):
    full = open(data["with_depth"], "rb").read()
    out = data["root"] / "resume.jsonl"
    first, second = full.split(b"\n")[:2]
    out.write_bytes(first + b"\n" + second[:len(second) // 2])  # killed while writing line 2
    r = run_ok("--images", data["images"], "--model", data["model"], "--out", str(out),
               "--depth", data["depth"])
    assert "torn last line" in r.stderr and "1 already in" in r.stderr
    assert out.read_bytes() == full
    r = run_ok("--images", data["images"], "--model", data["model"], "--out", str(out),
               "--depth", data["depth"])
    assert "3 already in" in r.stderr and "0 to do" in r.stderr
    assert out.read_bytes() == full


def test_missing_and_unreadable_views(data, tmp_path):
    images = str(tmp_path / "images")
    shutil.copytree(data["images"], images)
    vp_dir = os.path.join(images, SCAN_A, f"{VPS_A[1]}_rgb")
    missing = os.path.join(vp_dir, "17.jpg")
    os.remove(missing)
    out = str(tmp_path / "out.jsonl")
    r = run("--images", images, "--model", data["model"], "--out", out)
    assert r.returncode == 2 and missing in r.stderr and "missing view image" in r.stderr
    assert not os.path.exists(out)  # checked before any viewpoint runs

    shutil.copy(os.path.join(vp_dir, "16.jpg"), missing)
    bad = os.path.join(vp_dir, "5.jpg")
    with open(bad, "wb") as f:
        f.write(b"not a jpeg")
    r = run("--images", images, "--model", data["model"], "--out", out)
    assert r.returncode == 2 and bad in r.stderr and "unreadable image" in r.stderr

    depth = str(tmp_path / "depth")
    shutil.copytree(data["depth"], depth)
    gone = os.path.join(depth, SCAN_B, f"{VPS_B[0]}_depth", "35.png")
    os.remove(gone)
    r = run("--images", data["images"], "--model", data["model"], "--out", out + "2",
            "--depth", depth)
    assert r.returncode == 2 and gone in r.stderr and "missing depth image" in r.stderr
