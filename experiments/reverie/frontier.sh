#!/usr/bin/env bash
# The quality-diversity frontier of issue #15 for one model, on one decoding grid:
#   bash experiments/reverie/frontier.sh NAME MODEL_DIR
# greedy; sampling at T in {0.5, 0.7, 1.0}; top-p in {0.8, 0.9, 0.95} (T = 1). Quality: CIDEr-D
# and mean length on REVERIE v1 val_unseen (refs by id), 3 seeds per sampled setting. Diversity
# (the paper's protocol): instructions for the REVERIE data_v2 *training* trajectories, %novel
# against the training instructions, distinct unigrams/bigrams, Div-1, Div-2: greedy on all 4,071
# trajectories, and every setting (greedy included) on a fixed subset of 509 (every 8th item,
# `train_sub`; 2 cores cannot decode the full split 30 times per model), 3 seeds; per-item
# self-BLEU-4 over 5 samples on the subset. Every file lands in $RUNS/frontier/NAME/ (resumable: finished files
# are kept); the greedy predictions are copied to experiments/reverie/frontier/NAME/greedy/ and
# the table rows to experiments/reverie/frontier/NAME/points.json (see frontier_collect.py).
set -euo pipefail

main() {
    local name=$1 model=$2
    : "${AIGEN_DATA:?set AIGEN_DATA to the data root (laid out like ../shared/data)}"
    local aigen=${AIGEN:-target/release/aigen} runs=${RUNS:-experiments/runs}
    local R=$AIGEN_DATA/REVERIE
    local val=$R/REVERIE_val_unseen.json train=$R/data_v2/REVERIE_train.json
    local work=$runs/frontier/$name out=experiments/reverie/frontier/$name
    local sub=$runs/frontier/train_sub.json
    mkdir -p "$work" "$out/greedy"
    [ -f "$sub" ] || python3 experiments/reverie/frontier_collect.py subset "$train" "$sub"
    local t0 load0
    t0=$(date +%s)
    load0=$(cut -d' ' -f1-3 /proc/loadavg)
    # FRONTIER_SETTINGS="greedy" gives a model's greedy point alone (to choose which to sweep).
    local settings=(${FRONTIER_SETTINGS:-greedy t0.5 t0.7 t1.0 p0.8 p0.9 p0.95})
    for s in "${settings[@]}"; do
        local flags
        case $s in
            greedy) flags=(--strategy greedy) ;;
            t*) flags=(--strategy sample --temperature "${s#t}") ;;
            p*) flags=(--strategy sample --top-p "${s#p}") ;;
        esac
        local splits=(val_unseen train_sub)
        [ "$s" = greedy ] && splits=(val_unseen train train_sub)
        for split in "${splits[@]}"; do
            local file=$val seeds=(0 1 2)
            [ "$split" = train ] && file=$train
            [ "$split" = train_sub ] && file=$sub && seeds=(0 1 2 3 4)
            [ "$s" = greedy ] && seeds=(0)
            for seed in "${seeds[@]}"; do
                local base=$work/$s/$split-$seed
                mkdir -p "$work/$s"
                if [ ! -f "$base.eval.json" ]; then
                    "$aigen" generate --model "$model" --input "$file" --out "$base.jsonl" \
                        "${flags[@]}" --seed "$seed" --max-new-tokens 60 --log warn
                    "$aigen" export --input "$base.jsonl" --format predictions --out "$base.preds.json" --log warn
                    local metrics=cider_d
                    [ "$split" != val_unseen ] && metrics=bleu
                    "$aigen" eval --refs "$file" --preds "$base.preds.json" --train "$train" \
                        --metrics "$metrics" --json "$base.eval.tmp" --log warn >/dev/null
                    mv "$base.eval.tmp" "$base.eval.json"
                    rm -rf "$base.jsonl" "$base.jsonl.shards" "$base.jsonl.provenance.json"
                fi
            done
        done
        if [ "$s" != greedy ] && [ ! -f "$work/$s/self_bleu.json" ]; then
            python3 experiments/reverie/frontier_collect.py self-bleu-refs "$work/$s"
            for i in 0 1 2 3 4; do
                "$aigen" eval --refs "$work/$s/others-$i.json" --preds "$work/$s/train_sub-$i.preds.json" \
                    --grouping id --metrics bleu --json "$work/$s/self-$i.json" --log warn >/dev/null
            done
            python3 experiments/reverie/frontier_collect.py self-bleu "$work/$s"
        fi
    done
    cp "$work/greedy/val_unseen-0.preds.json" "$out/greedy/val_unseen_predictions.json"
    cp "$work/greedy/train-0.preds.json" "$out/greedy/train_predictions.json"
    echo "{\"seconds\": $(( $(date +%s) - t0 )), \"load_start\": \"$load0\", \"load_end\": \"$(cut -d' ' -f1-3 /proc/loadavg)\"}" > "$work/time.json"
    python3 experiments/reverie/frontier_collect.py points "$work" "$model" > "$out/points.json"
    echo "== $name: $out/points.json"
}

main "$@"
