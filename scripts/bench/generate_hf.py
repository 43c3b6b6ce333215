#!/usr/bin/env python3
"""HF `generate` side of `aigen bench generate`: greedy static-batch generation from prompt
embeddings with transformers, on the model and prompts that aigen exported, printing one JSON line.

Pinned versions: python 3.11, torch==2.13.0, transformers==5.27.1 (scripts/requirements/model.txt).
Run:
    "$(scripts/dev.sh venv model)" scripts/bench/generate_hf.py --export DIR --batch 8 --dtype f32 \
        --threads 2 [--limit N] [--compare] [--dump-tokens FILE]

Export directory (written by aigen):
  DIR/hf/{config.json,model.safetensors}  GPT2LMHeadModel (tied LM head), loaded with from_pretrained
  DIR/prompts.safetensors  embeds f32 (N, Pmax, H) prompt embeddings before wpe, right-padded;
                           prompt_len i64 (N,); new_tokens i64 (N,): forced tokens before EOS, -1 = free
  DIR/meta.json            {"eos_token_id", "max_new_tokens", "no_repeat_ngram", "n_items"}
  (hf/ is untied: its input table is aigen's wte + the text segment embedding, its lm_head aigen's
  wte, so HF computes exactly aigen's decoder; no_repeat_ngram goes to no_repeat_ngram_size)
  DIR/aigen_tokens.jsonl   optional, {"i": i, "tokens": [ids before EOS]} per item (for --compare)

Batching as aigen's static path: item indices sorted by (prompt_len, index), consecutive chunks of
--batch (the last chunk may be smaller), each LEFT-padded to its longest prompt (attention_mask 0
there), then model.generate(inputs_embeds=, attention_mask=, greedy, eos/pad = eos) with the
ForcedLength logits processor below, under inference_mode, model in eval mode (cast to bf16 for
--dtype bf16; the logits are cast to f32 by generate before the processors/argmax).

Checked in transformers 5.27.1 (generation/utils.py, models/gpt2/modeling_gpt2.py):
  * input_ids during generate: with inputs_embeds and no input_ids, generate starts input_ids as an
    empty (B, 0) LongTensor (`_maybe_initialize_input_ids_for_generation`) and appends each new
    token, so the logits processors see input_ids.shape[1] == tokens generated so far, and the
    returned sequences hold only the generated tokens. ForcedLength asserts this at every call.
  * position ids: generate builds them itself when none are passed
    (`_prepare_position_ids_for_generation`): attention_mask.cumsum(-1) - 1, padding set to 0, and
    `_update_model_kwargs_for_generation` appends last + 1 per new token. So real prompt tokens get
    0..len-1 whatever the left padding, and generated tokens continue at len, len+1, ... exactly as
    aigen; no position_ids are passed. GPT2Model adds wpe(position_ids) to inputs_embeds itself.
    (A forward hook on wpe, mask [[0,0,1,1],[1,1,1,1]], showed [[0,0,0,1],[0,1,2,3]], then [2],[4],
    then [3],[5].)
  * the prefill computes the LM head on the last position only (generate sets logits_to_keep=1).
Tested on a synthetic export (tiny random GPT-2, 10 items, prompt lengths 2..11, forced lengths incl.
0 and >= max_new_tokens, free rows stopping on their own EOS) against an independent reference (a
hand-written greedy loop, no cache, no padding, default positions 0..): f32 gives identical tokens
for --batch 1 and --batch 4 (left-padded rows == the item alone), forced lengths come out exactly.

Output fields: generated_tokens = sum over items of (tokens before EOS + 1), or max_new_tokens for an
item that never emits EOS; padded_waste = 1 - useful row-steps / computed row-steps, where a batch
computes (max over its rows of steps) x rows-in-batch row-steps; forced_violations = items with
0 <= new_tokens < max_new_tokens whose length differs from new_tokens (should be 0); wall_s times all
batches including building the padded tensors, after one untimed warm-up batch (the first one).
"""
import argparse
import warnings
import json
import resource
import time
from pathlib import Path

import torch
from safetensors.torch import load_file
from transformers import GPT2LMHeadModel, LogitsProcessor, LogitsProcessorList
from transformers.utils import logging as hf_logging


class ForcedLength(LogitsProcessor):
    """Row r with new_tokens[r] >= 0: EOS banned while t < new_tokens[r], only EOS allowed at
    t == new_tokens[r] (t = tokens generated so far). Rows with -1 are left alone."""

    def __init__(self, new_tokens, eos):
        self.nt = new_tokens
        self.forced = new_tokens >= 0
        self.eos = eos
        self.calls = 0

    def __call__(self, input_ids, scores):
        t = input_ids.shape[1]
        assert t == self.calls, f"input_ids holds {t} tokens at generation step {self.calls}"
        self.calls += 1
        before = self.forced & (t < self.nt)
        at = self.forced & (t == self.nt)
        scores[before, self.eos] = float("-inf")
        scores[at] = float("-inf")
        scores[at, self.eos] = 0.0
        return scores


