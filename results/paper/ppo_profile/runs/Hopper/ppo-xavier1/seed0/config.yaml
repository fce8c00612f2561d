algo: ppo
label: ppo-xavier1
task: Hopper
profile: default
obs_dim: 12
seed: 0
device: cpu
horizon: 200
config:
  gamma: 0.99
  gae_lambda: 0.95
  hidden:
  - 128
  - 128
  init_std: 1.0
  init: xavier
  policy_output_scale: 1.0
  bootstrap_at_horizon: true
  t_min: 2048
  n_epochs: 10
  minibatch_size: 64
  lr: 0.0003
  clip_eps: 0.2
  value_coef: 0.5
  entropy_coef: 0.0
  max_grad_norm: 0.5
  normalize_advantages: true
  target_kl: null
steps: 100000
provenance:
  commit: 0d4219de0b2590901668169b1e5b6f659732cbab
  dirty: true
  dirty_files:
  - results/trpo_ablation.md
  - results/trpo_vs_sb3.md
  - results/trpo_vs_sb3_defaults.md
  - results/trpo_vs_sb3_defaults_seeds3-4.csv -> results/raw/trpo_vs_sb3_defaults_seeds3-4.csv
  - results/trpo_vs_sb3_defaults_seeds3-4.md -> results/raw/trpo_vs_sb3_defaults_seeds3-4.md
  - results/trpo_vs_sb3_matched_kl.md
  - results/trpo_vs_sb3_matched_kl_seeds10-14.csv -> results/raw/trpo_vs_sb3_matched_kl_seeds10-14.csv
  - results/trpo_vs_sb3_matched_kl_seeds10-14.md -> results/raw/trpo_vs_sb3_matched_kl_seeds10-14.md
  - results/trpo_vs_sb3_matched_kl_seeds15-19.csv -> results/raw/trpo_vs_sb3_matched_kl_seeds15-19.csv
  - results/trpo_vs_sb3_matched_kl_seeds15-19.md -> results/raw/trpo_vs_sb3_matched_kl_seeds15-19.md
  - results/trpo_vs_sb3_matched_kl_seeds5-9.csv -> results/raw/trpo_vs_sb3_matched_kl_seeds5-9.csv
  - results/trpo_vs_sb3_matched_kl_seeds5-9.md -> results/raw/trpo_vs_sb3_matched_kl_seeds5-9.md
  - results/trpo_vs_sb3_seeds5-9.csv -> results/raw/trpo_vs_sb3_seeds5-9.csv
  - results/trpo_vs_sb3_seeds5-9.md -> results/raw/trpo_vs_sb3_seeds5-9.md
  - src/mbpge/experiments/analysis.py
  versions:
    mbpge: 0.1.0
    torch: 2.13.0+cpu
    gymnasium: 1.4.0
    mujoco: 4.0.1
    numpy: 2.4.6
  hardware: Intel(R) Xeon(R) Processor (AVX2, AVX-512, AVX512-BF16, AMX; torch 2.13.0+cpu)
  device: cpu
  threads: 1
