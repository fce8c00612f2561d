# The peers' hyperparameters (mbpge.experiments.peers): rl-baselines3-zoo's values per peer and
# task, as keyword arguments of the SB3 class (normalize: VecNormalize of observations and
# rewards; activation_fn names a torch.nn class). All use n_envs 1 and MlpPolicy. The zoo has
# no v5 entries; v5 is the same task with Gymnasium's later fixes.
source:
  sb3-ppo: >-
    DLR-RM/rl-baselines3-zoo hyperparams/ppo.yml at 208b6fdf (entries Hopper-v4, Walker2d-v4,
    HalfCheetah-v4: 'Tuned')
  sb3-sac: >-
    DLR-RM/rl-baselines3-zoo hyperparams/sac.yml at c94924e5 (entries Hopper-v3, Walker2d-v3,
    HalfCheetah-v3: '&mujoco-defaults', SB3's SAC defaults with learning_starts 10000)
networks:  # the zoo's PPO networks on Hopper and HalfCheetah; its Walker2d entry keeps SB3's
  ppo: &ppo_net
    log_std_init: -2
    ortho_init: false
    activation_fn: ReLU
    net_arch: {pi: [256, 256], vf: [256, 256]}
hyperparameters:
  sb3-ppo:
    Hopper:
      normalize: true
      batch_size: 32
      n_steps: 512
      gamma: 0.999
      learning_rate: 9.80828e-05
      ent_coef: 0.00229519
      clip_range: 0.2
      n_epochs: 5
      gae_lambda: 0.99
      max_grad_norm: 0.7
      vf_coef: 0.835671
      policy_kwargs: *ppo_net
    Walker2d:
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
    HalfCheetah:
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
      policy_kwargs: *ppo_net
  sb3-sac:
    Hopper: {learning_starts: 10000}
    Walker2d: {learning_starts: 10000}
    HalfCheetah: {learning_starts: 10000}
