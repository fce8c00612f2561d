algo: mbpge-plus-fm4-cap14
label: mbpge-plus-fm4-cap14
task: Ant
profile: default
obs_dim: 29
seed: 0
device: cpu
horizon: 200
config:
  n_r: 15
  n_min: 1
  alpha: 1.0
  deterministic_model: true
  state_bound_factor: 10.0
  imagine_horizon: null
  imagine_start: initial
  ratio_scale: real_std
  value_targets: all
  epochs_by_real: false
  fict_multiplier: 4
  fict_per_real_max: 14
  ppo:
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
    anchored: true
    weight_decay: 0.0
steps: 2071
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
  - -9.57365831930762e-06
  - 0.0030388182091123424
  - -0.00028399369746267167
  - -0.002945247872710018
  - 0.001872556972378979
  - -0.001763767894759671
  - -0.0027834647164548328
  - 0.0015192153167594433
  first_action_on: AMD EPYC (AVX2, AVX-512, AVX512-BF16; torch 2.13.0+cpu)
