#!/usr/bin/env bash
# Issue 39, seventh batch (second queue): Walker2d's best screen on seed 11.
set -e
cd "$(dirname "$0")"
S="../../../.venv/bin/mbpge train --horizon 1000 --steps 50000 --eval-every 5000 --out runs --threads 1 --no-progress --algo mbpge-plus-nr5"
$S --seed 11 --task Walker2d --label nr5-upd4-img20k-refit2k --set updates_per_iteration=4 imagined_steps=20000 model_refit_every=2000
$S --seed 11 --task Walker2d --label mbpge-plus-nr5
