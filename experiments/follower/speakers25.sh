#!/usr/bin/env bash
# Issue #25 item 7: does the grounded known-goal speaker (copy head, object dropout, held-out
# selection; CIDEr-D 0.955 on REVERIE v1 val_unseen) help the follower more than the speaker it
# replaced (0.773)? REVERIE data_v2, as run.sh does it: one set of baselines, then +10K greedy
# and +10K top-p 0.9 instructions of each speaker on the same 10K training-scan paths, 3 seeds.
# The old speaker is taken from git (the commit before it was replaced). R2R is not rerun: its
# shipped speaker did not change. aug50k is left out: at this step budget it did not beat 10K.
#
# Environment: AIGEN_DATA, AIGEN (binary), WORK (default experiments/runs/follower25), JOBS, SEEDS.
# Resumable like run.sh. Writes experiments/follower/speakers25/{summary.json,table.md} and the
# new speaker's seed-0 predictions; the grounded score of its val_unseen outputs
# (grounded-known-goal-new-greedy.*) is `aigen eval --follower` with the seed-0 baseline.
set -euo pipefail
cd "$(dirname "$0")/../.."
: "${AIGEN_DATA:?set AIGEN_DATA to the data root (laid out like ../shared/data)}"
export WORK=${WORK:-experiments/runs/follower25} DATASETS=reverie GREEDY_PATHS=10000
export VARIANTS="aug10k aug10k-sampled" SUMMARY=experiments/follower/speakers25
old=$WORK/old-speaker
if [ ! -f "$old/models/reverie-speaker-known-goal/aigen_generator.json" ]; then
    mkdir -p "$old"
    git archive 17fc6b5^ models/reverie-speaker-known-goal | tar -x -C "$old"
fi
mkdir -p "$SUMMARY"
SPEAKER=$old/models/reverie-speaker-known-goal TAG=-old bash experiments/follower/run.sh
SPEAKER=models/reverie-speaker-known-goal TAG=-new bash experiments/follower/run.sh
# The baseline's and the old speaker's seed-0 predictions are those #16 committed under
# experiments/follower/reverie/ (bit for bit for greedy): only the new speaker's are kept here.
rm -rf "$SUMMARY"/reverie/baseline "$SUMMARY"/reverie/aug10k-old "$SUMMARY"/reverie/aug10k-sampled-old
