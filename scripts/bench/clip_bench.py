#!/usr/bin/env python3
"""The transformers side of `aigen features extract --model clip-vit-b16` (docs/benchmarks.md):
CLIP ViT-B/16's vision tower with random weights (the speed does not depend on their values)
over the 36 views of Matterport3D/view_images_sample/17DRP5sb8fy/10c252c9..., one forward pass
of the 36 views as aigen does, float32 on the CPU. Prints views/s for the network alone and end
to end (PIL decode and CLIPImageProcessor included), one JSON line per round.

Pinned versions (scripts/requirements/detect.txt): python 3.11, torch==2.13.0,
transformers==5.27.1, pillow==12.0.0, numpy==2.3.4
Run:  "$(scripts/dev.sh venv detect)" scripts/bench/clip_bench.py AIGEN_DATA [ROUNDS] [THREADS]
"""
import json
import os
import sys
import time

import torch
from PIL import Image
from transformers import CLIPVisionConfig, CLIPVisionModelWithProjection
from transformers.models.clip.image_processing_pil_clip import CLIPImageProcessorPil

VIEWS = "Matterport3D/view_images_sample/17DRP5sb8fy/10c252c90fa24ef3b698c6f54d984c5c_rgb"


def main():
    data = sys.argv[1]
    rounds = int(sys.argv[2]) if len(sys.argv) > 2 else 1
    torch.set_num_threads(int(sys.argv[3]) if len(sys.argv) > 3 else 2)
    torch.manual_seed(0)
    cfg = CLIPVisionConfig(hidden_size=768, intermediate_size=3072, num_hidden_layers=12,
                           num_attention_heads=12, image_size=224, patch_size=16,
                           projection_dim=512, hidden_act="quick_gelu")
    model = CLIPVisionModelWithProjection(cfg).eval()
    proc = CLIPImageProcessorPil()
    files = [os.path.join(data, VIEWS, f"{i}.jpg") for i in range(36)]
    for r in range(rounds):
        t0 = time.perf_counter()
        images = [Image.open(f).convert("RGB") for f in files]
        pixels = proc(images=images, return_tensors="pt")["pixel_values"]
        t1 = time.perf_counter()
        with torch.inference_mode():
            model(pixel_values=pixels).image_embeds
        t2 = time.perf_counter()
        print(json.dumps({"round": r + 1, "network_views_per_s": 36 / (t2 - t1),
                          "end_to_end_views_per_s": 36 / (t2 - t0),
                          "threads": torch.get_num_threads()}), flush=True)


if __name__ == "__main__":
    main()
