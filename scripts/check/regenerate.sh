#!/usr/bin/env bash
# Outputs unchanged: regenerates committed predictions with the current binary and compares
# them byte for byte.
# - the shipped speakers' greedy val_unseen predictions (experiments/speakers/<name>/), made as
#   experiments/lib.sh makes them (`generate` greedy, seed 0, 60 tokens, then `export`);
# - with FOLLOWER=1, the REVERIE baseline follower (experiments/follower/reverie.toml, seed 0)
#   trained again from scratch and walked on val_unseen, against
#   experiments/follower/reverie/baseline/val_unseen_preds.json: training and inference both.
#   AIGEN_DATA=../shared/data bash scripts/check/regenerate.sh
# Prints one line per file (same / DIFFERENT) and exits 1 if any differs. Work in $WORK
# (default a temporary directory).
set -euo pipefail
cd "$(dirname "$0")/../.."
: "${AIGEN_DATA:?set AIGEN_DATA}"
AIGEN=${AIGEN:-target/release/aigen}
WORK=${WORK:-$(mktemp -d)}
mkdir -p "$WORK"
status=0
same() {  # same COMMITTED REGENERATED
    if cmp -s "$1" "$2"; then echo "same       $1"; else echo "DIFFERENT  $1"; status=1; fi
}
R=$AIGEN_DATA/REVERIE
for spec in r2r-speaker:r2r:R2R/R2R_val_unseen.json \
            reverie-speaker:reverie-benchmark:REVERIE/REVERIE_val_unseen.json \
            reverie-speaker-known-goal:reverie-known-goal:REVERIE/REVERIE_val_unseen.json \
            reverie-speaker-two-stage:reverie-two-stage:REVERIE/REVERIE_val_unseen.json; do
    IFS=: read -r model dir split <<< "$spec"
    "$AIGEN" generate --model "models/$model" --input "$AIGEN_DATA/$split" --data-root "$AIGEN_DATA" \
        --out "$WORK/$model.jsonl" --strategy greedy --seed 0 --max-new-tokens 60 2> "$WORK/$model.log"
    "$AIGEN" export --input "$WORK/$model.jsonl" --format predictions --out "$WORK/$model.json" \
        2>> "$WORK/$model.log"
    same "experiments/speakers/$dir/val_unseen_predictions.json" "$WORK/$model.json"
done
if [ "${FOLLOWER:-0}" = 1 ]; then
    export OMP_NUM_THREADS=1  # as experiments/follower/run.sh trained and walked it
    run=$WORK/follower-baseline
    [ -d "$run/final" ] || "$AIGEN" follower train --config experiments/follower/reverie.toml \
        --seed 0 --out "$run" 2> "$run.log"
    "$AIGEN" follower run --model "$run/best" --input "$R/data_v2/REVERIE_val_unseen.json" \
        --data-root "$AIGEN_DATA" --out "$WORK/follower.json" 2>> "$run.log"
    same experiments/follower/reverie/baseline/val_unseen_preds.json "$WORK/follower.json"
fi
exit $status
