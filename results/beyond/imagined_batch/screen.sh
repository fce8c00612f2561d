#!/usr/bin/env bash
# Issue 50, the imagined-batch screen: mbpge-plus-branched on PPO's long-episode base, then a
# dose-response of the imagined batch per update at a fixed gradient budget. 1000-step
# episodes, 100k real steps, evaluation every 5k (10 episodes of the mean action); seeds 10 and
# 11 for the doses, seed 10 for the other arms; one torch thread a run, two at a time; from the
# clean worktree /work/exp (PYTHONPATH), so every run records a clean commit.
#
# The fixed budget (every dose arm): 0.5 PPO updates per 1000 real steps, each of 10 epochs of
# 32 minibatches (ppo.n_minibatches), so 160 gradient steps per 1000 real steps (our PPO's
# base makes about 10 x 1000/64 = 156); each iteration collects at least 2000 real steps
# (real_steps_min) and branches from the newest 20k real steps of D (start_window).
set -e
cd "$(dirname "$0")"
S="env PYTHONPATH=/work/exp/src ../../../.venv/bin/mbpge train --algo mbpge-plus-branched --horizon 1000 --steps 100000 --eval-every 5000 --out runs --threads 1 --no-progress"
BASE="$(cat base.txt)"  # PPO's long-episode base as ppo.KEY=VALUE (written by the base screen)
BUDGET="ppo.n_minibatches=32 updates_per_1k_real=0.5 real_steps_min=2000 start_window=20000 ppo.log_grad_cosine=true"
jobs() {
  for task in HalfCheetah Hopper Walker2d; do
    for seed in 10 11; do
      for dose in 4000 16000 64000; do
        echo "$S --task $task --seed $seed --label s$dose --set $BASE $BUDGET imagined_steps=$dose"
      done
    done
    echo "$S --task $task --seed 10 --label on-base --set $BASE real_steps_min=2000 ppo.log_grad_cosine=true"
    echo "$S --task $task --seed 10 --label s16000-ent --set $BASE $BUDGET imagined_steps=16000 ppo.target_entropy=-0.583 ppo.entropy_coef=0.001"
    echo "$S --task $task --seed 10 --label s16000-h20 --set $BASE $BUDGET imagined_steps=16000 imagine_horizon=20"
  done
}
jobs | xargs -P 2 -I{} sh -c '{} > /dev/null 2>&1 || echo "FAILED: {}"'
