import math

import numpy as np
import pytest
import torch

import mbpge
from conftest import DriftModel, policy_for, tiny_mbpge_config
from mbpge.algorithms.mbpge import MBPGEConfig, return_ratio, schedule
from mbpge.collect import collect_real
from mbpge.data import TransitionDataset
from mbpge.imagine import imagine
from mbpge.models import DynamicsConfig, DynamicsModel


@pytest.mark.parametrize(
    ("r_real", "r_fict", "alpha", "n_next", "n_fict_next"),
    [
        (100.0, 80.0, 1.0, 3, 12),  # ratio 0.8 -> 12
        (100.0, 80.0, 0.8, 5, 10),  # 0.8 * 0.8 * 15 = 9.6 -> 10
        (100.0, 50.0, 1.0, 7, 8),  # 7.5 rounds half up -> 8
        (50.0, 100.0, 1.0, 7, 8),  # min(|R/R~|, |R~/R|) is symmetric
        (-10.0, -20.0, 1.0, 7, 8),  # both negative: compared by magnitude
        (100.0, 100.0, 1.0, 1, 15),  # perfect model: all fictitious, n = max(0, n_min) = 1
        (100.0, 1.0, 1.0, 14, 1),  # 0.15 -> 0, floored at 1 by eq. 16
        (100.0, -100.0, 1.0, 14, 1),  # opposite signs: model not trusted
        (0.0, 5.0, 1.0, 14, 1),  # one zero return: ratio 0
        (0.0, 0.0, 1.0, 1, 15),  # both zero: identical, ratio 1
        (100.0, float("nan"), 1.0, 14, 1),  # diverged imagination
        (100.0, float("inf"), 1.0, 14, 1),
        (100.0, 100.0, 0.0, 14, 1),  # alpha = 0: model-free but for the floor of 1
    ],
)
def test_schedule_hand_worked(r_real, r_fict, alpha, n_next, n_fict_next):
    assert schedule(r_real, r_fict, alpha, n_r=15, n_min=1) == (n_next, n_fict_next)


def test_schedule_n_min_and_ratio_range():
    assert schedule(100.0, 100.0, 1.0, n_r=15, n_min=4) == (4, 15)
    for a, b in [(3.0, 7.0), (-1.0, 2.0), (0.0, 0.0), (1e-300, 1e300)]:
        assert 0.0 <= return_ratio(a, b) <= 1.0
    assert return_ratio(3.0, 6.0) == pytest.approx(0.5)


def test_imagine_masks_after_termination():
    task = mbpge.make_task("Hopper")
    start = np.zeros((4, 12))
    start[:, 1] = 1.25 + 0.1 * np.arange(4)  # heights 1.25 .. 1.55
    drift = torch.zeros(12)
    drift[1] = -0.1  # the hopper sinks 0.1 per step: unhealthy once z <= 0.7
    drift[0] = 0.01
    batch, _ = imagine(
        DriftModel(drift), task, policy_for(task), start, 30, 200, torch.Generator().manual_seed(0)
    )
    trajs = batch.to_trajectories()
    assert len(trajs) == 30
    for t in trajs:
        assert t.source == "model" and t.terminated and not t.truncated
        z = t.observations[:, 1]
        k = len(t)  # terminates on the first step whose next state has z <= 0.7
        assert z[k] <= 0.7 + 1e-6 and (z[1:k] > 0.7).all()
        a = np.clip(t.actions, -1, 1)
        np.testing.assert_allclose(
            t.rewards, task.reward_fn(t.observations[:-1], a, t.observations[1:]), rtol=1e-5
        )
    assert {len(t) for t in trajs} == {6, 7, 8, 9}


def test_imagine_truncates_at_horizon_and_is_reproducible():
    task = mbpge.make_task("HalfCheetah")
    starts = np.random.default_rng(0).normal(size=(5, 18))
    model = DriftModel(torch.full((18,), 0.01), noise=0.1)

    def run(seed):
        batch, _ = imagine(
            model, task, policy_for(task), starts, 7, 25, torch.Generator().manual_seed(seed)
        )
        return batch.to_trajectories()

    a, b, c = run(1), run(1), run(2)
    assert all(len(t) == 25 and t.truncated and not t.terminated for t in a)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x.observations, y.observations)
        np.testing.assert_array_equal(x.actions, y.actions)
    assert not np.array_equal(a[0].observations, c[0].observations)
    # start states come from the given set
    assert all(any(np.allclose(t.observations[0], s, atol=1e-6) for s in starts) for t in a)


def test_imagine_drops_diverged_trajectories():
    task = mbpge.make_task("HalfCheetah")
    model = DriftModel(torch.zeros(18), nan_after=3)
    trajs, info = imagine(
        model,
        task,
        policy_for(task),
        np.zeros((1, 18)),
        10,
        20,
        torch.Generator().manual_seed(0),
    )
    assert info.n_diverged == 5 and trajs.n_trajectories == 5
    trajs = trajs.to_trajectories()
    assert all(np.isfinite(t.observations).all() and np.isfinite(t.rewards).all() for t in trajs)
    _, info = imagine(
        DriftModel(torch.full((18,), 5.0)),
        task,
        policy_for(task),
        np.zeros((1, 18)),
        4,
        20,
        torch.Generator().manual_seed(0),
        state_bound=50.0,
    )
    assert info.n_diverged == 4


