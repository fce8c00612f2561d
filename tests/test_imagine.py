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
