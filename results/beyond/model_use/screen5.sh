#!/usr/bin/env bash
# Issue 39, fifth batch: one candidate form for all three tasks, from the screens so far:
# branching from visited states (H = 100), updates per 1000 real steps instead of per
# collection, refits every 2000 real steps; seed 10, one at a time, one torch thread.
set -e
cd "$(dirname "$0")"
S="../../../.venv/bin/mbpge train --horizon 1000 --steps 50000 --eval-every 5000 --out runs --threads 1 --no-progress --algo mbpge-plus-nr5 --seed 10"
F="imagine_start=visited imagine_horizon=100 updates_per_1k_real=1 model_refit_every=2000"
$S --task HalfCheetah --label nr5-v100-u1k-refit2k --set $F
$S --task Walker2d --label nr5-v100-u1k-refit2k --set $F
$S --task Hopper --label nr5-v100-u1k-refit2k --set $F
