#!/usr/bin/env bash
# REVERIE, main.sh's model decoded by nucleus sampling (top-p 0.9, per-item seeds from seed 0)
# instead of greedy: the diversity/accuracy trade-off. Needs main.sh's run (trains it if absent).
# Predictions land in experiments/reverie/sampling/.
#   AIGEN_DATA=../shared/data bash experiments/reverie/main_sampling.sh
cd "$(dirname "$0")/../.."
source experiments/lib.sh
R=$AIGEN_DATA/REVERIE
export DECODE="--strategy sample --top-p 0.9 --seed 0" TAG=-sample-p09
run_experiment reverie main experiments/reverie/sampling "$R/data_v2/REVERIE_train.json" \
    --config experiments/reverie/cpu.toml --seed "${SEED:-0}" "$@" -- \
    val_seen="$R/REVERIE_val_seen.json" val_unseen="$R/REVERIE_val_unseen.json"
