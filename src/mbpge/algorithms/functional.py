"""Stateless pieces the policy-gradient algorithms share: advantage normalisation, weighted
surrogates, flat parameter vectors and the trust-region step of TRPO (Schulman et al. 2015a,
eq. 4), used by TRPO and by MB-MPO's outer step."""

from __future__ import annotations

from collections.abc import Callable, Iterable

import torch
from torch.func import functional_call, jvp, vjp

Params = dict[str, torch.Tensor]


# --- advantages and surrogates -------------------------------------------------------------------
def normalized(adv: torch.Tensor, w: torch.Tensor | None = None) -> torch.Tensor:
    """Advantages to zero mean and unit std: over the whole batch (``w`` None, unbiased std),
    or per row of ``[K, M]`` weighted by ``w`` (MB-MPO's per-member batches, padding weight 0,
    which stays 0)."""
    if w is None:
        return (adv - adv.mean()) / (adv.std() + 1e-8)
    count = w.sum(-1, keepdim=True).clamp_min(1.0)
    mu = (adv * w).sum(-1, keepdim=True) / count
    sd = (((adv - mu) ** 2 * w).sum(-1, keepdim=True) / count).sqrt()
    return (adv - mu) / (sd + 1e-8) * w


def weighted_surrogate(x: torch.Tensor, adv: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
    """``sum(w x A) / max(sum w, 1)`` over the last dimension: the vanilla policy-gradient
    objective with ``x = log pi(a|s)``, the importance-weighted one with ``x`` the ratio."""
    return (w * x * adv).sum(-1) / w.sum(-1).clamp_min(1.0)


# --- flat parameter vectors ----------------------------------------------------------------------
def flat(tensors: Params | Iterable[torch.Tensor]) -> torch.Tensor:
    """One vector of a parameter dict's values (in order), or of any tensors."""
    values = tensors.values() if isinstance(tensors, dict) else tensors
    return torch.cat([t.reshape(-1) for t in values])


def unflat(vec: torch.Tensor, like: Params) -> Params:
    """The inverse of :func:`flat` for a dict shaped like ``like`` (views into ``vec``)."""
    out, i = {}, 0
    for k, p in like.items():
        out[k] = vec[i : i + p.numel()].view_as(p)
        i += p.numel()
    return out


# --- the trust-region step (eq. 4) ---------------------------------------------------------------
def conjugate_gradient(
    avp: Callable[[torch.Tensor], torch.Tensor], b: torch.Tensor, iters: int, tol: float = 1e-10
) -> torch.Tensor:
    """Solve ``A x = b`` for symmetric positive definite ``A`` given only ``v -> A v``."""
    x = torch.zeros_like(b)
    r, p = b.clone(), b.clone()
    rr = r @ r
    for _ in range(iters):
        if rr < tol:
            break
        ap = avp(p)
        alpha = rr / (p @ ap)
        x += alpha * p
        r -= alpha * ap
        rr_new = r @ r
        p = r + (rr_new / rr) * p
        rr = rr_new
    return x


def natural_step(
    fvp: Callable[[torch.Tensor], torch.Tensor], g: torch.Tensor, max_kl: float, cg_iters: int
) -> torch.Tensor:
    """The full TRPO step: CG direction ``s ~ F^-1 g``, scaled so that the quadratic KL model
    ``0.5 b^2 s^T F s`` reaches ``max_kl``, i.e. ``b = sqrt(2 max_kl / s^T F s)``."""
    step_dir = conjugate_gradient(fvp, g, cg_iters)
    sfs = step_dir @ fvp(step_dir)
    return step_dir * torch.sqrt(2 * max_kl / sfs.clamp_min(1e-12))


def line_search(
    try_fraction: Callable[[float], tuple[float, float]], max_kl: float, steps: int, shrink: float
) -> tuple[bool, float, float, float]:
    """Backtrack over step fractions ``1, shrink, shrink^2, ...``; ``try_fraction(f)`` applies
    that fraction of the full step and returns ``(kl, improvement)``. The first fraction with
    ``kl <= max_kl`` and a positive improvement is accepted. Returns ``(accepted, fraction, kl,
    improvement)``, with zeros when nothing was accepted."""
    for i in range(steps):
        frac = shrink**i
        kl, improve = try_fraction(frac)
        if kl <= max_kl and improve > 0:
            return True, frac, kl, improve
    return False, 0.0, 0.0, 0.0


def gaussian_kl(
    mean_old: torch.Tensor, log_std_old: torch.Tensor, mean: torch.Tensor, log_std: torch.Tensor
) -> torch.Tensor:
    """KL(N_old || N_new) per state for diagonal Gaussians, summed over action dimensions."""
    var_old, var = (2 * log_std_old).exp(), (2 * log_std).exp()
    return (log_std - log_std_old + (var_old + (mean_old - mean) ** 2) / (2 * var) - 0.5).sum(-1)


# --- Fisher-vector products: two forms of one quantity -------------------------------------------
def kl_hessian_fvp(
    kl_grad: torch.Tensor, params: list[torch.Tensor], damping: float
) -> Callable[[torch.Tensor], torch.Tensor]:
    """``v -> (H + damping I) v`` with ``H`` the Hessian of the mean KL, by differentiating its
    gradient ``kl_grad`` (built with ``create_graph=True``) again: any policy (TRPO's form)."""

    def fvp(v: torch.Tensor) -> torch.Tensor:
        hv = torch.autograd.grad(kl_grad @ v, params, retain_graph=True)
        return flat(hv) + damping * v

    return fvp


def gaussian_fvp(
    policy: torch.nn.Module, theta: Params, obs: torch.Tensor, damping: float
) -> Callable[[torch.Tensor], torch.Tensor]:
    """``v -> (F + damping I) v`` for the mean KL of ``policy`` at ``theta`` over ``obs``.

    For a Gaussian with state-independent log-std the Hessian of the mean KL at the old policy
    is exactly the Fisher ``(1/N) sum_s J_mu(s)^T diag(sigma^-2) J_mu(s)`` for the mean's
    parameters and ``2 I`` for the log-std (the cross terms vanish where the means agree). So
    ``F v`` is one forward-mode product ``J v`` and one reverse-mode ``J^T u`` (its graph built
    once per step), instead of differentiating the KL's gradient (``tests/test_mbmpo.py``
    checks both agree). TRPO keeps :func:`kl_hessian_fvp`, which differs from this only in
    rounding, so that its committed runs reproduce bit for bit."""
    mean_params = {k: p for k, p in theta.items() if k != "log_std"}
    log_std = theta["log_std"]

    def mean_fn(p: Params) -> torch.Tensor:
        return functional_call(policy, {**p, "log_std": log_std}, (obs,))[0]

    _, mean_vjp = vjp(mean_fn, mean_params)
    scale = torch.exp(-2.0 * log_std) / obs.shape[0]

    def fvp(v: torch.Tensor) -> torch.Tensor:
        vs = unflat(v, theta)
        _, jv = jvp(mean_fn, (mean_params,), ({k: vs[k] for k in mean_params},))
        (jtu,) = mean_vjp(jv * scale)
        out = {**jtu, "log_std": 2.0 * vs["log_std"]}
        return flat({k: out[k] for k in theta}) + damping * v

    return fvp
