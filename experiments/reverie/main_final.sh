#!/usr/bin/env bash
# REVERIE, main.sh's run evaluated at the end of its adversarial stage (`final/`) instead of at
# its best validation CIDEr (`best/`, which here is the last MLE checkpoint): what the 150
# adversarial steps change, greedy decoding. Predictions land in experiments/reverie/adversarial-final/.
#   AIGEN_DATA=../shared/data bash experiments/reverie/main_final.sh
cd "$(dirname "$0")/../.."
source experiments/lib.sh
R=$AIGEN_DATA/REVERIE
export MODEL=final TAG=-final
run_experiment reverie main experiments/reverie/adversarial-final "$R/data_v2/REVERIE_train.json" \
    --config experiments/reverie/cpu.toml --seed "${SEED:-0}" "$@" -- \
    val_seen="$R/REVERIE_val_seen.json" val_unseen="$R/REVERIE_val_unseen.json"
