#!/usr/bin/env bash
# Issue 50, base screen round 1: our PPO at Gymnasium's 1000-step episodes, 100k real steps,
# seeds 10-12, evaluation every 5k (10 episodes of the mean action); one torch thread a run,
# two runs at a time. Arms: today's default; observation + return normalisation; that with
# initial std 0.6, 0.35 and 0.135 (the zoo's log_std_init -2).
set -e
cd "$(dirname "$0")"
S="../../../.venv/bin/mbpge train --algo ppo --horizon 1000 --steps 100000 --eval-every 5000 --out runs --threads 1 --no-progress"
N="obs_norm=true norm_reward=true"
jobs() {
  for seed in 10 11 12; do
    for task in HalfCheetah Hopper Walker2d; do
      echo "$S --task $task --seed $seed --label ppo"
      echo "$S --task $task --seed $seed --label ppo-norm --set $N"
      echo "$S --task $task --seed $seed --label ppo-norm-std0.6 --set $N init_std=0.6"
      echo "$S --task $task --seed $seed --label ppo-norm-std0.35 --set $N init_std=0.35"
      echo "$S --task $task --seed $seed --label ppo-norm-std0.135 --set $N init_std=0.135"
    done
  done
}
jobs | xargs -P 2 -I{} sh -c '{} > /dev/null 2>&1 || echo "FAILED: {}"'
