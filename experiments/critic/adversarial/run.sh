#!/usr/bin/env bash
# Issue #29, item 4: the adversarial stage on the trained critic.
#   AIGEN_DATA=../shared/data bash experiments/critic/adversarial/run.sh speaker-coco   # the MLE speaker (first)
#   AIGEN_DATA=../shared/data bash experiments/critic/adversarial/run.sh a1-critic      # the stage
#   AIGEN_DATA=../shared/data bash experiments/critic/adversarial/run.sh c1-ce-only     # its control
#   SEED=1 AIGEN_DATA=../shared/data bash experiments/critic/adversarial/run.sh a1-critic   # another seed
# trains $RUNS/adv-NAME from NAME.toml beside this script (resumable), records wall-clock time and
# the load average every 30 s, and writes NAME/summary.json (validation curve with D's ROC-AUC
# at every evaluation, per-step diagnostics of the first and last 50 steps) and NAME/log.jsonl.
# SEED=N (N > 0) trains the same configuration with `--seed N` into adv-NAME-sN and NAME-sN/
# (seed 0, the configuration's own, keeps the plain names).
set -euo pipefail
cd "$(dirname "$0")/../../.."
main() {
    local name=${1:?name}
    : "${AIGEN_DATA:?set AIGEN_DATA to the data root (laid out like ../shared/data)}"
    local aigen=${AIGEN:-target/release/aigen} runs=${RUNS:-experiments/runs}
    local here=experiments/critic/adversarial
    local seed=${SEED:-0} tag=$name
    [ "$seed" != 0 ] && tag=$name-s$seed
    local run=$runs/adv-$tag out=$here/$tag
    mkdir -p "$runs" "$out"
    (while sleep 30; do echo "$(date +%s) $(cat /proc/loadavg)"; done) >> "$out/loadavg.txt" &
    sampler=$!
    trap 'kill ${sampler:-} 2>/dev/null || true' EXIT
    if [ ! -f "$run/trained" ]; then
        local resume=()
        [ -f "$run/config.toml" ] && resume=(--resume)
        local t0 load0
        t0=$(date +%s)
        load0=$(cut -d' ' -f1-3 /proc/loadavg)
        "$aigen" train --config "$here/$name.toml" --data-root "$AIGEN_DATA" --out "$run" --seed "$seed" "${resume[@]}"
        echo "{\"seconds\": $(( $(date +%s) - t0 )), \"load_start\": \"$load0\", \"load_end\": \"$(cut -d' ' -f1-3 /proc/loadavg)\"}" > "$run/train_time.json"
        touch "$run/trained"
    fi
    cp "$run/log.jsonl" "$out/log.jsonl"
    cp "$run/train_time.json" "$out/train_time.json"
    if grep -q '"adversarial_step"' "$run/log.jsonl"; then
        python3 experiments/reverie/adversarial/summarize.py "$run" > "$out/summary.json"
        echo "== $tag: $(python3 -c 'import json,sys; s=json.load(open(sys.argv[1])); print(s["headline"])' "$out/summary.json")"
    fi
}
main "$@"
