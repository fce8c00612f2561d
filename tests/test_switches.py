"""The switches beyond the paper (issue 23): each against a hand-computable reference, and each
off by default (Algorithm 2 unchanged)."""

import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

import mbpge
from conftest import RESULTS, DriftModel, policy_for, tiny_mbpge_config
from mbpge.algorithms.mbpge import MBPGEConfig, mean_return
from mbpge.algorithms.ppo import PPOLearner, minibatch_bounds
from mbpge.config import ConfigError
from mbpge.data import Trajectory
from mbpge.imagine import Imagination, imagine
from mbpge.nets import GaussianPolicy, ObsNorm, ReturnNorm, ValueNet


def trajectory(rewards, obs_dim=2, act_dim=1, source="real", start=0.0):
    T = len(rewards)
    obs = start + np.arange((T + 1) * obs_dim, dtype=np.float32).reshape(T + 1, obs_dim)
    return Trajectory(
        observations=obs,
        actions=np.full((T, act_dim), 3.0, dtype=np.float32),  # outside a [-1, 1] box
        rewards=np.asarray(rewards, dtype=np.float32),
        log_probs=np.zeros(T, dtype=np.float32),
        terminated=False,
        truncated=True,
        source=source,
    )


# --- imagination horizon and branched starts -----------------------------------------------
def test_mean_return_over_the_first_steps():
    real = [trajectory([1.0, 2.0, 3.0, 4.0]), trajectory([10.0, 20.0])]
    assert mean_return(real) == pytest.approx((10 + 30) / 2)
    assert mean_return(real, 2) == pytest.approx((3 + 30) / 2)
    assert mean_return(real, 1) == pytest.approx((1 + 10) / 2)


def test_visited_starts_and_the_real_return_they_are_compared_with():
    agent = mbpge.MBPGE("Hopper", tiny_mbpge_config(imagine_start="visited"), seed=0)
    o = agent.task.obs_dim
    real = [trajectory([1.0, 2.0, 3.0, 4.0], obs_dim=o, act_dim=3), trajectory([7.0], obs_dim=o)]
    starts, (prev_s, prev_a) = agent.enrichment.starts(real, agent.dataset)
    r = agent.enrichment.real_return(real, agent.dataset, 2)
    # branch points t = 1, 2, 3 of the first trajectory (the 1-step one has none)
    np.testing.assert_array_equal(starts, real[0].observations[1:4])
    np.testing.assert_array_equal(prev_s, real[0].observations[0:3])
    np.testing.assert_array_equal(prev_a, np.ones((3, 3)))  # clipped to Hopper's [-1, 1]
    # 2-step real returns from t = 1, 2, 3: 2 + 3, 3 + 4, 4 (cut by the episode's end)
    assert r == pytest.approx((5 + 7 + 4) / 3)
    # 'initial' (Algorithm 2) with H = T: D's initial states and the whole return
    paper = mbpge.MBPGE("Hopper", tiny_mbpge_config(), seed=0)
    paper.add_real(real)
    s0, prev = paper.enrichment.starts(real, paper.dataset)
    r0 = paper.enrichment.real_return(real, paper.dataset)
    assert prev is None and len(s0) == 2 and r0 == pytest.approx((10 + 7) / 2)
    # 'visited' with no state inside a trajectory: the initial starts and their R, whole
    short = [trajectory([7.0], obs_dim=o), trajectory([5.0], obs_dim=o)]
    agent.add_real(short)
    s1, prev1 = agent.enrichment.starts(short, agent.dataset)
    assert prev1 is None and len(s1) == len(agent.dataset.initial_states())
    assert agent.enrichment.real_return(short, agent.dataset, 2) == pytest.approx(6.0)


def test_branched_imagination_uses_the_predecessor_from_the_first_step():
    task = mbpge.make_task("Hopper")
    seen = []

    class Model(DriftModel):
        def step(self, s, a, s_prev=None, a_prev=None, sample=True, generator=None):
            seen.append(None if s_prev is None else s_prev.clone())
            return super().step(s, a, s_prev, a_prev, sample, generator)

    starts = np.zeros((1, task.obs_dim), dtype=np.float32)
    prev = (np.full((1, task.obs_dim), 7.0, np.float32), np.zeros((1, task.act_dim), np.float32))
    imagine(
        Model(0.0),
        task,
        policy_for(task),
        starts,
        2,
        3,
        torch.Generator().manual_seed(0),
        start_prev=prev,
    )
    assert torch.equal(seen[0], torch.full((2, task.obs_dim), 7.0))
    seen.clear()
    imagine(Model(0.0), task, policy_for(task), starts, 2, 3, torch.Generator().manual_seed(0))
    assert seen[0] is None  # from s0: the first-step model f0
    with pytest.raises(ValueError, match="start_prev"):
        imagine(
            Model(0.0),
            task,
            policy_for(task),
            starts,
            2,
            3,
            torch.Generator(),
            start_prev=(np.zeros((2, task.obs_dim)), np.zeros((2, task.act_dim))),
        )


@pytest.mark.parametrize("start", ["initial", "visited"])
def test_short_imagination_makes_ceil_T_over_H_segments_per_trajectory(start):
    # (with the other switches on too: every switch runs end to end)
    cfg = tiny_mbpge_config(imagine_horizon=60, imagine_start=start, ratio_scale="real_std")
    agent = mbpge.MBPGE("Hopper", cfg, seed=0)
    agent.model.step = DriftModel(0.0).step  # never terminates, never diverges
    agent.model.terminated = lambda s: torch.zeros(len(s), dtype=torch.bool)
    agent.task.termination_fn = agent.model.terminated
    h = agent.learn(300).history
    # the logged real return is the episodes' own (iteration 1's real batch comes from the same
    # initial policy and seed as Algorithm 2's); what eq. 16 compared is logged apart
    paper = mbpge.MBPGE("Hopper", tiny_mbpge_config(), seed=0)
    paper.learn(10**9, callback=lambda a, _: a.iteration < 1)
    assert h[0]["return_real_mean"] == paper.history[0]["return_real_mean"]
    if start == "visited":  # (the first episodes fall before 60 steps: prefix = whole return)
        assert h[0]["return_real_compared"] != h[0]["return_real_mean"]
    assert "return_real_compared" not in paper.history[0]
    for row in h:
        # ñ_k = row['n_fict_k'] trajectories -> ceil(200 / 60) = 4 segments of <= 60 steps
        assert row["n_fict_used"] == 4 * row["n_fict_k"]
        assert row["fict_steps_iter"] == 60 * row["n_fict_used"]
    assert math.isfinite(h[-1]["return_ratio"])


def test_switches_are_off_by_default_and_checked():
    cfg = MBPGEConfig()
    assert (cfg.imagine_horizon, cfg.imagine_start) == (None, "initial")
    assert cfg.ratio_scale == "none"
    with pytest.raises(ValueError, match="real_std"):
        mbpge.MBPGE("Hopper", MBPGEConfig(ratio_scale="dataset"))
    with pytest.raises(ValueError, match="imagine_horizon"):
        mbpge.MBPGE("Hopper", MBPGEConfig(imagine_horizon=0))
    with pytest.raises(ValueError, match="bootstrap_at_horizon"):
        mbpge.MBPGE(
            "Hopper",
            MBPGEConfig(imagine_horizon=50, ppo=mbpge.PPOConfig(bootstrap_at_horizon=False)),
        )
    with pytest.raises(ValueError, match="'initial' or 'visited'"):
        mbpge.MBPGE("Hopper", MBPGEConfig(imagine_start="random"))


