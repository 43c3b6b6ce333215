#!/usr/bin/env bash
# Issue #29, item 3: the shippable form of the critic trained by `run.sh NAME`: `aigen critic
# shrink` keeps the word pieces of the REVERIE training instructions and of the object names,
# in half precision, and the shrunk critic is evaluated as run.sh evaluates the full one
# (experiments/critic/NAME-shrunk/).
#   AIGEN_DATA=../shared/data bash experiments/critic/shrink.sh NAME
set -euo pipefail
cd "$(dirname "$0")/../.."
: "${AIGEN_DATA:?set AIGEN_DATA}"
AIGEN=${AIGEN:-target/release/aigen}
RUNS=${RUNS:-experiments/runs}
name=${1:?name}
small=$RUNS/critic-$name-shrunk
out=experiments/critic/$name-shrunk
mkdir -p "$out"
if [ ! -d "$small" ]; then
  "$AIGEN" critic shrink --model "$RUNS/critic-$name/best" --half --data-root "$AIGEN_DATA" \
    --texts "$AIGEN_DATA/REVERIE/data_v2/REVERIE_train.json" --out "$small" | tee "$out/shrink.txt"
fi
ls -l "$small/model.safetensors" | awk '{print $5}' > "$out/weights_bytes"
for split in val_seen val_unseen; do
  "$AIGEN" critic eval --model "$small" --split "$AIGEN_DATA/REVERIE/REVERIE_$split.json" \
    --data-root "$AIGEN_DATA" --out "$out/${split}_eval.json" > /dev/null
done
python3 experiments/critic/table.py "$out"
