"""Writes a shipped speaker's model card (README.md) and card.json from its training run.

Usage: python3 card.py NAME RUN OUTDIR MODEL CHECK_SPLIT
  NAME         reverie-benchmark | reverie-known-goal | r2r
  RUN          the run directory (log.jsonl, config.toml, train_seconds, loadavg.txt, check50/)
  OUTDIR       experiments/speakers/NAME (summary.json, *_eval.json, path_pooled_*_eval.json)
  MODEL        models/<model name> (model.safetensors, tokenizer.json, train_config.toml)
  CHECK_SPLIT  the split of the 50-item check, relative to the data root

card.json holds what the test `crates/aigen-cli/tests/shipped_models.rs` checks: the weights'
SHA-256 and the scores of the first 50 val_unseen items. Standard library only.
"""
import hashlib
import json
import os
import re
import sys
import tomllib

name, run, outdir, model, check_split = sys.argv[1:6]
dataset = "r2r" if name == "r2r" else "reverie"
setting = {"reverie-benchmark": "benchmark", "reverie-known-goal": "known_goal"}.get(name)
cfg = tomllib.load(open(os.path.join(run, "config.toml"), "rb"))
summary = json.load(open(os.path.join(outdir, "summary.json")))
log = [json.loads(l) for l in open(os.path.join(run, "log.jsonl"))]
evals = [r for r in log if r.get("event") == "eval"]
steps = [r for r in log if r.get("stage") == "mle" and "loss" in r]
last_step = max(r["step"] for r in log if r.get("stage") == "mle")
best = max(evals, key=lambda r: r["val_CIDEr"])
train_seconds = float(open(os.path.join(run, "train_seconds")).read())
examples = {"reverie": 10290, "r2r": 14039}[dataset]
epochs = last_step * cfg["mle"]["batch_size"] / examples

loads = []
if os.path.exists(os.path.join(run, "loadavg.txt")):
    for line in open(os.path.join(run, "loadavg.txt")):
        parts = line.split()
        loads.append(float(parts[1]))
load_text = (f"1-minute load average sampled every 30 s: mean {sum(loads) / len(loads):.2f}, "
             f"max {max(loads):.2f}" if loads else "load not recorded")

weights = os.path.join(model, "model.safetensors")
sha = hashlib.sha256(open(weights, "rb").read()).hexdigest()
size_mb = os.path.getsize(weights) / 1e6

check = json.load(open(os.path.join(run, "check50", "eval.json")))
# Native metrics only: METEOR needs the jar's data, which a fresh machine may not have.
check_scores = {k: v["corpus"] for k, v in check["metrics"].items()
                if v.get("status") == "available" and k not in ("METEOR", "SPICE")}
card = {
    "name": os.path.basename(model),
    "dataset": dataset,
    "setting": setting,
    "weights_sha256": sha,
    "check": {
        "split": check_split,
        "first_items": 50,
        "decoding": "aigen generate defaults: greedy, --no-repeat-ngram 3, --max-new-tokens 60",
        "scores": check_scores,
    },
}
json.dump(card, open(os.path.join(model, "card.json"), "w"), indent=1, sort_keys=True)
open(os.path.join(model, "card.json"), "a").write("\n")


def row(label, ev, human=None):
    m = ev["metrics"]
    g = lambda k: f"{m[k]['corpus']:.3f}" if m.get(k, {}).get("status") == "available" else "-"
    d = ev["diversity"]
    return (f"| {label} | {g('Bleu_1')} | {g('Bleu_4')} | {g('METEOR')} | {g('ROUGE_L')} | "
            f"{g('CIDEr')} | {d['mean_length']:.1f} | {d['distinct_unigrams']} | {d['div2']:.3f} |")


rows = []
for split in ["val_seen", "val_unseen"]:
    ev = json.load(open(os.path.join(outdir, f"{split}_eval.json")))
    grouping = "id" if dataset == "reverie" else "path_id"
    rows.append(row(f"{split}, references by `{grouping}`", ev))
    pooled = os.path.join(outdir, f"path_pooled_{split}_eval.json")
    if os.path.exists(pooled):
        rows.append(row(f"{split}, references pooled by `path_id`", json.load(open(pooled))))

curve = " | ".join(f"{r['step']}: {r['val_CIDEr']:.3f}" for r in evals)
title = {
    "reverie-benchmark": "REVERIE speaker, benchmark setting (the paper's task)",
    "reverie-known-goal": "REVERIE speaker, known-goal setting (augmentation)",
    "r2r": "R2R speaker",
}[name]
told = {
    "reverie-benchmark": "It is **not** told the target object: the prompt lists the final panorama's objects "
    "(nearest the final heading first, then larger boxes) and each step's frontal-view objects, as a detector "
    "would, and the model picks the one to name. This is the paper's task; its numbers stand beside the paper's.",
    "reverie-known-goal": "It is told the target object's name (first in the prompt), then the per-step and "
    "final-panorama objects: the right speaker for augmentation, where the goal of a sampled path is known "
    "(`aigen sample-paths`). Its numbers are *not* comparable with the paper's benchmark numbers.",
    "r2r": "R2R has no target object: the prompt lists the objects of REVERIE's boxes in each step's frontal "
    "view and in the final panorama.",
}[name]
split_files = {
    "reverie": ("REVERIE/data_v2/REVERIE_train.json (10,290 instructions)",
                "REVERIE/data_v2/REVERIE_val_seen.json (501 items)",
                "REVERIE v1 val_seen (515 items) and val_unseen (1,328 items)"),
    "r2r": ("R2R/R2R_train.json (14,039 instructions)", "R2R/R2R_val_seen.json (340 paths)",
            "R2R val_seen (340 paths) and val_unseen (783 paths)"),
}[dataset]
g, d = cfg["generator"], cfg["mle"]
heldout = cfg.get("data", {}).get("selection") == "heldout_scans"
if heldout:
    # The trainer's own count (its first message, kept in RUN.train.log by experiments/lib.sh): the
    # training file without the eight held-out scans.
    said = re.search(r"\((\d+) examples\)", open(run.rstrip("/") + ".train.log").read())
    examples = int(said.group(1))
    epochs = last_step * cfg["mle"]["batch_size"] / examples
    train_text = "`" + split_files[0].split(" (")[0] + f"` without the held-out scans ({examples:,} instructions)"
    selection_text = ("the training file's records of eight held-out training scans "
                      "(`data.selection = \"heldout_scans\"`, `aigen_data::selection`)")
