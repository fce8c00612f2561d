"""Model-Based Meta-Policy Optimisation (Clavera et al. 2018), the paper's model-based baseline.

Each member of a deterministic dynamics ensemble is one task of a MAML problem (Finn et al.
2017). Per iteration (Clavera et al., Algorithm 1; settings of the paper's Table 3):

1. collect 20 real trajectories with the current *adapted* policies (4 per member for K = 5),
   add them to D and fit the ensemble (point estimates, weight decay 1e-4, own data order);
2. 5 meta-optimisation steps, each: for every member k imagine 40 trajectories with the
   pre-update policy on member k alone, take one inner vanilla-policy-gradient step
   ``theta'_k = theta + alpha grad J_k(theta)`` (alpha = 0.001), imagine 40 trajectories with
   ``theta'_k`` and improve ``theta`` on the post-update objective
   ``1/K sum_k J_k(theta'_k(theta))``; the meta-gradient goes through the inner step
   (``torch.func``). The outer optimiser is TRPO, as in the original paper.

Advantages are GAE (gamma 0.99, lambda 0.95) on a per-member linear feature baseline
(features ``[s, s^2, t, t^2, t^3, 1]``, ridge regression, the baseline of the original code),
normalised per member. The outer trust region is measured exactly (mean KL between the adapted
policies before and after the step, checked in the line search); its Fisher-vector product uses
the pre-update policy's Fisher on the post-update states, which differs from the adapted
policies' Fisher only through the 0.001-sized inner step.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch
from torch.func import functional_call, grad, jvp, vmap

from mbpge.algorithms.base import (
    PAPER_POLICY,
    register_algorithm,
    return_stats,
)
from mbpge.algorithms.functional import (
    Params,
    flat,
    gaussian_fvp,
    gaussian_kl,
    line_search,
    natural_step,
    normalized,
    unflat,
    weighted_surrogate,
)
from mbpge.algorithms.model_based import PAPER_MODEL, ModelBasedAlgorithm
from mbpge.algorithms.trpo import TrustRegionConfig
from mbpge.collect import collect_real
from mbpge.config import (
    check_config,
    non_negative,
    positive,
    positive_int,
    setting,
)
from mbpge.data import TrajectoryBatch, gae
from mbpge.imagine import Imagination
from mbpge.models import DynamicsConfig
from mbpge.nets import GaussianPolicy, NumpyPolicy, gaussian_log_prob


@dataclass
class MBMPOConfig(TrustRegionConfig):
    """MB-MPO settings; defaults are the paper's Table 3 and Clavera et al. 2018."""

    n_real_trajectories: int = setting(20, positive_int)
    """Real trajectories per iteration, split evenly over the members' adapted policies."""
    meta_steps: int = setting(5, positive_int)
    """Meta-optimisation steps per iteration."""
    n_imagined: int = setting(40, positive_int)
    """Imagined trajectories per member for the inner step and for the meta objective."""
    inner_lr: float = setting(0.001, non_negative)
    """alpha: step size of the inner vanilla policy-gradient step."""
    cg_iters: int = setting(10, positive_int)
    """Conjugate-gradient iterations of the outer step (the KL it bounds is that of the
    adapted policies)."""
    state_bound_factor: float = setting(10.0, positive)
    """Imagined trajectories leaving |s| <= factor * max|s in D| + 1 get zero weight."""
    model: DynamicsConfig = field(
        default_factory=lambda: DynamicsConfig(anchored=False, weight_decay=1e-4, max_steps=100)
    )
    """Dynamics ensemble: same sizes as MBPGE's, point estimates with weight decay 1e-4."""


# --- functional pieces (shared by the algorithm and the tests) ---------------------------------
@dataclass
class MemberBatch:
    """Imagined samples of every member k, flattened per member: ``[K, M, ...]`` rows of member
    k's trajectories, padding weight ``w = 0``."""

    obs: torch.Tensor
    act: torch.Tensor
    adv: torch.Tensor
    """Advantages, normalised per member (0 on padding)."""
    w: torch.Tensor
    n_steps: int = 0
    n_diverged: int = 0
    return_mean: float = float("nan")
    logp_old: torch.Tensor | None = None
    """Post-update batches: log pi(a|s) under the adapted policies that sampled them."""

    def pooled_obs(self) -> torch.Tensor:
        """Every member's real (weight > 0) states in one ``[N, obs]`` tensor."""
        return self.obs.reshape(-1, self.obs.shape[-1])[self.w.reshape(-1) > 0]


