# mbpge reproduce figure1: the paper's Figure 1, every task x method cell (default profile).
about: the paper's Figure 1
tasks: [Hopper, Walker2d, HalfCheetah, Swimmer]
seeds: 5
steps: 400000
horizon: null      # the paper's tasks: 200 steps (Appendix A.1)
eval_every: null
forms:
  - {algo: ppo}
  - {algo: trpo}
  - {algo: mbmpo}
  - {algo: mbpge}
  - {algo: mbpge-det}
