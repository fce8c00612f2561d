"""The normalised ensemble regressor behind every learned function of the dynamics model."""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch

from mbpge.models.ensemble import AnchoredEnsemble, EarlyStopping, EnsembleTrainer

if TYPE_CHECKING:
    from mbpge.models.dynamics import DynamicsConfig


class Normalizer(torch.nn.Module):
    """Per-dimension mean/std from data; constant dimensions get std 1 (no division by ~0)."""

    def __init__(self, dim: int) -> None:
        super().__init__()
        self.register_buffer("mean", torch.zeros(dim))
        self.register_buffer("std", torch.ones(dim))

    def update(self, x: torch.Tensor) -> None:
        self.mean.copy_(x.mean(0))
        std = x.std(0) if x.shape[0] > 1 else torch.ones_like(self.std)
        self.std.copy_(torch.where(std < 1e-6, torch.ones_like(std), std))

    def __call__(self, x: torch.Tensor) -> torch.Tensor:  # type: ignore[override]
        return (x - self.mean) / self.std

    def inverse(self, z: torch.Tensor) -> torch.Tensor:
        return z * self.std + self.mean


class EnsembleRegressor(torch.nn.Module):
    """A normalised ensemble regressor: one :class:`AnchoredEnsemble` with its input and target
    normalisers and its optimiser, fitted by the one trainer. The dynamics model's main and
    first-step ensembles and its learned reward and termination heads are each one."""

    def __init__(
        self, in_dim: int, out_dim: int, hidden, cfg: DynamicsConfig, generator, device, bf16: bool
    ) -> None:
        super().__init__()
        self.ens = AnchoredEnsemble(
            in_dim,
            out_dim,
            hidden,
            cfg.ensemble_size,
            cfg.noise_var,
            "relu",
            generator,
            device,
            bf16=bf16,
            variance=cfg.variance,
        )
        if not cfg.anchored:
            self.ens.unanchor(cfg.weight_decay)
        self.x_norm, self.y_norm = Normalizer(in_dim).to(device), Normalizer(out_dim).to(device)
        stopping = EarlyStopping(cfg.gl_threshold, cfg.gl_strips)
        self.trainer = EnsembleTrainer(
            self.ens, self.ens.make_optimizer(cfg.lr), cfg.batch_size, stopping
        )
        self.n_fits = 0

    @property
    def optimizer(self) -> torch.optim.Optimizer:
        """The trainer's Adam (its state is part of a checkpoint: refits are warm)."""
        return self.trainer.optimizer

    def fit(
        self, X, Y, Xv, Yv, cfg: DynamicsConfig, generator, max_steps: int | None = None
    ) -> dict[str, float]:
        """Normalise from the training data, then the one trainer (:meth:`AnchoredEnsemble.fit`):
        epochs up to ``max_epochs``, GL early stopping, and after the first fit at most
        ``max_steps`` gradient steps (warm start: weights and Adam state carry over); a given
        ``max_steps`` caps this fit instead, first or not."""
        if max_steps is None:  # the first fit runs to early stopping; refits are capped
            max_steps = cfg.max_steps if self.n_fits > 0 else None
        self.x_norm.update(X)
        self.y_norm.update(Y)
        h = self.trainer.fit(
            self.x_norm(X),
            self.y_norm(Y),
            cfg.max_epochs,
            (self.x_norm(Xv), self.y_norm(Yv)),
            generator,
            max_steps,
        )
        self.n_fits += 1
        self.holdout_predictions = h.best_predictions  # [K, N_val, out], normalised units
        return {"epochs": h.epochs, "steps": h.steps, "holdout_mse": float(h.best_val.mean())}

    def member_delta(self, x: torch.Tensor, members: list[int] | None = None) -> torch.Tensor:
        """Each member's own prediction for its own batch: ``x [M, B, in] -> [M, B, out]`` for
        ``members`` (all K when None)."""
        with torch.no_grad():
            return self.y_norm.inverse(self.ens(self.x_norm(x), members))

    def disagreement(self, x: torch.Tensor) -> torch.Tensor:
        """The members' spread about their mean per input row ``[B]``, in normalised target
        units, averaged over the outputs."""
        with torch.no_grad():
            f = self.ens.members(self.x_norm(x))
            return ((f - f.mean(0)) ** 2).mean(0).mean(-1)

    def predict_target(self, x: torch.Tensor, sample: bool, generator) -> torch.Tensor:
        """The head's target in raw units (a state delta, a reward, a 0/1 flag): a draw from the
        predictive Gaussian when ``sample``, else its mean."""
        xn = self.x_norm(x)
        if sample:
            z = self.ens.sample(xn, generator)
        else:
            z = self.ens.predict(xn)[0]
        return self.y_norm.inverse(z)
