"""Trust Region Policy Optimisation (Schulman et al. 2015a), eq. 4.

Natural-gradient direction by conjugate gradient on the Fisher-vector product of the mean KL,
step scaled to the KL limit, then a backtracking line search that accepts a step only if the
measured KL is within the limit and the surrogate improves. The value net is fitted by Adam.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch
from torch.nn.utils import vector_to_parameters

from mbpge.algorithms.base import (
    PAPER_POLICY,
    OnPolicyAlgorithm,
    PolicyConfig,
    register_algorithm,
)
from mbpge.algorithms.functional import (
    flat,
    gaussian_kl,
    kl_hessian_fvp,
    line_search,
    natural_step,
    normalized,
)
from mbpge.config import (
    boolean,
    check_config,
    non_negative,
    open_unit_interval,
    positive,
    positive_int,
    setting,
)
from mbpge.data import Trajectory, TrajectoryBatch
from mbpge.nets import gaussian_log_prob


@dataclass
class TrustRegionConfig(PolicyConfig):
    """The trust-region step of eq. 4, shared by TRPO and MB-MPO's outer step."""

    max_kl: float = setting(0.01, positive)
    """delta of eq. 4: bound on the mean KL of the joint action Gaussian (not sb3-contrib's
    per-dimension average: its target_kl is a true-KL bound of target_kl * act_dim)."""
    cg_iters: int = setting(15, positive_int)
    """Conjugate-gradient iterations."""
    cg_damping: float = setting(0.1, non_negative)
    """Damping added to the Fisher-vector product."""
    line_search_steps: int = setting(10, positive_int)
    """Maximum backtracking steps."""
    line_search_shrink: float = setting(0.8, open_unit_interval)
    """Step fraction multiplier per backtracking step."""


@dataclass
class TRPOConfig(TrustRegionConfig):
    """TRPO settings; defaults are the paper's Table 2 (sb3-contrib's where the paper is silent)."""

    t_min: int = setting(2048, positive_int)
    """T_min: collect whole real trajectories until the batch has at least this many steps."""
    value_lr: float = setting(1e-3, positive)
    """Adam step size of the value net."""
    value_epochs: int = setting(10, positive_int)
    """Passes over the batch fitting the value net per iteration."""
    value_minibatch_size: int = setting(128, positive_int)
    """Minibatch size of the value fit."""
    normalize_advantages: bool = setting(True, boolean)
    """Normalise advantages to zero mean and unit std."""


@register_algorithm
class TRPO(OnPolicyAlgorithm):
    """TRPO on real trajectories: the paper's second model-free baseline."""

    name = "trpo"
    config_cls = TRPOConfig

    @classmethod
    def paper_settings(cls, task: str | None) -> dict[str, Any]:
        """Table 2: max KL 0.01, T_min 2048."""
        return {**PAPER_POLICY, "max_kl": 0.01, "t_min": 2048}

    @classmethod
    def validate_config(cls, config: TRPOConfig) -> None:
        check_config(config)

    def setup(self) -> None:
        self.value_optimizer = torch.optim.Adam(self.value.parameters(), lr=self.config.value_lr)

    def policy_step(
        self, obs: torch.Tensor, act: torch.Tensor, adv: torch.Tensor
    ) -> dict[str, float]:
        """One trust-region step on (obs, act, adv); returns KL, improvement, line-search info."""
        cfg = self.config
        params = list(self.policy.parameters())
        with torch.no_grad():
            mean_old, log_std_old = self.policy(obs)
            # forward returns the log-std Parameter itself: without a copy the "old" log-std
            # would follow every trial step, dropping the std from the KL and the Fisher
            log_std_old = log_std_old.clone()
            logp_old = gaussian_log_prob(act, mean_old, log_std_old)

        def surrogate() -> torch.Tensor:  # eq. 4 objective
            mean, log_std = self.policy(obs)
            return (torch.exp(gaussian_log_prob(act, mean, log_std) - logp_old) * adv).mean()

        def mean_kl() -> torch.Tensor:
            mean, log_std = self.policy(obs)
            return gaussian_kl(mean_old, log_std_old, mean, log_std).mean()

        surr = surrogate()
        g = flat(torch.autograd.grad(surr, params))
        kl_grad = flat(torch.autograd.grad(mean_kl(), params, create_graph=True))
        fvp = kl_hessian_fvp(kl_grad, params, cfg.cg_damping)
        full_step = natural_step(fvp, g, cfg.max_kl, cfg.cg_iters)
        old = flat(params).detach()
        surr_old = surr.item()

        @torch.no_grad()
        def try_fraction(frac: float) -> tuple[float, float]:
            vector_to_parameters(old + frac * full_step, params)
            return mean_kl().item(), surrogate().item() - surr_old

        accepted, frac, kl, improve = line_search(
            try_fraction, cfg.max_kl, cfg.line_search_steps, cfg.line_search_shrink
        )
        if not accepted:
            with torch.no_grad():
                vector_to_parameters(old, params)
        return {
            "kl": kl,
            "improvement": improve,
            "step_fraction": frac,
            "line_search_accepted": float(accepted),
        }

    def update(self, trajectories: TrajectoryBatch | list[Trajectory]) -> dict[str, float]:
        """One TRPO update on whole trajectories of any source (a batch, or a list of them)."""
        cfg = self.config
        batch = TrajectoryBatch.of(trajectories, self.device)
        adv, ret = batch.advantages(self.value, cfg.gamma, cfg.gae_lambda, cfg.bootstrap_at_horizon)
        m = batch.mask
        obs, act, adv, ret = batch.obs[:, :-1][m], batch.actions[m], adv[m], ret[m]
        if cfg.normalize_advantages and adv.numel() > 1:
            adv = normalized(adv)
        stats = self.policy_step(obs, act, adv)
        n = obs.shape[0]
        losses = []
        for _ in range(cfg.value_epochs):
            perm = torch.randperm(n, generator=self.torch_gen).to(self.device)
            for start in range(0, n, cfg.value_minibatch_size):
                idx = perm[start : start + cfg.value_minibatch_size]
                loss = (self.value(obs[idx]) - ret[idx]).pow(2).mean()
                self.value_optimizer.zero_grad(set_to_none=True)
                loss.backward()
                self.value_optimizer.step()
                losses.append(loss.item())
        return {
            **stats,
            "value_loss": sum(losses) / len(losses),
            "policy_std": float(self.policy.log_std.detach().exp().mean()),
            "update_samples": n,
        }

    def extra_state(self) -> dict[str, Any]:
        return {"value_optimizer": self.value_optimizer.state_dict()}

    def load_extra_state(self, state: dict[str, Any]) -> None:
        self.value_optimizer.load_state_dict(state["value_optimizer"])
