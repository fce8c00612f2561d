"""Policy and value networks (Appendix A.2, "Policy").

``a ~ N(mu(s), sigma)`` with ``mu`` an MLP of two tanh layers of 128 units and ``sigma`` a
state-independent vector initialised to 1; Xavier-initialised weights (Glorot & Bengio 2010).
"""

from __future__ import annotations

import math

import numpy as np
import torch
from torch import nn


def mlp(
    in_dim: int,
    out_dim: int,
    hidden: tuple[int, ...],
    activation: type[nn.Module] = nn.Tanh,
    generator: torch.Generator | None = None,
    init: str = "xavier",
) -> nn.Sequential:
    """An MLP with zero biases and Xavier-uniform weights (Appendix A.2) or, with
    ``init="orthogonal"``, orthogonal weights of gain sqrt(2) in hidden layers and 1 at the output
    (the convention of Stable-Baselines3 and CleanRL)."""
    if init not in INITS:
        raise ValueError(f"init must be one of {INITS}, got {init!r}")
    layers: list[nn.Module] = []
    dims = (in_dim, *hidden)
    for a, b in zip(dims[:-1], dims[1:], strict=True):
        layers += [nn.Linear(a, b), activation()]
    layers.append(nn.Linear(dims[-1], out_dim))
    linears = [m for m in layers if isinstance(m, nn.Linear)]
    for i, m in enumerate(linears):
        if init == "xavier":
            nn.init.xavier_uniform_(m.weight, generator=generator)
        else:
            gain = 1.0 if i == len(linears) - 1 else math.sqrt(2.0)
            nn.init.orthogonal_(m.weight, gain=gain, generator=generator)
        nn.init.zeros_(m.bias)
    return nn.Sequential(*layers)


INITS = ("xavier", "orthogonal")


class ObsNorm(nn.Module):
    """Observations standardised by the running mean and variance of the real observations seen
    so far, clipped to [-clip, clip] (beyond the paper; the VecNormalize of Stable-Baselines3
    that rl-baselines3-zoo's MuJoCo entries use). The statistics are buffers, so they are saved
    with the networks; only :meth:`update` changes them (the algorithm calls it once per
    iteration, after the update, so one iteration's acting and learning see the same statistics).
    """

    def __init__(self, obs_dim: int, clip: float = 10.0, eps: float = 1e-8) -> None:
        super().__init__()
        self.clip, self.eps = clip, eps
        self.register_buffer("mean", torch.zeros(obs_dim, dtype=torch.float64))
        self.register_buffer("var", torch.ones(obs_dim, dtype=torch.float64))
        self.register_buffer("count", torch.zeros((), dtype=torch.float64))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        mean, std = self.mean.to(obs.dtype), (self.var + self.eps).sqrt().to(obs.dtype)
        return ((obs - mean) / std).clamp(-self.clip, self.clip)

    @torch.no_grad()
    def update(self, obs: torch.Tensor | np.ndarray) -> None:
        """Merge the batch ``obs [N, obs_dim]`` into the statistics (the pairwise update of
        Chan, Golub & LeVeque 1979): afterwards they are the mean and the population variance
        of every row ever passed in."""
        x = torch.as_tensor(obs, dtype=torch.float64, device=self.mean.device)
        n = x.shape[0]
        if n == 0:
            return
        b_mean, b_var = x.mean(0), x.var(0, correction=0)
        total = self.count + n
        delta = b_mean - self.mean
        m2 = self.var * self.count + b_var * n + delta**2 * self.count * n / total
        self.mean += delta * n / total
        self.var.copy_(m2 / total)
        self.count.copy_(total)

    def numpy(self) -> tuple[np.ndarray, np.ndarray, float]:
        """``(mean, std, clip)`` for :class:`NumpyPolicy`."""
        std = (self.var + self.eps).sqrt()
        return self.mean.cpu().numpy().copy(), std.cpu().numpy().copy(), self.clip


class ReturnNorm(ObsNorm):
    """Rewards divided by the running std of the discounted return, clipped to [-clip, clip]
    (beyond the paper; SB3's VecNormalize ``norm_reward``). The statistic is the variance of
    every ``G_t = gamma * G_{t-1} + r_t`` of the real trajectories seen so far, each
    trajectory's G starting at 0 (VecNormalize resets its return when an episode ends); the
    rewards are only scaled, not centred, so their sign and the task's optimum are kept."""

    def __init__(self, gamma: float, clip: float = 10.0, eps: float = 1e-8) -> None:
        super().__init__(1, clip, eps)
        self.gamma = gamma

    @torch.no_grad()
    def observe(self, rewards: list[np.ndarray]) -> None:
        """Merge the discounted running returns of each reward sequence into the statistics."""
        from scipy.signal import lfilter  # the recursion G_t = r_t + gamma G_{t-1} in C

        returns = [lfilter([1.0], [1.0, -self.gamma], np.asarray(r, np.float64)) for r in rewards]
        if returns:
            self.update(np.concatenate(returns)[:, None])

    @property
    def std(self) -> float:
        """The std rewards are divided by."""
        return float((self.var + self.eps).sqrt())

    def forward(self, rewards: torch.Tensor) -> torch.Tensor:
        scale = (self.var + self.eps).sqrt().to(rewards.dtype)
        return (rewards / scale).clamp(-self.clip, self.clip)


