"""Proximal Policy Optimisation (Schulman et al. 2017), clipped objective eq. 5.

``PPO.update(trajectories)`` takes a list of whole trajectories from any source (real or
imagined); MBPGE calls it with its enriched batch U_PPO.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import torch

from mbpge.algorithms.base import (
    PAPER_POLICY,
    OnPolicyAlgorithm,
    PolicyConfig,
    register_algorithm,
)
from mbpge.algorithms.functional import normalized
from mbpge.config import (
    ConfigError,
    boolean,
    check_config,
    non_negative,
    number,
    optional,
    positive,
    positive_int,
    setting,
)
from mbpge.data import Trajectory, TrajectoryBatch
from mbpge.nets import ReturnNorm


@dataclass
class PPOConfig(PolicyConfig):
    """PPO settings; defaults are the paper's Table 2 (and SB3's where the paper is silent)."""

    t_min: int = setting(2048, positive_int)
    """T_min: collect whole real trajectories until the batch has at least this many steps."""
    n_epochs: int = setting(10, positive_int)
    """Passes over the batch per update (paper silent; SB3 default)."""
    minibatch_size: int = setting(64, positive_int)
    """M: minibatch size (unused where ``n_minibatches`` is set)."""
    n_minibatches: int | None = setting(
        None, optional(positive_int), "an integer from 1 to 2**31 - 1, or null (by minibatch_size)"
    )
    """Beyond the paper: each epoch splits the batch into this many minibatches of near-equal
    size (sizes differ by at most 1; SB3's and CleanRL's ``num_minibatches``), so the gradient
    steps per update are fixed and a larger batch lowers each step's variance instead of adding
    steps; None: minibatches of ``minibatch_size`` (the paper). In full: docs/switches.md."""
    lr: float = setting(3e-4, positive)
    """Adam step size (policy and value)."""
    log_std_lr: float | None = setting(None, optional(positive), "a number > 0, or null (lr)")
    """Beyond the paper: Adam step size of the policy's state-independent log std alone (its
    own parameter group), so the exploration noise can be learned faster or slower than the
    networks; None: ``lr``, one step size for all (the paper). In full: docs/switches.md."""
    clip_eps: float = setting(0.2, positive)
    """epsilon of the clipped objective (eq. 5)."""
    value_coef: float = setting(0.5, non_negative)
    """Weight of the value loss."""
    entropy_coef: float = setting(0.0, non_negative)
    """Weight of the entropy bonus (0: none); with ``target_entropy``, its starting value."""
    target_entropy: float | None = setting(None, optional(number), "a number, or null")
    """Beyond the paper: the entropy bonus's weight alpha is learned so that the policy's
    entropy per action dimension holds at this target, as SAC tunes its temperature (Haarnoja
    et al. 2018, 'Soft Actor-Critic Algorithms and Applications', sec. 5): after every gradient
    step, log alpha takes an Adam step (step size ``lr``) on ``log alpha x (entropy - target)``,
    so alpha grows while the entropy is below the target and shrinks above it; it needs
    ``entropy_coef`` > 0 (alpha's start). A Gaussian's entropy per dimension is
    0.5 + 0.5 log(2 pi) + log std: std 0.3 is 0.215. None: a fixed weight (the paper: 0). In
    full: docs/switches.md."""
    max_grad_norm: float = setting(0.5, non_negative, "a number >= 0 (0 disables)")
    """Global gradient-norm clip (0 disables)."""
    norm_reward: bool = setting(False, boolean)
    """Beyond the paper: the rewards of every trajectory the update sees (real and imagined) are
    divided by the running std of the real discounted return and clipped to +-10 (SB3's
    VecNormalize ``norm_reward``, as rl-baselines3-zoo's MuJoCo entries use); the statistics
    take each iteration's real trajectories before its update. False: raw rewards (the
    paper). In full: docs/switches.md."""
    normalize_advantages: bool = setting(True, boolean)
    """Normalise advantages over the whole batch to zero mean and unit std."""
    target_kl: float | None = setting(
        None, optional(positive), "a number > 0, or null (never stop)"
    )
    """Stop the epochs early when the approximate KL exceeds this (None: never)."""
    policy_std_min: float | None = setting(
        None, optional(positive), "a number > 0, or null (no floor)"
    )
    """Beyond the paper: after every gradient step the policy's std is projected up to at least
    this (log_std clamped); None: no floor (the paper). In full: docs/switches.md."""
    log_grad_cosine: bool = setting(False, boolean)
    """Logging only: before each update, the cosine between the policy-gradient estimates of
    two halves of its batch (trajectories alternately; ``grad_cosine`` in the log), a measure
    of the gradient's quality (near 1: both halves agree, near 0: noise); one extra backward
    pass per update, nothing else of the run changes. False: not logged."""
    compile_loss: bool = setting(False, boolean)
    """Speed only: each minibatch's loss through ``torch.compile`` (other rounding, so not bit for
    bit the eager run); False: eager PyTorch. Its costs: docs/speed.md."""


LONG_EPISODES = 1000
"""Episodes of at least this many steps (Gymnasium's own horizon of its MuJoCo tasks) get PPO's
long-episode base in the default profile (:data:`LONG_EPISODE_PPO`)."""

LONG_EPISODE_PPO: dict[str, Any] = {
    "obs_norm": True,  # observations standardised by their running statistics
    "norm_reward": True,  # rewards scaled by the running std of the discounted return
    "init_std": 0.135,  # rl-baselines3-zoo's log_std_init -2 (the paper's 1.0 below)
    "t_min": 1000,  # an update per 1000-step episode, not per ~3 (HalfCheetah's gain)
    "gamma": 0.995,  # a longer discount (Hopper's and Walker2d's gain)
}
"""PPO's long-episode base (issue 50's base screens, rounds 1-3 on seeds 10-12,
``results/beyond/base/README.md``): laid over the
defaults by the default profile at episodes of :data:`LONG_EPISODES` steps or more, so that
``mbpge train --algo ppo --task HalfCheetah-v5`` runs it; the paper profile and the 200-step
tasks keep their settings."""

PAPER_PPO: dict[str, Any] = {
    "minibatch_size": 64,  # Tables 1-2: M
    "clip_eps": 0.2,  # Tables 1-2: epsilon
    "lr": 3e-4,  # Tables 1-2: Adam step size
}
"""PPO settings of the paper's Tables 1-2 (PPO alone also has T_min = 2048)."""


