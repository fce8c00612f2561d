# mbpge reproduce figure2: the paper's Figure 2, MBPGE's alpha (eq. 16's cap) swept.
about: the paper's Figure 2
tasks: [Hopper]
seeds: 5
steps: 400000
horizon: null
eval_every: null
varies: [alpha]    # the forms' own values of these keys win over --set
forms:
  - {algo: mbpge, label: mbpge-alpha1, set: {alpha: 1.0}}
  - {algo: mbpge, label: mbpge-alpha0.8, set: {alpha: 0.8}}
  - {algo: mbpge, label: mbpge-alpha0.6, set: {alpha: 0.6}}
