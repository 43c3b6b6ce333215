#!/usr/bin/env bash
# REVERIE ablation: no adversarial stage (MLE only). Same configuration, seed and data as main.sh
# with the adversarial stage switched off: its training is main.sh's MLE stage step for step
# (all randomness is a function of seed, stage and step; the resume test proves bit-exactness),
# so the best MLE checkpoint of main.sh's run is this ablation's model. Predictions land in
# experiments/reverie/ablations/no-adversarial/.
#   AIGEN_DATA=../shared/data bash experiments/reverie/ablation_no-adversarial.sh
cd "$(dirname "$0")/../.."
source experiments/lib.sh
R=$AIGEN_DATA/REVERIE
run_experiment reverie no-adversarial experiments/reverie/ablations/no-adversarial \
    "$R/data_v2/REVERIE_train.json" \
    --config experiments/reverie/cpu.toml --seed "${SEED:-0}" --no-adversarial "$@" -- \
    val_seen="$R/REVERIE_val_seen.json" val_unseen="$R/REVERIE_val_unseen.json"
