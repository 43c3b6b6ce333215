#!/usr/bin/env bash
# The human leave-one-out row of REVERIE v1: each item's first instruction scored against its
# other instructions (items with two or more), references by `id`, with `aigen eval`.
#   AIGEN_DATA=../shared/data bash experiments/grounded/human_loo.sh
set -euo pipefail
cd "$(dirname "$0")/../.."
: "${AIGEN_DATA:?set AIGEN_DATA}"
EVAL=${AIGEN_EVAL:-target/release/aigen-eval}
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
for split in val_seen val_unseen; do
  python3 - "$AIGEN_DATA/REVERIE/REVERIE_$split.json" "$tmp" <<'PY'
import json, sys
items = [e for e in json.load(open(sys.argv[1])) if len(e["instructions"]) > 1]
json.dump({e["id"]: e["instructions"][1:] for e in items}, open(sys.argv[2] + "/refs.json", "w"))
json.dump({e["id"]: e["instructions"][0] for e in items}, open(sys.argv[2] + "/preds.json", "w"))
PY
  echo "== REVERIE v1 $split, human leave-one-out"
  "$EVAL" --refs "$tmp/refs.json" --preds "$tmp/preds.json" --metrics bleu,meteor,rouge_l,cider_d \
    | grep -E "items|Bleu_1|Bleu_4|METEOR|ROUGE_L|CIDEr"
done
