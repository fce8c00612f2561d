algo: mbmpo
label: mbmpo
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
  obs_norm: false
  max_kl: 0.01
  cg_iters: 10
  cg_damping: 0.1
  line_search_steps: 10
  line_search_shrink: 0.8
  n_real_trajectories: 20
  meta_steps: 5
  n_imagined: 40
  inner_lr: 0.001
  state_bound_factor: 10.0
  model:
    preset: fast
    hidden:
    - 200
    - 200
    - 200
    - 200
    first_hidden:
    - 50
    - 50
    - 50
    ensemble_size: 5
    noise_var: 1.0e-05
    lr: 0.001
    batch_size: 256
    max_epochs: 100
    max_steps: 100
    gl_threshold: 5.0
    gl_strips: 3
    holdout_every: 10
    exclude_position_inputs: true
    bf16: false
    variance: per_dim
    clip_obs: false
    learn_reward: false
    learn_termination: false
    head_hidden:
    - 200
    - 200
    anchored: false
    weight_decay: 0.0001
steps: 12000
provenance:
  commit: d0778d77c5daf1fd695002f026468f89deeeda71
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
guard:
  first_action:
  - -0.00010065404787101427
  - 0.00018677107398359452
  first_action_on: AMD EPYC (AVX2, AVX-512, AVX512-BF16; torch 2.13.0+cpu)
