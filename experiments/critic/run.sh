#!/usr/bin/env bash
# Issue #29, items 1-2: trains the critic of experiments/critic/NAME.toml (resumable) and
# reports its ROC-AUC per negative kind, beside the two rules, on REVERIE v1 val_seen and
# val_unseen (known-goal prompts; each item's first instruction against one negative of each
# kind), or on R2R val_seen / val_unseen for a config whose data.dataset is r2r.
#   AIGEN_DATA=../shared/data bash experiments/critic/run.sh NAME
# Optional: GENERATED_VAL="FILE ..." (generated instructions for the evaluated split's items,
# the `generated` kind); AIGEN (default target/release/aigen); RUNS (default experiments/runs).
set -euo pipefail
cd "$(dirname "$0")/../.."
: "${AIGEN_DATA:?set AIGEN_DATA}"
AIGEN=${AIGEN:-target/release/aigen}
RUNS=${RUNS:-experiments/runs}
name=${1:?name}
cfg=experiments/critic/$name.toml
run=$RUNS/critic-$name
out=experiments/critic/$name
mkdir -p "$out" "$RUNS"
(while sleep 30; do echo "$(date +%s) $(cat /proc/loadavg)"; done) >> "$out/loadavg.txt" &
sampler=$!
trap 'kill $sampler 2>/dev/null || true' EXIT
t0=$(date +%s)
if [ ! -f "$run/trained" ]; then
  resume=(); [ -d "$run/checkpoints" ] && resume=(--resume)
  "$AIGEN" critic train --config "$cfg" --data-root "$AIGEN_DATA" --out "$run" "${resume[@]}"
  touch "$run/trained"
  echo "$(( $(date +%s) - t0 ))" > "$out/train_seconds"
fi
cp "$run/log.jsonl" "$out/log.jsonl"
cp "$run/best/aigen_critic.json" "$out/selection.json"
if grep -q 'dataset = "r2r"' "$cfg"; then
  splits=("val_seen=$AIGEN_DATA/R2R/R2R_val_seen.json" "val_unseen=$AIGEN_DATA/R2R/R2R_val_unseen.json")
else
  splits=("val_seen=$AIGEN_DATA/REVERIE/REVERIE_val_seen.json" "val_unseen=$AIGEN_DATA/REVERIE/REVERIE_val_unseen.json")
fi
for spec in "${splits[@]}"; do
  split=${spec%%=*}; file=${spec#*=}
  gen=()
  if [ "$split" = val_unseen ]; then
    for g in ${GENERATED_VAL:-}; do gen+=(--generated "$g"); done
  fi
  "$AIGEN" critic eval --model "$run/best" --split "$file" --data-root "$AIGEN_DATA" \
    "${gen[@]}" --out "$out/${split}_eval.json" > /dev/null
done
python3 experiments/critic/table.py "$out"
