#!/usr/bin/env bash
# Issue #16: do our instructions help a navigator? For REVERIE (data_v2) and R2R: a follower
# trained on the human instructions only (baseline), and on human + N generated instructions
# for paths sampled on the *training* scans (N = 10K, 50K greedy; 10K top-p 0.9 sampled, the
# same 10K paths),
# 3 seeds each; val_unseen scored by `aigen nav-eval`. Then the navigation-grounded score of
# every speaker (scripts in this directory's grounded.sh).
#
# Environment: AIGEN_DATA (data root), AIGEN (binary, default target/release/aigen), WORK
# (generated files and run directories, default experiments/runs/follower, not committed),
# JOBS (runs at a time, default 2: one libtorch thread each), SEEDS (default "0 1 2"),
# DATASETS (default "reverie r2r"), VARIANTS (default "aug10k aug50k aug10k-sampled"),
# SPEAKER (the REVERIE speaker directory, default models/reverie-speaker-known-goal), TAG (a
# suffix for the generated files and the augmented runs, so two speakers share one WORK and one
# set of baselines), GREEDY_PATHS (how many paths get greedy instructions, default 50000),
# SUMMARY (where summarize.py writes, default experiments/follower).
# Every step skips what is already finished, so the script can be rerun after an interruption.
set -euo pipefail

main() {
    cd "$(dirname "$0")/../.."
    : "${AIGEN_DATA:?set AIGEN_DATA to the data root (laid out like ../shared/data)}"
    export AIGEN=${AIGEN:-target/release/aigen} WORK=${WORK:-experiments/runs/follower}
    export OMP_NUM_THREADS=1
    local jobs=${JOBS:-2} seeds=${SEEDS:-0 1 2} datasets=${DATASETS:-reverie r2r}
    local variants=${VARIANTS:-aug10k aug50k aug10k-sampled}
    mkdir -p "$WORK"
    prepare_paths
    # The generation jobs and the baselines need nothing from each other: run them together.
    {
        for d in $datasets; do for dec in greedy sampled; do echo "generate $d $dec"; done; done
        for d in $datasets; do for s in $seeds; do echo "train $d baseline $s"; done; done
    } | xargs -P "$jobs" -L 1 bash experiments/follower/run.sh step
    {
        for s in $seeds; do
            for d in $datasets; do
                for v in $variants; do echo "train $d $v $s"; done
            done
        done
    } | xargs -P "$jobs" -L 1 bash experiments/follower/run.sh step
    python3 experiments/follower/summarize.py "$WORK" "${SUMMARY:-experiments/follower}"
}

# 50K paths per dataset on the training scans (REVERIE-like: 3-6 hops; R2R: 4-7 hops),
# shuffled with a fixed seed so that the first 10K are a sample of every scan.
prepare_paths() {
    for d in reverie r2r; do
        local out="$WORK/${d}_paths50k.jsonl"
        [ -f "$out" ] && continue
        local split=REVERIE/data_v2/REVERIE_train.json hops=(--min-hops 3 --max-hops 6)
        [ "$d" = r2r ] && split=R2R/R2R_train.json hops=(--min-hops 4 --max-hops 7)
        local scans=()
        while read -r s; do scans+=(--scans "$s"); done < <(python3 -c "import json,sys; print('\n'.join(sorted({x['scan'] for x in json.load(open(sys.argv[1]))})))" "$AIGEN_DATA/$split")
        "$AIGEN" sample-paths --connectivity "$AIGEN_DATA/Matterport3D/connectivity" \
            --objects "$AIGEN_DATA/REVERIE/BBoxes.json" --out "$WORK/${d}_all.jsonl" \
            --per-scan 1100 "${hops[@]}" --seed 0 "${scans[@]}"
        python3 -c "
import random, sys
lines = open(sys.argv[1]).read().splitlines()
random.Random(0).shuffle(lines)
open(sys.argv[2] + '.tmp', 'w').write('\n'.join(lines[:50000]) + '\n')
" "$WORK/${d}_all.jsonl" "$out"
        mv "$out.tmp" "$out"
    done
}

