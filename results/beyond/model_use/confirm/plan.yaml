# Issue 39's confirmation, committed before its first run (docs/plans.md). Run with
#   mbpge confirm results/beyond/model_use/confirm/plan.yaml --workers 2 [--seeds N]
# The form: the screens' choice by the rule in ../README.md ("How the confirmed form is
# chosen"), written before screen8's returns: branched rollouts from visited states (H = 100)
# with 2 policy updates per 1000 real steps on mbpge-plus-nr5, smallest ratio over the three
# tasks to mbpge-plus-nr5 at 50k on seed 10 1.02 (HalfCheetah 751 / 320, Walker2d 470 / 430,
# Hopper 731 / 720), against 0.55 for 4 updates per collection (Hopper 395).
study: mbpge-plus-branched against our PPO, SB3 PPO and SB3 SAC at 1000-step episodes, 100k real steps
compared:
  - label: mbpge-plus-branched
    algo: mbpge-plus-branched
    set: {imagine_start: visited, imagine_horizon: 100, updates_per_1k_real: 2, n_r: 5,
          deterministic_model: true, ratio_scale: real_std}
  - {label: sb3-sac, algo: sb3-sac}
  - {label: ppo, algo: ppo}
  - {label: sb3-ppo, algo: sb3-ppo}
tasks: [Hopper, Walker2d, HalfCheetah]
horizon: 1000
steps: 100000
eval_every: 5000
seeds: [20, 21, 22, 23, 24]
screen_seeds: [10, 11]
marks: [25000, 50000, 75000, 100000]
statistics: >-
  Per task and method, the periodic evaluation's return (10 episodes of the mean action) at
  each mark, over the 5 seeds: the IQM and the mean, each with rliable's 95% stratified
  bootstrap CI (percentile, 2000 resamples, generator seed 0), as `mbpge plot runs
  --evaluations` prints them. Per task, mbpge-plus-branched against each peer at 100k:
  rliable's probability of improvement with its 95% CI and SciPy's exact two-sided permutation
  p (all 252 splits of 5 + 5 seeds). Cost: training seconds per 10k real steps (evaluations
  excluded) from each run's own log, mean over the seeds; the form and SB3 SAC of a seed run
  side by side in one batch, on one CPU.
goals:
  - name: floor
    reading: "IQM at 100k >= 0.7 x the published MBPO row (2320 / 2430 / 6700) on every task"
  - name: model-free level
    reading: "IQM at 100k >= the best published model-free row (2750 / 3250 / 7900) on 2 of 3 tasks"
  - name: moonshot
    reading: "IQM at 100k >= DHMBPO's published 3399 / 6457 / 9878 on every task"
  - name: over SB3 SAC
    reading: "P(mbpge-plus-branched > sb3-sac) at 100k >= 0.75 on every task, its 95% CI's lower end above 0.5"
  - name: never below our PPO
    reading: "the IQM at each mark (25k, 50k, 75k, 100k) >= our PPO's IQM at that mark on every task"
  - name: cost
    reading: "mean seconds per 10k real steps <= SB3 SAC's mean on every task (same batches, same CPU)"
runs: runs