def policy_log_prob(policy: GaussianPolicy, params: Params, obs, act) -> torch.Tensor:
    mean, log_std = functional_call(policy, params, (obs,))
    return gaussian_log_prob(act, mean, log_std)


def inner_objective(policy, params: Params, obs, act, adv, w) -> torch.Tensor:
    """Vanilla policy-gradient surrogate J_k = weighted mean of log pi(a|s) A (one member)."""
    return weighted_surrogate(policy_log_prob(policy, params, obs, act), adv, w)


def adapt(policy, params: Params, pre: MemberBatch, inner_lr: float) -> Params:
    """One inner step per member: ``theta'_k = theta + alpha grad J_k(theta)``, from the
    pre-update batch. Differentiable in ``params`` (torch.func composes)."""
    g = vmap(
        grad(lambda p, o, a, adv, w: inner_objective(policy, p, o, a, adv, w)),
        in_dims=(None, 0, 0, 0, 0),
    )(params, pre.obs, pre.act, pre.adv, pre.w)
    return {k: params[k] + inner_lr * g[k] for k in params}


def post_logp(policy, adapted: Params, post: MemberBatch) -> torch.Tensor:
    return vmap(lambda p, o, a: policy_log_prob(policy, p, o, a))(adapted, post.obs, post.act)


def post_surrogate(policy, adapted: Params, post: MemberBatch) -> torch.Tensor:
    """``1/K sum_k J_k(theta'_k)``: each member's importance-weighted surrogate on its
    post-update samples, averaged over members."""
    ratio = torch.exp(post_logp(policy, adapted, post) - post.logp_old)
    return weighted_surrogate(ratio, post.adv, post.w).mean()


def meta_objective(policy, params: Params, pre, post, inner_lr: float) -> torch.Tensor:
    """``1/K sum_k J_k(theta'_k(theta))`` with the importance ratio to the sampling policies."""
    return post_surrogate(policy, adapt(policy, params, pre, inner_lr), post)


def post_objective(policy, params: Params, obs, act, adv, w, logp_old) -> torch.Tensor:
    """One member's post-update surrogate ``J_k(theta'_k)``: importance-weighted mean of
    ``ratio * A`` over its post-update samples."""
    ratio = torch.exp(policy_log_prob(policy, params, obs, act) - logp_old)
    return weighted_surrogate(ratio, adv, w)


def meta_gradient(policy, params: Params, pre, post, inner_lr: float) -> Params:
    """``grad_theta`` of :func:`meta_objective` by the chain rule through the inner step:
    ``1/K sum_k (I + alpha H_k) g_k`` with ``g_k = grad J_k^post(theta'_k)`` and ``H_k`` the
    Hessian of member k's inner objective at ``theta`` (a Hessian-vector product, batched over
    members). The same quantity as differentiating :func:`meta_objective` (tested), without
    back-propagating through a vmapped gradient, which was ~3/4 of its cost."""
    adapted = {k: v.detach() for k, v in adapt(policy, params, pre, inner_lr).items()}
    g = vmap(grad(lambda p, *b: post_objective(policy, p, *b)))(
        adapted, post.obs, post.act, post.adv, post.w, post.logp_old
    )

    def hvp(o, a, adv, w, v):
        inner = grad(lambda p: inner_objective(policy, p, o, a, adv, w))
        return jvp(inner, (params,), (v,))[1]

    hg = vmap(hvp)(pre.obs, pre.act, pre.adv, pre.w, g)
    return {k: (g[k] + inner_lr * hg[k]).mean(0) for k in params}


def adapted_kl(policy, before: Params, after: Params, post: MemberBatch) -> float:
    """Mean over members of the weighted mean KL(pi_before_k || pi_after_k) on member k's
    post-update states: the outer step's trust region, measured on the adapted policies."""
    with torch.no_grad():

        def forward(p, o):
            return functional_call(policy, p, (o,))

        mean_a, logstd_a = vmap(forward)(before, post.obs)
        mean_n, logstd_n = vmap(forward)(after, post.obs)
        kls = gaussian_kl(mean_a, logstd_a[:, None], mean_n, logstd_n[:, None])
        return float(((kls * post.w).sum(-1) / post.w.sum(-1).clamp_min(1)).mean())


