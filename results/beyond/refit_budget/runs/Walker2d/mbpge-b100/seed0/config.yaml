algo: mbpge
label: mbpge-b100
task: Walker2d
seed: 0
device: cpu
horizon: 200
config:
  n_r: 15
  n_min: 1
  alpha: 0.8
  deterministic_model: false
  state_bound_factor: 10.0
  ppo:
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
  model:
    preset: fast
    hidden: null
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
    anchored: true
    weight_decay: 0.0
steps: 30000
provenance:
  commit: 4f24db0b3e1a67668182c0e630090b33aaf9fc35
  dirty: true
  versions:
    mbpge: 0.1.0
    torch: 2.13.0+cpu
    gymnasium: 1.4.0
    mujoco: 4.0.1
    numpy: 2.4.6
  hardware: Intel(R) Xeon(R) Processor (AVX2, AVX-512, AVX512-BF16, AMX; torch 2.13.0+cpu)
  device: cpu
  threads: 1
