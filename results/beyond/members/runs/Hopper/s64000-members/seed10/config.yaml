algo: mbpge-plus-wide
label: s64000-members
task: Hopper
profile: default
obs_dim: 12
seed: 10
device: cpu
horizon: 1000
config:
  n_r: 5
  n_min: 1
  alpha: 1.0
  deterministic_model: true
  member_rollouts: true
  state_bound_factor: 10.0
  imagine_horizon: 100
  imagine_start: visited
  start_window: 20000
  ratio_scale: real_std
  fict_multiplier: 1
  fict_per_real_max: null
  imagined_steps: 64000
  real_steps_min: 2000
  updates_per_iteration: 1
  updates_per_1k_real: 0.5
  model_refit_every: null
  on_diverge: drop
  imagine_cut_quantile: null
  ppo:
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
    t_min: 2048
    n_epochs: 10
    minibatch_size: 64
    n_minibatches: 32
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
    log_grad_cosine: true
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
eval_every: 5000
eval_episodes: 10
steps: 100000
provenance:
  commit: d2bf034a5a5a92c1cd9dea36e153da6785f64cd2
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
