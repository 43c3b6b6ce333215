#!/usr/bin/env bash
# REVERIE, full model (objects per step + final panorama, geometry, adversarial stage), `cpu`
# preset, seed 0: train on data_v2 train, select on data_v2 val_seen, report on v1 val_seen and
# val_unseen with references grouped by REVERIE `id`. Predictions land in experiments/reverie/.
#   AIGEN_DATA=../shared/data bash experiments/reverie/main.sh
cd "$(dirname "$0")/../.."
source experiments/lib.sh
R=$AIGEN_DATA/REVERIE
run_experiment reverie main experiments/reverie "$R/data_v2/REVERIE_train.json" \
    --config experiments/reverie/cpu.toml --seed "${SEED:-0}" "$@" -- \
    val_seen="$R/REVERIE_val_seen.json" val_unseen="$R/REVERIE_val_unseen.json"