def outer_step(policy, theta: Params, pre, post, cfg: MBMPOConfig) -> tuple[Params | None, dict]:
    """The TRPO step of the meta objective: natural gradient (through the inner step) in the
    pre-update policy's Fisher on the post-update states, then the line search on the exact KL
    of the adapted policies. Returns the accepted parameters (None if none) and its stats."""
    g = flat(meta_gradient(policy, theta, pre, post, cfg.inner_lr))
    fvp = gaussian_fvp(policy, theta, post.pooled_obs(), cfg.cg_damping)
    full = natural_step(fvp, g, cfg.max_kl, cfg.cg_iters)
    with torch.no_grad():
        base = float(meta_objective(policy, theta, pre, post, cfg.inner_lr))
    adapted_old = {k: v.detach() for k, v in adapt(policy, theta, pre, cfg.inner_lr).items()}
    old_vec = flat(theta)

    def candidate(frac: float) -> Params:
        return unflat(old_vec + frac * full, theta)

    def try_fraction(frac: float) -> tuple[float, float]:
        adapted_new = adapt(policy, candidate(frac), pre, cfg.inner_lr)
        with torch.no_grad():
            improve = float(post_surrogate(policy, adapted_new, post)) - base
        return adapted_kl(policy, adapted_old, adapted_new, post), improve

    accepted, frac, kl, improve = line_search(
        try_fraction, cfg.max_kl, cfg.line_search_steps, cfg.line_search_shrink
    )
    stats = {
        "meta_kl": kl,
        "meta_improvement": improve,
        "meta_accepted": float(accepted),
        "meta_step_fraction": frac,
    }
    return (candidate(frac) if accepted else None), stats


def linear_baseline_values(obs, mask, returns, horizon: int, reg: float = 1e-5):
    """Per-member ridge regression of returns-to-go on ``[s, s^2, t, t^2, t^3, 1]``; returns the
    fitted values at every ``s_t``, ``t = 0..T`` (``obs [K, n, T + 1, d]``)."""
    K, n, T1, _ = obs.shape
    t = (torch.arange(T1, dtype=obs.dtype, device=obs.device) / horizon).expand(K, n, T1)
    feats = torch.cat(
        [
            obs,
            obs**2,
            t[..., None],
            t[..., None] ** 2,
            t[..., None] ** 3,
            torch.ones_like(t)[..., None],
        ],
        -1,
    )
    # the normal equations in float64: [s, s^2, t^3] features make them ill-conditioned, and in
    # float32 the solution moved with the summation order (e.g. how much padding a batch has)
    f = feats[:, :, :-1].reshape(K, n * (T1 - 1), -1).double()
    w = mask.reshape(K, -1, 1).double()
    A = (f * w).transpose(1, 2) @ f + reg * torch.eye(
        f.shape[-1], dtype=torch.float64, device=obs.device
    )
    b = (f * w).transpose(1, 2) @ returns.reshape(K, -1, 1).double()
    coef = torch.linalg.solve(A, b)
    return (feats.double() @ coef[:, None]).squeeze(-1).to(obs.dtype)  # [K, n, T + 1]


