#!/usr/bin/env bash
# Issue 39 screens of the new forms (fdcac8b): seed 10, 50k real steps, 1000-step episodes,
# on mbpge-plus-nr5, one at a time, one torch thread.
set -e
cd "$(dirname "$0")"
S="../../../.venv/bin/mbpge train --horizon 1000 --seed 10 --steps 50000 --eval-every 5000 --out runs --threads 1 --no-progress --algo mbpge-plus-nr5"
$S --task HalfCheetah --label nr5-upd4 --set updates_per_iteration=4
$S --task HalfCheetah --label nr5-img20k --set imagined_steps=20000
$S --task Hopper --label nr5-refit2k --set model_refit_every=2000
$S --task Hopper --label nr5-refit2k-img20k --set model_refit_every=2000 imagined_steps=20000
$S --task HalfCheetah --label nr5-upd4-img20k --set updates_per_iteration=4 imagined_steps=20000
