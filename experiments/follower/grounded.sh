#!/usr/bin/env bash
# Issue #16: the navigation-grounded score of every speaker in docs/results.md: each writes an
# instruction for every val_unseen path (greedy, and top-p 0.9 sampled), and the baseline
# follower (seed 0 of run.sh, trained on human instructions only) walks them; beside it the
# same follower on the human instructions of the same paths, and the caption metrics.
# REVERIE speakers are scored on REVERIE v1 val_unseen (their report split), R2R's on R2R
# val_unseen. Environment as run.sh; needs run.sh's baseline followers.
set -euo pipefail

main() {
    cd "$(dirname "$0")/../.."
    : "${AIGEN_DATA:?set AIGEN_DATA to the data root (laid out like ../shared/data)}"
    local aigen=${AIGEN:-target/release/aigen} work=${WORK:-experiments/runs/follower}
    export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1}
    local out=experiments/follower/grounded
    mkdir -p "$out" "$work/grounded"
    local speakers=(
        "reverie benchmark models/reverie-speaker"
        "reverie known-goal models/reverie-speaker-known-goal"
        "r2r r2r models/r2r-speaker"
    )
    # The adversarial variants of docs/results.md at the end of their 300 steps (`final/`: their
    # `best/` is the starting speaker itself wherever no evaluation beat it); v7 and v8 were
    # stopped before the end and have no `final/`.
    for v in v0-original v1-straight-through v2-symmetric-length v3-balance v4-matching \
        c0-ce-only; do
        local dir=experiments/runs/reverie-adv-$v/final
        [ -f "$dir/model.safetensors" ] && speakers+=("reverie adv-$v $dir")
    done
    for entry in "${speakers[@]}"; do
        read -r dataset name model <<< "$entry"
        local split=$AIGEN_DATA/REVERIE/REVERIE_val_unseen.json
        [ "$dataset" = r2r ] && split=$AIGEN_DATA/R2R/R2R_val_unseen.json
        for dec in greedy sampled; do
            local gen="$work/grounded/$name-$dec.jsonl" result="$out/$name-$dec.json"
            [ -f "$result" ] && continue
            local flags=()
            [ "$dec" = sampled ] && flags=(--strategy sample --top-p 0.9 --seed 0)
            [ -f "$gen" ] || "$aigen" generate --model "$model" --input "$split" \
                --data-root "$AIGEN_DATA" --out "$gen" --batch-size 64 "${flags[@]}"
            "$aigen" export --input "$gen" --format predictions --out "$gen.predictions.json"
            "$aigen" eval --refs "$split" --preds "$gen.predictions.json" --metrics bleu,rouge_l,cider_d \
                --follower "$work/$dataset-baseline-s0/best" --data-root "$AIGEN_DATA" \
                --json "$result.tmp" > "$out/$name-$dec.txt"
            mv "$result.tmp" "$result"
        done
    done
}

main "$@"
