"""The imagination engine (``mbpge.imagine``): its memory and the model it refuses."""

from __future__ import annotations

import numpy as np
import pytest
import torch

import mbpge
from conftest import FAULTY
from mbpge.errors import NonFiniteError
from mbpge.imagine import _Rollout


def test_imagination_memory_follows_the_steps_taken_not_the_horizon():
    out = _Rollout(n=4, T=10**8, obs_dim=3, act_dim=1, device="cpu")
    assert out.obs.shape == (4, 65, 3)  # not 1e8 steps up front

    def act(s, g):
        return torch.zeros(len(s), 1), torch.zeros(len(s))

    steps = {"n": 0}

    def step(s, a, sp, ap):
        steps["n"] += 1
        return s + 1

    def done(s):  # every trajectory terminates after 100 steps
        return torch.full((len(s),), steps["n"] >= 100)

    box = (np.array([-1.0]), np.array([1.0]))
    out.run((torch.zeros(4, 3), None, None), act, step, (lambda s, a, n: s.sum(-1), done), box,
            (None, None), None)  # fmt: skip
    batch = out.batch()
    assert out.width == 128 and batch.lengths.tolist() == [100] * 4
    assert torch.equal(batch.obs[0, :101, 0], torch.arange(101, dtype=torch.float32))
    assert batch.obs.shape[1] == 129 and not batch.obs[:, 101:].any()


def test_a_model_with_non_finite_weights_is_a_stop_not_a_rollout():
    agent = mbpge.MBPGE(FAULTY, seed=0)
    with torch.no_grad():
        next(agent.model.parameters())[0] = float("nan")
    with pytest.raises(NonFiniteError, match="model weights"):
        agent.check_finite({})
    with pytest.raises(NonFiniteError, match="model_holdout_mse"):
        mbpge.MBPGE(FAULTY, seed=0).check_finite({"model_holdout_mse": float("nan")})


def test_imagines_arguments_are_checked_in_one_error_each():
    """QA (issue 52): a fractional horizon, a member past the ensemble and no generator were
    raw torch errors deep in the rollout."""
    from mbpge.config import ConfigError
    from mbpge.imagine import imagine

    agent = mbpge.MBPGE("Hopper", seed=0)
    starts = np.zeros((2, agent.task.obs_dim), np.float32)
    g = torch.Generator().manual_seed(0)
    args = (agent.model, agent.task, agent.policy, starts, 2)
    with pytest.raises(
        ConfigError, match=r"horizon = 10.5 is invalid; allowed: an integer from 1 to"
    ):
        imagine(*args, 10.5, g)
    for bad in ([99], [1.5], [True], ["1"], []):  # each one line, none read as a member
        with pytest.raises(ValueError, match=r"allowed: a non-empty list of integer .* 0 to 4"):
            imagine(*args, 3, g, members=bad)
    batch, _ = imagine(*args, 3, g, members=np.array([0, 1]))  # NumPy indices are indices
    assert batch.n_trajectories == 4  # 2 per member
    with pytest.raises(ConfigError, match="n_trajectories = 0 is invalid"):
        imagine(agent.model, agent.task, agent.policy, starts, 0, 3, g)
    for key in ("deterministic", "drop_diverged"):  # the third QA pass: "no" read as True
        with pytest.raises(TypeError, match=f"{key} must be True or False"):
            imagine(*args, 3, g, **{key: "no"})
    with pytest.raises(TypeError, match="generator must be a torch.Generator"):
        imagine(*args, 3, None)
    batch, _ = imagine(*args, np.int64(3), g)  # a NumPy integer is an integer
    assert batch.max_length <= 3


