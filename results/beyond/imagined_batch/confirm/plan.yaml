# Issue 50's second confirmation: the form the imagined-batch screen chose, committed before its
# first run (docs/plans.md). Run with
#   mbpge confirm results/beyond/imagined_batch/confirm/plan.yaml --workers 2 [--tasks T]
# The form: the screen's arm by the rule in ../README.md ("How the form is chosen"), written
# before the screen's returns: s64000 (`--algo mbpge-plus-wide`), the largest smallest ratio over
# the three tasks of its 100k mean (2 seeds) to our PPO's on the base (3 seeds): 1.01 (Hopper
# 1035 / 1026; HalfCheetah 2970 / 2855 1.04, Walker2d 843 / 676 1.25); next s16000, 0.97
# (HalfCheetah). Its gradient cosine logged (`ppo.log_grad_cosine`, logging only).
# SB3 SAC is re-run beside the form's seed 20 on each task, for the cost goal within one batch;
# its returns for the other goals are issue 39's committed runs of seeds 20-24, and our PPO's
# are the base confirmation's (../../base/confirm/): the tests are unpaired.
study: mbpge-plus-wide against SB3 SAC and our PPO on its long-episode base at 1000-step episodes, 100k real steps
compared:
  - label: mbpge-plus-wide
    algo: mbpge-plus-wide
    set: {ppo.log_grad_cosine: true, imagined_steps: 64000, ppo.n_minibatches: 32, updates_per_1k_real: 0.5,
          real_steps_min: 2000, start_window: 20000, ppo.norm_reward: true, ppo.init_std: 0.135}
  - {label: sb3-sac, algo: sb3-sac, seeds: [20]}
tasks: [Hopper, Walker2d, HalfCheetah]
horizon: 1000
steps: 100000
eval_every: 5000
seeds: [20, 21, 22, 23, 24]
screen_seeds: [10, 11]
marks: [25000, 50000, 75000, 100000]
reused:
  sb3-sac: results/beyond/model_use/confirm/runs (seeds 20-24, issue 39's confirmation; the returns)
  ppo: results/beyond/base/confirm/runs (seeds 20-24, our PPO on the long-episode base)
statistics: >-
  Per task and method, the periodic evaluation's return (10 episodes of the mean action) at
  each mark over the 5 seeds: the IQM and the mean, each with rliable's 95% stratified
  bootstrap CI (percentile, 2000 resamples, generator seed 0), as `mbpge plot runs
  --evaluations` prints them. SB3 SAC's and our PPO's returns are the reused runs (the tests
  are unpaired). Per task at 100k: rliable's probability of improvement of the form over SB3
  SAC with its 95% CI and SciPy's exact two-sided permutation p (all 252 splits). Across the
  tasks: the IQM of score / published MBPO at 100k with rliable's stratified bootstrap CI.
  Cost: training seconds per 10k real steps (evaluations excluded), the form's seed-20 run
  against SB3 SAC's seed-20 run of this plan, side by side in one batch per task on one CPU.
goals:
  - name: floor
    reading: "IQM at 100k >= 0.7 x the published MBPO row (2320 / 2430 / 6687) on every task"
  - name: over SB3 SAC
    reading: "P(mbpge-plus-wide > sb3-sac) at 100k >= 0.75 on every task, its 95% CI's lower end above 0.5 (SB3 SAC: issue 39's seeds 20-24)"
  - name: never below our PPO
    reading: "the IQM at each mark (25k, 50k, 75k, 100k) >= our PPO's IQM at that mark on every task (our PPO on the base: ../../base/confirm/runs)"
  - name: cost
    reading: "seconds per 10k real steps of the form's seed-20 run <= SB3 SAC's seed-20 run of this plan on every task (one batch, one CPU)"
  - name: moonshot
    reading: "IQM at 100k >= DHMBPO's published 3399 / 6457 / 9878 on every task"
  - name: step
    reading: "the IQM over the three tasks of score / published MBPO at 100k >= 0.5"
runs: runs
