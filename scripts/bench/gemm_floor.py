"""Time of the matrix products alone in one GPT-2 decode step (12 x 768, vocab 50257).

The floor under any implementation that calls libtorch's GEMMs: a decode step cannot be faster
than its own matmuls. Compare with the per-step times of `aigen bench decode` and of
scripts/bench/model_decode_hf.py (median_s / new_tokens). Pinned: torch==2.13.0.

    python scripts/bench/gemm_floor.py --batch 1 --threads 2
"""
import argparse
import json
import time

import torch


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--batch", type=int, default=1)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--layers", type=int, default=12)
    ap.add_argument("--hidden", type=int, default=768)
    ap.add_argument("--vocab", type=int, default=50257)
    ap.add_argument("--steps", type=int, default=40)
    ap.add_argument("--dtype", choices=["f32", "bf16"], default="f32")
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    torch.set_grad_enabled(False)
    torch.manual_seed(0)
    kind = torch.float32 if a.dtype == "f32" else torch.bfloat16
    h = a.hidden
    shapes = [(h, 3 * h), (h, h), (h, 4 * h), (4 * h, h)]
    layers = [
        [(torch.randn(i, o) * 0.02).to(kind) for i, o in shapes] for _ in range(a.layers)
    ]
    biases = [torch.zeros(o, dtype=kind) for _, o in shapes]
    head = (torch.randn(a.vocab, h) * 0.02).to(kind)
    x = torch.randn(a.batch, h, dtype=kind)
    x4 = torch.randn(a.batch, 4 * h, dtype=kind)

    def step():
        for ws in layers:
            for w, b in zip(ws, biases):
                torch.addmm(b, x4 if w.shape[0] == 4 * h else x, w)
        torch.nn.functional.linear(x, head).argmax(-1)

    for _ in range(3):
        step()
    t = time.perf_counter()
    for _ in range(a.steps):
        step()
    per_step = (time.perf_counter() - t) / a.steps
    print(json.dumps({"impl": "matmuls only (torch)", "dtype": a.dtype, "batch": a.batch,
                      "threads": a.threads, "ms_per_step": per_step * 1e3,
                      "tokens_per_s_ceiling": a.batch / per_step}))


if __name__ == "__main__":
    main()
