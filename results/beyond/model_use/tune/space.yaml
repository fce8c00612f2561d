# mbpge tune's search space for issue 39's screen: how much model use helps mbpge-plus-nr5 on
# HalfCheetah at 1000-step episodes (see ../README.md)
updates_per_iteration: {int: [1, 4]}
imagined_steps: {choice: [null, 5000, 20000]}
model_refit_every: {choice: [null, 3000]}
