#!/usr/bin/env python3
"""HF `generate` side of `aigen bench decode`: greedy decoding with the KV cache on a randomly
initialised GPT2LMHeadModel of the same sizes, printing one JSON line with the same fields.

Pinned versions: python 3.11, torch==2.13.0, transformers==5.27.1 (scripts/requirements/model.txt).
Run:  "$(scripts/dev.sh venv model)" scripts/bench/model_decode_hf.py --batch 1 --threads 2
"""
import argparse
import json
import resource
import statistics
import time

import torch
from transformers import GPT2Config, GPT2LMHeadModel


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--layers", type=int, default=12)
    p.add_argument("--hidden", type=int, default=768)
    p.add_argument("--heads", type=int, default=12)
    p.add_argument("--vocab", type=int, default=50257)
    p.add_argument("--batch", type=int, default=1)
    p.add_argument("--prompt", type=int, default=16)
    p.add_argument("--new-tokens", type=int, default=40)
    p.add_argument("--rounds", type=int, default=5)
    p.add_argument("--dtype", choices=["f32", "bf16"], default="f32")
    p.add_argument("--threads", type=int, default=0)
    p.add_argument("--device", default="cpu")
    p.add_argument("--seed", type=int, default=0)
    a = p.parse_args()
    if a.threads > 0:
        torch.set_num_threads(a.threads)
    torch.manual_seed(a.seed)
    cfg = GPT2Config(vocab_size=a.vocab, n_positions=max(1024, a.prompt + a.new_tokens), n_embd=a.hidden,
                     n_layer=a.layers, n_head=a.heads)
    model = GPT2LMHeadModel(cfg).eval().to(a.device)
    if a.dtype == "bf16":
        model = model.to(torch.bfloat16)
    ids = torch.randint(0, a.vocab, (a.batch, a.prompt), device=a.device)
    mask = torch.ones_like(ids)
    times = []
    for r in range(a.rounds + 1):
        t0 = time.perf_counter()
        out = model.generate(ids, attention_mask=mask, do_sample=False, max_new_tokens=a.new_tokens,
                             min_new_tokens=a.new_tokens, eos_token_id=None, pad_token_id=0)
        if a.device.startswith("cuda"):
            torch.cuda.synchronize()
        dt = time.perf_counter() - t0
        assert out.shape == (a.batch, a.prompt + a.new_tokens), out.shape
        if r > 0:
            times.append(dt)
    med = statistics.median(times)
    print(json.dumps({
        "impl": "HF transformers generate", "device": a.device, "dtype": a.dtype, "threads": torch.get_num_threads(),
        "layers": a.layers, "hidden": a.hidden, "heads": a.heads, "vocab": a.vocab, "batch": a.batch,
        "prompt": a.prompt, "new_tokens": a.new_tokens, "rounds": a.rounds, "median_s": med,
        "tokens_per_s": a.batch * a.new_tokens / med,
        "peak_rss_gb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024 / 1e9,
    }))


if __name__ == "__main__":
    main()