def check_ppo(config: PPOConfig) -> None:
    """:func:`check_config`, and the rules between PPO's fields (PPO and MBPGE's update)."""
    check_config(config)
    if config.target_entropy is not None and config.entropy_coef <= 0:
        raise ConfigError(
            f"PPOConfig.target_entropy = {config.target_entropy!r} learns the entropy weight "
            f"from entropy_coef (its start), which is {config.entropy_coef!r}; allowed: "
            "entropy_coef > 0 with target_entropy (e.g. entropy_coef=0.001)"
        )


def minibatch_bounds(n: int, size: int, count: int | None) -> list[tuple[int, int]]:
    """``(start, stop)`` of each minibatch of an epoch over ``n`` rows: slices of ``size`` (the
    last one shorter), or with ``count`` exactly ``min(count, n)`` slices whose sizes differ by
    at most 1 (``n_minibatches``: the same number of gradient steps at any batch size)."""
    if count is None:
        return [(s, min(s + size, n)) for s in range(0, n, size)]
    k = min(count, n)
    cuts = [i * n // k for i in range(k + 1)]
    return list(zip(cuts[:-1], cuts[1:], strict=True))


def explained_variance(pred: torch.Tensor, target: torch.Tensor) -> float:
    var = target.var()
    return float("nan") if var == 0 else float(1.0 - (target - pred).var() / var)


class PPOLearner:
    """The PPO update on any list of trajectories; shared by :class:`PPO` and MBPGE."""

    def __init__(self, policy, value, config: PPOConfig, generator: torch.Generator, device):
        self.policy, self.value, self.config = policy, value, config
        self.generator, self.device = generator, device
        params = list(policy.parameters()) + list(value.parameters())
        self.params = params
        self.return_norm = ReturnNorm(config.gamma) if config.norm_reward else None
        self.log_alpha = None  # target_entropy: the learned log weight of the entropy bonus
        if config.target_entropy is not None:
            start = torch.tensor(math.log(config.entropy_coef), device=device)
            self.log_alpha = start.requires_grad_()
            self.alpha_optimizer = torch.optim.Adam([self.log_alpha], lr=config.lr)
        groups: list[dict[str, Any]] = [{"params": params}]
        if config.log_std_lr is not None:  # log std in a group of its own, with its step size
            rest = [p for p in params if p is not policy.log_std]
            groups = [{"params": rest}, {"params": [policy.log_std], "lr": config.log_std_lr}]
        # fused Adam: one kernel for all parameters (its cost: docs/speed.md)
        self.optimizer = torch.optim.Adam(groups, lr=config.lr, fused=True)
        # dynamic shapes: the last minibatch of an epoch is smaller, and one compile serves all
        self.loss_fn = (
            torch.compile(self.minibatch_loss, dynamic=True)
            if config.compile_loss
            else self.minibatch_loss
        )

    def observe_real(self, real: list[Trajectory]) -> None:
        """Merge an iteration's real trajectories into the return statistics of
        ``norm_reward`` (a no-op without it); the algorithm calls it before that iteration's
        update, so even the first update sees scaled rewards."""
        if self.return_norm is not None:
            self.return_norm.observe([t.rewards for t in real])

    def update(self, trajectories: TrajectoryBatch | list[Trajectory]) -> dict[str, float]:
        """One update on whole trajectories of any source (a batch, or a list of them)."""
        flat = self.flatten(trajectories)
        cosine = self.grad_cosine(*flat) if self.config.log_grad_cosine else None
        stats = self.update_flat(*flat[:5])
        if self.return_norm is not None:
            stats["return_norm_std"] = self.return_norm.std
        if cosine is not None:
            stats["grad_cosine"] = cosine
        if self.log_alpha is not None:
            stats["entropy_coef"] = float(self.entropy_weight())
        return stats

    def grad_cosine(self, obs, act, logp_old, adv, ret, traj) -> float:
        """Cosine between the policy gradients of eq. 5's surrogate (at ratio 1, advantages
        normalised over the whole batch as the update does) on the steps of the even and of the
        odd trajectories; NaN with fewer than two trajectories or a zero gradient."""
        if self.config.normalize_advantages and adv.numel() > 1:
            adv = normalized(adv)
        params = [p for p in self.policy.parameters() if p.requires_grad]
        grads = []
        for half in (traj % 2 == 0, traj % 2 == 1):
            if not bool(half.any()):
                return float("nan")
            ratio = (self.policy.log_prob(obs[half], act[half]) - logp_old[half]).exp()
            g = torch.autograd.grad(-(ratio * adv[half]).mean(), params)
            grads.append(torch.cat([x.reshape(-1) for x in g]))
        a, b = grads
        norm = a.norm() * b.norm()
        return float("nan") if norm == 0 else float(a @ b / norm)

    def flatten(self, trajectories: TrajectoryBatch | list[Trajectory]) -> tuple[torch.Tensor, ...]:
        """:meth:`update_flat`'s inputs from whole trajectories: the valid steps' ``(obs, act,
        logp_old, adv, ret)``, advantages and returns by GAE with the current V, then each
        step's trajectory index (for :meth:`grad_cosine`)."""
        batch = TrajectoryBatch.of(trajectories, self.device)
        if self.return_norm is not None:  # norm_reward: GAE and V on scaled rewards
            batch = dataclasses.replace(batch, rewards=self.return_norm(batch.rewards))
        adv, ret = batch.advantages(
            self.value, self.config.gamma, self.config.gae_lambda, self.config.bootstrap_at_horizon
        )
        m = batch.mask
        obs, act = batch.obs[:, :-1][m], batch.actions[m]
        logp_old, adv, ret = batch.log_probs[m], adv[m], ret[m]
        traj = torch.arange(m.shape[0], device=m.device)[:, None].expand_as(m)[m]
        return obs, act, logp_old, adv, ret, traj

    def update_flat(
        self,
        obs: torch.Tensor,
        act: torch.Tensor,
        logp_old: torch.Tensor,
        adv: torch.Tensor,
        ret: torch.Tensor,
    ) -> dict[str, float]:
        """The clipped-objective epochs on flat per-step tensors (advantages already computed)."""
        cfg = self.config
        if cfg.normalize_advantages and adv.numel() > 1:
            adv = normalized(adv)
        n = obs.shape[0]
        bounds = minibatch_bounds(n, cfg.minibatch_size, cfg.n_minibatches)
        stats: dict[str, list[torch.Tensor]] = {"pg": [], "vf": [], "kl": [], "clip": []}
        stop = False
        for _ in range(cfg.n_epochs):
            perm = torch.randperm(n, generator=self.generator).to(self.device)
            # one gather per epoch; the minibatches are then contiguous slices (views), the
            # same rows in the same order as indexing each minibatch
            epoch = [x.index_select(0, perm) for x in (obs, act, logp_old, adv, ret)]
            for start, stop_at in bounds:
                kl = self._minibatch_step(*(x[start:stop_at] for x in epoch), stats=stats)
                if cfg.target_kl is not None and kl.item() > 1.5 * cfg.target_kl:
                    stop = True
                    break
            if stop:
                break
        with torch.no_grad():
            ev = explained_variance(self.value(obs), ret)

        def mean(xs: list[torch.Tensor]) -> float:
            return float(torch.stack(xs).mean())

        return {
            "policy_loss": mean(stats["pg"]),
            "value_loss": mean(stats["vf"]),
            "approx_kl": float(stats["kl"][-1]),
            "clip_fraction": mean(stats["clip"]),
            "explained_variance": ev,
            "entropy": float(self.policy.entropy().detach()),
            "policy_std": float(self.policy.log_std.detach().exp().mean()),
            "update_samples": n,
        }

    def _minibatch_step(self, o, a_t, lp_old, a, r, *, stats: dict[str, list]):
        """One gradient step of eq. 5 plus the value loss on one minibatch; appends its
        statistics to ``stats`` and returns its KL estimate."""
        cfg = self.config
        loss, pg_loss, vf_loss, ratio, log_ratio = self.loss_fn(o, a_t, lp_old, a, r)
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        if cfg.max_grad_norm:
            torch.nn.utils.clip_grad_norm_(self.params, cfg.max_grad_norm)
        self.optimizer.step()
        if cfg.policy_std_min is not None:
            with torch.no_grad():  # projected gradient step: the floor binds only where crossed
                self.policy.log_std.clamp_(min=math.log(cfg.policy_std_min))
        if self.log_alpha is not None:
            self.tune_alpha()
        with torch.no_grad():  # kept as tensors: no per-minibatch sync with .item()
            kl = ((ratio - 1) - log_ratio).mean()  # Schulman's k3 estimator
            stats["pg"].append(pg_loss.detach())
            stats["vf"].append(vf_loss.detach())
            stats["kl"].append(kl)
            stats["clip"].append(((ratio - 1).abs() > cfg.clip_eps).float().mean())
        return kl

    def tune_alpha(self) -> None:
        """``target_entropy``: one Adam step on ``log alpha x (entropy - target)`` (SAC's
        temperature loss for a state-independent std): alpha grows while the entropy per action
        dimension is below the target."""
        per_dim = self.policy.entropy().detach() / self.policy.act_dim
        loss = self.log_alpha * (per_dim - self.config.target_entropy)
        self.alpha_optimizer.zero_grad(set_to_none=True)
        loss.backward()
        self.alpha_optimizer.step()

    def entropy_weight(self) -> float | torch.Tensor:
        """The entropy bonus's weight now: ``entropy_coef``, or the learned alpha."""
        if self.log_alpha is None:
            return self.config.entropy_coef
        return self.log_alpha.detach().exp()

    def minibatch_loss(self, o, a_t, lp_old, a, r):
        """eq. 5's clipped surrogate plus the value loss (and the entropy bonus) on one
        minibatch: ``(loss, pg_loss, vf_loss, ratio, log_ratio)``."""
        cfg = self.config
        log_ratio = self.policy.log_prob(o, a_t) - lp_old
        ratio = log_ratio.exp()
        # eq. 5: min(r A, clip(r, 1 - eps, 1 + eps) A)
        pg_loss = -torch.min(ratio * a, ratio.clamp(1 - cfg.clip_eps, 1 + cfg.clip_eps) * a).mean()
        vf_loss = (self.value(o) - r).pow(2).mean()
        loss = pg_loss + cfg.value_coef * vf_loss
        if cfg.entropy_coef:  # (target_entropy needs entropy_coef > 0: alpha's start)
            loss = loss - self.entropy_weight() * self.policy.entropy()
        return loss, pg_loss, vf_loss, ratio, log_ratio

    def state_dict(self) -> dict[str, Any]:
        state: dict[str, Any] = {"optimizer": self.optimizer.state_dict()}
        if self.return_norm is not None:  # no key otherwise: older checkpoints stay the same
            state["return_norm"] = self.return_norm.state_dict()
        if self.log_alpha is not None:
            state["log_alpha"] = self.log_alpha.detach().clone()
            state["alpha_optimizer"] = self.alpha_optimizer.state_dict()
        return state

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.optimizer.load_state_dict(state["optimizer"])
        if self.return_norm is not None:
            self.return_norm.load_state_dict(state["return_norm"])
        if self.log_alpha is not None:
            with torch.no_grad():
                self.log_alpha.copy_(state["log_alpha"])
            self.alpha_optimizer.load_state_dict(state["alpha_optimizer"])


@register_algorithm
class PPO(OnPolicyAlgorithm):
    """PPO on real trajectories only: the model-free baseline of the paper."""

    name = "ppo"
    config_cls = PPOConfig

    @classmethod
    def paper_settings(cls, task: str | None) -> dict[str, Any]:
        """Table 2."""
        return {**PAPER_POLICY, **PAPER_PPO, "t_min": 2048}

    @classmethod
    def horizon_settings(cls, horizon: int | None) -> dict[str, Any]:
        """:data:`LONG_EPISODE_PPO` at episodes of :data:`LONG_EPISODES` steps or more."""
        return dict(LONG_EPISODE_PPO) if horizon is not None and horizon >= LONG_EPISODES else {}

    @classmethod
    def validate_config(cls, config: PPOConfig) -> None:
        check_ppo(config)

    def setup(self) -> None:
        self.learner = PPOLearner(self.policy, self.value, self.config, self.torch_gen, self.device)

    def update(self, trajectories: TrajectoryBatch | list[Trajectory]) -> dict[str, float]:
        """One PPO update on ``trajectories`` (any mix of real and imagined); the real ones of a
        list update ``norm_reward``'s return statistics first."""
        if isinstance(trajectories, list):
            self.learner.observe_real([t for t in trajectories if t.source == "real"])
        return self.learner.update(trajectories)

    def extra_state(self) -> dict[str, Any]:
        return self.learner.state_dict()

    def load_extra_state(self, state: dict[str, Any]) -> None:
        self.learner.load_state_dict(state)
