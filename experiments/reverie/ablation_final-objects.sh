#!/usr/bin/env bash
# REVERIE ablation: object names from the final panorama only (no per-step objects). Same configuration, seed and data as main.sh,
# stopped after ${STOP_AFTER:-500} MLE steps (the budget every ablation gets; compare with the
# full model's validation at the same step in its log.jsonl). Predictions land in
# experiments/reverie/ablations/final-objects/.
#   AIGEN_DATA=../shared/data bash experiments/reverie/ablation_final-objects.sh
cd "$(dirname "$0")/../.."
source experiments/lib.sh
R=$AIGEN_DATA/REVERIE
export STOP_AFTER=${STOP_AFTER:-500}
run_experiment reverie final-objects experiments/reverie/ablations/final-objects "$R/data_v2/REVERIE_train.json" \
    --config experiments/reverie/ablation-final-objects.toml --seed "${SEED:-0}"  "$@" -- \
    val_seen="$R/REVERIE_val_seen.json" val_unseen="$R/REVERIE_val_unseen.json"