@register_algorithm
class MBMPO(ModelBasedAlgorithm):
    """MB-MPO with TRPO as the outer optimiser; ``learn(total_steps)`` counts real steps."""

    name = "mbmpo"
    config_cls = MBMPOConfig

    @classmethod
    def paper_settings(cls, task: str | None) -> dict[str, Any]:
        """Table 3 and Appendix A.2: the paper's model sizes as point estimates with weight
        decay 1e-4 (its members step deterministically, so eq. 15's variance form is unused)."""
        model = {k: v for k, v in PAPER_MODEL.items() if k != "variance"}
        return {
            **PAPER_POLICY,
            "n_real_trajectories": 20,
            "meta_steps": 5,
            "n_imagined": 40,
            "inner_lr": 0.001,
            "model": {**model, "anchored": False, "weight_decay": 1e-4},
        }

    @classmethod
    def validate_config(cls, config: MBMPOConfig) -> None:
        check_config(config)
        check_config(config.model)

    def setup(self) -> None:
        cfg = self.config
        self.setup_model(cfg.model)
        self.K = cfg.model.ensemble_size

    def params(self) -> Params:
        return {k: p.detach() for k, p in self.policy.named_parameters()}

    # --- imagination on every member at once -------------------------------------------------
    def imagine_members(self, params: Params | None) -> MemberBatch:
        """``n_imagined`` trajectories on each member k (member k steps its own group) through
        the one imagination engine, with the current policy (``params=None``) or one adapted
        parameter set per member (leading dim K, then the batch carries their log-probs)."""
        engine = Imagination(
            self.model, self.task, self.device_gen, "per_member", self.state_bound()
        )
        batch, info = engine.rollout(
            self.policy,
            self.dataset.initial_states(),
            self.config.n_imagined,
            self.task.horizon,
            members=list(range(self.K)),
            policy_params=params,
            drop_diverged=False,  # keep the [K, n] layout; diverged rows have an empty mask
        )
        out = self._advantages(batch, info.n_diverged)
        if params is not None:
            with torch.no_grad():
                out.logp_old = post_logp(self.policy, params, out)
        return out

    def _advantages(self, batch: TrajectoryBatch, n_diverged: int) -> MemberBatch:
        """GAE on the per-member linear baseline, normalised per member, as ``[K, n * T]``."""
        cfg, K = self.config, self.K
        n, T = batch.n_trajectories // K, batch.max_length
        rews, mask = batch.rewards, batch.mask
        maskf = mask.to(rews.dtype)
        # discounted returns-to-go inside each trajectory: GAE with V = 0 and lambda = 1
        no_bootstrap = torch.zeros_like(batch.bootstrap)
        zeros = torch.zeros(K * n, T + 1, device=rews.device)
        ret, _ = gae(rews, zeros, mask, batch.lengths, no_bootstrap, cfg.gamma, 1.0)
        values = linear_baseline_values(
            batch.obs.reshape(K, n, T + 1, -1),
            mask.reshape(K, n, T),
            ret.reshape(K, n, T),
            self.task.horizon,
        )
        adv, _ = gae(
            rews,
            values.reshape(K * n, T + 1),
            mask,
            batch.lengths,
            batch.bootstraps(cfg.bootstrap_at_horizon),
            cfg.gamma,
            cfg.gae_lambda,
        )
        w = maskf.reshape(K, n * T)
        kept = batch.lengths > 0
        returns = batch.returns()
        return MemberBatch(
            obs=batch.obs[:, :-1].reshape(K, n * T, -1),
            act=batch.actions.reshape(K, n * T, -1),
            adv=normalized(adv.reshape(K, n * T), w),
            w=w,
            n_steps=int(w.sum()),
            n_diverged=n_diverged,
            return_mean=float(returns[kept].mean()) if bool(kept.any()) else float("nan"),
        )

    # --- one meta-optimisation step ------------------------------------------------------------
    def meta_step(self) -> dict[str, float]:
        cfg, policy = self.config, self.policy
        theta = self.params()
        pre = self.imagine_members(None)
        adapted_old = {k: v.detach() for k, v in adapt(policy, theta, pre, cfg.inner_lr).items()}
        post = self.imagine_members(adapted_old)
        accepted, stats = outer_step(policy, theta, pre, post, cfg)
        if accepted is not None:
            with torch.no_grad():
                for k, p in policy.named_parameters():
                    p.copy_(accepted[k])
        self.total_steps += pre.n_steps + post.n_steps
        return {
            **stats,
            "return_pre_mean": pre.return_mean,
            "return_post_mean": post.return_mean,
            "n_fict_diverged": pre.n_diverged + post.n_diverged,
        }

    # --- Algorithm 1 of Clavera et al. -----------------------------------------------------------
    def adapted_policies(self) -> list[NumpyPolicy]:
        theta = self.params()
        pre = self.imagine_members(None)
        adapted = adapt(self.policy, theta, pre, self.config.inner_lr)
        return [
            self.policy.numpy_snapshot({k: v[j] for k, v in adapted.items()}) for j in range(self.K)
        ]

    def iterate(self) -> dict[str, float]:
        cfg = self.config
        t0 = time.perf_counter()
        policies = self.adapted_policies() if self.model.trained else [self.policy]
        per = [cfg.n_real_trajectories // len(policies)] * len(policies)
        for j in range(cfg.n_real_trajectories - sum(per)):
            per[j] += 1
        real = []
        for pol, n in zip(policies, per, strict=True):
            if n:
                real += collect_real(self.env, pol, self.np_rng, n_trajectories=n)
        n_real = self.add_real(real)
        self.total_steps += n_real
        t1 = time.perf_counter()
        model_stats = self.model.fit(self.dataset)
        t2 = time.perf_counter()
        meta = [self.meta_step() for _ in range(cfg.meta_steps)]
        self.observe_real(real)
        t3 = time.perf_counter()
        mean = {k: float(np.mean([m[k] for m in meta])) for k in meta[0]}
        return {
            **return_stats(real, "real"),
            **mean,
            "upscale": self.total_steps / max(self.real_steps, 1),
            **model_stats,
            "time_collect_s": t1 - t0,
            "time_model_fit_s": t2 - t1,
            "time_meta_s": t3 - t2,
        }

    def extra_state(self) -> dict[str, Any]:
        return self.model_state()

    def load_extra_state(self, state: dict[str, Any]) -> None:
        self.load_model_state(state)
