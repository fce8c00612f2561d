updates_per_iteration: 1
imagined_steps: 5000
model_refit_every: null