def split_eos(row, eos):
    """Tokens before the first EOS, and whether an EOS was emitted."""
    row = row.tolist()
    if eos in row:
        return row[: row.index(eos)], True
    return row, False


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--export", required=True, type=Path)
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--dtype", choices=["f32", "bf16"], default="f32")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--limit", type=int, default=0, help="only the first N items (by index)")
    ap.add_argument("--compare", action="store_true", help="identical_share against aigen_tokens.jsonl")
    ap.add_argument("--dump-tokens", type=Path, help="write HF's tokens as jsonl")
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    hf_logging.set_verbosity_error()
    hf_logging.disable_progress_bar()
    warnings.filterwarnings("ignore", message=".*no_repeat_ngram_size.*")

    meta = json.loads((a.export / "meta.json").read_text())
    eos, max_new = int(meta["eos_token_id"]), int(meta["max_new_tokens"])
    pr = load_file(str(a.export / "prompts.safetensors"))
    embeds, plen, new_tokens = pr["embeds"], pr["prompt_len"].long(), pr["new_tokens"].long()
    n = embeds.shape[0] if a.limit <= 0 else min(a.limit, embeds.shape[0])
    kind = torch.float32 if a.dtype == "f32" else torch.bfloat16
    embeds = embeds[:n].to(kind)

    model = GPT2LMHeadModel.from_pretrained(str(a.export / "hf")).eval()
    if a.dtype == "bf16":
        model = model.to(torch.bfloat16)

    order = sorted(range(n), key=lambda i: (int(plen[i]), i))
    chunks = [order[s:s + a.batch] for s in range(0, n, a.batch)]

    def run_batch(idx):
        lens = plen[idx]
        width = int(lens.max())
        x = embeds.new_zeros(len(idx), width, embeds.shape[2])
        mask = torch.zeros(len(idx), width, dtype=torch.long)
        for r, i in enumerate(idx):
            li = int(plen[i])
            x[r, width - li:] = embeds[i, :li]
            mask[r, width - li:] = 1
        proc = ForcedLength(new_tokens[idx], eos)
        return model.generate(inputs_embeds=x, attention_mask=mask, max_new_tokens=max_new, do_sample=False,
                              num_beams=1, eos_token_id=eos, pad_token_id=eos,
                              no_repeat_ngram_size=int(meta.get("no_repeat_ngram", 0)),
                              logits_processor=LogitsProcessorList([proc]))

    with torch.inference_mode():
        run_batch(chunks[0])  # warm-up, untimed
        t0 = time.perf_counter()
        outs = [run_batch(idx) for idx in chunks]
        wall = time.perf_counter() - t0

    tokens = [None] * n
    generated = useful = computed = violations = 0
    for idx, out in zip(chunks, outs):
        assert out.shape[1] <= max_new, out.shape
        steps = []
        for r, i in enumerate(idx):
            toks, ended = split_eos(out[r], eos)
            tokens[i] = toks
            s = len(toks) + 1 if ended else max_new
            steps.append(s)
            nt = int(new_tokens[i])
            if 0 <= nt < max_new and not (ended and len(toks) == nt):
                violations += 1
        generated += sum(steps)
        useful += sum(steps)
        computed += max(steps) * len(idx)

    res = {
        "impl": "hf generate", "hidden": model.config.n_embd, "layers": model.config.n_layer, "vocab": model.config.vocab_size, "dtype": a.dtype, "batch": a.batch, "threads": torch.get_num_threads(),
        "items": n, "wall_s": wall, "trajectories_per_s": n / wall, "generated_tokens": generated,
        "tokens_per_s": generated / wall, "padded_waste": 1 - useful / computed,
        "forced_violations": violations, "attn_implementation": model.config._attn_implementation,
        "peak_rss_gb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024 / 1e9,
    }
    if a.compare:
        ref = {}
        with open(a.export / "aigen_tokens.jsonl") as f:
            for line in f:
                if line.strip():
                    d = json.loads(line)
                    ref[int(d["i"])] = list(d["tokens"])
        res["identical_share"] = sum(ref.get(i) == tokens[i] for i in range(n)) / n
    if a.dump_tokens:
        with open(a.dump_tokens, "w") as f:
            for i in range(n):
                f.write(json.dumps({"i": i, "tokens": tokens[i]}) + "\n")
    print(json.dumps(res))


if __name__ == "__main__":
    main()
