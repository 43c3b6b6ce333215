#!/usr/bin/env bash
# R2R, full model (REVERIE's object boxes per step + final panorama, geometry, adversarial
# stage), experiments/r2r/cpu.toml, seed 0: train on R2R train, select on val_seen, report on
# val_seen and val_unseen with references grouped by `path_id`. Predictions land in
# experiments/r2r/.
#   AIGEN_DATA=../shared/data bash experiments/r2r/main.sh
cd "$(dirname "$0")/../.."
source experiments/lib.sh
R=$AIGEN_DATA/R2R
export MAX_NEW_TOKENS=${MAX_NEW_TOKENS:-100}
run_experiment r2r main experiments/r2r "$R/R2R_train.json" \
    --config experiments/r2r/cpu.toml --seed "${SEED:-0}" "$@" -- \
    val_seen="$R/R2R_val_seen.json" val_unseen="$R/R2R_val_unseen.json"
