#!/usr/bin/env bash
# Issue 50, base screen round 3: round 2's two single changes that raised a task's return
# (t_min 1000: HalfCheetah; gamma 0.995: Hopper and Walker2d) together, with initial std 0.2,
# with t_min 500 and with gamma 0.999, on round 1's best arm (observation and return
# normalisation, std 0.135); same protocol as screen1.sh. Runs from the clean worktree
# /work/exp (PYTHONPATH), so each run records a clean commit.
set -e
cd "$(dirname "$0")"
S="env PYTHONPATH=/work/exp/src ../../../.venv/bin/mbpge train --algo ppo --horizon 1000 --steps 100000 --eval-every 5000 --out runs --threads 1 --no-progress"
B="obs_norm=true norm_reward=true init_std=0.135"
arms=(
  "c-t1000-g0.995 t_min=1000 gamma=0.995"
  "c-t1000-g0.995-std0.2 t_min=1000 gamma=0.995 init_std=0.2"
  "c-t500-g0.995 t_min=500 gamma=0.995"
  "c-t1000-g0.999 t_min=1000 gamma=0.999"
)
. ./arms.sh
