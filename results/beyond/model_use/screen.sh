#!/usr/bin/env bash
# Issue 39 diagnosis screens: seed 10, 50k real steps, 1000-step episodes, one at a time, one
# torch thread.  The base rows (mbpge-plus-nr5, nr3, nr5-v100, ppo, seed 10) are the committed
# runs of ../standard_screen/runs/ (same code path: the guard replays them bit for bit).
set -e
cd "$(dirname "$0")"
S="../../../.venv/bin/mbpge train --horizon 1000 --seed 10 --steps 50000 --eval-every 5000 --out runs --threads 1 --no-progress"
$S --task HalfCheetah --algo mbpge-plus-nr5 --label nr5-fm4-cap50 --set fict_multiplier=4 fict_per_real_max=50
$S --task Hopper --algo mbpge-plus-nr5 --label nr5-fm4-cap50 --set fict_multiplier=4 fict_per_real_max=50
$S --task Hopper --algo mbpge-plus --label mbpge-plus-nr3 --set n_r=3
