algo: sb3-ppo
label: sb3-ppo
task: HalfCheetah
env_id: HalfCheetah-v5
seed: 23
horizon: 1000
eval_every: 5000
eval_episodes: 10
hyperparameters:
  normalize: true
  batch_size: 64
  n_steps: 512
  gamma: 0.98
  learning_rate: 2.0633e-05
  ent_coef: 0.000401762
  clip_range: 0.1
  n_epochs: 20
  gae_lambda: 0.92
  max_grad_norm: 0.8
  vf_coef: 0.58096
  policy_kwargs:
    log_std_init: -2
    ortho_init: false
    activation_fn: ReLU
    net_arch:
      pi:
      - 256
      - 256
      vf:
      - 256
      - 256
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
