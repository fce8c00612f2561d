algo: sb3-sac
label: sb3-sac
task: HalfCheetah
env_id: HalfCheetah-v5
seed: 20
horizon: 1000
eval_every: 5000
eval_episodes: 10
hyperparameters:
  learning_starts: 10000
hyperparameters_source: 'DLR-RM/rl-baselines3-zoo hyperparams/sac.yml at c94924e5
  (entries Hopper-v3, Walker2d-v3, HalfCheetah-v3: ''&mujoco-defaults'', SB3''s SAC
  defaults with learning_starts 10000)'
versions:
  stable-baselines3: 2.9.2
  gymnasium: 1.4.0
  mujoco: 4.1.0
  torch: 2.13.0+cpu
steps: 100000
provenance:
  commit: 6f8edfd055ad7e58f2b81525d766e8e9e5f768fe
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
