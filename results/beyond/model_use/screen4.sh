#!/usr/bin/env bash
# Issue 39, fourth batch (after screen3's first runs): branching from visited states with
# H = 100 and 4 updates per collection, the best HalfCheetah screen at 50k, on a second seed and
# on the other tasks; one at a time, one torch thread.
set -e
cd "$(dirname "$0")"
S="../../../.venv/bin/mbpge train --horizon 1000 --steps 50000 --eval-every 5000 --out runs --threads 1 --no-progress --algo mbpge-plus-nr5"
V="imagine_start=visited imagine_horizon=100"
$S --seed 11 --task HalfCheetah --label nr5-v100-upd4 --set $V updates_per_iteration=4
$S --seed 10 --task Walker2d --label nr5-v100-upd4 --set $V updates_per_iteration=4
$S --seed 10 --task Hopper --label nr5-v100-refit2k --set $V model_refit_every=2000
