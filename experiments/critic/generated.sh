#!/usr/bin/env bash
# Issue #29, item 1: the critic with generated negatives. The shipped known-goal speaker writes
# an instruction for every REVERIE data_v2 training item, greedily and sampled (top-p 0.9, seed
# 0), into experiments/runs/critic-gen/; the shippable critic's recipe is trained with them as
# the `generated` kind (reverie-minilm3-generated.toml) and evaluated as run.sh does, with the
# same speaker's greedy val_unseen instructions as the evaluation's `generated` kind. The
# shipped critic is evaluated on those too, for comparison.
#   AIGEN_DATA=../shared/data bash experiments/critic/generated.sh
set -euo pipefail
cd "$(dirname "$0")/../.."
: "${AIGEN_DATA:?set AIGEN_DATA}"
export AIGEN=${AIGEN:-target/release/aigen}
W=experiments/runs/critic-gen
mkdir -p "$W"
speaker=models/reverie-speaker-known-goal
gen() {  # gen OUT INPUT DECODING...
    local out=$1 input=$2; shift 2
    [ -f "$out" ] || "$AIGEN" generate --model "$speaker" --input "$input" --data-root "$AIGEN_DATA" \
        --out "$out" --batch-size 64 "$@"
}
gen "$W/train_greedy.jsonl" "$AIGEN_DATA/REVERIE/data_v2/REVERIE_train.json" --strategy greedy
gen "$W/train_sample.jsonl" "$AIGEN_DATA/REVERIE/data_v2/REVERIE_train.json" --strategy sample --top-p 0.9 --seed 0
gen "$W/val_unseen_greedy.jsonl" "$AIGEN_DATA/REVERIE/REVERIE_val_unseen.json" --strategy greedy
GENERATED_VAL="$W/val_unseen_greedy.jsonl" bash experiments/critic/run.sh reverie-minilm3-generated
out=experiments/critic/reverie-minilm3-generated
"$AIGEN" critic eval --model models/reverie-critic-minilm --split "$AIGEN_DATA/REVERIE/REVERIE_val_unseen.json" \
    --data-root "$AIGEN_DATA" --generated "$W/val_unseen_greedy.jsonl" --out "$out/shipped_val_unseen_eval.json" > /dev/null
