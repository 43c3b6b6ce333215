#!/usr/bin/env bash
# Grounding of the committed predictions of the shipped speakers and of the human row
# (`aigen eval --grounding`), REVERIE v1 and R2R val_seen / val_unseen, greedy, references by
# `id` (REVERIE) or `path_id` (R2R). Writes experiments/grounded/shipped.json (the table of
# docs/results.md, "Grounding").
#   AIGEN_DATA=../shared/data bash experiments/grounded/shipped.sh
set -euo pipefail
cd "$(dirname "$0")/../.."
: "${AIGEN_DATA:?set AIGEN_DATA}"
EVAL=${AIGEN_EVAL:-target/release/aigen-eval}
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
for spec in reverie-benchmark:REVERIE reverie-known-goal:REVERIE r2r:R2R; do
  name=${spec%%:*} ds=${spec#*:}
  train=$AIGEN_DATA/REVERIE/data_v2/REVERIE_train.json
  [ "$ds" = R2R ] && train=$AIGEN_DATA/R2R/R2R_train.json
  for split in val_seen val_unseen; do
    "$EVAL" --refs "$AIGEN_DATA/$ds/${ds}_$split.json" \
      --preds "experiments/speakers/$name/${split}_predictions.json" --train "$train" \
      --metrics cider_d --grounding --data-root "$AIGEN_DATA" --json "$tmp/$name-$split.json" > /dev/null
  done
done
python3 - "$tmp" experiments/grounded/shipped.json <<'PY'
import json, os, sys
tmp, out = sys.argv[1], sys.argv[2]
rows = {}
for f in sorted(os.listdir(tmp)):
    r = json.load(open(os.path.join(tmp, f)))
    g = r["grounding"]
    g.pop("per_item")
    g["CIDEr"] = r["metrics"]["CIDEr"]["corpus"]
    rows[f[:-5]] = g
json.dump(rows, open(out, "w"), indent=1, sort_keys=True)
PY
echo "wrote experiments/grounded/shipped.json"
