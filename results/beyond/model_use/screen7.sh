#!/usr/bin/env bash
# Issue 39, seventh batch: do sparse refits undo HalfCheetah's gain from 4 updates with more
# imagination (seed 10), and does Walker2d's best screen hold on seed 11? One torch thread.
set -e
cd "$(dirname "$0")"
S="../../../.venv/bin/mbpge train --horizon 1000 --steps 50000 --eval-every 5000 --out runs --threads 1 --no-progress --algo mbpge-plus-nr5"
F="updates_per_iteration=4 imagined_steps=20000 model_refit_every=2000"
$S --seed 10 --task HalfCheetah --label nr5-upd4-img20k-refit2k --set $F
