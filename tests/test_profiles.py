"""The 'paper' profile: every setting the paper states, the same from Python and the CLI; the
pieces it switches on (finite-horizon return, eq. 15 as printed, the paper's Swimmer and Ant
observations) checked against references derived by hand or from the simulator."""

import dataclasses

import numpy as np
import pytest
import torch
import yaml

import mbpge
from conftest import random_transitions
from mbpge.algorithms import ALGORITHMS
from mbpge.cli import main
from mbpge.config import ConfigError, check_config
from mbpge.data import Trajectory, TrajectoryBatch
from mbpge.models import AnchoredEnsemble, DynamicsConfig, DynamicsModel
from mbpge.running.spec import run_config
from mbpge.tasks import make_task


def test_config_command_paper_profile_walker(capsys):
    assert main(["config", "--algo", "mbpge", "--task", "Walker2d", "--profile", "paper"]) == 0
    out = yaml.safe_load(capsys.readouterr().out)
    cfg = out["config"]
    assert out["profile"] == "paper" and cfg["alpha"] == 0.8
    assert cfg["model"]["preset"] == "paper" and cfg["model"]["first_hidden"] == [50, 50, 50]
    assert cfg["model"]["max_steps"] is None and cfg["model"]["exclude_position_inputs"] is False
    assert cfg["model"]["variance"] == "isotropic"
    assert cfg["ppo"]["policy_output_scale"] == 1.0 and cfg["ppo"]["bootstrap_at_horizon"] is False
    net = DynamicsModel(18, 6, DynamicsConfig(**{**cfg["model"], "first_hidden": (50, 50, 50)}))
    sizes = [w.shape[-1] for w in net.main.ens.weights][:-1]
    assert sizes == [1000, 900, 800, 700]
    assert main(["config", "--algo", "mbpge", "--task", "Walker2d"]) == 0
    default = yaml.safe_load(capsys.readouterr().out)["config"]
    assert default["alpha"] == 0.8 and default["model"]["preset"] == "fast"


@pytest.mark.parametrize("algo", ["ppo", "trpo", "mbpge", "mbmpo"])
def test_python_and_cli_give_the_same_paper_config(algo):
    cls = ALGORITHMS[algo]
    for task in ("Hopper", "Walker2d", "Swimmer"):
        _, cli_cfg = run_config(algo, task=task, profile="paper")
        python_task = mbpge.make_task(task, profile="paper")
        assert cls.resolve_config(cls.default_config(task, "paper"), python_task, None) == cli_cfg
        assert cli_cfg.__dict__ != cls.default_config(task).__dict__  # the profiles differ
        net = getattr(cli_cfg, "ppo", cli_cfg)
        assert net.policy_output_scale == 1.0 and not net.bootstrap_at_horizon
    if algo == "mbmpo":
        model = cls.default_config("Hopper", "paper").model
        assert model.preset == "paper" and not model.anchored and model.weight_decay == 1e-4


def test_python_api_profile_builds_the_paper_task_and_config():
    agent = mbpge.PPO("Swimmer", profile="paper", seed=0)
    assert agent.task.obs_dim == 9 and agent.task.profile == "paper"
    assert agent.config.policy_output_scale == 1.0
    assert mbpge.PPO("Swimmer").task.obs_dim == 10
    with pytest.raises(ConfigError, match="unknown profile 'fast'"):
        mbpge.PPO("Hopper", profile="fast")
    with pytest.raises(ConfigError, match="unknown profile"):
        run_config("ppo", task="Hopper", profile="fast")


def test_paper_profile_checkpoint_keeps_the_task_variant(tmp_path):
    cfg = mbpge.PPO.default_config("Swimmer", "paper")
    cfg.t_min, cfg.hidden, cfg.n_epochs = 128, (16,), 1
    agent = mbpge.PPO("Swimmer", cfg, seed=3, profile="paper").learn(128)
    agent.save(tmp_path / "a.pt")
    back = mbpge.PPO.load(tmp_path / "a.pt")
    assert back.task.obs_dim == 9 and back.task.profile == "paper"
    obs = np.random.default_rng(0).normal(size=(4, 9))
    np.testing.assert_array_equal(agent.predict(obs), back.predict(obs))


