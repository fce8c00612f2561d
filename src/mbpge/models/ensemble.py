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
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch import nn

from mbpge.config import (
    as_int,
    check_flag,
    non_negative,
    one_line_text,
    optional,
    positive,
    positive_int,
    python_value,
    real_array,
    require,
)
from mbpge.errors import NonFiniteError

ACTIVATIONS = {"relu": torch.relu, "tanh": torch.tanh, "silu": torch.nn.functional.silu}
# in-place versions where autograd allows it (the backward of relu and tanh needs only their
# output): saves one [K, B, width] allocation and memory pass per layer; silu needs its input
INPLACE_ACTIVATIONS = {"relu": torch.relu_, "tanh": torch.tanh_}
VARIANCES = ("per_dim", "isotropic")
"""Forms of the predictive variance (eq. 15), see :meth:`AnchoredEnsemble.predict`."""
PREDICT_CHUNK = 1024
"""Rows per chunk in ``members``/``predict``: keeps each layer's [K, chunk, width] activations
cache-resident (measured in benchmarks/ensemble_speed.py; 4096 rows at once was slower)."""


def usable_device(device: Any) -> torch.device:
    """``device`` as a ``torch.device`` this process can allocate on, else one ValueError
    (``'gpu'``, or ``'cuda'`` where torch has no CUDA, were torch's own errors)."""
    try:
        device = torch.device(device)
        torch.empty(1, device=device).cpu()  # a device that holds no data (meta) fails here
    except (RuntimeError, TypeError, AssertionError, NotImplementedError) as e:
        raise ValueError(f"device = {device!r} is not usable here ({one_line_text(e)[:80]}); "
                         "allowed: 'cpu', or 'cuda' where a CUDA device is") from None  # fmt: skip
    return device


def member_indices(members: Any, K: int | None) -> list[int]:
    """``members`` as a list of ints (NumPy integers too): a non-empty flat sequence of member
    indices below ``K`` (None: a model that does not say how many), else one ValueError naming
    what is allowed (a nested list is not flattened, a bool is not an index)."""
    if isinstance(members, torch.Tensor):
        members = members.tolist()
    flat = isinstance(members, list | tuple | range) or (
        isinstance(members, np.ndarray) and members.ndim == 1
    )
    flat = flat and not any(isinstance(m, list | tuple | np.ndarray) for m in members)
    out = [as_int(m) for m in members] if flat else []
    ok = out and all(
        isinstance(m, int) and not isinstance(m, bool) and m >= 0 and (K is None or m < K)
        for m in out
    )
    if not ok:
        shown = members.tolist() if isinstance(members, np.ndarray) else members
        raise ValueError(f"members = {shown!r}; allowed: a non-empty list of integer member "
                         f"indices from 0 to {'K - 1' if K is None else K - 1}")  # fmt: skip
    return out


