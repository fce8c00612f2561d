import math

import numpy as np
import pytest
import torch
from torch.func import grad

import mbpge
from mbpge.algorithms.functional import flat, gaussian_fvp, gaussian_kl, unflat
from mbpge.algorithms.mbmpo import (
    MBMPOConfig,
    MemberBatch,
    adapt,
    inner_objective,
    meta_gradient,
    meta_objective,
    post_logp,
)
from mbpge.models import DynamicsConfig
from mbpge.nets import GaussianPolicy


def tiny_problem(K=3, M=20, obs_dim=4, act_dim=2, seed=0):
    g = torch.Generator().manual_seed(seed)
    policy = GaussianPolicy(obs_dim, act_dim, hidden=(5,), generator=g).double()
    params = {k: p.detach() for k, p in policy.named_parameters()}

    def batch():
        return MemberBatch(
            obs=torch.randn(K, M, obs_dim, generator=g, dtype=torch.float64),
            act=torch.randn(K, M, act_dim, generator=g, dtype=torch.float64),
            adv=torch.randn(K, M, generator=g, dtype=torch.float64),
            w=(torch.rand(K, M, generator=g) > 0.2).double(),
        )

    pre, post = batch(), batch()
    adapted = adapt(policy, params, pre, 0.05)
    post.logp_old = post_logp(policy, adapted, post).detach() + 0.01 * torch.randn(
        K, M, generator=g, dtype=torch.float64
    )
    return policy, params, pre, post


def test_inner_step_lowers_inner_surrogate_loss():
    policy, params, pre, _ = tiny_problem()
    for lr in (0.001, 0.01):
        adapted = adapt(policy, params, pre, lr)
        for k in range(3):
            args = [getattr(pre, x)[k] for x in ("obs", "act", "adv", "w")]
            loss_before = -inner_objective(policy, params, *args)
            loss_after = -inner_objective(policy, {n: v[k] for n, v in adapted.items()}, *args)
            assert loss_after < loss_before


def test_meta_gradient_matches_finite_differences():
    policy, params, pre, post = tiny_problem()
    inner_lr = 0.05  # larger than the paper's 0.001 so the inner step's curvature term matters

    def L(p):
        return meta_objective(policy, p, pre, post, inner_lr)

    g = flat(grad(L)(params))
    # the gradient through the inner step differs from the one that treats it as constant
    g_first_order = flat(grad(lambda p: meta_objective(policy, p, pre, post, 0.0))(params))
    assert (g - g_first_order).norm() > 1e-4 * g.norm()
    # the chain-rule form the algorithm runs equals differentiating the meta objective
    torch.testing.assert_close(
        flat(meta_gradient(policy, params, pre, post, inner_lr)), g, rtol=1e-9, atol=1e-12
    )
    base = flat(params)
    gen = torch.Generator().manual_seed(1)
    for _ in range(3):
        v = torch.randn(base.shape, generator=gen, dtype=torch.float64)
        eps = 1e-5
        fd = (L(unflat(base + eps * v, params)) - L(unflat(base - eps * v, params))) / (2 * eps)
        assert float(g @ v) == pytest.approx(float(fd), rel=1e-6, abs=1e-9)


def test_tiny_mbmpo_learn_and_round_trip(tmp_path):
    cfg = MBMPOConfig(
        n_real_trajectories=4,
        meta_steps=1,
        n_imagined=3,
        hidden=(16,),
        cg_iters=3,
        model=DynamicsConfig(
            hidden=(32,),
            first_hidden=(8,),
            max_epochs=2,
            max_steps=3,
            anchored=False,
            weight_decay=1e-4,
        ),
    )
    agent = mbpge.MBMPO("Hopper", cfg, seed=0).learn(150)
    h = agent.history
    assert agent.real_steps >= 150 and len(h) >= 2
    assert all(math.isfinite(r["return_real_mean"]) for r in h)
    assert h[-1]["total_steps"] > h[-1]["real_steps"]
    assert agent.model.main.ens.gammas == [0.0] * len(agent.model.main.ens.gammas)
    agent.save(tmp_path / "m.pt")
    back = mbpge.MBMPO.load(tmp_path / "m.pt")
    obs = np.random.default_rng(0).normal(size=(5, 12))
    np.testing.assert_array_equal(agent.predict(obs), back.predict(obs))
    agent.learn(300)
    back.learn(300)
    for p, q in zip(agent.policy.parameters(), back.policy.parameters(), strict=True):
        torch.testing.assert_close(p, q, rtol=0, atol=0)


def test_analytic_fisher_vector_product_equals_kl_hessian():
    """gaussian_fvp (J^T diag(sigma^-2) J and 2 for the log-std) is the Hessian of the mean KL at
    the old policy, computed here by differentiating the KL's gradient (the old formulation)."""
    from torch.func import jvp

    g = torch.Generator().manual_seed(3)
    policy = GaussianPolicy(5, 3, hidden=(7, 6), generator=g, init_std=0.7).double()
    with torch.no_grad():
        policy.log_std.copy_(torch.tensor([-0.3, 0.1, 0.4]))
    theta = {k: p.detach() for k, p in policy.named_parameters()}
    obs = torch.randn(40, 5, generator=g, dtype=torch.float64)
    with torch.no_grad():
        mean_old, log_std_old = torch.func.functional_call(policy, theta, (obs,))

    def kl(p):
        mean, log_std = torch.func.functional_call(policy, p, (obs,))
        return gaussian_kl(mean_old, log_std_old, mean, log_std).mean()

    kl_grad = grad(kl)
    fvp = gaussian_fvp(policy, theta, obs, damping=0.1)
    for _ in range(3):
        v = torch.randn(flat(theta).shape, generator=g, dtype=torch.float64)
        _, hv = jvp(kl_grad, (theta,), (unflat(v, theta),))
        torch.testing.assert_close(fvp(v), flat(hv) + 0.1 * v, rtol=1e-9, atol=1e-12)
