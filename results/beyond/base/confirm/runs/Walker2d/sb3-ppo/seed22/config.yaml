algo: sb3-ppo
label: sb3-ppo
task: Walker2d
env_id: Walker2d-v5
seed: 22
horizon: 1000
eval_every: 5000
eval_episodes: 10
hyperparameters:
  normalize: true
  batch_size: 32
  n_steps: 512
  gamma: 0.99
  learning_rate: 5.05041e-05
  ent_coef: 0.000585045
  clip_range: 0.1
  n_epochs: 20
  gae_lambda: 0.95
  max_grad_norm: 1
  vf_coef: 0.871923
hyperparameters_source: 'DLR-RM/rl-baselines3-zoo hyperparams/ppo.yml at 208b6fdf
  (entries Hopper-v4, Walker2d-v4, HalfCheetah-v4: ''Tuned'')'
versions:
  stable-baselines3: 2.9.2
  gymnasium: 1.4.0
  mujoco: 4.1.0
  torch: 2.13.0+cpu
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
