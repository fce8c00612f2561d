#!/usr/bin/env bash
# Issue 39, sixth batch: updates_per_1k_real 2 (about the update count of 4 per collection on
# HalfCheetah) with branching and sparse refits on all three tasks, and the disagreement cut on
# the best HalfCheetah form; seed 10, one at a time, one torch thread.
set -e
cd "$(dirname "$0")"
S="../../../.venv/bin/mbpge train --horizon 1000 --steps 50000 --eval-every 5000 --out runs --threads 1 --no-progress --algo mbpge-plus-nr5 --seed 10"
F="imagine_start=visited imagine_horizon=100 updates_per_1k_real=2 model_refit_every=2000"
$S --task HalfCheetah --label nr5-v100-u2k-refit2k --set $F
$S --task HalfCheetah --label nr5-v100-upd4-cut90 --set imagine_start=visited imagine_horizon=100 updates_per_iteration=4 imagine_cut_quantile=0.9
$S --task Walker2d --label nr5-v100-u2k-refit2k --set $F
$S --task Hopper --label nr5-v100-u2k-refit2k --set $F