def test_a_removed_switch_loads_at_algorithm_2_and_is_refused_otherwise():
    """value_targets and epochs_by_real were screened and removed (issue 33), on_diverge
    (issue 51: used by no run): records and
    checkpoints that hold them at Algorithm 2's value still load; another value names the commit
    that runs it."""
    from dataclasses import asdict

    from mbpge.config import ConfigError, config_from_dict

    old = {**asdict(MBPGEConfig()), "value_targets": "all", "epochs_by_real": False,
           "on_diverge": "drop"}  # fmt: skip
    assert asdict(config_from_dict(MBPGEConfig, old)) == asdict(MBPGEConfig())
    for key, value in (("value_targets", "real"), ("epochs_by_real", True),
                       ("on_diverge", "truncate")):  # fmt: skip
        with pytest.raises(ConfigError, match=rf"{key} = .* removed.*docs/switches.md names"):
            config_from_dict(MBPGEConfig, {**old, key: value})


# --- ratio_scale = 'real_std' ------------------------------------------------------------------
@pytest.mark.parametrize(
    ("r", "rf", "scale", "expected"),
    [
        (100.0, 80.0, 30.0, 0.8),  # same sign, above the scale: eq. 16 itself
        (-50.0, -100.0, 30.0, 0.5),
        (-1.0, 20.0, 30.0, 0.3),  # opposite signs near zero: 1 - 21 / 30 (eq. 16: 0)
        (2.0, 4.0, 10.0, 0.8),  # same sign, below the scale: 1 - 2 / 10 (eq. 16: 0.5)
        (100.0, -100.0, 30.0, 0.0),  # opposite and large: floored at 0
        (0.0, 0.0, 30.0, 1.0),
        (5.0, float("nan"), 30.0, 0.0),
    ],
)
def test_ratio_with_a_scale_hand_worked(r, rf, scale, expected):
    from mbpge.algorithms.mbpge import return_ratio, schedule

    assert return_ratio(r, rf, scale) == pytest.approx(expected)
    if r * rf > 0 and min(abs(r), abs(rf)) >= scale:
        assert return_ratio(r, rf, scale) == pytest.approx(return_ratio(r, rf))
    n_fict = max(int(math.floor(expected * 15 + 0.5)), 1)
    assert schedule(r, rf, 1.0, 15, 1, scale) == (max(15 - n_fict, 1), n_fict)


def test_return_scale_is_the_std_of_the_real_returns_in_D():
    from mbpge.algorithms.mbpge import segment_returns

    agent = mbpge.MBPGE("Hopper", tiny_mbpge_config(ratio_scale="real_std"), seed=0)
    o, a = agent.task.obs_dim, agent.task.act_dim
    real = [trajectory([1.0, 2.0, 3.0, 4.0], o, a), trajectory([10.0, 20.0], o, a)]
    agent.add_real(real)
    assert agent.enrichment.scale(agent.dataset, 200) == pytest.approx(np.std([10.0, 30.0]))
    assert agent.enrichment.scale(agent.dataset, 2) == pytest.approx(np.std([3.0, 30.0]))
    # H-step returns from every t >= 1: 2 + 3, 3 + 4, 4 and 20
    np.testing.assert_allclose(segment_returns([t.rewards for t in real], 2), [5, 7, 4, 20])
    visited = mbpge.MBPGE(
        "Hopper", tiny_mbpge_config(ratio_scale="real_std", imagine_start="visited")
    )
    visited.add_real(real)  # the enrichment is built once from the config
    want = np.std([5.0, 7.0, 4.0, 20.0])
    assert visited.enrichment.scale(visited.dataset, 2) == pytest.approx(want)
    assert mbpge.MBPGE("Hopper", tiny_mbpge_config(), seed=0).enrichment.scale(None, 200) == 0.0


def test_mbpge_plus_is_mbpge_with_its_switches_and_mbpge_stays_algorithm_2():
    from dataclasses import asdict

    from mbpge.algorithms.mbpge import PLUS_SETTINGS
    from mbpge.running.spec import run_config

    _, plus = run_config("mbpge-plus", task="HalfCheetah", device="cpu")
    _, by_hand = run_config("mbpge", PLUS_SETTINGS, task="HalfCheetah", device="cpu")
    _, paper = run_config("mbpge", task="HalfCheetah", device="cpu")
    assert asdict(plus) == asdict(by_hand)
    assert (plus.deterministic_model, plus.ratio_scale) == (True, "real_std")
    assert (paper.deterministic_model, paper.ratio_scale) == (False, "none")
    assert (paper.imagine_horizon, paper.imagine_start) == (None, "initial")


def test_the_capped_multiplier_variant_is_mbpge_plus_with_two_more_switches():
    from dataclasses import asdict

    from mbpge.running.spec import run_config

    # the screen's runs were made as mbpge-plus with these --set values
    by_hand = {"fict_multiplier": 4, "fict_per_real_max": 14}
    _, variant = run_config("mbpge-plus-fm4-cap14", task="Hopper", device="cpu")
    _, screened = run_config("mbpge-plus", by_hand, task="Hopper", device="cpu")
    _, plus = run_config("mbpge-plus", task="Hopper", device="cpu")
    assert asdict(variant) == asdict(screened)
    assert (variant.fict_multiplier, variant.fict_per_real_max) == (4, 14)
    assert (plus.fict_multiplier, plus.fict_per_real_max) == (1, None)
    assert {k: v for k, v in asdict(variant).items() if k not in by_hand} == {
        k: v for k, v in asdict(plus).items() if k not in by_hand
    }


