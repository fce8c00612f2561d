# mbpge reproduce standard: the 1000-step benchmark (issue 31; results/beyond/standard/).
# Ours with Gymnasium v5's own episodes and a periodic evaluation, and the SB3 peers with the
# zoo's values (zoo.yaml) where the bench extra is installed.
about: the standard 1000-step benchmark
tasks: [Hopper, Walker2d, HalfCheetah]
seeds: 3
steps: 100000
horizon: 1000
eval_every: 5000
settings:
  # PPO as these runs ran it, before its long-episode base became the default at 1000 steps
  # (e3a9b9e, docs/profiles.md): pinned so that this study's one command re-makes its runs
  plain_ppo: &plain_ppo {obs_norm: false, norm_reward: false, init_std: 1.0, t_min: 2048, gamma: 0.99}
  # mbpge-plus-nr5's exploration settings for every task, from the third round of the screen
  # on seed 10 (results/beyond/standard_exploration): observation normalisation, an initial
  # policy std of 0.6 (between the paper's 1.0 and the zoo's 0.135) and PPO's KL stop
  midstd: &midstd {ppo: {obs_norm: true, init_std: 0.6, target_kl: 0.05}}
forms:
  - {algo: ppo, set: *plain_ppo}
  - {algo: mbpge}
  - {algo: mbpge-plus}
  - {algo: mbpge-plus-nr5}
  # HalfCheetah's alone, as the zoo's entries carry theirs per task (its log_std_init -2, std
  # 0.135, and VecNormalize): the same settings made Hopper and Walker2d worse in the screen
  - algo: ppo
    label: ppo-lowstd
    tasks: [HalfCheetah]
    set: {<<: *plain_ppo, obs_norm: true, init_std: 0.135}
  - algo: mbpge-plus-nr5
    label: mbpge-plus-nr5-lowstd
    tasks: [HalfCheetah]
    set: {ppo: {obs_norm: true, init_std: 0.135, target_kl: 0.05}}
  - {algo: mbpge-plus-nr5, label: mbpge-plus-nr5-midstd, set: *midstd}
peers: [sb3-ppo, sb3-sac]