@pytest.fixture(scope="module")
def small_model():
    task = mbpge.make_task("Hopper")
    env = task.make_env(seed=0)
    pol = policy_for(task)
    trajs = collect_real(env, pol, np.random.default_rng(0), min_steps=1500)
    D = TransitionDataset()
    D.add(trajs, task.action_low, task.action_high)
    model = DynamicsModel(
        12,
        3,
        DynamicsConfig(hidden=(32, 32), max_epochs=5),
        task.position_dims,
        torch.Generator().manual_seed(0),
    )
    model.fit(D)
    return task, model, D


def test_imagine_on_real_model_deterministic_replay(small_model):
    task, model, D = small_model
    pol = policy_for(task)
    batch, _ = imagine(
        model,
        task,
        pol,
        D.initial_states(),
        6,
        40,
        torch.Generator().manual_seed(0),
        deterministic=True,
    )
    trajs = batch.to_trajectories()
    for t in trajs:
        # identical actions give identical trajectories: replay them through the mean model
        s = torch.tensor(t.observations[:1], dtype=torch.float32)
        a = torch.tensor(np.clip(t.actions, -1, 1), dtype=torch.float32)
        prev_s = prev_a = None
        for k in range(len(t)):
            nxt = model.step(s, a[k : k + 1], prev_s, prev_a, sample=False)
            np.testing.assert_allclose(nxt.numpy()[0], t.observations[k + 1], rtol=1e-5, atol=1e-5)
            prev_s, prev_a, s = s, a[k : k + 1], nxt
    stoch, _ = imagine(
        model, task, pol, D.initial_states(), 6, 40, torch.Generator().manual_seed(0)
    )
    again, _ = imagine(
        model, task, pol, D.initial_states(), 6, 40, torch.Generator().manual_seed(0)
    )
    torch.testing.assert_close(stoch.obs, again.obs, rtol=0, atol=0)


@pytest.mark.parametrize("deterministic", [False, True])
def test_tiny_learn_both_variants(deterministic):
    agent = mbpge.MBPGE("Hopper", tiny_mbpge_config(deterministic_model=deterministic), seed=0)
    agent.learn(400)
    h = agent.history
    assert agent.real_steps >= 400 and len(h) >= 2
    assert h[0]["n_real_k"] == 3 and h[0]["n_fict_k"] == 1  # n_0 = N_r (3, tiny), ñ_0 = 1
    for row in h:
        assert row["n_real_k"] + row["n_fict_k"] >= 3
        assert math.isfinite(row["return_real_mean"])
        assert row["upscale"] >= 1.0
    assert h[-1]["total_steps"] > h[-1]["real_steps"]
    for p in agent.policy.parameters():
        assert torch.isfinite(p).all()


def test_nan_imagination_never_reaches_the_policy():
    agent = mbpge.MBPGE("Hopper", tiny_mbpge_config(), seed=0)
    agent.model.step = lambda s, *a, **k: torch.full_like(s, float("nan"))
    stats = agent.learn(150).history[-1]
    assert stats["n_fict_used"] == 0 and stats["n_fict_diverged"] == stats["n_fict_k"]
    assert stats["n_fict_next"] == 1 and math.isnan(stats["return_fict_mean"])
    assert all(torch.isfinite(p).all() for p in agent.policy.parameters())


def test_save_load_mid_training_round_trip(tmp_path):
    a = mbpge.MBPGE("Hopper", tiny_mbpge_config(), seed=5).learn(300)
    a.save(tmp_path / "ckpt.pt")
    b = mbpge.MBPGE.load(tmp_path / "ckpt.pt")
    assert (b.n_real, b.n_fict) == (a.n_real, a.n_fict)
    assert len(b.dataset) == len(a.dataset)
    torch.testing.assert_close(b.model.main.ens.anchor_w0, a.model.main.ens.anchor_w0)
    a.learn(700)
    b.learn(700)

    def untimed(history):  # NaN (an iteration with no usable imagined return) equals itself
        return [{k: "nan" if v != v else v for k, v in row.items() if not k.startswith("time_")}
                for row in history]  # fmt: skip

    assert untimed(a.history) == untimed(b.history)
    for p, q in zip(a.policy.parameters(), b.policy.parameters(), strict=True):
        torch.testing.assert_close(p, q, rtol=0, atol=0)
    for p, q in zip(a.model.parameters(), b.model.parameters(), strict=True):
        torch.testing.assert_close(p, q, rtol=0, atol=0)


def test_invalid_mbpge_configs():
    with pytest.raises(ValueError, match="alpha"):
        mbpge.MBPGE("Hopper", MBPGEConfig(alpha=1.5))
    with pytest.raises(ValueError, match="n_r"):
        mbpge.MBPGE("Hopper", MBPGEConfig(n_r=0))
    with pytest.raises(ValueError, match="n_min"):
        mbpge.MBPGE("Hopper", MBPGEConfig(n_r=3, n_min=4))
    with pytest.raises(ValueError, match="preset"):
        mbpge.MBPGE("Hopper", MBPGEConfig(model=DynamicsConfig(preset="huge")))
