algo: ppo
label: ppo
task: Hopper
seed: 0
device: cpu
horizon: 200
config:
  t_min: 2048
  n_epochs: 10
  minibatch_size: 64
  lr: 0.0003
  clip_eps: 0.2
  gamma: 0.99
  gae_lambda: 0.95
  value_coef: 0.5
  entropy_coef: 0.0
  max_grad_norm: 0.5
  normalize_advantages: true
  target_kl: null
  hidden:
  - 128
  - 128
  init_std: 1.0
  init: xavier
  policy_output_scale: 0.01
steps: 100000