def test_imagines_starts_members_and_bound_are_refused_in_one_line_each():
    """QA pass 3 (issue 52): a negative or NaN state_bound was accepted, all-NaN starts gave an
    empty batch, and scalar, set or nested members, a malformed start_prev or no start states
    were raw errors (or, nested, flattened into indices)."""
    from mbpge.imagine import imagine

    agent = mbpge.MBPGE("Hopper", seed=0)
    d, k = agent.task.obs_dim, agent.task.act_dim
    starts = np.zeros((2, d), np.float32)
    g = torch.Generator().manual_seed(0)
    model, task, policy = agent.model, agent.task, agent.policy
    for bound in (-1.0, float("nan"), 0.0, np.ones(d + 1), np.ones((2, d)), True):
        with pytest.raises(ValueError, match="state_bound = .* is invalid; allowed: None, or a"):
            imagine(model, task, policy, starts, 2, 3, g, state_bound=bound)
    bound = np.full(d, np.inf)
    bound[0] = 1e6  # inf: that dimension is unbounded
    batch, info = imagine(model, task, policy, starts, 2, 3, g, state_bound=bound)
    assert batch.n_trajectories == 2 and info.n_diverged == 0
    for bad, says in ((np.full((2, d), np.nan), r"non-finite values \(rows \[0, 1\]\)"),
                      (np.full((2, d), 1e300), r"beyond float32's range \(|x| > 3.4e38\)"),
                      (np.zeros(d), rf"got shape \({d},\)"),
                      (np.zeros((0, d)), rf"got shape \(0, {d}\)")):  # fmt: skip
        with pytest.raises(ValueError, match=says):
            imagine(model, task, policy, bad, 2, 3, g)
    # no numbers: None, text (it was parsed as numbers), complex (its imaginary part was cut)
    for bad in (None, "abc", [["1.0"] * d], np.zeros((2, d), complex), 10**400):
        with pytest.raises(TypeError, match="start_states must be a torch tensor, a NumPy"):
            imagine(model, task, policy, bad, 2, 3, g)
    for bound in ("10", 10**400, 1 + 2j):
        with pytest.raises(TypeError, match="state_bound must be a torch tensor"):
            imagine(model, task, policy, starts, 2, 3, g, state_bound=bound)
    for n, h in ((10**30, 3), (2, 10**30), (2, 2**63), (2, np.uint64(2**63))):
        with pytest.raises(ValueError, match=r"is invalid; allowed: an integer from 1 to 2147"):
            imagine(model, task, policy, starts, n, h, g)
    for pieces, says in (((None, task, policy), "model must be a dynamics model"),
                         ((model, "Hopper", policy), "task must be an mbpge Task"),
                         ((model, task, None), "policy must be a GaussianPolicy")):  # fmt: skip
        with pytest.raises(TypeError, match=says):
            imagine(*pieces, starts, 2, 3, g)
    for members in (1, {0, 1}, [[0, 1], [2]], [[0], [1]], "01", {0: 1}):
        with pytest.raises(ValueError, match="allowed: a non-empty list of integer member"):
            imagine(model, task, policy, starts, 2, 3, g, members=members)
    for prev, says in ((np.zeros((2, d)), "start_prev must be a pair"),
                       ((np.zeros((2, d)),), "start_prev must be a pair"),
                       ((np.zeros((2, d)), np.zeros((2, k + 1))), r"start_prev\[1\] must be"),
                       ((np.zeros((2, d)), None), r"start_prev\[1\] must be"),
                       ((np.zeros((3, d)), np.zeros((3, k))), "one .* row per start")):  # fmt: skip
        with pytest.raises((TypeError, ValueError), match=says):
            imagine(model, task, policy, starts, 2, 3, g, start_prev=prev)
    batch, _ = imagine(model, task, policy, torch.zeros(2, d), 2, 3, g,
                       start_prev=(torch.zeros(2, d), torch.zeros(2, k)))  # fmt: skip
    assert batch.n_trajectories == 2  # tensors serve as arrays do


def test_policy_params_name_every_parameter_with_one_row_per_member():
    """The fourth QA pass: a missing key silently kept the policy's own weights, an extra one
    was ignored, and a wrong count, dtype or shape was a raw vmap or matmul error."""
    from mbpge.errors import NonFiniteError
    from mbpge.imagine import imagine

    agent = mbpge.MBPGE("Hopper", seed=0)
    model, task, policy = agent.model, agent.task, agent.policy
    starts = np.zeros((2, task.obs_dim), np.float32)
    g = torch.Generator().manual_seed(0)
    own = {k: p.detach() for k, p in policy.named_parameters()}
    params = {k: v.expand(2, *v.shape).clone() for k, v in own.items()}
    batch, _ = imagine(model, task, policy, starts, 3, 4, g, members=[0, 1], policy_params=params)
    assert batch.n_trajectories == 6
    first = next(iter(own))
    for bad, says in (({k: v for k, v in params.items() if k != first}, rf"missing \['{first}'\]"),
                      ({**params, "lr": params[first]}, r"unknown \['lr'\]"),
                      ({**params, first: params[first][:1]}, "one row per member"),
                      ({**params, first: params[first].double()}, "must be a torch.float32"),
                      ({**params, first: params[first].tolist()}, "got list"),
                      ("params", "must be a dict")):  # fmt: skip
        with pytest.raises((TypeError, ValueError), match=says):
            imagine(model, task, policy, starts, 3, 4, g, members=[0, 1], policy_params=bad)
    with pytest.raises(NonFiniteError, match="holds NaN or inf"):  # every row 'diverged'
        imagine(model, task, policy, starts, 3, 4, g, members=[0, 1],
                policy_params={**params, first: params[first] * np.nan})  # fmt: skip