else:
    train_text, selection_text = f"`{split_files[0]}`", f"`{split_files[1]}`"
stopping = (f"early stopping after {d['early_stopping_patience']} evaluations without a better CIDEr-D"
            if d.get("early_stopping_patience") else "no early stopping")
keys = [f"`mle.{k} = {d[k]}`" for k in ("object_substitution", "object_dropout", "label_smoothing") if d.get(k)]
if g.get("copy"):
    keys.append("`generator.copy = true` (a pointer-generator head over the prompt's object names)")
extra_keys = (", " + ", ".join(keys)) if keys else ""


def grounding_rows():
    out = []
    for split in ["val_seen", "val_unseen"]:
        ev = json.load(open(os.path.join(outdir, f"{split}_eval.json")))
        gr = ev.get("grounding")
        if not gr:
            continue
        for who in ["model", "human"]:
            m = gr[who]
            target = m.get("target") or {}
            named = f"{target['per_item']:.3f}" if target.get("per_item") is not None else "-"
            out.append(f"| {split}, {'this model' if who == 'model' else 'human (one reference against the others)'} | "
                       f"{m['mentions_per_instruction']:.2f} | {m['off_path']['per_mention']:.3f} | "
                       f"{m['recitation']:.3f} | {named} |")
    return out


grounding = grounding_rows()
grounding_text = ("\n## Grounding (`aigen eval --grounding`, references by `id`)\n"
                  "| split | mentions / instr. | off-path (per mention) | recitation | target named |\n"
                  "|---|---:|---:|---:|---:|\n" + "\n".join(grounding) + "\n") if grounding else ""
tok = cfg["tokenizer"]
stopped = "early stopping" if last_step < d["steps"] else "the step budget"
text = f"""# {os.path.basename(model)}: {title}

A trained aigen generator for `aigen generate`: a GPT-2 decoder ({g['layers']} layers x {g['hidden']}, {g['heads']}
heads, {tok.get('vocab_size', 'GPT-2')}-entry byte-level BPE trained on the training instructions) prompted with object
names from REVERIE's `BBoxes.json` and the trajectory geometry of the Matterport3D graphs (no images:
none are public). {told}

```sh
aigen generate --model {model} --input ../shared/data/{check_split} --data-root ../shared/data --out gen.jsonl --explain
```

Files: `model.safetensors` (generator weights, f32, {size_mb:.1f} MB), `aigen_generator.json`, `tokenizer.json`,
`train_config.toml` (the resolved training configuration: prompts are built from it), `card.json`
(what the test checks). No discriminator: this speaker is trained by MLE only.

SHA-256 of `model.safetensors`: `{sha}`

## Data and configuration
- Training: {train_text}; model selection by CIDEr-D on {selection_text}; reported on
  {split_files[2]}.
- `experiments/speakers/{name}.toml`: preset `cpu`, setting `{setting or 'n/a'}`, batch {d['batch_size']}, Adam lr {d['lr']}
  (warm-up {d['warmup_steps']}, linear decay to {d['min_lr_ratio']} x lr at step {d['steps']}), seed {cfg['seed']}, {cfg['threads']} libtorch threads,
  evaluation every {cfg['eval']['every']} steps, {stopping}{extra_keys}.

## Training
{last_step} MLE steps ({epochs:.1f} epochs; ended by {stopped}); best validation CIDEr-D {best['val_CIDEr']:.3f} at step
{best['step']} (this model). Wall-clock {train_seconds / 60:.1f} min on the 2-core CPU sandbox (no GPU), one job
at a time; {load_text}.{(' ' + os.environ['CARD_LOAD_NOTE']) if os.environ.get('CARD_LOAD_NOTE') else ''}

Validation CIDEr-D by step: {curve}

## Metrics
Greedy decoding with `aigen generate`'s defaults (`--no-repeat-ngram 3`), seed 0; BLEU, ROUGE-L and CIDEr-D
bit-exact with pycocoevalcap 1.2 (METEOR where the jar's data is installed, else `-`).

| split | BLEU-1 | BLEU-4 | METEOR | ROUGE-L | CIDEr-D | length | unigrams | Div-2 |
|---|---:|---:|---:|---:|---:|---:|---:|---:|
{chr(10).join(rows)}

{grounding_text}
Check (the test in `crates/aigen-cli/tests/shipped_models.rs`): the first 50 items of `{check_split}`,
{', '.join(f'{k} {v:.6f}' for k, v in sorted(check_scores.items()))}.

## Reproduce
```sh
cargo build --release -p aigen-cli
AIGEN_DATA=../shared/data bash experiments/speakers/run.sh {name}
```
Training is a function of seed, configuration and thread count alone (resuming is bit-exact, a
tested property); what was checked of repeat runs from scratch is in `docs/results.md`.
"""
open(os.path.join(model, "README.md"), "w").write(text)
print(f"wrote {model}/README.md and card.json (weights {sha})")
