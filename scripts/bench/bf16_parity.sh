#!/usr/bin/env bash
# bf16 against f32 inference, measured on the shipped speakers (#17 item 3): greedy instructions
# for every val_unseen trajectory with `aigen generate --dtype f32` and `--dtype bf16`, the share
# that come out identical and the CIDEr-D of each (`aigen eval`, the model card's grouping).
#
#   AIGEN_DATA=../shared/data scripts/bench/bf16_parity.sh [WORK_DIR]
#
# Prints one JSON line per model. f32 stays the default of `aigen generate` where the CIDEr-D
# difference exceeds 0.005 on any model.
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)
data=${AIGEN_DATA:?set AIGEN_DATA to a directory laid out like ../shared/data}
work=${1:-$(mktemp -d)}
aigen=${AIGEN_BIN:-$root/target/release/aigen}
threads=${THREADS:-2}
mkdir -p "$work"
main() {
  for spec in "reverie-speaker-known-goal REVERIE/REVERIE_val_unseen.json known_goal" \
              "reverie-speaker REVERIE/REVERIE_val_unseen.json benchmark" \
              "r2r-speaker R2R/R2R_val_unseen.json r2r"; do
    set -- $spec
    local model=$1 split=$data/$2 setting=$3
    for dtype in f32 bf16; do
      rm -rf "$work/$model-$dtype.jsonl"*
      OMP_NUM_THREADS=$threads "$aigen" generate --model "$root/models/$model" --input "$split" \
        --data-root "$data" --dtype "$dtype" --out "$work/$model-$dtype.jsonl" 2>/dev/null
      "$aigen" export --input "$work/$model-$dtype.jsonl" --format predictions \
        --out "$work/$model-$dtype.preds.json" >/dev/null 2>&1
      "$aigen" eval --refs "$split" --preds "$work/$model-$dtype.preds.json" \
        --metrics bleu,rouge_l,cider_d --json "$work/$model-$dtype.eval.json" >/dev/null 2>&1
    done
    python3 - "$work" "$model" "$setting" <<'PY'
import json, sys
work, model, setting = sys.argv[1:]
def lines(d):
    return [json.loads(l)["instruction"] for l in open(f"{work}/{model}-{d}.jsonl")]
def cider(d):
    r = json.load(open(f"{work}/{model}-{d}.eval.json"))
    return r["metrics"]["CIDEr"]["corpus"]
a, b = lines("f32"), lines("bf16")
same = sum(x == y for x, y in zip(a, b)) / len(a)
cf, cb = cider("f32"), cider("bf16")
print(json.dumps({"model": model, "setting": setting, "items": len(a), "identical_share": same,
                  "cider_d_f32": cf, "cider_d_bf16": cb, "cider_d_diff": cb - cf}))
PY
  done
}
main
