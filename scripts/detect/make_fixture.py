#!/usr/bin/env python3
"""Writes crates/aigen-data/tests/fixtures/detect/mask2former_tiny.jsonl: detect_mask2former.py's
output (with depth) for two synthetic viewpoints of scan 00800-TEEsavR23oF, made with a tiny
random-weight Mask2Former. Also the builders the test (test_detect_mask2former.py) shares: the
tiny checkpoint and the synthetic view/depth images.

Pinned versions (scripts/requirements/detect.txt):
    python 3.11, torch==2.13.0, transformers==5.27.1, scipy==1.17.1, numpy==2.3.4, pillow==12.0.0
Run:  "$(scripts/dev.sh venv detect)" scripts/detect/make_fixture.py
"""
import hashlib
import os
import subprocess
import sys
import tempfile
import zlib

import numpy as np
import torch
from PIL import Image

HERE = os.path.dirname(os.path.abspath(__file__))
SCRIPT = os.path.join(HERE, "detect_mask2former.py")
FIXTURE = os.path.join(HERE, "..", "..", "crates", "aigen-data", "tests", "fixtures", "detect",
                       "mask2former_tiny.jsonl")
SCAN = "00800-TEEsavR23oF"
WIDTH, HEIGHT = 96, 64  # not square, so a swapped x/y shows

# ADE20K-150 in its semantic-segmentation order (Mask2Former's ADE checkpoints use it), mostly
# first synonyms only; a few keep synonyms, odd spacing included, to exercise the name cut.
ADE150 = (
    "wall;building, edifice;sky;floor, flooring;tree;ceiling;road, route;bed ;window , windowpane;"
    "grass;cabinet;sidewalk;person;earth;door;table;mountain;plant;curtain;chair;car;water;"
    "painting, picture;sofa, couch, lounge;shelf;house;sea;mirror;rug;field;armchair;seat;fence;"
    "desk;rock;wardrobe;lamp;bathtub;railing;cushion;base;box;column;signboard;chest of drawers;"
    "counter;sand;sink;skyscraper;fireplace;refrigerator;grandstand;path;stairs;runway;case;"
    "pool table;pillow;screen door;stairway;river;bridge;bookcase;blind;coffee table;"
    "toilet, commode;flower;book;hill;bench;countertop;stove;palm;kitchen island;computer;"
    "swivel chair;boat;bar;arcade machine;hovel;bus;towel;light;truck;tower;chandelier;awning;"
    "streetlight;booth;television receiver;airplane;dirt track;apparel;pole;land;bannister;"
    "escalator;ottoman;bottle;buffet;poster;stage;van;ship;fountain;conveyer belt;canopy;washer;"
    "plaything;swimming pool;stool;barrel;basket;waterfall;tent;bag;minibike;cradle;oven;ball;"
    "food;step;tank;trade name;microwave;pot;animal;bicycle;lake;dishwasher;screen;blanket;"
    "sculpture;hood;sconce;vase;traffic light;tray;ashcan;fan;pier;crt screen;plate;monitor;"
    "bulletin board;shower;radiator;glass;clock;flag"
).split(";")
assert len(ADE150) == 150


def viewpoint_ids(n, tag="vp"):
    """Matterport-style 32-hex viewpoint ids, fixed per (tag, index)."""
    return [hashlib.md5(f"aigen-detect-{tag}-{i}".encode()).hexdigest() for i in range(n)]


def view_image(key):
    """A flat background with three coloured rectangles, seeded by `key`."""
    rs = np.random.RandomState(zlib.crc32(key.encode()))
    a = np.empty((HEIGHT, WIDTH, 3), np.uint8)
    a[:] = rs.randint(0, 256, 3)
    for _ in range(3):
        x, y = rs.randint(0, WIDTH - 16), rs.randint(0, HEIGHT - 16)
        w, h = rs.randint(8, 40), rs.randint(8, 32)
        a[y:y + h, x:x + w] = rs.randint(0, 256, 3)
    return a


def depth_mm(ix):
    """16-bit depth in millimetres: 0.5 m + 1 cm per column + 10 cm per view (so some boxes are
    beyond aigen's 3 m default), with the top 4 rows 0 (no reading, to be ignored)."""
    d = 500 + 10 * np.arange(WIDTH)[None, :] + 100 * ix + np.zeros((HEIGHT, 1), np.int64)
    d[:4] = 0
    return d.astype(np.uint16)


