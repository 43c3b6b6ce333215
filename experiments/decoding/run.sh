#!/usr/bin/env bash
# Issue #40 item 3, decoding against degeneration, with a shipped speaker as it is (no training):
# greedy, beam, nucleus sampling, and sampling with K candidates chosen by minimum Bayes risk
# (`--mbr`) or by the critic (`--critic`, with and without the generator's weight). Each is
# decoded on the selection split (the 428 REVERIE data_v2 training records of the eight held-out
# training scans, `aigen_data::selection`, which neither the speaker nor the critic trained on)
# and on REVERIE v1 val_unseen, then scored with `aigen eval` (CIDEr-D, the text block and, on
# val_unseen, grounding). Choices are made on the selection rows; val_unseen is the report.
#   AIGEN_DATA=../shared/data bash experiments/decoding/run.sh
# DATASET=r2r decodes R2R instead (SPEAKER=models/r2r-speaker; its selection split is the R2R
# training records of the same eight scans, val_unseen R2R's; the REVERIE critic has no R2R rows).
# Optional: SPEAKER (models/reverie-speaker-known-goal), CRITIC (models/reverie-critic-minilm),
# K (8), OUT (experiments/decoding/<speaker's name>), AIGEN (target/release/aigen), ONLY (names
# of the decodings to run, space-separated; default all), EVAL=0 (decode only; a later run
# finds the finished decodings, `aigen generate` resuming them, and scores them). Decodings and
# reports go to WORK (default OUT/work, not committed); the predictions, rows.jsonl and
# table.md to OUT.
set -euo pipefail
cd "$(dirname "$0")/../.."
: "${AIGEN_DATA:?set AIGEN_DATA}"
AIGEN=${AIGEN:-target/release/aigen}
SPEAKER=${SPEAKER:-models/reverie-speaker-known-goal}
CRITIC=${CRITIC:-models/reverie-critic-minilm}
K=${K:-8}
out=${OUT:-experiments/decoding/$(basename "$SPEAKER")}
mkdir -p "$out"
work=${WORK:-$out/work}
mkdir -p "$work"
dataset=${DATASET:-reverie}
case $dataset in
  reverie) train=$AIGEN_DATA/REVERIE/data_v2/REVERIE_train.json
           val=$AIGEN_DATA/REVERIE/REVERIE_val_unseen.json ;;
  r2r) train=$AIGEN_DATA/R2R/R2R_train.json
       val=$AIGEN_DATA/R2R/R2R_val_unseen.json ;;
  *) echo "DATASET must be reverie or r2r, not $dataset" >&2; exit 2 ;;
esac
selection=$work/selection.json
expected=()
[ "$dataset" = reverie ] && expected=(428)
python3 experiments/selection.py "$train" "$selection" "${expected[@]}"
sample=(--strategy sample --top-p 0.9 --temperature 1.0)
declare -A flags=(
  [greedy]="--strategy greedy"
  [beam4]="--strategy beam --beam-width 4"
  [sample]="${sample[*]}"
  [sample-mbr$K]="${sample[*]} --candidates $K --mbr"
  [sample-critic$K]="${sample[*]} --candidates $K --critic $CRITIC"
  [sample-critic-lm$K]="${sample[*]} --candidates $K --critic $CRITIC --lm-weight 10"
  [sample-t0.7-mbr$K]="--strategy sample --top-p 1.0 --temperature 0.7 --candidates $K --mbr"
)
names=${ONLY:-greedy beam4 sample sample-mbr$K sample-t0.7-mbr$K sample-critic$K sample-critic-lm$K}
run() {
  local split=$1 name=$2
  local file=$selection
  [ "$split" = val_unseen ] && file=$val
  local preds=$out/$split-${name}_predictions.json
  local t0 t1 load
  load=$(cut -d' ' -f1 /proc/loadavg)
  t0=$(date +%s.%N)
  # shellcheck disable=SC2086 # one word per flag
  "$AIGEN" generate --model "$SPEAKER" --input "$file" --data-root "$AIGEN_DATA" \
    --out "$work/$split-$name.jsonl" --seed 0 --max-new-tokens 60 ${flags[$name]} > /dev/null
  t1=$(date +%s.%N)
  "$AIGEN" export --input "$work/$split-$name.jsonl" --format predictions --out "$preds" > /dev/null
  [ "${EVAL:-1}" = 0 ] && return
  # Grounding on val_unseen only: 7 selection records name a target the object table does not
  # list at their goal, which the grounding measures refuse; the text block's name-dependent
  # rows then know English words only there.
  local grounding=()
  [ "$split" = val_unseen ] && grounding=(--grounding --data-root "$AIGEN_DATA")
  "$AIGEN" eval --refs "$file" --preds "$preds" --train "$train" --metrics cider_d \
    "${grounding[@]}" --json "$work/$split-$name-eval.json" > "$work/$split-$name-eval.txt"
  python3 experiments/decoding/row.py "$work/$split-$name-eval.json" "$split" "$name" \
    "${flags[$name]}" "$t0" "$t1" "$load" >> "$out/rows.jsonl"
}
: > "$out/rows.jsonl"
for name in $names; do
  for split in selection val_unseen; do
    echo "== $split $name: ${flags[$name]}" >&2
    run "$split" "$name"
  done
done
[ "${EVAL:-1}" = 0 ] && exit 0
python3 experiments/decoding/table.py "$out/rows.jsonl" > "$out/table.md"
cat "$out/table.md"
