#!/usr/bin/env bash
# One adversarial variant of issue #15, started from the shipped known-goal MLE speaker:
#   bash experiments/reverie/adversarial/run.sh v1-straight-through
# trains $RUNS/reverie-adv-<name> from experiments/reverie/adversarial/<name>.toml (resuming if
# interrupted), records wall-clock time and load, draws its figures and writes
# experiments/reverie/adversarial/<name>/summary.json (diagnostics by phase, validation curve).
set -euo pipefail

main() {
    local name=$1
    : "${AIGEN_DATA:?set AIGEN_DATA to the data root (laid out like ../shared/data)}"
    local aigen=${AIGEN:-target/release/aigen} runs=${RUNS:-experiments/runs}
    local here=experiments/reverie/adversarial
    local run=$runs/reverie-adv-$name out=$here/$name
    mkdir -p "$runs" "$out"
    if [ ! -f "$run/trained" ]; then
        local resume=()
        [ -f "$run/config.toml" ] && resume=(--resume)
        local t0 load0
        t0=$(date +%s)
        load0=$(cut -d' ' -f1-3 /proc/loadavg)
        "$aigen" train --config "$here/$name.toml" --out "$run" "${resume[@]}"
        echo "{\"seconds\": $(( $(date +%s) - t0 )), \"load_start\": \"$load0\", \"load_end\": \"$(cut -d' ' -f1-3 /proc/loadavg)\"}" > "$run/train_time.json"
        touch "$run/trained"
    fi
    "$aigen" plot "$run" --out "$out/plots" --format png >/dev/null
    cp "$here/$name.toml" "$out/config.toml"
    python3 "$here/summarize.py" "$run" > "$out/summary.json"
    echo "== $name: $(python3 -c 'import json,sys; s=json.load(open(sys.argv[1])); print(s["headline"])' "$out/summary.json")"
}

main "$@"
