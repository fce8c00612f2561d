algo: trpo
label: trpo
task: Swimmer
profile: default
obs_dim: 10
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
  policy_output_scale: 0.01
  bootstrap_at_horizon: true
  max_kl: 0.01
  cg_iters: 15
  cg_damping: 0.1
  line_search_steps: 10
  line_search_shrink: 0.8
  t_min: 2048
  value_lr: 0.001
  value_epochs: 10
  value_minibatch_size: 128
  normalize_advantages: true
steps: 6600
provenance:
  commit: 277e3a3115f7168676631646d85136399d5a3ba5
  dirty: false
  versions:
    mbpge: 0.1.0
    torch: 2.13.0+cpu
    gymnasium: 1.4.0
    mujoco: 4.1.0
    numpy: 2.4.6
  hardware: AMD EPYC (AVX2; torch 2.13.0+cpu)
  device: cpu
  threads: 1
guard:
  first_action:
  - -0.00010065404787101427
  - 0.00018677107398359452
  first_action_on: AMD EPYC (AVX2, AVX-512, AVX512-BF16; torch 2.13.0+cpu)
