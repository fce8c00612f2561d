#!/usr/bin/env bash
# Issue 50, the exploited task's screen: mbpge-plus-wide with one ensemble member per imagined
# trajectory (member_rollouts) against the imagined-batch screen's s64000 runs, which are
# mbpge-plus-wide's config (../imagined_batch/runs/*/s64000/). 1000-step episodes, 100k real
# steps, evaluation every 5k (10 episodes of the mean action); HalfCheetah on seeds 10 and 11,
# Hopper and Walker2d on seed 10; one torch thread a run, two at a time; from a clean worktree
# (/work/exp2, PYTHONPATH), so every run records a clean commit.
set -e
cd "$(dirname "$0")"
S="env PYTHONPATH=/work/exp2/src ../../../.venv/bin/mbpge train --algo mbpge-plus-wide --horizon 1000 --steps 100000 --eval-every 5000 --out runs --threads 1 --no-progress"
ARM="--label s64000-members --set member_rollouts=true ppo.log_grad_cosine=true"
jobs() {
  echo "$S --task HalfCheetah --seed 10 $ARM"
  echo "$S --task HalfCheetah --seed 11 $ARM"
  echo "$S --task Hopper --seed 10 $ARM"
  echo "$S --task Walker2d --seed 10 $ARM"
}
jobs | xargs -P 2 -I{} sh -c '{} > /dev/null 2>&1 || echo "FAILED: {}"'
