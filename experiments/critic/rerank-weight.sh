#!/usr/bin/env bash
# Issue #29, item 3: reranking beam search's n-best list at equal decoding cost by the critic
# *and* the generator (`aigen generate --lm-weight W`: the key is ln(critic score) + W x the
# hypothesis's length-normalised log-probability; W = 0 is the critic alone, as in rerank.sh).
# W is chosen on the selection split (the 428 REVERIE data_v2 training records of the eight
# held-out training scans, `aigen_data::selection`, which neither the speaker nor the critic
# trained on), by CIDEr-D; then REVERIE v1 val_unseen is decoded once with the chosen W.
#   AIGEN_DATA=../shared/data bash experiments/critic/rerank-weight.sh
# Optional: SPEAKER (models/reverie-speaker-known-goal), CRITIC (models/reverie-critic-minilm),
# K (5), WEIGHTS ("3 10 30 100"), OUT (experiments/critic/rerank-weight), AIGEN
# (target/release/aigen), NO_BEAM=1 (leave out the beam-only rows, the same for every critic).
set -euo pipefail
cd "$(dirname "$0")/../.."
: "${AIGEN_DATA:?set AIGEN_DATA}"
AIGEN=${AIGEN:-target/release/aigen}
SPEAKER=${SPEAKER:-models/reverie-speaker-known-goal}
CRITIC=${CRITIC:-models/reverie-critic-minilm}
K=${K:-5}
WEIGHTS=${WEIGHTS:-3 10 30 100}
out=${OUT:-experiments/critic/rerank-weight}
mkdir -p "$out"
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
train=$AIGEN_DATA/REVERIE/data_v2/REVERIE_train.json
val=$AIGEN_DATA/REVERIE/REVERIE_val_unseen.json
selection=$tmp/selection.json
# The selection scans: the first eight training scans in SHA-256 order of their ids.
python3 experiments/selection.py "$train" "$selection" 428
run() {
  local split=$1 name=$2; shift 2
  local file=$selection
  [ "$split" = val_unseen ] && file=$val
  local t0; t0=$(date +%s.%N)
  "$AIGEN" generate --model "$SPEAKER" --input "$file" --data-root "$AIGEN_DATA" \
    --out "$tmp/$split-$name.jsonl" --seed 0 --max-new-tokens 60 --strategy beam \
    --beam-width "$K" "$@" > /dev/null
  local t1; t1=$(date +%s.%N)
  "$AIGEN" export --input "$tmp/$split-$name.jsonl" --format predictions \
    --out "$out/$split-${name}_predictions.json" > /dev/null
  # Grounding on val_unseen only: 7 selection records name a target the object table does not
  # list at their goal, which the grounding measures refuse (the choice is by CIDEr-D alone).
  local grounding=()
  [ "$split" = val_unseen ] && grounding=(--grounding --data-root "$AIGEN_DATA")
  "$AIGEN" eval --refs "$file" --preds "$out/$split-${name}_predictions.json" --train "$train" \
    --metrics cider_d "${grounding[@]}" --json "$tmp/$split-$name-eval.json" > /dev/null
  python3 - "$tmp/$split-$name-eval.json" "$split" "$name" "$t0" "$t1" "$*" "$(cut -d' ' -f1 /proc/loadavg)" >> "$out/rows.jsonl" <<'PY'
import json, sys
r = json.load(open(sys.argv[1]))
row = {"split": sys.argv[2], "name": sys.argv[3], "flags": sys.argv[6],
       "cider_d": r["metrics"]["CIDEr"]["corpus"]}
if "grounding" in r:
    g = r["grounding"]["model"]
    row.update({"off_path": g["off_path"]["per_mention"], "recitation": g["recitation"],
                "target_named": g["target"]["per_item"], "mentions": g["mentions_per_instruction"]})
row.update({"generate_seconds": round(float(sys.argv[5]) - float(sys.argv[4]), 1),
            "load_1min": float(sys.argv[7])})
print(json.dumps(row))
PY
}
rm -f "$out/rows.jsonl"
[ "${NO_BEAM:-0}" = 1 ] || run selection beam
run selection critic --candidates "$K" --critic "$CRITIC"
for w in $WEIGHTS; do
  run selection "w$w" --candidates "$K" --critic "$CRITIC" --lm-weight "$w"
done
# The weight with the best selection CIDEr-D (the first of equals), then val_unseen once.
best=$(python3 - "$out/rows.jsonl" <<'PY'
import json, sys
rows = [json.loads(l) for l in open(sys.argv[1]) if json.loads(l)["name"].startswith("w")]
print(max(rows, key=lambda r: r["cider_d"])["name"][1:])
PY
)
echo "chosen on the selection split: --lm-weight $best"
[ "${NO_BEAM:-0}" = 1 ] || run val_unseen beam
run val_unseen critic --candidates "$K" --critic "$CRITIC"
run val_unseen "w$best" --candidates "$K" --critic "$CRITIC" --lm-weight "$best"
cat "$out/rows.jsonl"