class GaussianPolicy(nn.Module):
    """Diagonal Gaussian policy with a state-independent log standard deviation; with an
    :class:`ObsNorm` its mean sees standardised observations."""

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        hidden: tuple[int, ...] = (128, 128),
        init_std: float = 1.0,
        generator: torch.Generator | None = None,
        output_scale: float = 1.0,
        init: str = "xavier",
        obs_norm: ObsNorm | None = None,
    ) -> None:
        super().__init__()
        self.obs_dim, self.act_dim = obs_dim, act_dim
        self.mu = mlp(obs_dim, act_dim, hidden, nn.Tanh, generator, init)
        if obs_norm is not None:  # no attribute otherwise: the paper's networks' keys unchanged
            self.obs_norm = obs_norm
        with torch.no_grad():  # a near-zero initial mean keeps early actions off the box limits
            self.mu[-1].weight.mul_(output_scale)
        self.log_std = nn.Parameter(torch.full((act_dim,), math.log(init_std)))

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Mean ``[..., act_dim]`` and log-std ``[act_dim]``."""
        if hasattr(self, "obs_norm"):
            obs = self.obs_norm(obs)
        return self.mu(obs), self.log_std

    def log_prob(self, obs: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        mean, log_std = self(obs)
        return gaussian_log_prob(actions, mean, log_std)

    def sample(
        self, obs: torch.Tensor, generator: torch.Generator | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """One action per observation and its log-probability (no gradient)."""
        with torch.no_grad():
            return gaussian_sample(*self(obs), generator)

    def entropy(self) -> torch.Tensor:
        return (self.log_std + 0.5 * (1.0 + LOG_2PI)).sum()

    def numpy_snapshot(self, params: dict[str, torch.Tensor] | None = None) -> NumpyPolicy:
        """A frozen numpy copy for fast single-state acting in the simulator loop: of this
        policy, or of a parameter dict of its shape (``torch.func``, e.g. an adapted policy)."""
        p = dict(self.named_parameters()) if params is None else params
        linears = [f"mu.{n}" for n, m in self.mu.named_children() if isinstance(m, nn.Linear)]

        def array(t: torch.Tensor) -> np.ndarray:
            return t.detach().cpu().double().numpy()

        return NumpyPolicy(
            [array(p[f"{n}.weight"]).T.copy() for n in linears],
            [array(p[f"{n}.bias"]).copy() for n in linears],
            array(p["log_std"]).copy(),
            self.obs_norm.numpy() if hasattr(self, "obs_norm") else None,
        )


LOG_2PI = math.log(2.0 * math.pi)


def gaussian_sample(
    mean: torch.Tensor, log_std: torch.Tensor, generator: torch.Generator | None = None
) -> tuple[torch.Tensor, torch.Tensor]:
    """``a = mean + exp(log_std) eps`` and ``log N(a; mean, exp(log_std)^2)`` (summed over the
    action dimension); ``log_std`` broadcasts against ``mean`` (``[act]``, or ``[G, 1, act]`` for
    one policy per group of rows)."""
    eps = torch.randn(mean.shape, generator=generator, device=mean.device, dtype=mean.dtype)
    logp = -0.5 * (eps * eps).sum(-1) - log_std.sum(-1) - 0.5 * mean.shape[-1] * LOG_2PI
    return mean + log_std.exp() * eps, logp


def gaussian_log_prob(
    actions: torch.Tensor, mean: torch.Tensor, log_std: torch.Tensor
) -> torch.Tensor:
    z = (actions - mean) * torch.exp(-log_std)
    return -0.5 * (z * z).sum(-1) - log_std.sum() - 0.5 * actions.shape[-1] * LOG_2PI


class NumpyPolicy:
    """The policy's tanh MLP in numpy (float64): torch's per-call overhead (~10 us per op) costs
    more than the whole matmul for one 12-dimensional state, and the simulator loop acts one state
    at a time. Log-probabilities for updates are recomputed in torch from the stored actions."""

    def __init__(
        self,
        weights: list[np.ndarray],
        biases: list[np.ndarray],
        log_std: np.ndarray,
        obs_norm: tuple[np.ndarray, np.ndarray, float] | None = None,
    ):
        self.weights, self.biases, self.log_std = weights, biases, log_std
        self.std = np.exp(log_std)
        self.obs_norm = obs_norm  # (mean, std, clip) of ObsNorm.numpy(), or None

    def mean(self, obs: np.ndarray) -> np.ndarray:
        h = obs
        if self.obs_norm is not None:
            mean, std, clip = self.obs_norm
            h = np.clip((obs - mean) / std, -clip, clip)
        last = len(self.weights) - 1
        for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            h = h @ w + b
            if i < last:
                h = np.tanh(h)
        return h

    def sample(self, obs: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """Actions ``[..., act_dim]`` and their log-probabilities ``[...]``."""
        mean = self.mean(obs)
        eps = rng.standard_normal(mean.shape)
        logp = -0.5 * (eps * eps).sum(-1) - self.log_std.sum() - 0.5 * len(self.std) * LOG_2PI
        return mean + self.std * eps, logp


class ValueNet(nn.Module):
    """State-value function V(s): a tanh MLP (two layers of 128 units by default)."""

    def __init__(
        self,
        obs_dim: int,
        hidden: tuple[int, ...] = (128, 128),
        generator: torch.Generator | None = None,
        init: str = "xavier",
        obs_norm: ObsNorm | None = None,
    ) -> None:
        super().__init__()
        self.v = mlp(obs_dim, 1, hidden, nn.Tanh, generator, init)
        if obs_norm is not None:  # the policy's statistics, shared
            self.obs_norm = obs_norm

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        if hasattr(self, "obs_norm"):
            obs = self.obs_norm(obs)
        return self.v(obs).squeeze(-1)
