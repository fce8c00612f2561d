algo: ppo
label: ppo
task: HalfCheetah
profile: default
obs_dim: 18
seed: 23
device: cpu
horizon: 1000
config:
  gamma: 0.995
  gae_lambda: 0.95
  hidden:
  - 128
  - 128
  init_std: 0.135
  init: xavier
  policy_output_scale: 0.01
  bootstrap_at_horizon: true
  obs_norm: true
  t_min: 1000
  n_epochs: 10
  minibatch_size: 64
  n_minibatches: null
  lr: 0.0003
  log_std_lr: null
  clip_eps: 0.2
  value_coef: 0.5
  entropy_coef: 0.0
  target_entropy: null
  max_grad_norm: 0.5
  norm_reward: true
  normalize_advantages: true
  target_kl: null
  policy_std_min: null
  log_grad_cosine: false
  compile_loss: false
eval_every: 5000
eval_episodes: 10
steps: 100000
provenance:
  commit: 40985ee2767a373ebd7b27f431d5e6b4c313eaf2
  dirty: false
  versions:
    mbpge: 0.1.0
    torch: 2.13.0+cpu
    gymnasium: 1.4.0
    mujoco: 4.1.0
    numpy: 2.4.6
  hardware: AMD EPYC (AVX2, AVX-512, AVX512-BF16; torch 2.13.0+cpu)
  device: cpu
  threads: 1
