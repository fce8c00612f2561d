"""Anchored ensemble: randomized anchored MAP sampling (Pearce et al. 2018; paper sec. 2.2, Alg. 1).

All K members live in stacked weight tensors ``[K, fan_in, fan_out]`` and are computed together
with batched matrix products: there is no Python loop over members in forward, fit or predict.

Prior: ``N(0, Sigma_prior)`` with ``Sigma_prior = 2 / (fan_in + fan_out)`` for every weight and
bias of a layer (Xavier, Appendix A.2). Each member's initial parameters ``theta_{j,0}`` are drawn
from the prior and are also its anchor (Alg. 1, lines 4-7; eq. 10-11 with
``Sigma_0 ~= Sigma_prior``); anchors are buffers and never change.

Loss per member (eq. 13), with ``Gamma = noise_var * Sigma_prior^{-1}``::

    (1/N) sum_n ||y_n - f(x_n)||^2  +  (1/N) sum_i Gamma_i (theta_i - theta_{0,i})^2

squared error summed over output dimensions, N the number of training points; with minibatches
the data term is the minibatch mean (an unbiased estimate of the same quantity) and the anchor
term keeps the full-data 1/N.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Iterator

import torch
from torch import nn

ACTIVATIONS = {"relu": torch.relu, "tanh": torch.tanh, "silu": torch.nn.functional.silu}
# in-place versions where autograd allows it (the backward of relu and tanh needs only their
# output): saves one [K, B, width] allocation and memory pass per layer; silu needs its input
INPLACE_ACTIVATIONS = {"relu": torch.relu_, "tanh": torch.tanh_}
PREDICT_CHUNK = 1024
"""Rows per chunk in ``members``/``predict``: keeps each layer's [K, chunk, width] activations
cache-resident (measured in benchmarks/ensemble_speed.py; 4096 rows at once was slower)."""


class AnchoredEnsemble(nn.Module):
    """K MLP regressors trained as anchored MAP samples; a plain regressor on given X, Y."""

    def __init__(
        self,
        in_dim: int,
        out_dim: int,
        hidden: tuple[int, ...] = (1000, 900, 800, 700),
        ensemble_size: int = 5,
        noise_var: float = 1e-5,
        activation: str = "relu",
        generator: torch.Generator | None = None,
        device: str | torch.device = "cpu",
        bf16: bool = False,
    ) -> None:
        super().__init__()
        if activation not in ACTIVATIONS:
            raise ValueError(f"activation must be one of {sorted(ACTIVATIONS)}, got {activation!r}")
        if not (isinstance(ensemble_size, int) and ensemble_size >= 1):
            raise ValueError(f"ensemble_size must be an integer >= 1, got {ensemble_size!r}")
        if not noise_var > 0:
            raise ValueError(f"noise_var must be > 0, got {noise_var!r}")
        self.in_dim, self.out_dim, self.hidden = in_dim, out_dim, tuple(hidden)
        self.K, self.noise_var, self.activation = ensemble_size, float(noise_var), activation
        self.bf16 = bf16
        self._act = INPLACE_ACTIVATIONS.get(activation, ACTIVATIONS[activation])
        dims = (in_dim, *self.hidden, out_dim)
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        gammas = []
        for i, (a, b) in enumerate(zip(dims[:-1], dims[1:], strict=True)):
            prior_var = 2.0 / (a + b)  # Sigma_prior, Xavier (Appendix A.2)
            std = math.sqrt(prior_var)
            w0 = torch.randn(ensemble_size, a, b, generator=generator) * std  # theta_{j,0}
            b0 = torch.randn(ensemble_size, 1, b, generator=generator) * std
            self.register_buffer(f"anchor_w{i}", w0.clone())
            self.register_buffer(f"anchor_b{i}", b0.clone())
            self.weights.append(nn.Parameter(w0))
            self.biases.append(nn.Parameter(b0))
            gammas.append(self.noise_var / prior_var)  # Gamma = noise_var * Sigma_prior^{-1}
        self.gammas = gammas
        self.weight_decay = 0.0
        self.to(device)

    @property
    def device(self) -> torch.device:
        return self.weights[0].device

    def anchors(self) -> Iterator[tuple[torch.Tensor, torch.Tensor]]:
        for i in range(len(self.weights)):
            yield getattr(self, f"anchor_w{i}"), getattr(self, f"anchor_b{i}")

    def _autocast(self):
        if self.bf16:
            return torch.autocast(self.device.type, dtype=torch.bfloat16)
        return contextlib.nullcontext()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``x`` is ``[B, in]`` (shared by all members) or ``[K, B, in]`` (one batch per member);
        returns ``[K, B, out]``."""
        if x.shape[-1] != self.in_dim:
            raise ValueError(f"input must have shape [..., {self.in_dim}], got {tuple(x.shape)}")
        h = x
        last = len(self.weights) - 1
        with self._autocast():
            for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
                # [B, in] @ [K, in, out] broadcasts to [K, B, out]; [K, B, in] is a bmm
                h = torch.baddbmm(b, h, w) if h.dim() == 3 else torch.matmul(h, w) + b
                if i < last:
                    h = self._act(h)
        return h.float()

    def members(self, x: torch.Tensor) -> torch.Tensor:
        """Every member's prediction ``[K, B, out]`` (no gradient), in row chunks of
        :data:`PREDICT_CHUNK`."""
        with torch.no_grad():
            if x.dim() != 2 or x.shape[0] <= PREDICT_CHUNK:
                return self(x)
            return torch.cat([self(c) for c in x.split(PREDICT_CHUNK)], dim=1)

    def predict(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Predictive mean (eq. 14) and per-dimension variance (eq. 15, diagonal):
        ``noise_var + mean_j (f_j - mean)^2``."""
        f = self.members(x)
        mean = f.mean(0)
        var = self.noise_var + ((f - mean) ** 2).mean(0)
        return mean, var

    def sample(self, x: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        """One draw from ``N(mean, var)`` of :meth:`predict` per input row."""
        mean, var = self.predict(x)
        eps = torch.randn(mean.shape, generator=generator, device=mean.device, dtype=mean.dtype)
        return mean + var.sqrt() * eps

    def anchor_penalty(self) -> torch.Tensor:
        """``sum_i Gamma_i (theta_i - theta_{0,i})^2`` per member, shape ``[K]``."""
        total = torch.zeros(self.K, device=self.device)
        for (w, b), (w0, b0), g in zip(
            zip(self.weights, self.biases, strict=True), self.anchors(), self.gammas, strict=True
        ):
            total = total + g * ((w - w0).pow(2).sum((1, 2)) + (b - b0).pow(2).sum((1, 2)))
        return total

    @torch.no_grad()
    def _add_anchor_grad(self, n_total: int) -> None:
        """Add the gradient of eq. 13's anchor term, ``2 Gamma (theta - theta_0) / N``, in place
        (the general path, for optimisers that are not :meth:`make_optimizer`'s)."""
        for (w, b), (w0, b0), g in zip(
            zip(self.weights, self.biases, strict=True), self.anchors(), self.gammas, strict=True
        ):
            c = 2.0 * g / n_total
            torch._foreach_add_([w.grad, b.grad], torch._foreach_sub([w, b], [w0, b0]), alpha=c)

    @torch.no_grad()
    def _fuse_anchor_into(self, opt: torch.optim.Optimizer, n_total: int) -> list | None:
        """Put the anchor gradient ``2 Gamma (theta - theta_0) / N`` into Adam's own L2 term.

        With :meth:`make_optimizer`'s one parameter group per layer, ``c theta`` (``c = 2 Gamma /
        N``) becomes that group's ``weight_decay``, applied inside the fused Adam kernel, and only
        the constant ``-c theta_0`` is left to add per step: one pass over the weights instead of
        two plus a temporary (the anchor term cost ~23% of a bf16 step at the paper sizes).
        Returns those constants, or None when ``opt`` is not laid out that way (then the caller
        adds the whole gradient with :meth:`_add_anchor_grad`)."""
        layers = list(zip(self.weights, self.biases, strict=True))
        groups = opt.param_groups
        if not (
            isinstance(opt, torch.optim.Adam)
            and not opt.defaults.get("decoupled_weight_decay", False)
            and len(groups) == len(layers)
            and all(
                len(g["params"]) == 2 and g["params"][0] is w and g["params"][1] is b
                for g, (w, b) in zip(groups, layers, strict=True)
            )
        ):
            return None
        constants: list[torch.Tensor] = []
        for group, (w0, b0), gamma in zip(groups, self.anchors(), self.gammas, strict=True):
            c = 2.0 * gamma / n_total
            group["weight_decay"] = self.weight_decay + c
            constants += [w0 * -c, b0 * -c]
        return constants

    def loss(self, x: torch.Tensor, y: torch.Tensor, n_total: int) -> torch.Tensor:
        """eq. 13 per member ``[K]``: ``x`` ``[K, B, in]``, ``y`` ``[K, B, out]``."""
        data = (self(x) - y).pow(2).sum(-1).mean(-1)
        return data + self.anchor_penalty() / n_total

    def make_optimizer(self, lr: float) -> torch.optim.Optimizer:
        """Fused Adam with one parameter group per layer, so that :meth:`fit` can fold each
        layer's anchor term into that group's L2 ``weight_decay``."""
        fused = self.device.type in ("cpu", "cuda")
        groups = [
            {"params": [w, b], "weight_decay": self.weight_decay}
            for w, b in zip(self.weights, self.biases, strict=True)
        ]
        return torch.optim.Adam(groups, lr=lr, fused=fused)

    def unanchor(self, weight_decay: float) -> AnchoredEnsemble:
        """Turn the members into plain point estimates with L2 weight decay (no anchors; the
        random initialisation stays): the deterministic ensemble of ME-TRPO / MB-MPO."""
        self.gammas = [0.0] * len(self.gammas)
        self.weight_decay = float(weight_decay)
        return self

    def fit(
        self,
        X: torch.Tensor,
        Y: torch.Tensor,
        *,
        epochs: int,
        batch_size: int,
        lr: float = 1e-3,
        validation: tuple[torch.Tensor, torch.Tensor] | None = None,
        generator: torch.Generator | None = None,
        optimizer: torch.optim.Optimizer | None = None,
        max_steps: int | None = None,
    ) -> dict[str, list]:
        """Minimise eq. 13 for every member with Adam; each member sees its own shuffle.

        Returns the history: ``train`` (mean data term per epoch, averaged over members) and, with
        ``validation=(Xv, Yv)``, ``val`` (per-member mean squared error per epoch, ``[K]``).
        """
        N = X.shape[0]
        if X.shape != (N, self.in_dim) or Y.shape != (N, self.out_dim):
            raise ValueError(
                f"X must be [N, {self.in_dim}] and Y [N, {self.out_dim}], "
                f"got {tuple(X.shape)} and {tuple(Y.shape)}"
            )
        if N == 0:
            raise ValueError("cannot fit on an empty dataset")
        opt = optimizer or self.make_optimizer(lr)
        anchor_consts = self._fuse_anchor_into(opt, N)
        layer_params = [p for layer in zip(self.weights, self.biases, strict=True) for p in layer]
        X, Y = X.to(self.device), Y.to(self.device)
        history: dict[str, list] = {"train": [], "val": []}
        steps = 0
        for _ in range(epochs):
            # one permutation per member, drawn outside any compiled region (PERF-NOTES)
            perm = torch.argsort(torch.rand(self.K, N, generator=generator), dim=1).to(self.device)
            total = torch.zeros((), device=self.device)
            n_batches = 0
            for start in range(0, N, batch_size):
                idx = perm[:, start : start + batch_size]
                # members are independent, so their losses are summed into one backward pass
                data = (self(X[idx]) - Y[idx]).pow(2).sum(-1).mean(-1).sum()
                opt.zero_grad(set_to_none=True)
                data.backward()
                if anchor_consts is None:
                    self._add_anchor_grad(N)
                else:  # Adam's weight_decay adds c theta; the constant -c theta_0 goes here
                    with torch.no_grad():
                        torch._foreach_add_([p.grad for p in layer_params], anchor_consts)
                opt.step()
                total += data.detach()
                n_batches += 1
                steps += 1
                if max_steps is not None and steps >= max_steps:
                    break
            history["train"].append(float(total) / n_batches / self.K)
            if validation is not None:
                history["val"].append(self.member_mse(*validation))
            if max_steps is not None and steps >= max_steps:
                break
        return history

    def member_mse(self, X: torch.Tensor, Y: torch.Tensor, chunk: int = 8192) -> torch.Tensor:
        """Per-member mean squared error (summed over outputs) on (X, Y): ``[K]``."""
        X, Y = X.to(self.device), Y.to(self.device)
        total = torch.zeros(self.K, device=self.device)
        for s in range(0, X.shape[0], chunk):
            f = self.members(X[s : s + chunk])
            total += (f - Y[s : s + chunk]).pow(2).sum((1, 2))
        return total / max(X.shape[0], 1)
