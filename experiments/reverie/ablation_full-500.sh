#!/usr/bin/env bash
# REVERIE ablations' reference row: the full model at the ablations' budget. Same configuration,
# seed and data as main.sh, stopped after ${STOP_AFTER:-500} MLE steps: step for step the first
# 500 steps of main.sh's run (training is a pure function of seed, stage and step), so its
# best/ after the step-500 evaluation is this model. Predictions land in
# experiments/reverie/ablations/full-500/.
#   AIGEN_DATA=../shared/data bash experiments/reverie/ablation_full-500.sh
cd "$(dirname "$0")/../.."
source experiments/lib.sh
R=$AIGEN_DATA/REVERIE
export STOP_AFTER=${STOP_AFTER:-500}
run_experiment reverie full-500 experiments/reverie/ablations/full-500 "$R/data_v2/REVERIE_train.json" \
    --config experiments/reverie/ablation.toml --seed "${SEED:-0}"  "$@" -- \
    val_seen="$R/REVERIE_val_seen.json" val_unseen="$R/REVERIE_val_unseen.json"
