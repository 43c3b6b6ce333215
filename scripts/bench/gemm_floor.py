"""Time of the matrix products alone in one GPT-2 decode step (12 x 768, vocab 50257).

The floor under any implementation that calls libtorch's GEMMs: a decode step cannot be faster
than its own matmuls. Compare with the per-step times of `aigen bench decode` and of
scripts/bench/model_decode_hf.py (median_s / new_tokens). Pinned: torch==2.13.0
(scripts/requirements/model.txt).

    "$(scripts/dev.sh venv model)" scripts/bench/gemm_floor.py --batch 1 --threads 2

Other modes (same --layers --hidden --vocab --dtype --threads --batch; one JSON line each):
  --mode prefill --prompt P   the 4 addmm shapes x layers on M = batch * P rows (a prompt of P
                              positions for `batch` rows) plus the LM head on `batch` rows only (only
                              the last position's logits are needed); ms per prefill, rows (prompt
                              positions) per second, GFLOP/s. Attention score products not included.
  --mode bandwidth [--mb 1024]  memory bandwidth of streaming an f32 tensor of --mb MiB: read
                              (x.sum()) and copy (y.copy_(x), counted as read + write bytes) GB/s,
                              and the memory-bound floor of a decode step: weight bytes (the 4 layer
                              matrices x layers + the LM head, in --dtype) / read bandwidth.

    "$(scripts/dev.sh venv model)" scripts/bench/gemm_floor.py --mode prefill --prompt 48 --batch 8 --threads 2
    "$(scripts/dev.sh venv model)" scripts/bench/gemm_floor.py --mode bandwidth --threads 2
"""
import argparse
import json
import time

import torch


def timed(fn, steps, warmup=3):
    for _ in range(warmup):
        fn()
    t = time.perf_counter()
    for _ in range(steps):
        fn()
    return (time.perf_counter() - t) / steps


def model_weights(a, kind):
    h = a.hidden
    shapes = [(h, 3 * h), (h, h), (h, 4 * h), (4 * h, h)]
    layers = [
        [(torch.randn(i, o) * 0.02).to(kind) for i, o in shapes] for _ in range(a.layers)
    ]
    biases = [torch.zeros(o, dtype=kind) for _, o in shapes]
    head = (torch.randn(a.vocab, h) * 0.02).to(kind)
    return layers, biases, head


def run_matmuls(a, kind, rows, head_rows):
    """Seconds per pass of the layer addmms on `rows` rows + the LM head on `head_rows` rows."""
    h = a.hidden
    layers, biases, head = model_weights(a, kind)
    x = torch.randn(rows, h, dtype=kind)
    x4 = torch.randn(rows, 4 * h, dtype=kind)
    xh = x[:head_rows]

    def step():
        for ws in layers:
            for w, b in zip(ws, biases):
                torch.addmm(b, x4 if w.shape[0] == 4 * h else x, w)
        torch.nn.functional.linear(xh, head).argmax(-1)

    return timed(step, a.steps)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--mode", choices=["decode", "prefill", "bandwidth"], default="decode")
    ap.add_argument("--batch", type=int, default=1)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--layers", type=int, default=12)
    ap.add_argument("--hidden", type=int, default=768)
    ap.add_argument("--vocab", type=int, default=50257)
    ap.add_argument("--steps", type=int, default=0, help="timed repetitions (0: 40 decode, 5 otherwise)")
    ap.add_argument("--dtype", choices=["f32", "bf16"], default="f32")
    ap.add_argument("--prompt", type=int, default=48, help="prefill: prompt positions per row")
    ap.add_argument("--mb", type=int, default=1024, help="bandwidth: MiB of the streamed f32 tensor")
    a = ap.parse_args()
    if a.steps <= 0:
        a.steps = 40 if a.mode == "decode" else 5
    torch.set_num_threads(a.threads)
    torch.set_grad_enabled(False)
    torch.manual_seed(0)
    kind = torch.float32 if a.dtype == "f32" else torch.bfloat16
    h = a.hidden

    if a.mode == "decode":
        per_step = run_matmuls(a, kind, a.batch, a.batch)
        print(json.dumps({"impl": "matmuls only (torch)", "dtype": a.dtype, "batch": a.batch,
                          "layers": a.layers, "hidden": a.hidden, "vocab": a.vocab,
                          "threads": a.threads, "ms_per_step": per_step * 1e3,
                          "tokens_per_s_ceiling": a.batch / per_step}))
    elif a.mode == "prefill":
        rows = a.batch * a.prompt
        per = run_matmuls(a, kind, rows, a.batch)
        flops = 2 * rows * 12 * h * h * a.layers + 2 * a.batch * h * a.vocab
        print(json.dumps({"impl": "matmuls only (torch)", "mode": "prefill", "dtype": a.dtype,
                          "layers": a.layers, "hidden": a.hidden, "vocab": a.vocab,
                          "batch": a.batch, "prompt": a.prompt, "threads": a.threads,
                          "ms_per_prefill": per * 1e3, "rows_per_s": rows / per,
                          "gflops_per_s": flops / per / 1e9}))
    else:
        n = a.mb * 2**20 // 4
        x = torch.empty(n, dtype=torch.float32).fill_(1.0)  # touch every page before timing
        y = torch.empty_like(x).fill_(0.0)
        nbytes = x.numel() * 4
        read_s = timed(lambda: x.sum(), a.steps, warmup=2)
        copy_s = timed(lambda: y.copy_(x), a.steps, warmup=2)
        read_gbs = nbytes / read_s / 1e9
        esize = torch.empty((), dtype=kind).element_size()
        weight_bytes = (12 * h * h * a.layers + a.vocab * h) * esize
        floor = weight_bytes / (read_gbs * 1e9)
        print(json.dumps({"impl": "memory bandwidth (torch)", "mode": "bandwidth", "dtype": a.dtype,
                          "batch": a.batch, "threads": a.threads, "tensor_mb": a.mb,
                          "read_gb_per_s": read_gbs, "copy_gb_per_s": 2 * nbytes / copy_s / 1e9,
                          "weights_gb": weight_bytes / 1e9, "ms_per_step_floor": floor * 1e3,
                          "tokens_per_s_ceiling": a.batch / floor}))


if __name__ == "__main__":
    main()
