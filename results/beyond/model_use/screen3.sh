#!/usr/bin/env bash
# Issue 39, third batch (5669153): the combinations the first screens point at, one at a time,
# one torch thread; seed 10 unless named (seed 11 is a second screen seed).
set -e
cd "$(dirname "$0")"
S="../../../.venv/bin/mbpge train --horizon 1000 --steps 50000 --eval-every 5000 --out runs --threads 1 --no-progress --algo mbpge-plus-nr5"
$S --seed 10 --task Hopper --label nr5-upd4-img20k-refit2k --set updates_per_iteration=4 imagined_steps=20000 model_refit_every=2000
$S --seed 10 --task HalfCheetah --label nr5-v100-upd4 --set imagine_start=visited imagine_horizon=100 updates_per_iteration=4
$S --seed 11 --task HalfCheetah --label nr5-upd4-img20k --set updates_per_iteration=4 imagined_steps=20000
$S --seed 11 --task HalfCheetah --label mbpge-plus-nr5
$S --seed 10 --task Walker2d --label mbpge-plus-nr5
$S --seed 10 --task Walker2d --label nr5-upd4-img20k-refit2k --set updates_per_iteration=4 imagined_steps=20000 model_refit_every=2000
