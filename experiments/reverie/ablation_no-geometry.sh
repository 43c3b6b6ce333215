#!/usr/bin/env bash
# REVERIE ablation: no per-step geometry (object names only). Same configuration, seed and data as main.sh,
# stopped after ${STOP_AFTER:-500} MLE steps (the budget every ablation gets; compare with the
# full model's validation at the same step in its log.jsonl). Predictions land in
# experiments/reverie/ablations/no-geometry/.
#   AIGEN_DATA=../shared/data bash experiments/reverie/ablation_no-geometry.sh
cd "$(dirname "$0")/../.."
source experiments/lib.sh
R=$AIGEN_DATA/REVERIE
export STOP_AFTER=${STOP_AFTER:-500}
run_experiment reverie no-geometry experiments/reverie/ablations/no-geometry "$R/data_v2/REVERIE_train.json" \
    --config experiments/reverie/ablation.toml --seed "${SEED:-0}" --no-geometry "$@" -- \
    val_seen="$R/REVERIE_val_seen.json" val_unseen="$R/REVERIE_val_unseen.json"
