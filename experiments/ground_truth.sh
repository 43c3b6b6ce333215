#!/usr/bin/env bash
# The ground truth's own diversity on each report split, measured like the models': one human
# instruction per item (the first), scored by `aigen eval` (metrics against all references,
# itself included, are meaningless here; only the diversity block is used).
#   AIGEN_DATA=../shared/data bash experiments/ground_truth.sh
cd "$(dirname "$0")/.."
set -euo pipefail
: "${AIGEN_DATA:?set AIGEN_DATA}"
AIGEN=${AIGEN:-target/release/aigen}
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
for spec in reverie:REVERIE/REVERIE_val_seen.json:val_seen reverie:REVERIE/REVERIE_val_unseen.json:val_unseen \
    r2r:R2R/R2R_val_seen.json:val_seen r2r:R2R/R2R_val_unseen.json:val_unseen; do
    IFS=: read -r dataset file split <<< "$spec"
    train=$AIGEN_DATA/REVERIE/data_v2/REVERIE_train.json
    [ "$dataset" = r2r ] && train=$AIGEN_DATA/R2R/R2R_train.json
    key=id
    [ "$dataset" = r2r ] && key=path_id
    python3 - "$AIGEN_DATA/$file" "$key" "$tmp/preds.json" <<'PY'
import json, sys
items = json.load(open(sys.argv[1]))
json.dump([{"id": str(it[sys.argv[2]]), "instruction": it["instructions"][0]} for it in items],
          open(sys.argv[3], "w"))
PY
    "$AIGEN" eval --refs "$AIGEN_DATA/$file" --preds "$tmp/preds.json" --train "$train" \
        --metrics bleu --json "$tmp/eval.json" > /dev/null
    python3 - "$tmp/eval.json" "experiments/$dataset/gt_${split}_eval.json" <<'PY'
import json, sys
r = json.load(open(sys.argv[1]))
json.dump({"diversity": r["diversity"]}, open(sys.argv[2], "w"), indent=1, sort_keys=True)
PY
    echo "wrote experiments/$dataset/gt_${split}_eval.json"
done