def write_views(images, scan, vps, depth=None):
    """The 36 views of each viewpoint as `<images>/<scan>/<vp>_rgb/<ix>.jpg` (and depth PNGs)."""
    for vp in vps:
        d = os.path.join(images, scan, f"{vp}_rgb")
        os.makedirs(d, exist_ok=True)
        for ix in range(36):
            Image.fromarray(view_image(f"{scan}/{vp}/{ix}")).save(os.path.join(d, f"{ix}.jpg"))
        if depth:
            d = os.path.join(depth, scan, f"{vp}_depth")
            os.makedirs(d, exist_ok=True)
            for ix in range(36):
                Image.fromarray(depth_mm(ix)).save(os.path.join(d, f"{ix}.png"))


def build_tiny_model(out_dir):
    """Saves a random-weight Mask2Former (tiny Swin backbone, 8 queries, 150 ADE labels) and a PIL
    image processor to `out_dir`. Raw random weights give near-uniform class scores (~1/151) and
    masks near 0.5, hence no segment; scaling the class and mask heads and centring the mask
    features makes confident scores and several segments per view."""
    from transformers import (Mask2FormerConfig, Mask2FormerForUniversalSegmentation,
                              Mask2FormerImageProcessorPil, SwinConfig)
    torch.manual_seed(0)
    swin = SwinConfig(image_size=WIDTH, patch_size=4, embed_dim=16, depths=[1, 1, 1, 1],
                      num_heads=[1, 1, 2, 2], window_size=2,
                      out_features=["stage1", "stage2", "stage3", "stage4"])
    # feature sizes are multiples of 32: the pixel decoder's GroupNorm has 32 groups.
    cfg = Mask2FormerConfig(backbone_config=swin, feature_size=32, mask_feature_size=32,
                            hidden_dim=32, encoder_feedforward_dim=32, encoder_layers=1,
                            decoder_layers=2, num_attention_heads=2, dim_feedforward=32,
                            num_queries=8, id2label=dict(enumerate(ADE150)))
    model = Mask2FormerForUniversalSegmentation(cfg).eval()
    proc = Mask2FormerImageProcessorPil(size={"shortest_edge": HEIGHT, "longest_edge": WIDTH})
    calib = proc(images=[view_image(f"calibration/{i}") for i in range(12)], return_tensors="pt")
    params = dict(model.named_parameters())
    proj = model.model.pixel_level_module.decoder.mask_projection
    with torch.no_grad():
        params["class_predictor.weight"].mul_(30)
        params["model.transformer_module.decoder.mask_predictor.mask_embedder.2.0.weight"].mul_(20)
        proj.weight.mul_(3)
        proj.bias.mul_(3)
        seen = []
        hook = proj.register_forward_hook(lambda m, i, o: seen.append(o))
        model(**calib)
        hook.remove()
        proj.bias.sub_(seen[0].mean((0, 2, 3)))  # each query then wins only part of a view
    model.save_pretrained(out_dir)
    proc.save_pretrained(out_dir)
    return out_dir


def main():
    with tempfile.TemporaryDirectory() as tmp:
        model = build_tiny_model(os.path.join(tmp, "model"))
        images, depth = os.path.join(tmp, "images"), os.path.join(tmp, "depth")
        write_views(images, SCAN, viewpoint_ids(2), depth)
        out = os.path.join(tmp, "det.jsonl")
        env = dict(os.environ, HF_HUB_OFFLINE="1", OMP_NUM_THREADS="1")
        subprocess.run([sys.executable, SCRIPT, "--images", images, "--depth", depth,
                        "--model", model, "--out", out, "--device", "cpu"], check=True, env=env)
        os.makedirs(os.path.dirname(FIXTURE), exist_ok=True)
        with open(out, "rb") as src, open(FIXTURE, "wb") as dst:
            dst.write(src.read())
    print(f"wrote {os.path.normpath(FIXTURE)} ({os.path.getsize(FIXTURE)} bytes)")


if __name__ == "__main__":
    main()