@pytest.mark.parametrize("name, obs_dim", [("Swimmer", 9), ("Ant", 28)])
def test_paper_observation_variants_match_the_simulator(name, obs_dim):
    task = make_task(name, profile="paper")
    assert task.obs_dim == obs_dim and task.position_dims == (0,)
    env = task.make_env(seed=0)
    obs, _ = env.reset(seed=0)
    data = env.unwrapped.data
    assert obs[0] == data.qpos[0]  # x kept ...
    np.testing.assert_array_equal(obs[1:3], data.qpos[2:4])  # ... y dropped
    env.close()
    o, a, no, r, term = random_transitions(task, 1500, seed=1)
    np.testing.assert_allclose(task.reward_fn(o, a, no), r, rtol=1e-5, atol=1e-8)
    np.testing.assert_array_equal(task.termination_fn(no), term)
    if name == "Ant":
        assert term.sum() >= 1


def test_finite_horizon_return_does_not_bootstrap():
    """eq. 2: with lambda = 1 the value target of a truncated trajectory is the plain discounted
    sum of its rewards (no V(s_T)); the default adds gamma^(T-t) V(s_T)."""
    T, gamma = 5, 0.9
    rew = np.arange(1.0, T + 1)
    traj = Trajectory(
        observations=np.ones((T + 1, 2)),
        actions=np.zeros((T, 1)),
        rewards=rew,
        log_probs=np.zeros(T),
        terminated=False,
        truncated=True,
    )
    batch = TrajectoryBatch.from_trajectories([traj], "cpu")

    def value(obs):
        return torch.full(obs.shape[:-1], 10.0)

    _, ret_finite = batch.advantages(value, gamma, 1.0, bootstrap_at_horizon=False)
    _, ret_boot = batch.advantages(value, gamma, 1.0)
    disc = [sum(gamma**k * rew[t + k] for k in range(T - t)) for t in range(T)]
    np.testing.assert_allclose(ret_finite[0].numpy(), disc, rtol=1e-6)
    boot = [d + gamma ** (T - t) * 10.0 for t, d in enumerate(disc)]
    np.testing.assert_allclose(ret_boot[0].numpy(), boot, rtol=1e-6)


def test_isotropic_variance_is_eq15_as_printed():
    g = torch.Generator().manual_seed(0)
    x = torch.randn(7, 3, generator=g)
    per_dim = AnchoredEnsemble(3, 4, (8,), 5, 1e-3, generator=torch.Generator().manual_seed(1))
    iso = AnchoredEnsemble(
        3, 4, (8,), 5, 1e-3, generator=torch.Generator().manual_seed(1), variance="isotropic"
    )
    f = per_dim(x)  # [K, B, out]; same weights in both
    mean = f.mean(0)
    dev = f - mean
    scalar = 1e-3 + torch.einsum("kbd,kbd->b", dev, dev) / 5  # I s^2 + 1/K sum_j d_j^T d_j
    m_iso, v_iso = iso.predict(x)
    m_pd, v_pd = per_dim.predict(x)
    torch.testing.assert_close(m_iso, m_pd)
    torch.testing.assert_close(v_iso, scalar[:, None].expand(7, 4))
    torch.testing.assert_close(v_pd, 1e-3 + (dev**2).mean(0))
    with pytest.raises(ConfigError, match="variance"):
        check_config(DynamicsConfig(variance="full"))


@pytest.mark.parametrize("clip", [False, True])
def test_clip_obs_keeps_imagined_velocities_in_the_observed_range(clip):
    task = make_task("Hopper")
    assert list(np.isfinite(task.obs_high)) == [False] * 6 + [True] * 6
    cfg = DynamicsConfig(hidden=(8,), first_hidden=(8,), clip_obs=clip)
    model = DynamicsModel(
        12, 3, cfg, (0,), torch.Generator().manual_seed(0), obs_bounds=(task.obs_low, task.obs_high)
    )
    s = torch.zeros(64, 12)
    s[:, 6:] = 9.99
    s[:, 1] = 50.0  # a position: never clipped
    nxt = model.step(s, torch.ones(64, 3), s, torch.ones(64, 3), sample=False)
    raw = s + model.main.predict_target(
        model._in_main(s, torch.ones(64, 3), s, torch.ones(64, 3)), False, None
    )
    assert (raw[:, 6:].abs() > 10).any()  # untrained: random deltas push some past 10
    if clip:
        assert (nxt[:, 6:].abs() <= 10).all()
        torch.testing.assert_close(nxt[:, :6], raw[:, :6])
    else:
        torch.testing.assert_close(nxt, raw)


