#!/usr/bin/env bash
# Issue 39, eighth batch: the two candidate forms for all three tasks with a refit every
# iteration (screens 5-7 had sparse refits, and both HalfCheetah pairs fell with them):
# branching from visited states with H = 100 and either updates_per_1k_real 2 (the update count
# scales with real steps, so Hopper's short iterations keep one update) or 4 updates per
# collection. Seed 10, 50k, one torch thread, two at a time (the pairs below).
set -e
cd "$(dirname "$0")"
S="../../../.venv/bin/mbpge train --horizon 1000 --steps 50000 --eval-every 5000 --out runs --threads 1 --no-progress --algo mbpge-plus-nr5 --seed 10"
V="imagine_start=visited imagine_horizon=100"
case "$1" in
  a) $S --task HalfCheetah --label nr5-v100-u2k --set $V updates_per_1k_real=2
     $S --task Walker2d --label nr5-v100-u2k --set $V updates_per_1k_real=2 ;;
  b) $S --task Hopper --label nr5-v100-u2k --set $V updates_per_1k_real=2
     $S --task Hopper --label nr5-v100-upd4 --set $V updates_per_iteration=4 ;;
esac
