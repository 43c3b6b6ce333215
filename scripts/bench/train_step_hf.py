"""One MLE training step of a GPT-2 generator with PyTorch + transformers: the reference side of
`aigen bench train`. Same shapes and work: batch of prefix + instruction tokens, cross-entropy on
the instruction positions only (labels -100 on the prefix, HF's own shift), backward,
clip_grad_norm_(1.0), torch.optim.Adam(lr=2e-4), dropout 0.1, random weights and inputs.
This is how a user writes the step with transformers (`GPT2LMHeadModel(..., labels=...)`).
Pinned: torch==2.13.0, transformers==5.27.1 (scripts/requirements/model.txt).

    "$(scripts/dev.sh venv model)" scripts/bench/train_step_hf.py --threads 2
"""
import argparse
import json
import resource
import time

import torch
from transformers import GPT2Config, GPT2LMHeadModel


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--layers", type=int, default=12)
    ap.add_argument("--hidden", type=int, default=768)
    ap.add_argument("--heads", type=int, default=12)
    ap.add_argument("--vocab", type=int, default=50257)
    ap.add_argument("--batch", type=int, default=6)
    ap.add_argument("--prefix", type=int, default=48)
    ap.add_argument("--text", type=int, default=40)
    ap.add_argument("--steps", type=int, default=5)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    torch.manual_seed(a.seed)
    cfg = GPT2Config(vocab_size=a.vocab, n_positions=max(1024, a.prefix + a.text),
                     n_embd=a.hidden, n_layer=a.layers, n_head=a.heads,
                     resid_pdrop=0.1, embd_pdrop=0.1, attn_pdrop=0.1)
    model = GPT2LMHeadModel(cfg)
    model.train()
    opt = torch.optim.Adam(model.parameters(), lr=2e-4)
    g = torch.Generator().manual_seed(a.seed)
    prompt = torch.randint(0, a.vocab, (a.batch, a.prefix), generator=g)
    targets = torch.randint(0, a.vocab, (a.batch, a.text), generator=g)
    ids = torch.cat([prompt, targets], 1)
    labels = ids.clone()
    labels[:, : a.prefix] = -100
    times = []
    for step in range(a.steps + 1):
        t0 = time.perf_counter()
        opt.zero_grad()
        loss = model(input_ids=ids, labels=labels).loss
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        opt.step()
        loss.item()
        if step > 0:
            times.append(time.perf_counter() - t0)
    times.sort()
    print(json.dumps({
        "impl": "PyTorch + transformers", "threads": a.threads, "layers": a.layers,
        "hidden": a.hidden, "heads": a.heads, "vocab": a.vocab, "batch": a.batch,
        "prefix": a.prefix, "text": a.text, "steps": a.steps,
        "median_step_s": times[len(times) // 2],
        "peak_rss_gb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024 / 1e9,
    }))


if __name__ == "__main__":
    main()
