#!/usr/bin/env bash
# The MLE training step, aigen against PyTorch + transformers, in one run (#17 item 5): paper size
# (GPT-2 12 x 768, vocabulary 50257, batch 6, prefix 48 + instruction 40) and cpu size (4 x 256,
# vocabulary 2000, batch 32, prefix 24 + instruction 24: the shipped speakers' shapes), one and two
# libtorch threads, aigen and PyTorch alternating, twice each. Median step time of each run.
#
#   scripts/bench/train_bench.sh [OUT.jsonl]
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)
out=${1:-train_bench.jsonl}
aigen=${AIGEN_BIN:-$root/target/release/aigen}
# The HF side runs in the pinned model venv unless AIGEN_BENCH_PYTHON names another python; the
# default is only built (once, several GB) when the variable is unset.
py=${AIGEN_BENCH_PYTHON:-$("$root/scripts/dev.sh" venv model)}
: >"$out"
main() {
  local paper=(--steps 5)
  local cpu=(--layers 4 --hidden 256 --heads 4 --vocab 2000 --batch 32 --prefix 24 --text 24 --steps 20)
  python3 -c "import json,os; print(json.dumps({'note': 'start', 'load': os.getloadavg()}))" | tee -a "$out"
  for size in paper cpu; do
    local -n args=$size
    for threads in 1 2; do
      for round in 1 2; do
        "$aigen" bench train --threads "$threads" "${args[@]}" | tee -a "$out"
        "$py" "$root/scripts/bench/train_step_hf.py" --threads "$threads" "${args[@]}" | tee -a "$out"
      done
    done
  done
  python3 -c "import json,os; print(json.dumps({'note': 'end', 'load': os.getloadavg()}))" | tee -a "$out"
}
main