# The greedy instructions of DATASET for speaker TAG: the first GREEDY_PATHS paths.
greedy_file() {
    local n=${GREEDY_PATHS:-50000}
    echo "$WORK/${1}_gen$((n / 1000))k_greedy$2.jsonl"
}

# step generate DATASET greedy|sampled | step train DATASET VARIANT SEED
step() {
    local what=$1 d=$2 tag=${TAG:-}
    local speaker=${SPEAKER:-models/reverie-speaker-known-goal}
    [ "$d" = r2r ] && speaker=models/r2r-speaker
    case "$what" in
    generate)
        # Greedy for all 50K paths (or the first GREEDY_PATHS); sampled (about 3x slower per
        # item here) for the first 10K.
        local dec=$3 out input="$WORK/${d}_paths50k.jsonl" flags=()
        out=$(greedy_file "$d" "$tag")
        if [ "$dec" = greedy ] && [ "${GREEDY_PATHS:-50000}" != 50000 ]; then
            input="$WORK/${d}_paths${GREEDY_PATHS}.jsonl"
            head -n "$GREEDY_PATHS" "$WORK/${d}_paths50k.jsonl" > "$input"
        fi
        if [ "$dec" = sampled ]; then
            flags=(--strategy sample --top-p 0.9 --seed 0)
            out="$WORK/${d}_gen10k_sampled$tag.jsonl" input="$WORK/${d}_paths10k.jsonl"
            head -n 10000 "$WORK/${d}_paths50k.jsonl" > "$input"
        fi
        [ -f "$out" ] && return 0
        local t0=$SECONDS
        "$AIGEN" generate --model "$speaker" --input "$input" \
            --data-root "$AIGEN_DATA" --out "$out" --batch-size 64 "${flags[@]}" 2> "$out.log"
        echo "{\"seconds\": $((SECONDS - t0)), \"load\": \"$(cut -d' ' -f1-3 /proc/loadavg)\"}" > "$out.time.json"
        ;;
    train)
        local variant=$3 seed=$4 aug=()
        case "$variant" in
        baseline) ;;
        aug10k) aug=(--augment "$(greedy_file "$d" "$tag")" --augment-ratio 0.5 --augment-limit 10000) ;;
        aug50k)
            if [ "${GREEDY_PATHS:-50000}" != 50000 ]; then
                echo "aug50k needs GREEDY_PATHS=50000 (it is $GREEDY_PATHS)" >&2
                return 2
            fi
            aug=(--augment "$(greedy_file "$d" "$tag")" --augment-ratio 0.5)
            ;;
        aug10k-sampled) aug=(--augment "$WORK/${d}_gen10k_sampled$tag.jsonl" --augment-ratio 0.5) ;;
        *) echo "unknown variant $variant" >&2; return 2 ;;
        esac
        [ "$variant" = baseline ] && tag=
        local run="$WORK/$d-$variant$tag-s$seed" split=REVERIE/data_v2/REVERIE_val_unseen.json
        [ "$d" = r2r ] && split=R2R/R2R_val_unseen.json
        [ -f "$run/val_unseen_eval.json" ] && return 0
        local t0=$SECONDS resume=()
        [ -f "$run/config.toml" ] && resume=(--resume)
        if [ ! -d "$run/final" ]; then
            "$AIGEN" follower train --config "experiments/follower/$d.toml" --seed "$seed" \
                --out "$run" "${resume[@]}" "${aug[@]}" 2> "$run.log"
        fi
        echo "{\"seconds\": $((SECONDS - t0)), \"load\": \"$(cut -d' ' -f1-3 /proc/loadavg)\"}" > "$run/train_time.json"
        "$AIGEN" follower run --model "$run/best" --input "$AIGEN_DATA/$split" \
            --data-root "$AIGEN_DATA" --out "$run/val_unseen_preds.json"
        "$AIGEN" nav-eval "$run/val_unseen_preds.json" --split "$AIGEN_DATA/$split" \
            --data-root "$AIGEN_DATA" --json "$run/val_unseen_eval.json" > "$run/val_unseen_eval.txt"
        ;;
    esac
}

if [ "${1:-}" = step ]; then
    shift
    step "$@"
else
    main "$@"
fi
