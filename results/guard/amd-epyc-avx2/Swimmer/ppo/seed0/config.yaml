algo: ppo
label: ppo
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
  policy_std_min: null
  compile_loss: false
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
