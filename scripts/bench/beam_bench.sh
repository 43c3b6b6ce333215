#!/usr/bin/env bash
# Beam search in `aigen generate`, two binaries side by side on the same inputs (one at a time,
# alternating), with byte comparison of their outputs. Each line: one JSON record (wall time
# and peak RSS from /usr/bin/time, load average before the run). Run it on a quiet machine.
#
#   AIGEN_DATA=../shared/data scripts/bench/beam_bench.sh OLD_BIN NEW_BIN [OUT.jsonl] [PAPER_MODEL]
#
# cpu size: the shipped known-goal speaker on all of REVERIE val_unseen (1,328), beam 4, batch
# 16 and 64 items. paper size (optional): PAPER_MODEL = a model directory of the paper preset
# (e.g. `aigen train --preset paper --dataset reverie --mle-steps 1 --no-adversarial`), on the
# first PAPER_ITEMS (default 48) trajectories, batch 16.
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)
data=${AIGEN_DATA:?set AIGEN_DATA to a directory laid out like ../shared/data}
old=${1:?old binary}
new=${2:?new binary}
out=${3:-beam_bench.jsonl}
paper=${4:-}
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
: >"$out"
split=$data/REVERIE/REVERIE_val_unseen.json

run() { # label model input batch
  local label=$1 model=$2 input=$3 batch=$4 name bin
  for name in old new; do
    bin=$old
    [ "$name" = new ] && bin=$new
    local load dest="$work/$label-$batch-$name.jsonl"
    load=$(cut -d' ' -f1 /proc/loadavg)
    /usr/bin/time -f "%e %M" -o "$work/time" "$bin" generate --log warn --model "$model" \
      --input "$input" --data-root "$data" --out "$dest" --strategy beam --beam-width 4 \
      --batch-size "$batch" >/dev/null
    read -r wall rss <"$work/time"
    python3 -c "import json,sys; print(json.dumps({'size': sys.argv[1], 'binary': sys.argv[2], 'batch': int(sys.argv[3]), 'items': sum(1 for _ in open(sys.argv[4])), 'wall_s': float(sys.argv[5]), 'peak_rss_mb': int(sys.argv[6]) // 1024, 'load_before': float(sys.argv[7])}))" \
      "$label" "$name" "$batch" "$dest" "$wall" "$rss" "$load" | tee -a "$out"
  done
  if cmp -s "$work/$label-$batch-old.jsonl" "$work/$label-$batch-new.jsonl"; then same=true; else same=false; fi
  echo "{\"size\": \"$label\", \"batch\": $batch, \"outputs_identical\": $same}" | tee -a "$out"
}

for b in 16 64; do run cpu "$root/models/reverie-speaker-known-goal" "$split" "$b"; done
if [ -n "$paper" ]; then
  python3 -c "import json,sys; json.dump(json.load(open(sys.argv[1]))[:int(sys.argv[3])], open(sys.argv[2], 'w'))" \
    "$split" "$work/paper-items.json" "${PAPER_ITEMS:-48}"
  run paper "$paper" "$work/paper-items.json" 16
fi