def test_tiny_paper_profile_mbpge_learns(tmp_path):
    cfg = mbpge.MBPGE.default_config("Hopper", "paper")
    small = {"hidden": (16,), "first_hidden": (8,), "max_epochs": 2}
    cfg = dataclasses.replace(
        cfg,
        n_r=3,
        model=dataclasses.replace(cfg.model, **small),
        ppo=dataclasses.replace(cfg.ppo, hidden=(16,), n_epochs=1),
    )
    agent = mbpge.MBPGE("Hopper", cfg, seed=0, profile="paper").learn(300)
    assert agent.model.main.ens.variance == "isotropic"
    assert agent.model.state_inputs[0] == 0  # x is a model input
    assert agent.history[-1]["model_first_steps"] >= 1


def _field_paths(cfg, prefix=()):
    for f in dataclasses.fields(cfg):
        value = getattr(cfg, f.name)
        if dataclasses.is_dataclass(value):
            yield from _field_paths(value, (*prefix, f.name))
        else:
            yield (*prefix, f.name)


@pytest.mark.parametrize("algo", ["ppo", "trpo", "mbpge", "mbmpo"])
def test_every_config_field_rejects_a_wrong_value_by_name(algo):
    """Every field of every config dataclass, nested ones included, has a rule: a value of the
    wrong kind is a ConfigError that names the field (not a traceback later in training)."""
    cls = ALGORITHMS[algo]
    paths = list(_field_paths(cls.config_cls()))
    assert len(paths) >= 10
    for path in paths:
        cfg = cls.config_cls()
        node = cfg
        for key in path[:-1]:
            node = getattr(node, key)
        setattr(node, path[-1], "bogus")
        with pytest.raises(ConfigError, match=rf"\.{path[-1]} = 'bogus' is invalid; allowed"):
            cls.validate_config(cfg)


# --- the long-episode base of the default profile (issue 50) ---------------------------------
def test_ppo_runs_its_long_episode_base_at_gymnasiums_horizon_and_nowhere_else():
    """A Gymnasium id at its own 1000 steps, or a paper task asked for 1000, gets the base in
    the default profile; the 200-step tasks, the paper profile, an explicit config and MBPGE
    (Algorithm 2's PPO update) keep their settings."""
    from mbpge.algorithms.ppo import LONG_EPISODE_PPO, PAPER_PPO

    base = dict(LONG_EPISODE_PPO)
    assert base and all(getattr(mbpge.PPOConfig(), k) != v for k, v in base.items())

    def has_base(config):
        return all(getattr(config, k) == v for k, v in base.items())

    assert has_base(mbpge.PPO("HalfCheetah-v5").config)
    assert has_base(mbpge.PPO(make_task("Hopper", horizon=1000)).config)
    assert has_base(mbpge.PPO(make_task("Hopper", horizon=1001)).config)
    assert not has_base(mbpge.PPO("Hopper").config)  # 200 steps: the measured default
    assert not has_base(mbpge.PPO(make_task("Hopper", horizon=999)).config)
    paper = mbpge.PPO("HalfCheetah-v5", profile="paper").config
    assert paper.init_std == 1.0 and not paper.obs_norm and not paper.norm_reward
    assert paper.lr == PAPER_PPO["lr"]
    assert not has_base(mbpge.PPO("HalfCheetah-v5", mbpge.PPOConfig()).config)
    assert not has_base(mbpge.MBPGE("HalfCheetah-v5").config.ppo)
    cls, config = run_config("ppo", {"init_std": 0.5}, "Hopper", "cpu", "default", 1000)
    assert config.init_std == 0.5 and config.obs_norm and config.norm_reward  # overrides win


def test_config_command_names_the_long_episode_base(capsys):
    assert main(["config", "--algo", "ppo", "--task", "Hopper", "--horizon", "1000"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("# 1000-step episodes: the default profile lays ppo's long-episode")
    assert yaml.safe_load(out)["config"]["norm_reward"] is True
    assert main(["config", "--algo", "ppo", "--task", "Hopper"]) == 0
    assert not capsys.readouterr().out.startswith("#")
