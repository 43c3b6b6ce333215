#!/usr/bin/env bash
# Issue #29, item 3: two filters of generated instructions, on the augmentation experiment of
# issue #16 (REVERIE; experiments/follower/run.sh). 10K sampled training-scan paths (the first
# 10K of run.sh's 50K), instructions by the shipped known-goal speaker (top-p 0.9, seed 0)
# scored by the shipped critic on the way (`generate --critic --score`); then
#   srdf:   kept when the human-trained follower (seed 0) retraces the path, nDTW >= 0.9
#           (`aigen follower filter`, SRDF's rule);
#   critic: kept when the critic's score is >= 0.5;
#   union:  kept by either;
# and a follower trained for each pool (and on all 10K) with the recipe and equal compute of
# issue #16 (half of each batch generated), SEEDS (default 0) seeds, scored on val_unseen.
#   AIGEN_DATA=../shared/data bash experiments/critic/filters.sh
# Every file lands in $WORK (default experiments/runs/filters), resumable; the table goes to
# experiments/critic/filters/summary.json.
set -euo pipefail
cd "$(dirname "$0")/../.."
: "${AIGEN_DATA:?set AIGEN_DATA}"
export AIGEN=${AIGEN:-target/release/aigen} OMP_NUM_THREADS=1
WORK=${WORK:-experiments/runs/filters}
out=experiments/critic/filters
mkdir -p "$WORK" "$out"
F=experiments/runs/follower
timed() {  # timed NAME CMD...: runs CMD once (NAME.done marks it), recording seconds and load
    local name=$1; shift
    [ -f "$WORK/$name.done" ] && return 0
    local t0=$SECONDS load0
    load0=$(cut -d' ' -f1-3 /proc/loadavg)
    "$@"
    echo "{\"seconds\": $((SECONDS - t0)), \"load_start\": \"$load0\", \"load_end\": \"$(cut -d' ' -f1-3 /proc/loadavg)\"}" > "$WORK/$name.time.json"
    touch "$WORK/$name.done"
}
paths() {
    local scans=()
    while read -r s; do scans+=(--scans "$s"); done < <(python3 -c "import json,sys; print('\n'.join(sorted({x['scan'] for x in json.load(open(sys.argv[1]))})))" "$AIGEN_DATA/REVERIE/data_v2/REVERIE_train.json")
    "$AIGEN" sample-paths --connectivity "$AIGEN_DATA/Matterport3D/connectivity" \
        --objects "$AIGEN_DATA/REVERIE/BBoxes.json" --out "$WORK/all_paths.jsonl" \
        --per-scan 1100 --min-hops 3 --max-hops 6 --seed 0 "${scans[@]}"
    # run.sh's shuffle, then its first 10K.
    python3 -c "
import random, sys
lines = open(sys.argv[1]).read().splitlines()
random.Random(0).shuffle(lines)
open(sys.argv[2], 'w').write('\n'.join(lines[:50000][:10000]) + '\n')
" "$WORK/all_paths.jsonl" "$WORK/paths10k.jsonl"
}
timed paths paths
timed generate "$AIGEN" generate --model models/reverie-speaker-known-goal --input "$WORK/paths10k.jsonl" \
    --data-root "$AIGEN_DATA" --out "$WORK/gen10k.jsonl" --batch-size 64 --strategy sample --top-p 0.9 \
    --seed 0 --critic models/reverie-critic --score
follower() {  # follower NAME SEED [--augment FILE]
    local name=$1 seed=$2; shift 2
    local run=$WORK/$name-s$seed split=$AIGEN_DATA/REVERIE/data_v2/REVERIE_val_unseen.json
    local resume=()
    [ -f "$run/config.toml" ] && resume=(--resume)
    [ -d "$run/final" ] || "$AIGEN" follower train --config experiments/follower/reverie.toml \
        --seed "$seed" --out "$run" "${resume[@]}" "$@" 2> "$run.log"
    "$AIGEN" follower run --model "$run/best" --input "$split" --data-root "$AIGEN_DATA" \
        --out "$run/val_unseen_preds.json"
    "$AIGEN" nav-eval "$run/val_unseen_preds.json" --split "$split" --data-root "$AIGEN_DATA" \
        --json "$run/val_unseen_eval.json" > /dev/null
}
timed baseline-s0 follower baseline 0
timed srdf "$AIGEN" follower filter --model "$WORK/baseline-s0/best" --input "$WORK/gen10k.jsonl" \
    --data-root "$AIGEN_DATA" --min-ndtw 0.9 --out "$WORK/srdf.jsonl" --scores "$WORK/srdf_checks.jsonl"
python3 - "$WORK" <<'PY'
import json, sys
w = sys.argv[1]
lines = open(f"{w}/gen10k.jsonl").read().splitlines()
srdf = {json.loads(l)["id"] for l in open(f"{w}/srdf.jsonl")}
critic = [l for l in lines if json.loads(l)["score"] >= 0.5]
cids = {json.loads(l)["id"] for l in critic}
open(f"{w}/critic.jsonl", "w").write("\n".join(critic) + "\n")
union = [l for l in lines if json.loads(l)["id"] in srdf | cids]
open(f"{w}/union.jsonl", "w").write("\n".join(union) + "\n")
PY
for seed in ${SEEDS:-0}; do
    [ "$seed" = 0 ] || timed "baseline-s$seed" follower baseline "$seed"
    for pool in all srdf critic union; do
        file=$WORK/$pool.jsonl
        [ "$pool" = all ] && file=$WORK/gen10k.jsonl
        timed "$pool-s$seed" follower "$pool" "$seed" --augment "$file" --augment-ratio 0.5
    done
done
python3 experiments/critic/filters_table.py "$WORK" > "$out/summary.json"
cat "$out/summary.json"
