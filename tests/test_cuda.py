"""The CUDA path: every algorithm's tiny learn, save/load and resume on a GPU.

Skipped, saying so, where no CUDA device is present (this project's CI machines have none);
``benchmarks/device_check.sh`` runs this file on a GPU machine.
"""

import math

import pytest
import torch

import mbpge
from mbpge.models import DynamicsConfig

pytestmark = pytest.mark.skipif(
    not torch.cuda.is_available(), reason="no CUDA device here: the CUDA path was not run"
)

TINY_MODEL = dict(hidden=(32, 32), first_hidden=(8,), max_epochs=3, max_steps=5)


def tiny(algo: str):
    ppo = mbpge.PPOConfig(hidden=(16,), n_epochs=2, t_min=256)
    if algo == "ppo":
        return mbpge.PPO, ppo, 600
    if algo == "trpo":
        return mbpge.TRPO, mbpge.TRPOConfig(hidden=(16,), t_min=256, value_epochs=1), 600
    if algo in ("mbpge", "mbpge-det"):
        cfg = mbpge.MBPGEConfig(
            n_r=4, ppo=ppo, model=DynamicsConfig(**TINY_MODEL), deterministic_model=algo != "mbpge"
        )
        return mbpge.MBPGE, cfg, 500
    model = DynamicsConfig(**TINY_MODEL, anchored=False, weight_decay=1e-4)
    cfg = mbpge.MBMPOConfig(
        n_real_trajectories=4, meta_steps=1, n_imagined=3, hidden=(16,), cg_iters=3, model=model
    )
    return mbpge.MBMPO, cfg, 150


@pytest.mark.parametrize("algo", ["ppo", "trpo", "mbpge", "mbpge-det", "mbmpo"])
def test_learn_save_load_resume_on_cuda(algo, tmp_path):
    cls, cfg, steps = tiny(algo)
    agent = cls("Hopper", cfg, seed=0, device="cuda").learn(steps)
    assert all(math.isfinite(h["return_real_mean"]) for h in agent.history)
    assert all(p.device.type == "cuda" for p in agent.policy.parameters())
    if hasattr(agent, "model"):
        assert agent.model.device.type == "cuda" and agent.device_gen.device.type == "cuda"
    agent.save(tmp_path / "a.pt")
    back = cls.load(tmp_path / "a.pt", device="cuda")
    # resume: both continue from the same state, with the same random streams
    agent.learn(2 * steps)
    back.learn(2 * steps)
    assert agent.iteration == back.iteration
    for p, q in zip(agent.policy.parameters(), back.policy.parameters(), strict=True):
        torch.testing.assert_close(p, q, rtol=1e-6, atol=1e-6)


def test_same_seed_same_cuda_run():
    cls, cfg, steps = tiny("mbpge")
    a = cls("Hopper", cfg, seed=1, device="cuda").learn(steps)
    b = cls("Hopper", cfg, seed=1, device="cuda").learn(steps)
    assert [h["n_fict_k"] for h in a.history] == [h["n_fict_k"] for h in b.history]
    for p, q in zip(a.policy.parameters(), b.policy.parameters(), strict=True):
        torch.testing.assert_close(p, q, rtol=1e-6, atol=1e-6)
