#!/usr/bin/env bash
# Issue #29, item 3 (first measure): does reranking by the critic help the shipped known-goal
# speaker? REVERIE v1 val_unseen, references by `id`: top-p 0.9 sampling with one candidate
# against the critic's favourite of K, and beam search's best against the critic's favourite of
# its n-best list; CIDEr-D and the grounding measures (`aigen eval --grounding`).
#   AIGEN_DATA=../shared/data bash experiments/critic/rerank.sh
# Optional: SPEAKER (default models/reverie-speaker-known-goal), CRITIC (models/reverie-critic),
# K (5), OUT (experiments/critic/rerank), AIGEN (target/release/aigen).
set -euo pipefail
cd "$(dirname "$0")/../.."
: "${AIGEN_DATA:?set AIGEN_DATA}"
AIGEN=${AIGEN:-target/release/aigen}
SPEAKER=${SPEAKER:-models/reverie-speaker-known-goal}
CRITIC=${CRITIC:-models/reverie-critic}
K=${K:-5}
out=${OUT:-experiments/critic/rerank}
mkdir -p "$out"
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
split=$AIGEN_DATA/REVERIE/REVERIE_val_unseen.json
train=$AIGEN_DATA/REVERIE/data_v2/REVERIE_train.json
run() {
  local name=$1; shift
  local t0; t0=$(date +%s.%N)
  "$AIGEN" generate --model "$SPEAKER" --input "$split" --data-root "$AIGEN_DATA" \
    --out "$tmp/$name.jsonl" --seed 0 --max-new-tokens 60 "$@" > /dev/null
  local t1; t1=$(date +%s.%N)
  "$AIGEN" export --input "$tmp/$name.jsonl" --format predictions --out "$out/${name}_predictions.json" > /dev/null
  "$AIGEN" eval --refs "$split" --preds "$out/${name}_predictions.json" --train "$train" \
    --metrics cider_d --grounding --data-root "$AIGEN_DATA" --json "$tmp/$name-eval.json" > /dev/null
  python3 - "$tmp/$name-eval.json" "$name" "$t0" "$t1" "$*" "$(cut -d' ' -f1 /proc/loadavg)" >> "$out/rows.jsonl" <<'PY'
import json, sys
r = json.load(open(sys.argv[1]))
g = r["grounding"]["model"]
print(json.dumps({"name": sys.argv[2], "flags": sys.argv[5], "cider_d": r["metrics"]["CIDEr"]["corpus"],
                  "off_path": g["off_path"]["per_mention"], "recitation": g["recitation"],
                  "target_named": g["target"]["per_item"], "mentions": g["mentions_per_instruction"],
                  "generate_seconds": round(float(sys.argv[4]) - float(sys.argv[3]), 1), "load_1min": float(sys.argv[6])}))
PY
}
rm -f "$out/rows.jsonl"
run sample1 --strategy sample --top-p 0.9
run sample${K}-critic --strategy sample --top-p 0.9 --candidates "$K" --critic "$CRITIC"
run beam${K} --strategy beam --beam-width "$K"
run beam${K}-critic --strategy beam --beam-width "$K" --candidates "$K" --critic "$CRITIC"
cat "$out/rows.jsonl"
