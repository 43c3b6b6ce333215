#!/usr/bin/env bash
# REVERIE ablations' reference row: the full model at the ablations' budget. Same configuration,
# seed and data as main.sh, stopped after ${STOP_AFTER:-1000} MLE steps: step for step the first
# 1,000 steps of main.sh's run (training is a pure function of seed, stage and step), so its
# best/ after the step-1000 evaluation is this model. Predictions land in
# experiments/reverie/ablations/full-1000/.
#   AIGEN_DATA=../shared/data bash experiments/reverie/ablation_full-1000.sh
cd "$(dirname "$0")/../.."
source experiments/lib.sh
R=$AIGEN_DATA/REVERIE
export STOP_AFTER=${STOP_AFTER:-1000}
run_experiment reverie full-1000 experiments/reverie/ablations/full-1000 "$R/data_v2/REVERIE_train.json" \
    --config experiments/reverie/cpu.toml --seed "${SEED:-0}"  "$@" -- \
    val_seen="$R/REVERIE_val_seen.json" val_unseen="$R/REVERIE_val_unseen.json"