# --- fict_multiplier ------------------------------------------------------------------------------
def test_fict_multiplier_imagines_m_per_slot_and_leaves_the_schedule():
    def run(m, cap=None):
        cfg = tiny_mbpge_config(fict_multiplier=m, fict_per_real_max=cap)
        agent = mbpge.MBPGE("Hopper", cfg, seed=0)
        agent.model.step = DriftModel(0.0).step  # never terminates, never diverges
        agent.model.terminated = lambda s: torch.zeros(len(s), dtype=torch.bool)
        agent.task.termination_fn = agent.model.terminated
        return agent.learn(10**9, callback=lambda a, _: a.iteration < 3).history

    one, three = run(1), run(3)
    for a, b in zip(one, three, strict=True):
        assert b["n_fict_used"] == 3 * b["n_fict_k"] and a["n_fict_used"] == a["n_fict_k"]
        assert b["fict_steps_iter"] == 200 * b["n_fict_used"]  # whole imagined trajectories
    # iteration 1's real batch and schedule input are Algorithm 2's
    assert (three[0]["n_real_k"], three[0]["n_fict_k"]) == (one[0]["n_real_k"], 1)
    assert three[0]["return_real_mean"] == one[0]["return_real_mean"]
    from mbpge.algorithms.mbpge import n_imagined

    for row in run(3, cap=0.5):  # the cap, floor(0.5 n), binds where 3 ñ exceeds it
        assert row["n_fict_used"] == n_imagined(row["n_real_k"], row["n_fict_k"], 3, 0.5)
        assert row["n_fict_used"] <= max(row["n_fict_k"], row["n_real_k"] // 2)
    with pytest.raises(ValueError, match="fict_multiplier"):
        mbpge.MBPGE("Hopper", MBPGEConfig(fict_multiplier=0))
    assert MBPGEConfig().fict_multiplier == 1


@pytest.mark.parametrize(
    ("n_real", "n_fict", "m", "cap", "expected"),
    [
        (8, 7, 4, 14.0, 28),  # HalfCheetah-like: the cap (112) does not bind
        (1, 14, 4, 14.0, 14),  # Hopper-like: capped at 14 per real one, Algorithm 2's extreme
        (2, 13, 4, 5.0, 13),  # the cap (10) is below eq. 16's ñ: ñ stays
        (3, 2, 4, 2.5, 7),  # floor(2.5 * 3) = 7 of 8
        (1, 14, 4, None, 56),  # no cap
        (5, 3, 1, None, 3),  # Algorithm 2
    ],
)
def test_fictitious_count_with_multiplier_and_cap(n_real, n_fict, m, cap, expected):
    from mbpge.algorithms.mbpge import n_imagined

    assert n_imagined(n_real, n_fict, m, cap) == expected
    with pytest.raises(ValueError, match="fict_per_real_max"):
        mbpge.MBPGE("Hopper", MBPGEConfig(fict_per_real_max=0))


# --- ppo.policy_std_min ------------------------------------------------------------------------
def test_std_floor_is_a_projection_of_the_gradient_step_onto_log_std_min():
    """One step on a batch whose advantages narrow action dim 0 and widen dim 1: with the floor,
    log_std is the step's own ``max(log_std, log(policy_std_min))``, per dimension, and every
    other parameter is the unfloored step's, bit for bit."""

    def one_step(floor):
        g = torch.Generator().manual_seed(0)
        policy, value = GaussianPolicy(3, 2, generator=g), ValueNet(3, generator=g)
        cfg = mbpge.PPOConfig(n_epochs=1, minibatch_size=1000, policy_std_min=floor)
        ln = PPOLearner(policy, value, cfg, torch.Generator().manual_seed(1), torch.device("cpu"))
        obs = torch.randn(8, 3, generator=torch.Generator().manual_seed(2))
        with torch.no_grad():  # std is 1: z is the action's distance from the mean in stds
            near_far = torch.tensor([[0.1, 3.0]] * 4 + [[3.0, 0.1]] * 4)
            act = policy(obs)[0] + near_far
            logp = policy.log_prob(obs, act)
        adv = torch.tensor([1.0] * 4 + [-1.0] * 4)  # rewarded: near in dim 0, far in dim 1
        ln.update_flat(obs, act, logp, adv, torch.zeros(8))
        return ln

    free = one_step(None)
    log_std = free.policy.log_std.detach()
    assert log_std[0] < 0 < log_std[1]  # the step narrows dim 0 and widens dim 1
    floor = math.exp(float(log_std[0]) / 2)  # between the two: it binds on dim 0 only
    floored = one_step(floor)
    expected = torch.maximum(log_std, torch.tensor(math.log(floor)))
    torch.testing.assert_close(floored.policy.log_std.detach(), expected, rtol=0, atol=0)
    assert floored.policy.log_std[0] > log_std[0]
    assert_same_but_log_std(free, floored)


def assert_same_but_log_std(a: PPOLearner, b: PPOLearner) -> None:
    """Every parameter of two learners' policy and value nets but the log std: bit for bit."""
    for (name, p), q in zip(a.policy.named_parameters(), b.policy.parameters(), strict=True):
        if name != "log_std":
            torch.testing.assert_close(p, q, rtol=0, atol=0)
    for p, q in zip(a.value.parameters(), b.value.parameters(), strict=True):
        torch.testing.assert_close(p, q, rtol=0, atol=0)


def test_std_floor_is_off_by_default_and_checked():
    assert mbpge.PPOConfig().policy_std_min is None
    with pytest.raises(ValueError, match="policy_std_min"):
        mbpge.PPO("Hopper", mbpge.PPOConfig(policy_std_min=0.0))


# --- ppo.log_std_lr -----------------------------------------------------------------------------
def _one_adam_step(log_std_lr):
    """One PPO gradient step (one epoch, one minibatch) on a fixed batch; the learner after it."""
    g = torch.Generator().manual_seed(0)
    policy, value = GaussianPolicy(3, 2, generator=g), ValueNet(3, generator=g)
    cfg = mbpge.PPOConfig(n_epochs=1, minibatch_size=1000, log_std_lr=log_std_lr)
    ln = PPOLearner(policy, value, cfg, torch.Generator().manual_seed(1), torch.device("cpu"))
    data = torch.Generator().manual_seed(2)
    obs, noise = torch.randn(8, 3, generator=data), torch.randn(8, 2, generator=data)
    with torch.no_grad():
        act = policy(obs)[0] + noise
        logp = policy.log_prob(obs, act)
    ln.update_flat(obs, act, logp, torch.linspace(-1.0, 1.0, 8), torch.zeros(8))
    return ln


def test_log_std_step_size_moves_log_std_alone_by_its_own_first_adam_step():
    """Adam's first step is ``lr * g / (|g| + eps)`` per element (bias-corrected moments are g
    and g^2): with ``log_std_lr`` the log std moves by that step size times the sign of its
    gradient, and every other parameter is the one-group step's, bit for bit."""
    start = GaussianPolicy(3, 2, generator=torch.Generator().manual_seed(0)).log_std.detach()
    base, fast = _one_adam_step(None), _one_adam_step(0.05)
    moved = base.policy.log_std.detach() - start
    assert torch.all(moved.abs() > 1e-4)  # the batch does push log std
    torch.testing.assert_close(moved.abs(), torch.full((2,), 3e-4), rtol=1e-4, atol=0)
    expected = start + 0.05 * torch.sign(moved)
    torch.testing.assert_close(fast.policy.log_std.detach(), expected, rtol=0, atol=1e-6)
    assert_same_but_log_std(base, fast)


def test_log_std_step_size_is_off_by_default_and_checked():
    assert mbpge.PPOConfig().log_std_lr is None
    assert len(_one_adam_step(None).optimizer.param_groups) == 1  # the paper's one Adam
    with pytest.raises(ValueError, match="log_std_lr"):
        mbpge.PPO("Hopper", mbpge.PPOConfig(log_std_lr=0.0))


def test_a_named_variant_is_usable_from_python_as_the_cli_resolves_it():
    """``MBPGE(task, variant=name)`` runs exactly the config ``mbpge train --algo name``
    records, for every named variant; a variant and a config together, or an unknown name,
    are refused."""
    import dataclasses

    import pytest

    import mbpge
    from mbpge.config import ConfigError
    from mbpge.running.spec import run_config

    for name in mbpge.MBPGE.variants:
        agent = mbpge.MBPGE("Walker2d", seed=0, variant=name)
        _, cli = run_config(name, task="Walker2d", device="cpu")
        assert dataclasses.asdict(agent.config) == dataclasses.asdict(cli), name
    assert mbpge.MBPGE("Hopper", variant="mbpge-det").config.deterministic_model
    with pytest.raises(ConfigError, match="not both"):
        mbpge.MBPGE("Hopper", config=mbpge.MBPGEConfig(), variant="mbpge-plus")
    with pytest.raises(ConfigError, match="no variant 'mbpge-fast'"):
        mbpge.MBPGE("Hopper", variant="mbpge-fast")


def test_the_long_episode_variant_is_mbpge_plus_with_n_r_5():
    """mbpge-plus-nr5 resolves to the config of the screened form (``--algo mbpge-plus --set
    n_r=5``, which made the committed 1000-step runs) and differs from mbpge-plus in n_r only."""
    from dataclasses import asdict

    from mbpge.running.spec import run_config

    _, variant = run_config("mbpge-plus-nr5", task="HalfCheetah", device="cpu", horizon=1000)
    _, screened = run_config("mbpge-plus", {"n_r": 5}, "HalfCheetah", "cpu", horizon=1000)
    _, plus = run_config("mbpge-plus", task="HalfCheetah", device="cpu", horizon=1000)
    assert asdict(variant) == asdict(screened) and variant.n_r == 5 and plus.n_r == 15
    assert {k: v for k, v in asdict(variant).items() if k != "n_r"} == {
        k: v for k, v in asdict(plus).items() if k != "n_r"
    }


# --- observation normalisation (obs_norm, issue 31) -------------------------------------------
@settings(max_examples=30, deadline=None)
@given(
    sizes=st.lists(st.integers(1, 9), min_size=1, max_size=5),
    scale=st.floats(0.1, 100.0),
    seed=st.integers(0, 2**16),
)
def test_obs_norm_statistics_are_those_of_every_row_passed_in(sizes, scale, seed):
    """Merged batch by batch, the statistics equal numpy's mean and population variance of all
    rows at once; the forward pass standardises by them and clips at +-10."""
    rng = np.random.default_rng(seed)
    batches = [rng.normal(3.0, scale, size=(n, 4)) for n in sizes]
    norm = ObsNorm(4)
    for b in batches:
        norm.update(b)
    rows = np.concatenate(batches)
    np.testing.assert_allclose(norm.mean.numpy(), rows.mean(0), rtol=1e-9, atol=1e-9 * scale)
    np.testing.assert_allclose(norm.var.numpy(), rows.var(0), rtol=1e-7, atol=1e-12 * scale**2)
    assert norm.count.item() == len(rows)
    x = torch.as_tensor(rows[:3])
    expected = ((rows[:3] - rows.mean(0)) / np.sqrt(rows.var(0) + 1e-8)).clip(-10, 10)
    np.testing.assert_allclose(norm(x).numpy(), expected, rtol=1e-7, atol=1e-9)


def test_obs_norm_is_off_by_default_and_leaves_the_networks_as_they_were():
    assert not mbpge.PPOConfig().obs_norm and not MBPGEConfig().ppo.obs_norm
    agent = mbpge.PPO("Hopper", mbpge.PPOConfig(hidden=(8,)), seed=0)
    keys = set(agent.policy.state_dict()) | set(agent.value.state_dict())
    assert not any("obs_norm" in k for k in keys)
    with pytest.raises(ValueError, match="obs_norm"):
        mbpge.PPO("Hopper", mbpge.PPOConfig(obs_norm="yes"))


OBS_NORM_TINY = {
    "ppo": {"hidden": [8], "t_min": 150, "obs_norm": True},
    "trpo": {"hidden": [8], "t_min": 150, "obs_norm": True},
    "mbpge": {
        "n_r": 4,
        "ppo": {"hidden": [16, 16], "n_epochs": 2, "obs_norm": True},
        "model": {"hidden": [32, 32], "first_hidden": [16], "max_epochs": 3, "max_steps": 5},
    },
    "mbmpo": {
        "n_real_trajectories": 2,
        "meta_steps": 1,
        "hidden": [8],
        "obs_norm": True,
        "model": {"hidden": [16], "first_hidden": [8], "max_epochs": 2, "max_steps": 3},
    },
}


@pytest.mark.parametrize("algo", list(OBS_NORM_TINY))
def test_obs_norm_learns_from_real_observations_after_the_update(algo):
    """Each iteration's acting and update see the statistics from before it; afterwards they
    hold every real observation so far (never imagined ones), shared by policy and value, and
    the numpy acting path applies them as the torch one does."""
    from mbpge.running.spec import run_config

    cls, config = run_config(algo, OBS_NORM_TINY[algo], "Hopper", "cpu")
    agent = cls("Hopper", config, seed=0)
    seen, before = [], []
    observe = agent.observe_real

    def recording(trajectories):
        before.append(agent.policy.obs_norm.count.item())
        seen.extend(trajectories)
        observe(trajectories)

    agent.observe_real = recording
    agent.learn(400)
    rows = np.concatenate([t.observations for t in seen])
    assert before[0] == 0 and len(before) == agent.iteration >= 2
    assert sum(t.source == "real" for t in seen) == len(seen)
    norm = agent.policy.obs_norm
    assert agent.value.obs_norm is norm and norm.count.item() == len(rows)
    np.testing.assert_allclose(norm.mean.numpy(), rows.mean(0), rtol=1e-9, atol=1e-12)
    obs = rows[:5] * 3.0
    torch_mean = agent.policy(torch.as_tensor(obs, dtype=torch.float32))[0].detach().numpy()
    np.testing.assert_allclose(agent.policy.numpy_snapshot().mean(obs), torch_mean, atol=1e-5)


def test_obs_norm_statistics_survive_save_and_load_exactly(tmp_path):
    """Trained in two halves with a save and load between, the run equals one in one go."""
    cfg = mbpge.PPOConfig(hidden=(8,), t_min=150, obs_norm=True)
    once = mbpge.PPO("Hopper", cfg, seed=1).learn(600)
    half = mbpge.PPO("Hopper", cfg, seed=1).learn(300)
    half.save(tmp_path / "half.pt")
    resumed = mbpge.PPO.load(tmp_path / "half.pt").learn(600)
    for k, v in once.policy.state_dict().items():
        torch.testing.assert_close(resumed.policy.state_dict()[k], v, rtol=0, atol=0)
    strip = [{k: v for k, v in r.items() if not k.startswith("time_")} for r in once.history]
    assert strip == [
        {k: v for k, v in r.items() if not k.startswith("time_")} for r in resumed.history
    ]


# --- return normalisation (norm_reward, issue 50) ---------------------------------------------
def test_return_norm_divides_by_the_std_of_the_discounted_running_return_hand_worked():
    """gamma 0.5, rewards [1, 2] and [3]: G = 1, 0.5 * 1 + 2 = 2.5 and 3 (each trajectory's G
    starts at 0), so var = mean((G - 13/6)^2) = 13/18; the reward's variance (2/3) or the
    undiscounted return's would give other scales. A second batch [4] merges: G in {1, 2.5, 3,
    4}, var 1.171875."""
    norm = ReturnNorm(gamma=0.5)
    norm.observe([np.array([1.0, 2.0]), np.array([3.0])])
    assert norm.var.item() == pytest.approx(13 / 18, rel=1e-12)
    r = torch.tensor([[1.0, -2.0], [100.0, 0.0]], dtype=torch.float64)
    expected = (r / math.sqrt(13 / 18 + 1e-8)).clamp(-10, 10)  # 100 / 0.85 is clipped to 10
    torch.testing.assert_close(norm(r), expected)
    assert norm(r)[1, 0].item() == 10.0 and norm(r)[0, 1].item() < 0  # scaled, not centred
    norm.observe([np.array([4.0])])
    assert norm.var.item() == pytest.approx(np.var([1.0, 2.5, 3.0, 4.0]), rel=1e-12)
    assert norm.std == pytest.approx(math.sqrt(1.171875 + 1e-8))


def test_norm_reward_scales_every_trajectory_of_the_update_and_only_real_ones_count():
    """The update's value targets are those of the rewards divided by the statistic's std, for
    real and imagined trajectories alike; only real trajectories enter the statistic."""
    policy = GaussianPolicy(2, 1, (8,), generator=torch.Generator().manual_seed(0))
    value = ValueNet(2, (8,), torch.Generator().manual_seed(1))
    on = PPOLearner(policy, value, mbpge.PPOConfig(norm_reward=True), torch.Generator(), "cpu")
    off = PPOLearner(policy, value, mbpge.PPOConfig(), torch.Generator(), "cpu")
    real = [trajectory([1.0, 2.0, 3.0]), trajectory([-4.0, 5.0])]
    fict = [trajectory([7.0, -1.0], source="model")]
    on.observe_real(real)
    norm = ReturnNorm(0.99)
    norm.observe([t.rewards for t in real])
    assert on.return_norm.var.item() == pytest.approx(norm.var.item(), rel=1e-12)
    std = math.sqrt(norm.var.item() + 1e-8)
    scaled = [trajectory(t.rewards / std, source=t.source) for t in real + fict]
    for got, want in zip(on.flatten(real + fict), off.flatten(scaled), strict=True):
        torch.testing.assert_close(got, want)
    agent = mbpge.PPO("Hopper", mbpge.PPOConfig(hidden=(8,), t_min=150, norm_reward=True), 0)
    agent.learn(150)
    row = agent.history[0]
    # the first update already saw the statistic of its own real steps
    assert agent.learner.return_norm.count.item() == row["real_steps"]
    assert row["return_norm_std"] == pytest.approx(agent.learner.return_norm.std)


def test_norm_reward_is_off_by_default_checked_and_survives_save_and_load(tmp_path):
    assert not mbpge.PPOConfig().norm_reward and not MBPGEConfig().ppo.norm_reward
    assert mbpge.PPO("Hopper", mbpge.PPOConfig(hidden=(8,)), 0).learner.return_norm is None
    with pytest.raises(ValueError, match="norm_reward"):
        mbpge.PPO("Hopper", mbpge.PPOConfig(norm_reward=1))
    cfg = mbpge.PPOConfig(hidden=(8,), t_min=150, norm_reward=True)
    once = mbpge.PPO("Hopper", cfg, seed=1).learn(600)
    half = mbpge.PPO("Hopper", cfg, seed=1).learn(300)
    half.save(tmp_path / "half.pt")
    resumed = mbpge.PPO.load(tmp_path / "half.pt").learn(600)
    assert resumed.learner.return_norm.count.item() == once.learner.return_norm.count.item()
    for k, v in once.value.state_dict().items():
        torch.testing.assert_close(resumed.value.state_dict()[k], v, rtol=0, atol=0)


def test_mbpge_feeds_its_real_trajectories_to_the_return_statistic():
    ppo = mbpge.PPOConfig(hidden=(16, 16), n_epochs=2, norm_reward=True)
    cfg = tiny_mbpge_config()
    cfg.ppo = ppo
    agent = mbpge.MBPGE("Hopper", cfg, seed=0)
    agent.learn(1)
    assert agent.learner.return_norm.count.item() == agent.real_steps  # real steps only


# --- minibatches by count (n_minibatches, issue 50) -------------------------------------------
@settings(max_examples=60, deadline=None)
@given(n=st.integers(1, 5000), k=st.integers(1, 64))
def test_n_minibatches_splits_any_batch_into_that_many_near_equal_slices(n, k):
    bounds = minibatch_bounds(n, 64, k)
    assert len(bounds) == min(n, k)
    sizes = [b - a for a, b in bounds]
    assert bounds[0][0] == 0 and bounds[-1][1] == n and min(sizes) >= 1
    assert max(sizes) - min(sizes) <= 1
    assert all(a[1] == b[0] for a, b in zip(bounds[:-1], bounds[1:], strict=True))


def test_minibatch_size_alone_keeps_slices_of_that_size():
    assert minibatch_bounds(150, 64, None) == [(0, 64), (64, 128), (128, 150)]


@pytest.mark.parametrize("n_steps", [37, 300, 4000])
def test_n_minibatches_makes_the_same_gradient_steps_at_any_batch_size(n_steps):
    """Adam's step count after one update is n_epochs x n_minibatches, whatever the batch."""
    policy = GaussianPolicy(2, 1, (8,), generator=torch.Generator().manual_seed(0))
    value = ValueNet(2, (8,), torch.Generator().manual_seed(1))
    cfg = mbpge.PPOConfig(n_epochs=3, n_minibatches=8)
    learner = PPOLearner(policy, value, cfg, torch.Generator().manual_seed(2), "cpu")
    rng = np.random.default_rng(0)
    learner.update([trajectory(rng.normal(size=n_steps))])
    steps = {int(s["step"]) for s in learner.optimizer.state.values()}
    assert steps == {3 * 8}
    with pytest.raises(ValueError, match="n_minibatches"):
        mbpge.PPO("Hopper", mbpge.PPOConfig(n_minibatches=0))


# --- gradient quality in the log (log_grad_cosine, issue 50) ----------------------------------
def test_grad_cosine_of_agreeing_and_of_opposed_halves_hand_worked():
    """Trajectories 0 and 1 with the same state and action: advantages of the same sign give
    the same gradient (cosine 1); opposite signs give opposite gradients (cosine -1), which a
    cosine of the whole batch with one half, or of unnormalised halves, would not."""
    policy = GaussianPolicy(2, 1, (8,), generator=torch.Generator().manual_seed(0))
    value = ValueNet(2, (8,), torch.Generator().manual_seed(1))
    learner = PPOLearner(policy, value, mbpge.PPOConfig(), torch.Generator(), "cpu")
    obs = torch.tensor([[0.3, -0.2], [0.3, -0.2], [0.1, 0.5]])
    act = torch.tensor([[0.7], [0.7], [-0.4]])
    logp = policy.log_prob(obs, act).detach()
    traj, ret = torch.tensor([0, 1, 0]), torch.zeros(3)
    opposed = learner.grad_cosine(obs[:2], act[:2], logp[:2], torch.tensor([1.0, -3.0]),
                                  ret[:2], traj[:2])  # fmt: skip
    assert opposed == pytest.approx(-1.0, abs=1e-6)
    agreeing = learner.grad_cosine(obs[:2], act[:2], logp[:2], torch.tensor([2.0, 5.0]),
                                   ret[:2], traj[:2])  # fmt: skip
    # normalised over the batch, 2 and 5 become -1 and +1: opposed again; unnormalised, aligned
    assert agreeing == pytest.approx(-1.0, abs=1e-6)
    learner.config.normalize_advantages = False
    assert learner.grad_cosine(obs[:2], act[:2], logp[:2], torch.tensor([2.0, 5.0]), ret[:2],
                               traj[:2]) == pytest.approx(1.0, abs=1e-6)  # fmt: skip
    mixed = learner.grad_cosine(obs, act, logp, torch.tensor([1.0, 1.0, -1.0]), ret, traj)
    assert -1.0 < mixed < 1.0
    assert math.isnan(learner.grad_cosine(obs, act, logp, torch.ones(3), ret, torch.zeros(3)))


def test_grad_cosine_only_logs_and_leaves_the_run_as_it_was():
    cfg = mbpge.PPOConfig(hidden=(8,), t_min=150)
    plain = mbpge.PPO("Hopper", cfg, seed=3).learn(300)
    logged = mbpge.PPO("Hopper", mbpge.PPOConfig(hidden=(8,), t_min=150, log_grad_cosine=True),
                       seed=3).learn(300)  # fmt: skip
    for k, v in plain.policy.state_dict().items():
        torch.testing.assert_close(logged.policy.state_dict()[k], v, rtol=0, atol=0)
    assert all(-1 <= r["grad_cosine"] <= 1 for r in logged.history)
    assert "grad_cosine" not in plain.history[0]


# --- one member per imagined trajectory (member_rollouts, issue 50) ----------------------------
class MemberDriftModel:
    """Member k moves every state by k per step (its own deterministic model)."""

    device = torch.device("cpu")

    def step_members(self, s, a, s_prev=None, a_prev=None, members=None):
        return s + torch.tensor(members, dtype=s.dtype)[:, None, None]


def test_member_rollouts_give_each_member_ceil_n_over_K_whole_trajectories():
    """7 rollouts on K = 5 members: ceil(7 / 5) = 2 on each, 10 in all, member-major; a
    trajectory on member k drifts by k at every one of its 3 steps, never by a mix of members
    (the members' mean would drift by 2 everywhere)."""
    agent = mbpge.MBPGE("Hopper", tiny_mbpge_config(deterministic_model=True, member_rollouts=True))
    assert agent.imagination().propagation == "per_member"
    task = agent.task
    task.termination_fn = lambda s: torch.zeros(len(s), dtype=torch.bool)
    engine = Imagination(MemberDriftModel(), task, torch.Generator().manual_seed(0), "per_member")
    starts = np.zeros((1, task.obs_dim), dtype=np.float32)
    batch, _ = agent.imagine(engine, starts, 7, 3, None)
    assert batch.n_trajectories == 10 and batch.n_steps == 30
    drift = batch.obs[:, 1:4, 0] - batch.obs[:, 0:3, 0]  # [10, 3]
    want = torch.arange(5, dtype=torch.float32).repeat_interleave(2)[:, None].expand(10, 3)
    torch.testing.assert_close(drift, want, rtol=0, atol=0)


def test_member_rollouts_are_off_by_default_need_the_mean_and_run_end_to_end():
    assert MBPGEConfig().member_rollouts is False
    assert mbpge.MBPGE("Hopper", tiny_mbpge_config()).imagination().propagation == "sample"
    with pytest.raises(ValueError, match="deterministic_model = true"):
        mbpge.MBPGE("Hopper", tiny_mbpge_config(member_rollouts=True))
    cfg = tiny_mbpge_config(deterministic_model=True, member_rollouts=True)
    h = mbpge.MBPGE("Hopper", cfg, seed=0).learn(300).history
    # ñ_k rollouts become ceil(ñ_k / 5) on each of the 5 members (diverged ones dropped)
    assert all(r["n_fict_used"] + r["n_fict_diverged"] == 5 * -(-r["n_fict_k"] // 5) for r in h)


# --- a window over D for branched starts (start_window, issue 50) ------------------------------
def test_start_window_branches_from_the_newest_trajectories_of_D_that_fill_it():
    """D holds trajectories of 3, 4 and 5 steps, oldest first; a window of 6 takes the newest
    (5 steps, short of 6) and the one before (4): starts t = 1..4 of the newest and t = 1..3 of
    the one before, in D's order; eq. 16's R is the mean 2-step real return over those starts."""
    agent = mbpge.MBPGE(
        "Hopper", tiny_mbpge_config(imagine_start="visited", start_window=6), seed=0
    )
    o = agent.task.obs_dim
    d = [trajectory([1.0] * 3, o, 3), trajectory([2.0] * 4, o, 3, start=100.0),
         trajectory([3.0] * 5, o, 3, start=200.0)]  # fmt: skip
    agent.add_real(d)
    this_iteration = [d[-1]]
    starts, (prev_s, prev_a) = agent.enrichment.starts(this_iteration, agent.dataset)
    r = agent.enrichment.real_return(this_iteration, agent.dataset, 2)
    want = np.concatenate([d[1].observations[1:4], d[2].observations[1:5]])
    np.testing.assert_array_equal(starts, want.astype(np.float32))
    np.testing.assert_array_equal(prev_s[:3], d[1].observations[0:3].astype(np.float32))
    np.testing.assert_array_equal(prev_a, np.ones((7, 3)))  # D keeps actions clipped to the box
    # 2-step returns: 4, 4, 2 from the 4-step trajectory, 6, 6, 6, 3 from the 5-step one
    assert r == pytest.approx((4 + 4 + 2 + 6 + 6 + 6 + 3) / 7)
    # without the window: this iteration's trajectory alone
    plain = mbpge.MBPGE("Hopper", tiny_mbpge_config(imagine_start="visited"), seed=0)
    plain.add_real(d)
    starts, _ = plain.enrichment.starts(this_iteration, plain.dataset)
    r = plain.enrichment.real_return(this_iteration, plain.dataset, 2)
    np.testing.assert_array_equal(starts, d[2].observations[1:5])
    assert r == pytest.approx((6 + 6 + 6 + 3) / 4)


def test_start_window_is_off_by_default_and_needs_branched_starts():
    assert MBPGEConfig().start_window is None
    with pytest.raises(ValueError, match="start_window"):
        mbpge.MBPGE("Hopper", tiny_mbpge_config(start_window=100))
    with pytest.raises(ValueError, match="start_window"):
        mbpge.MBPGE("Hopper", tiny_mbpge_config(imagine_start="visited", start_window=0))


# --- the entropy target (target_entropy, issue 50) ---------------------------------------------
@pytest.mark.parametrize("init_std, grows", [(0.1, True), (1.0, False)])
def test_target_entropy_moves_the_weight_towards_the_target_hand_case(init_std, grows):
    """Target 0.215 per dimension (std 0.3). A policy of std 0.1 (entropy per dimension
    1.419 + log 0.1 = -0.884, below) raises alpha; one of std 1.0 (1.419, above) lowers it. The
    first Adam step moves log alpha by exactly lr, against the sign of (entropy - target)."""
    policy = GaussianPolicy(2, 3, (8,), init_std, generator=torch.Generator().manual_seed(0))
    value = ValueNet(2, (8,), torch.Generator().manual_seed(1))
    cfg = mbpge.PPOConfig(target_entropy=0.215, entropy_coef=0.01, lr=1e-3)
    learner = PPOLearner(policy, value, cfg, torch.Generator().manual_seed(2), "cpu")
    per_dim = float(policy.entropy().detach()) / 3
    assert per_dim == pytest.approx(0.5 * (1 + math.log(2 * math.pi)) + math.log(init_std))
    learner.tune_alpha()
    step = learner.log_alpha.item() - math.log(0.01)
    assert step == pytest.approx(1e-3 if grows else -1e-3, rel=1e-3)  # float32 log alpha
    before = learner.entropy_weight()
    stats = learner.update([trajectory(np.linspace(-1, 1, 40))])
    assert (stats["entropy_coef"] > before) == grows
    assert stats["entropy_coef"] == pytest.approx(float(learner.entropy_weight()))


def test_target_entropy_is_off_by_default_needs_a_start_and_survives_save_and_load(tmp_path):
    assert mbpge.PPOConfig().target_entropy is None
    with pytest.raises(ValueError, match="entropy_coef > 0"):
        mbpge.PPO("Hopper", mbpge.PPOConfig(target_entropy=0.2))
    with pytest.raises(ValueError, match="entropy_coef > 0"):
        mbpge.MBPGE("Hopper", MBPGEConfig(ppo=mbpge.PPOConfig(target_entropy=0.2)))
    cfg = mbpge.PPOConfig(hidden=(8,), t_min=150, target_entropy=0.0, entropy_coef=0.01)
    once = mbpge.PPO("Hopper", cfg, seed=1).learn(600)
    half = mbpge.PPO("Hopper", cfg, seed=1).learn(300)
    half.save(tmp_path / "half.pt")
    resumed = mbpge.PPO.load(tmp_path / "half.pt").learn(600)
    assert resumed.learner.log_alpha.item() == once.learner.log_alpha.item()
    assert [r["entropy_coef"] for r in resumed.history] == [r["entropy_coef"] for r in once.history]


# --- real steps per iteration (real_steps_min, issue 50) ---------------------------------------
def test_real_steps_min_collects_n_k_trajectories_and_at_least_that_many_steps():
    agent = mbpge.MBPGE("Hopper", tiny_mbpge_config(real_steps_min=500), seed=0)
    row = agent.learn(1).history[0]
    assert row["n_real"] >= agent.config.n_r and row["real_steps_iter"] >= 500
    plain = mbpge.MBPGE("Hopper", tiny_mbpge_config(), seed=0).learn(1).history[0]
    # n_0 = N_r = 3 episodes (the tiny config's N_r), fewer than 500 steps
    assert plain["n_real"] == agent.config.n_r == 3 and plain["real_steps_iter"] < 500
    assert MBPGEConfig().real_steps_min is None
    with pytest.raises(ValueError, match="real_steps_min"):
        mbpge.MBPGE("Hopper", tiny_mbpge_config(real_steps_min=0))


def test_the_wide_variant_is_the_screens_chosen_arm():
    """``mbpge-plus-wide`` resolves to the config of the imagined-batch screen's s64000 runs
    (made with ``--algo mbpge-plus-branched --set ...``), the logging switch aside."""
    from dataclasses import asdict

    import yaml

    from mbpge.config import config_from_dict
    from mbpge.running.spec import plain, run_config

    root = RESULTS / "beyond/imagined_batch/runs"
    records = sorted(root.glob("*/s64000/seed*/config.yaml"))
    assert records
    for path in records:
        recorded = yaml.safe_load(path.read_text())
        # bf16 'auto' resolves by the CPU (True with AMX): the record's own value, so that the
        # comparison holds on any CPU
        bf16 = recorded["config"]["model"]["bf16"]
        over = {"ppo": {"log_grad_cosine": True}, "model": {"bf16": bf16}}
        _, wide = run_config("mbpge-plus-wide", over, recorded["task"], "cpu", horizon=1000)
        stored = config_from_dict(MBPGEConfig, recorded["config"])
        assert plain(asdict(stored)) == plain(asdict(wide)), path


# --- the forms that use the model more (issue 39): each off by default -------------------------
def test_the_forms_are_off_by_default_and_checked():
    c = MBPGEConfig()
    assert (c.imagined_steps, c.updates_per_iteration, c.model_refit_every) == (None, 1, None)
    for bad in ({"imagined_steps": 0}, {"updates_per_iteration": 0}, {"model_refit_every": -5}):
        with pytest.raises(ConfigError, match="allowed"):
            mbpge.MBPGE("Hopper", tiny_mbpge_config(**bad), seed=0)
    with pytest.raises(ConfigError, match="bootstrap_at_horizon"):
        cfg = tiny_mbpge_config(imagine_cut_quantile=0.9)
        cfg.ppo.bootstrap_at_horizon = False
        mbpge.MBPGE("Hopper", cfg, seed=0)
    with pytest.raises(ConfigError, match="imagined_steps sizes the imagined batch itself"):
        mbpge.MBPGE("Hopper", tiny_mbpge_config(imagined_steps=1000, fict_multiplier=4), seed=0)


class TrustedModel(DriftModel):
    """A stand-in whose members always agree: a disagreement cut never fires by itself."""

    def disagreement(self, s, a, s_prev=None, a_prev=None):
        return torch.zeros(len(s))


def test_with_a_cut_a_diverging_trajectory_is_cut_at_its_last_state_inside_the_bound():
    # s_t = 5 t in every dimension; the bound is 12: s_3 = 15 leaves it at step t = 2. Without
    # a disagreement cut it is dropped (Algorithm 2); with one it is truncated there.
    task = mbpge.make_task("HalfCheetah")
    gen = torch.Generator().manual_seed(0)
    starts = np.zeros((1, task.obs_dim), dtype=np.float32)
    model = TrustedModel(torch.full((task.obs_dim,), 5.0))
    drop = Imagination(model, task, gen, "mean", 12.0)
    batch, info = drop.rollout(policy_for(task), starts, 3, 20)
    assert batch.n_trajectories == 0 and info.n_diverged == 3
    assert info.diverged_step == 2.0 and info.diverged_dim == 0  # every dimension at once: 0
    cut = Imagination(model, task, gen, "mean", 12.0, cut=1.0)
    batch, info = cut.rollout(policy_for(task), starts, 3, 20)
    assert info.n_diverged == 3 and info.steps == 6
    assert batch.lengths.tolist() == [2, 2, 2] and batch.bootstrap.all()  # V(s_2) bootstraps
    # the states kept are s_0, s_1 and the last one inside the bound, s_2 = 10
    np.testing.assert_array_equal(batch.obs[0, :3, 0].numpy(), [0.0, 5.0, 10.0])
    # one that leaves the bound at its first step keeps nothing and is dropped
    batch, _ = Imagination(model, task, gen, "mean", 4.0, cut=1.0).rollout(
        policy_for(task), starts, 2, 20
    )
    assert batch.n_trajectories == 0


def test_the_first_dimension_to_leave_the_bound_is_named():
    task = mbpge.make_task("HalfCheetah")
    drift = torch.zeros(task.obs_dim)
    drift[7] = 3.0  # only dimension 7 moves: it leaves |s| <= 10 at step 3 (s = 12)
    engine = Imagination(DriftModel(drift), task, torch.Generator(), "mean", 10.0)
    _, info = engine.rollout(policy_for(task), np.zeros((1, task.obs_dim), np.float32), 4, 10)
    assert (info.n_diverged, info.diverged_step, info.diverged_dim) == (4, 3.0, 7)


@pytest.mark.parametrize(
    "n_fict_k, n_r, steps, H, expected",
    [(3, 5, 10_000, 1000, 6), (1, 5, 10_000, 1000, 2), (5, 5, 999, 1000, 1), (1, 15, 200, 1000, 1)],
)
def test_imagined_steps_sizes_the_batch_by_the_models_share(n_fict_k, n_r, steps, H, expected):
    cfg = tiny_mbpge_config(imagined_steps=steps)
    cfg.n_r = n_r
    agent = mbpge.MBPGE(mbpge.make_task("Hopper", horizon=H), cfg, seed=0)
    assert (
        agent.enrichment.count(1, n_fict_k)
        == expected
        == max(1, math.ceil(n_fict_k / n_r * steps / H))
    )
    paper = mbpge.MBPGE("Hopper", tiny_mbpge_config(), seed=0)
    assert paper.enrichment.count(2, 3) == 3  # Algorithm 2: ñ_k


def test_several_updates_per_collection_each_on_a_fresh_imagined_batch():
    agent = mbpge.MBPGE("Hopper", tiny_mbpge_config(updates_per_iteration=3), seed=0)
    still = DriftModel(torch.zeros(agent.task.obs_dim))  # a model that never diverges
    agent.imagination = lambda: Imagination(still, agent.task, agent.device_gen, "mean", None)
    seen = []
    update = agent.learner.update

    def counting(batch):
        seen.append((int(batch.is_real.sum()), batch.n_trajectories))
        return update(batch)

    agent.learner.update = counting
    row = agent.iterate()
    assert len(seen) == 3
    assert seen[0][0] == row["n_real_k"] > 0  # the first update holds the real trajectories
    assert all(real == 0 and n > 0 for real, n in seen[1:])  # the others imagined ones alone
    assert agent.total_steps > row["real_steps_iter"] + row["fict_steps_iter"]


def test_refit_every_n_real_steps_and_resume_keeps_the_count(tmp_path):
    agent = mbpge.MBPGE("Hopper", tiny_mbpge_config(model_refit_every=60), seed=0)
    fits = []
    fit = agent.model.fit
    agent.model.fit = lambda d: fits.append(d.n_trajectories) or fit(d)
    rows = [agent.iterate() for _ in range(6)]
    steps = np.cumsum([r["real_steps_iter"] for r in rows])
    # refit at the first iteration, then once 60 real steps have come since the last refit
    want, since = [], 0
    for i, n in enumerate(r["real_steps_iter"] for r in rows):
        since += n
        if i == 0 or since >= 60:
            want.append(1)
            since = 0
        else:
            want.append(0)
    assert [r["model_refit"] for r in rows] == want and len(fits) == sum(want)
    assert steps[-1] > 60 and 0 in want  # the hand case skips some refits
    agent.save(tmp_path / "a.pt")
    again = mbpge.MBPGE.load(tmp_path / "a.pt")
    assert again.steps_since_fit == agent.steps_since_fit


def test_algorithm_2_logs_no_column_of_the_forms():
    row = mbpge.MBPGE("Hopper", tiny_mbpge_config(), seed=0).iterate()
    assert not {"model_refit", "fict_diverged_step", "fict_diverged_dim"} & set(row)
    on = mbpge.MBPGE("Hopper", tiny_mbpge_config(imagine_cut_quantile=0.9, model_refit_every=10),
                     seed=0)  # fmt: skip
    assert {"model_refit", "fict_diverged_step", "fict_diverged_dim"} <= set(on.iterate())


class SpreadModel(DriftModel):
    """A stand-in whose members disagree by ``spread * t`` at the t-th second-order step."""

    def __init__(self, drift, spread):
        super().__init__(drift)
        self.spread, self.seen = spread, 0

    def disagreement(self, s, a, s_prev=None, a_prev=None):
        self.seen += 1
        return torch.full((len(s),), self.spread * self.seen)


def test_a_rollout_is_cut_where_the_ensembles_disagreement_passes_the_threshold():
    # disagreement 1, 2, 3, ... at second-order steps 1, 2, 3 (step 0 uses the first-step
    # model and is never cut); threshold 2.5: step 3 is past it, so 3 steps are kept
    task = mbpge.make_task("HalfCheetah")
    model = SpreadModel(torch.zeros(task.obs_dim), 1.0)
    engine = Imagination(model, task, torch.Generator(), "mean", None, cut=2.5)
    batch, info = engine.rollout(policy_for(task), np.zeros((1, task.obs_dim), np.float32), 2, 20)
    assert batch.lengths.tolist() == [3, 3] and batch.bootstrap.all()
    assert (info.n_diverged, info.diverged_step, info.diverged_dim) == (2, 3.0, -1)
    # no cut: the whole horizon
    full, _ = Imagination(model, task, torch.Generator(), "mean", None).rollout(
        policy_for(task), np.zeros((1, task.obs_dim), np.float32), 2, 20
    )
    assert full.lengths.tolist() == [20, 20]


def test_the_cut_is_a_quantile_of_the_disagreement_on_real_transitions():
    agent = mbpge.MBPGE("Hopper", tiny_mbpge_config(imagine_cut_quantile=0.9), seed=0)
    assert agent.cut_threshold() is None  # D holds nothing yet
    row = agent.iterate()
    real = agent.model.real_disagreement(agent.dataset)
    assert agent.cut_threshold() == pytest.approx(float(torch.quantile(real, 0.9)))
    assert real.numel() > 0 and {"fict_diverged_step", "fict_diverged_dim"} <= set(row)
    assert mbpge.MBPGE("Hopper", tiny_mbpge_config(), seed=0).cut_threshold() is None
    with pytest.raises(ConfigError, match="allowed"):
        mbpge.MBPGE("Hopper", tiny_mbpge_config(imagine_cut_quantile=1.5), seed=0)


@pytest.mark.parametrize(
    "u, real_steps, expected", [(2.0, 5000, 10), (2.0, 150, 1), (1.0, 1500, 2), (0.5, 1000, 1)]
)
def test_updates_per_1k_real_steps(u, real_steps, expected):
    agent = mbpge.MBPGE("Hopper", tiny_mbpge_config(updates_per_1k_real=u), seed=0)
    assert agent.n_updates(real_steps) == expected  # max(1, round(u x steps / 1000)), halves up
    assert mbpge.MBPGE("Hopper", tiny_mbpge_config(updates_per_iteration=3)).n_updates(5000) == 3
    with pytest.raises(ConfigError, match="updates_per_1k_real sets the updates"):
        mbpge.MBPGE("Hopper", tiny_mbpge_config(updates_per_1k_real=1.0, updates_per_iteration=2))


def test_updates_per_1k_real_counts_its_updates_in_the_log():
    agent = mbpge.MBPGE("Hopper", tiny_mbpge_config(updates_per_1k_real=30.0), seed=0)
    still = DriftModel(torch.zeros(agent.task.obs_dim))
    agent.imagination = lambda: Imagination(still, agent.task, agent.device_gen, "mean", None)
    calls = []
    update = agent.learner.update
    agent.learner.update = lambda batch: calls.append(1) or update(batch)
    row = agent.iterate()
    want = max(1, math.floor(30 * row["real_steps_iter"] / 1000 + 0.5))  # halves up
    assert row["ppo_updates"] == len(calls) == want


def test_the_branched_variant_is_mbpge_plus_nr5_with_the_screened_keys():
    """``mbpge-plus-branched`` is the screened form (results/beyond/model_use, screen8's
    nr5-v100-u2k): mbpge-plus-nr5's values with three keys laid over them, nothing else."""
    from mbpge.algorithms import ALGO_VARIANTS

    algo, values = ALGO_VARIANTS["mbpge-plus-branched"]
    _, nr5 = ALGO_VARIANTS["mbpge-plus-nr5"]
    assert algo == "mbpge"
    extra = {k: v for k, v in values.items() if nr5.get(k, object()) != v}
    assert extra == {"imagine_start": "visited", "imagine_horizon": 100, "updates_per_1k_real": 2}
