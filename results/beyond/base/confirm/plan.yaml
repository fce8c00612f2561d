# Issue 50's first confirmation: our PPO on its long-episode base against SB3 PPO, committed
# before its first run (docs/plans.md). Run with
#   mbpge confirm results/beyond/base/confirm/plan.yaml --workers 2
# The base: the choice of the base screens (../README.md, rounds 1-3 on seeds 10-12) by the
# largest smallest ratio over the three tasks of its 100k mean to SB3 PPO's 5-seed mean
# (2312 / 804 / 480, seeds 20-24): obs_norm, norm_reward, init_std 0.135, t_min 1000, gamma
# 0.995, 1.23 (HalfCheetah 2855, Hopper 1036, Walker2d 677); the next, the same with gamma
# 0.999, 1.00. `--algo ppo` at 1000-step episodes runs it (the default profile's long-episode
# base, algorithms/ppo.py LONG_EPISODE_PPO); the `set` below only makes the check explicit.
# SB3 PPO is re-run beside it (the same seeds as issue 39's committed runs), so that the cost
# goal compares runs of one batch on one CPU.
study: our PPO on its long-episode base against SB3 PPO (rl-baselines3-zoo's values) at 1000-step episodes, 100k real steps
compared:
  - label: ppo
    algo: ppo
    set: {obs_norm: true, norm_reward: true, init_std: 0.135, t_min: 1000, gamma: 0.995}
  - {label: sb3-ppo, algo: sb3-ppo}
tasks: [Hopper, Walker2d, HalfCheetah]
horizon: 1000
steps: 100000
eval_every: 5000
seeds: [20, 21, 22, 23, 24]
screen_seeds: [10, 11, 12]
marks: [25000, 50000, 75000, 100000]
statistics: >-
  Per task and method, the periodic evaluation's return (10 episodes of the mean action) at
  each mark over the 5 seeds: the IQM and the mean, each with rliable's 95% stratified
  bootstrap CI (percentile, 2000 resamples, generator seed 0), as `mbpge plot runs
  --evaluations` prints them. Per task at 100k: rliable's probability of improvement of ppo
  over sb3-ppo with its 95% CI and SciPy's exact two-sided permutation p (all 252 splits).
  Cost: training seconds per 10k real steps (evaluations excluded) from each run's own log,
  mean over the seeds; the two methods of a seed run side by side in one batch, on one CPU.
goals:
  - name: level
    reading: "ppo's IQM at 100k >= sb3-ppo's IQM at 100k on every task (both from these 5 seeds)"
  - name: cost
    reading: "ppo's mean seconds per 10k real steps <= sb3-ppo's on every task (same batches, same CPU)"
runs: runs