def check_generator(generator: Any) -> None:
    """A TypeError unless ``generator`` is a ``torch.Generator`` or None (torch's own error for
    another kind names randn's signatures)."""
    if generator is not None and not isinstance(generator, torch.Generator):
        raise TypeError(f"generator must be a torch.Generator or None, got "
                        f"{type(generator).__name__}")  # fmt: skip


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
        variance: str = "per_dim",
    ) -> None:
        super().__init__()
        if not isinstance(variance, str) or variance not in VARIANCES:
            raise ValueError(f"variance must be one of {VARIANCES}, got {variance!r}")
        if not isinstance(activation, str) or activation not in ACTIVATIONS:
            raise ValueError(f"activation must be one of {sorted(ACTIVATIONS)}, got {activation!r}")
        ensemble_size = require(as_int(ensemble_size), positive_int, "ensemble_size")
        in_dim, out_dim = as_int(in_dim), as_int(out_dim)
        if not isinstance(hidden, list | tuple | np.ndarray) or np.ndim(hidden) != 1:
            raise ValueError(f"hidden = {hidden!r} is invalid; allowed: a list of layer sizes "
                             "(integers >= 1; empty: a linear model)")  # fmt: skip
        hidden = tuple(as_int(h) for h in hidden)
        for name, n in (("in_dim", in_dim), ("out_dim", out_dim), *(("hidden", h) for h in hidden)):
            require(n, positive_int, name)  # a NumPy integer is an integer
        noise_var = require(python_value(noise_var), positive, "noise_var")
        check_flag(bf16, "bf16")
        check_generator(generator)
        device = usable_device(device)
        self.in_dim, self.out_dim, self.hidden = in_dim, out_dim, tuple(hidden)
        self.K, self.noise_var, self.activation = ensemble_size, float(noise_var), activation
        self.bf16, self.variance = bf16, variance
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
        # bf16 only where gradients flow (training steps): predictions, hold-out passes and
        # imagination run in fp32, since the members' spread is a difference of nearly equal
        # numbers that bf16's ~3 significant digits would blur
        if self.bf16 and torch.is_grad_enabled():
            return torch.autocast(self.device.type, dtype=torch.bfloat16)
        return contextlib.nullcontext()

    def forward(self, x: torch.Tensor, members: list[int] | None = None) -> torch.Tensor:
        """``x`` is ``[B, in]`` (shared by all members) or ``[K, B, in]`` (one batch per member);
        returns ``[K, B, out]``. With ``members`` (indices), only those members run, member
        ``members[j]`` on ``x[j]`` when ``x`` is ``[len(members), B, in]``."""
        if not isinstance(x, torch.Tensor) or x.dtype != torch.float32:
            x = self.as_input(x)  # NumPy, lists, other dtypes: as predict reads them
        if members is not None:
            members = member_indices(members, self.K)
        k = self.K if members is None else len(members)
        if x.dim() not in (2, 3) or x.shape[-1] != self.in_dim or (x.dim() == 3 and len(x) != k):
            raise ValueError(
                f"input must have shape [B, {self.in_dim}] or [{k}, B, {self.in_dim}] (one batch "
                f"per member), got {tuple(x.shape)}"
            )
        weights, biases = list(self.weights), list(self.biases)
        if members is not None and list(members) != list(range(self.K)):
            sel = torch.as_tensor(members, dtype=torch.long, device=self.device)
            weights = [w.index_select(0, sel) for w in weights]
            biases = [b.index_select(0, sel) for b in biases]
        h = x
        last = len(weights) - 1
        with self._autocast():
            for i, (w, b) in enumerate(zip(weights, biases, strict=True)):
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

    def as_input(self, x: Any, name: str = "x") -> torch.Tensor:
        """``x`` as a tensor: a tensor as it is, a NumPy array or a nested list of numbers as
        float32 on the ensemble's device; anything else is a one-line error naming what is
        accepted."""
        if isinstance(x, torch.Tensor):  # float32, as the members are (ints, bools, float64 too)
            if x.is_complex():
                raise TypeError(f"{name} must hold real numbers, got a {x.dtype} tensor")
            return x if x.dtype == torch.float32 else x.float()
        array = real_array(x, name).astype(np.float32, copy=False)
        return torch.as_tensor(array, device=self.device)

    def predict(self, x: torch.Tensor | np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
        """Predictive mean (eq. 14) and variance (eq. 15), ``[B, out]`` each for ``x`` ``[B,
        in]``, ``[out]`` for one input ``[in]`` (NumPy arrays for NumPy input, as the agents'
        ``predict``).

        ``variance='per_dim'`` (Pearce et al. 2018's reading): ``noise_var + mean_j (f_j -
        mean)_d^2`` for each output dimension d. ``'isotropic'`` (eq. 15 as printed): ``I noise_var
        + (1/K) sum_j (f_j - mean)^T (f_j - mean)``, one scalar, the spread summed over all output
        dimensions, added to every dimension."""
        rows = self.as_input(x)
        if rows.dim() not in (1, 2) or rows.shape[-1] != self.in_dim:  # before any chunking
            raise ValueError(
                f"predict takes [B, {self.in_dim}] or one input [{self.in_dim}], got "
                f"{tuple(rows.shape)}"
            )
        mean, var = self.predictive(self.members(rows.reshape(-1, rows.shape[-1])))
        if rows.dim() == 1:
            mean, var = mean[0], var[0]
        if not isinstance(x, torch.Tensor):
            return mean.cpu().numpy(), var.cpu().numpy()
        return mean, var

    def predictive(self, f: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """eq. 14-15 from the members' predictions ``f`` ``[K, B, out]`` (see :meth:`predict`)."""
        mean = f.mean(0)
        spread = ((f - mean) ** 2).mean(0)
        if self.variance == "isotropic":
            spread = spread.sum(-1, keepdim=True).expand_as(mean)
        return mean, self.noise_var + spread

    def sample(self, x: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        """One draw from ``N(mean, var)`` of :meth:`predict` per input row (NumPy for NumPy
        input, as :meth:`predict`)."""
        check_generator(generator)
        mean, var = self.predict(self.as_input(x))
        eps = torch.randn(mean.shape, generator=generator, device=mean.device, dtype=mean.dtype)
        draw = mean + var.sqrt() * eps
        return draw if isinstance(x, torch.Tensor) else draw.cpu().numpy()

    # --- eq. 13 -------------------------------------------------------------------------------
    def data_loss(self, x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        """eq. 13's data term per member ``[K]``: ``(1/B) sum_n ||y_n - f(x_n)||^2`` on a
        minibatch (``x`` ``[K, B, in]`` or ``[B, in]``, ``y`` ``[K, B, out]``)."""
        return (self(x) - y).pow(2).sum(-1).mean(-1)

    def anchor_penalty(self) -> torch.Tensor:
        """``sum_i Gamma_i (theta_i - theta_{0,i})^2`` per member, shape ``[K]``."""
        total = torch.zeros(self.K, device=self.device)
        for (w, b), (w0, b0), g in zip(
            zip(self.weights, self.biases, strict=True), self.anchors(), self.gammas, strict=True
        ):
            total = total + g * ((w - w0).pow(2).sum((1, 2)) + (b - b0).pow(2).sum((1, 2)))
        return total

    def loss(self, x: torch.Tensor, y: torch.Tensor, n_total: int) -> torch.Tensor:
        """eq. 13 per member ``[K]``: data term + ``(1/N) sum_i Gamma_i (theta_i - theta_0i)^2``
        with ``N = n_total`` training points (plus ``weight_decay`` L2 when unanchored, which
        :meth:`make_optimizer`'s Adam applies)."""
        return self.data_loss(x, y) + self.anchor_penalty() / n_total

    @torch.no_grad()
    def _fuse_anchor_into(self, opt: torch.optim.Optimizer, n_total: int) -> list | None:
        """Put the anchor gradient ``2 Gamma (theta - theta_0) / N`` into Adam's own L2 term.

        With :meth:`make_optimizer`'s one parameter group per layer, ``c theta`` (``c = 2 Gamma /
        N``) becomes that group's ``weight_decay``, applied inside the fused Adam kernel, and only
        the constant ``-c theta_0`` is left to add per step: one pass over the weights instead of
        two plus a temporary (the anchor term cost ~23% of a bf16 step at the paper sizes).
        Returns those constants, or None when ``opt`` is not laid out that way (then the step
        differentiates :meth:`loss` itself). ``tests/test_models.py`` checks that both paths take
        the same steps."""
        if not self._layered(opt):
            return None
        constants: list[torch.Tensor] = []
        for group, (w0, b0), gamma in zip(
            opt.param_groups, self.anchors(), self.gammas, strict=True
        ):
            c = 2.0 * gamma / n_total
            group["weight_decay"] = self.weight_decay + c
            constants += [w0 * -c, b0 * -c]
        return constants

    def _layered(self, opt: torch.optim.Optimizer) -> bool:
        """``opt`` is an L2 (not decoupled) Adam with one group ``[w_i, b_i]`` per layer."""
        layers = list(zip(self.weights, self.biases, strict=True))
        groups = opt.param_groups
        return (
            isinstance(opt, torch.optim.Adam)
            and not opt.defaults.get("decoupled_weight_decay", False)
            and len(groups) == len(layers)
            and all(
                len(g["params"]) == 2 and g["params"][0] is w and g["params"][1] is b
                for g, (w, b) in zip(groups, layers, strict=True)
            )
        )

    def make_optimizer(self, lr: float) -> torch.optim.Optimizer:
        """Fused Adam with one parameter group per layer, so that :meth:`fit` can fold each
        layer's anchor term into that group's L2 ``weight_decay``."""
        lr = require(python_value(lr), positive, "lr")
        fused = self.device.type in ("cpu", "cuda")
        groups = [
            {"params": [w, b], "weight_decay": self.weight_decay}
            for w, b in zip(self.weights, self.biases, strict=True)
        ]
        return torch.optim.Adam(groups, lr=lr, fused=fused)

    def unanchor(self, weight_decay: float) -> AnchoredEnsemble:
        """Turn the members into plain point estimates with L2 weight decay (no anchors; the
        random initialisation stays): the deterministic ensemble of ME-TRPO / MB-MPO."""
        weight_decay = require(python_value(weight_decay), non_negative, "weight_decay")
        self.gammas = [0.0] * len(self.gammas)
        self.weight_decay = float(weight_decay)
        return self

    # --- the one trainer ---------------------------------------------------------------------
    def fit(
        self,
        X: torch.Tensor,
        Y: torch.Tensor,
        *,
        epochs: int,
        batch_size: int,
        validation: tuple[torch.Tensor, torch.Tensor] | None = None,
        generator: torch.Generator | None = None,
        **trainer: Any,
    ) -> FitResult:
        """One :meth:`EnsembleTrainer.fit` of this ensemble by a new trainer; ``trainer``
        keywords: ``lr`` (1e-3, of a fresh Adam) or ``optimizer``, ``max_steps``,
        ``early_stopping``, ``fused`` (True). A model that refits keeps an
        :class:`EnsembleTrainer`."""
        o = self._trainer_options(trainer)
        batch_size = require(as_int(batch_size), positive_int, "batch_size")
        check_generator(generator)
        X, Y, validation = self._fit_data(X, Y, validation)
        optimizer = o["optimizer"] or self.make_optimizer(o["lr"])
        fitter = EnsembleTrainer(self, optimizer, batch_size, o["early_stopping"], o["fused"])
        result = fitter.fit(X, Y, epochs, validation, generator, o["max_steps"])
        finite = all(bool(torch.isfinite(w).all()) for w in self.parameters())
        if not finite or not all(math.isfinite(x) for x in result.train):
            what = "weights are" if not finite else "training loss is"
            raise NonFiniteError(f"the fit diverged: the members' {what} no longer finite "
                                 f"(mean training loss by epoch {result.train[:3]}...); a "
                                 "smaller lr, or smaller targets")  # fmt: skip
        return result

    def _trainer_options(self, trainer: dict[str, Any]) -> dict[str, Any]:
        """:meth:`fit`'s trainer keywords over their defaults, each checked (``lr`` by
        :meth:`make_optimizer`)."""
        options = {"lr": 1e-3, "optimizer": None, "max_steps": None, "early_stopping": None,
                   "fused": True}  # fmt: skip
        unknown = set(trainer) - set(options)
        if unknown:
            raise TypeError(f"fit got {sorted(unknown)}; a trainer takes {', '.join(options)}")
        o = {**options, **trainer}
        if o["optimizer"] is not None:
            if not isinstance(o["optimizer"], torch.optim.Optimizer):
                raise TypeError(f"optimizer must be a torch.optim.Optimizer of this ensemble's "
                                f"parameters, got {type(o['optimizer']).__name__}")  # fmt: skip
            held = {id(p) for group in o["optimizer"].param_groups for p in group["params"]}
            if not all(id(p) in held for p in self.parameters()):  # it would train nothing
                raise ValueError("optimizer does not hold this ensemble's parameters (give "
                                 "ens.make_optimizer(lr))")  # fmt: skip
        if not isinstance(o["early_stopping"], EarlyStopping | None):
            raise TypeError(f"early_stopping must be an EarlyStopping or None, got "
                            f"{o['early_stopping']!r}")  # fmt: skip
        check_flag(o["fused"], "fused")
        return o

    def _fit_data(self, X, Y, validation):
        """:meth:`fit`'s data as tensors (NumPy arrays too), finite, the validation a pair;
        shapes are the trainer's to check."""
        X, Y = self.as_input(X, "X"), self.as_input(Y, "Y")
        if validation is not None:
            if not isinstance(validation, tuple | list) or len(validation) != 2:
                size = f" of {len(validation)}" if isinstance(validation, tuple | list) else ""
                raise ValueError(f"validation must be a pair (X_val, Y_val), got "
                                 f"{type(validation).__name__}{size}")  # fmt: skip
            validation = (self.as_input(validation[0], "validation X"),
                          self.as_input(validation[1], "validation Y"))  # fmt: skip
        for name, t in (("X", X), ("Y", Y), *zip(("validation X", "validation Y"),
                                                 validation or (), strict=False)):  # fmt: skip
            if t.is_floating_point() and not torch.isfinite(t).all():
                raise ValueError(f"{name} holds non-finite values (NaN or inf); the ensemble "
                                 "fits finite data only")  # fmt: skip
        return X, Y, validation

    def member_mse(
        self, X: torch.Tensor, Y: torch.Tensor, chunk: int = 8192, keep_predictions: bool = False
    ):
        """Per-member mean squared error (summed over outputs) on (X, Y): ``[K]``; with
        ``keep_predictions`` also the members' predictions ``[K, N, out]`` (the rows
        :meth:`members` gives: ``chunk`` is a multiple of :data:`PREDICT_CHUNK`)."""
        X, Y = self.as_input(X, "X").to(self.device), self.as_input(Y, "Y").to(self.device)
        N = X.shape[0] if X.dim() else 0
        if X.shape != (N, self.in_dim) or Y.shape != (N, self.out_dim):  # no broadcast
            raise ValueError(f"member_mse takes X [N, {self.in_dim}] and Y [N, {self.out_dim}], "
                             f"got {tuple(X.shape)} and {tuple(Y.shape)}")  # fmt: skip
        chunk = require(as_int(chunk), positive_int, "chunk")
        check_flag(keep_predictions, "keep_predictions")
        total = torch.zeros(self.K, device=self.device)
        kept = []
        for s in range(0, X.shape[0], chunk):
            f = self.members(X[s : s + chunk])
            total += (f - Y[s : s + chunk]).pow(2).sum((1, 2))
            if keep_predictions:
                kept.append(f)
        mse = total / max(X.shape[0], 1)
        if not keep_predictions:
            return mse
        return mse, torch.cat(kept, dim=1) if kept else Y.new_zeros((self.K, 0, self.out_dim))


@dataclass
class FitResult:
    """What one fit did: per epoch the mean minibatch loss (members averaged: the data term, or
    all of eq. 13 on the reference path) and every member's validation MSE; the epochs and
    gradient steps run; with validation, each member's error with the weights it ends with
    (``best_val [K]``) and, under early stopping, its hold-out predictions with those weights
    (``best_predictions [K, N_val, out]``: what a pass over the hold-out would compute)."""

    train: list[float]
    val: list[torch.Tensor]
    epochs: int
    steps: int
    best_val: torch.Tensor | None = None
    best_predictions: torch.Tensor | None = None

    def __getitem__(self, key: str) -> Any:  # the mapping a fit returned before
        return getattr(self, key)


class EnsembleTrainer:
    """The one trainer of an :class:`AnchoredEnsemble` (mbrl-lib's ``ModelTrainer`` holds the
    same state): its optimiser, whose Adam state carries over from fit to fit (warm start), the
    minibatch size, GL early stopping, and the fused anchor step. Each :meth:`fit` minimises
    eq. 13 for every member, each member on its own shuffle."""

    def __init__(
        self,
        ens: AnchoredEnsemble,
        optimizer: torch.optim.Optimizer,
        batch_size: int,
        early_stopping: EarlyStopping | None = None,
        fused: bool = True,
    ) -> None:
        self.ens, self.optimizer, self.batch_size = ens, optimizer, batch_size
        self.early_stopping, self.fused = early_stopping, fused

    def fit(
        self,
        X: torch.Tensor,
        Y: torch.Tensor,
        epochs: int,
        validation: tuple[torch.Tensor, torch.Tensor] | None = None,
        generator: torch.Generator | None = None,
        max_steps: int | None = None,
    ) -> FitResult:
        """At most ``epochs`` epochs and ``max_steps`` gradient steps. With ``validation=(Xv,
        Yv)`` each epoch ends with every member's validation MSE; with early stopping too,
        Prechelt's GL criterion ends the fit and every member gets back its best weights.
        ``fused=False`` differentiates :meth:`AnchoredEnsemble.loss` as written (the reference
        the fast path is tested against)."""
        ens, opt = self.ens, self.optimizer
        epochs = require(as_int(epochs), positive_int, "epochs")
        max_steps = require(as_int(max_steps), optional(positive_int), "max_steps")
        N = X.shape[0] if X.dim() else 0  # a number is no dataset
        if X.shape != (N, ens.in_dim) or Y.shape != (N, ens.out_dim):
            raise ValueError(
                f"X must be [N, {ens.in_dim}] and Y [N, {ens.out_dim}], "
                f"got {tuple(X.shape)} and {tuple(Y.shape)}"
            )
        if N == 0:
            raise ValueError("cannot fit on an empty dataset")
        if validation is not None:  # a broadcast shape would give a wrong validation loss
            Xv, Yv = validation
            Nv = Xv.shape[0] if Xv.dim() else 0
            if Nv == 0 or Xv.shape != (Nv, ens.in_dim) or Yv.shape != (Nv, ens.out_dim):
                raise ValueError(
                    f"validation must be (X [Nv, {ens.in_dim}], Y [Nv, {ens.out_dim}]) with "
                    f"Nv >= 1, got {tuple(Xv.shape)} and {tuple(Yv.shape)}"
                )
        if self.early_stopping is not None and validation is None:
            raise ValueError("early_stopping needs validation data")
        anchor_consts = ens._fuse_anchor_into(opt, N) if self.fused else None
        if anchor_consts is None and ens._layered(opt):
            for group in opt.param_groups:  # the reference path: eq. 13 by autograd
                group["weight_decay"] = ens.weight_decay
        X, Y = X.to(ens.device), Y.to(ens.device)
        stop = self.early_stopping.start(ens, *validation) if self.early_stopping else None
        result = FitResult(train=[], val=[], epochs=0, steps=0)
        for _ in range(epochs):
            budget_left = self._epoch(X, Y, anchor_consts, generator, max_steps, result)
            result.epochs += 1
            if validation is not None:
                val, f = ens.member_mse(*validation, keep_predictions=True)
                result.val.append(val)
                if stop is not None and stop.update(val, f):
                    break
            if not budget_left:
                break
        if stop is not None:
            result.best_val = stop.restore()
            result.best_predictions = stop.best_predictions
        elif validation is not None:
            result.best_val = result.val[-1] if result.val else None
        return result

    def _epoch(self, X, Y, anchor_consts, generator, max_steps, result: FitResult) -> bool:
        """One pass over a fresh shuffle per member; False once the step budget is spent."""
        ens, opt, N, K = self.ens, self.optimizer, X.shape[0], self.ens.K
        params = [p for layer in zip(ens.weights, ens.biases, strict=True) for p in layer]
        # one permutation per member, drawn outside any compiled region (a generator draw inside
        # a compiled function fails in torch 2.13.0 on the CPU)
        perm = torch.argsort(torch.rand(K, N, generator=generator), dim=1).to(ens.device)
        total = torch.zeros((), device=ens.device)
        n_batches = 0
        budget_left = True
        for start in range(0, N, self.batch_size):
            idx = perm[:, start : start + self.batch_size]
            xb, yb = X[idx], Y[idx]
            opt.zero_grad(set_to_none=True)
            if anchor_consts is None:
                loss = ens.loss(xb, yb, N).sum()  # eq. 13; members are independent
                loss.backward()
                data = loss
            else:  # the same eq. 13 step: Adam's weight_decay adds c theta, -c theta_0 here
                data = ens.data_loss(xb, yb).sum()
                data.backward()
                with torch.no_grad():
                    torch._foreach_add_([p.grad for p in params], anchor_consts)
            opt.step()
            total += data.detach()
            n_batches += 1
            result.steps += 1
            if max_steps is not None and result.steps >= max_steps:
                budget_left = False
                break
        result.train.append(float(total) / n_batches / K)
        return budget_left


@dataclass(frozen=True)
class EarlyStopping:
    """Prechelt's (1998) GL criterion per member, ``GL(t) = 100 (E_va(t) / E_opt(t) - 1)``:
    stop once every member's GL has exceeded ``threshold`` (percent) for ``strips`` consecutive
    epochs (one noisy epoch does not end a fit); every member then gets back its best weights."""

    threshold: float = 5.0
    strips: int = 3

    def __post_init__(self) -> None:
        require(python_value(self.threshold), non_negative, "threshold")  # NaN: never stops
        require(as_int(self.strips), positive_int, "strips")  # 0: stops after one epoch

    def start(self, ens: AnchoredEnsemble, Xv: torch.Tensor, Yv: torch.Tensor) -> _GLRun:
        """The tracker of one fit of ``ens``, starting from its current weights."""
        return _GLRun(self, ens, Xv, Yv)


class _GLRun:
    """One fit's early-stopping state: each member's best validation error and weights."""

    def __init__(self, rule: EarlyStopping, ens: AnchoredEnsemble, Xv, Yv) -> None:
        self.rule = rule
        self.params = list(ens.parameters())
        self.best, self.best_predictions = ens.member_mse(Xv, Yv, keep_predictions=True)
        self.best_state = [p.detach().clone() for p in self.params]
        self.over = torch.zeros(ens.K, dtype=torch.long, device=ens.device)

    @torch.no_grad()
    def update(self, val: torch.Tensor, predictions: torch.Tensor) -> bool:
        """Record one epoch's per-member validation error (and the hold-out predictions it was
        computed from); True when the fit should stop."""
        improved = val < self.best
        self.best = torch.where(improved, val, self.best)
        self.best_predictions = torch.where(
            improved.view(-1, 1, 1), predictions, self.best_predictions
        )
        for p, b in zip(self.params, self.best_state, strict=True):
            b.copy_(torch.where(improved.view(-1, *([1] * (p.dim() - 1))), p, b))
        gl = 100.0 * (val / self.best - 1.0)
        exceeded = gl > self.rule.threshold
        self.over = torch.where(exceeded, self.over + 1, torch.zeros_like(self.over))
        return bool((self.over >= self.rule.strips).all())

    @torch.no_grad()
    def restore(self) -> torch.Tensor:
        """Copy every member's best weights back; returns their validation errors ``[K]``."""
        for p, b in zip(self.params, self.best_state, strict=True):
            p.copy_(b)
        return self.best
