#!/usr/bin/env bash
# Issue 50, base screen round 2: one change at a time on round 1's best arm on Hopper and
# HalfCheetah (observation and return normalisation, initial std 0.135), same protocol as
# screen1.sh (1000-step episodes, 100k real steps, seeds 10-12, evaluation every 5k, one torch
# thread a run, two at a time).
set -e
cd "$(dirname "$0")"
S="../../../.venv/bin/mbpge train --algo ppo --horizon 1000 --steps 100000 --eval-every 5000 --out runs --threads 1 --no-progress"
B="obs_norm=true norm_reward=true init_std=0.135"
arms=(
  "b-t1000 t_min=1000"
  "b-kl0.02 target_kl=0.02"
  "b-lam0.99 gae_lambda=0.99"
  "b-g0.995 gamma=0.995"
  "b-ep5 n_epochs=5"
  "b-lr1e-4 lr=0.0001"
  "b-clip0.1 clip_eps=0.1"
  "b-h256 hidden=[256,256]"
  "b-std0.2 init_std=0.2"
  "b-mb32 minibatch_size=32"
)
. ./arms.sh
