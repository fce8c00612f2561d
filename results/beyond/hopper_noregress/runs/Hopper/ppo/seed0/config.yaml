algo: ppo
label: ppo
task: Hopper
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
steps: 50000
provenance:
  commit: d73cf0fd1071ada57ed924526c6185da31481ecc
  dirty: false
  versions:
    mbpge: 0.1.0
    torch: 2.13.0+cpu
    gymnasium: 1.4.0
    mujoco: 4.0.1
    numpy: 2.4.6
  hardware: Intel(R) Xeon(R) Processor (AVX2, AVX-512, AVX512-BF16, AMX; torch 2.13.0+cpu)
  device: cpu
  threads: 1
