from __future__ import annotations

import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.envs.mujoco.inverted_pendulum_v5 import InvertedPendulumEnv
from gymnasium.utils.env_checker import check_env

import mbpge
from conftest import PAPER_TASKS, one_line, random_transitions, tiny_train
from mbpge.cli import main
from mbpge.tasks import available_tasks, make_task, register_task

EXPECTED = {  # obs_dim, act_dim, dt, early termination
    "Hopper": (12, 3, 0.008, True),
    "Walker2d": (18, 6, 0.008, True),
    "HalfCheetah": (18, 6, 0.05, False),
    "Swimmer": (10, 2, 0.04, False),
    "Ant": (29, 8, 0.05, True),
}


@pytest.mark.parametrize("name", PAPER_TASKS)
def test_task_shapes_and_x_position(name):
    task = make_task(name)
    obs_dim, act_dim, dt, _ = EXPECTED[name]
    assert (task.obs_dim, task.act_dim, task.horizon) == (obs_dim, act_dim, 200)
    assert task.dt == pytest.approx(dt)
    env = task.make_env(seed=0)
    obs, _ = env.reset(seed=0)
    # obs[0] is the absolute x position: qpos[0] of the simulator
    assert obs[0] == env.unwrapped.data.qpos[0]
    env.close()


@pytest.mark.parametrize("name", PAPER_TASKS)
def test_reward_and_termination_match_simulator(name):
    task = make_task(name)
    obs, act, next_obs, rew, term = random_transitions(task, 2500, seed=1)
    assert len(obs) >= 2000 and (not EXPECTED[name][3] or term.sum() >= 5)
    ours = task.reward_fn(obs, act, next_obs)
    assert ours.shape == rew.shape
    np.testing.assert_allclose(ours, rew, rtol=1e-5, atol=1e-8)
    # documented exception (Hopper, |qvel| >= 100 hidden by clipping) counted: none here
    mismatches = int((task.termination_fn(next_obs) != term).sum())
    assert mismatches == 0
    if not EXPECTED[name][3]:
        assert not term.any()


@pytest.mark.parametrize("name", PAPER_TASKS)
def test_numpy_and_torch_agree_batched(name):
    task = make_task(name)
    obs, act, next_obs, _, _ = random_transitions(task, 300, seed=2)
    shape = (3, 100)  # any leading shape
    o, a, no = (x.reshape(*shape, -1) for x in (obs, act, next_obs))
    r_np, d_np = task.reward_fn(o, a, no), task.termination_fn(no)
    r_t = task.reward_fn(*(torch.from_numpy(x) for x in (o, a, no)))
    d_t = task.termination_fn(torch.from_numpy(no))
    assert r_np.shape == shape and d_np.shape == shape and d_np.dtype == bool
    assert isinstance(r_t, torch.Tensor) and d_t.dtype == torch.bool
    np.testing.assert_allclose(r_t.numpy(), r_np, rtol=1e-12)
    np.testing.assert_array_equal(d_t.numpy(), d_np)
    r32 = task.reward_fn(*(torch.from_numpy(x).float() for x in (o, a, no)))
    assert r32.dtype == torch.float32
    np.testing.assert_allclose(r32.numpy(), r_np, rtol=1e-4, atol=1e-4)


@pytest.mark.parametrize("name", PAPER_TASKS)
def test_check_env(name):
    env = make_task(name).make_env()
    check_env(env.unwrapped, skip_render_check=True)
    env.close()


def test_same_seed_same_trajectory():
    task = make_task("Hopper")
    a = random_transitions(task, 500, seed=7)
    b = random_transitions(task, 500, seed=7)
    c = random_transitions(task, 500, seed=8)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
    assert not np.array_equal(a[0], c[0])


def test_horizon_truncates():
    task = make_task("HalfCheetah", horizon=7)
    env = task.make_env(seed=0)
    env.reset(seed=0)
    for t in range(7):
        _, _, term, trunc, _ = env.step(env.action_space.sample())
        assert not term and trunc == (t == 6)


def test_unknown_task_lists_allowed():
    with pytest.raises(ValueError, match="available tasks: .*Hopper"):
        make_task("Hoppper")
    with pytest.raises(ValueError, match="horizon"):
        make_task("Hopper", horizon=0)


def test_bad_shapes_and_dtypes_rejected():
    task = make_task("Hopper")
    o, a = np.zeros((4, 12)), np.zeros((4, 3))
    with pytest.raises(ValueError, match=r"\[\.\.\., 12\]"):
        task.reward_fn(np.zeros((4, 11)), a, o)
    with pytest.raises(ValueError, match=r"\[\.\.\., 3\]"):
        task.reward_fn(o, np.zeros((4, 2)), o)
    with pytest.raises(ValueError, match="leading shape"):
        task.reward_fn(o, np.zeros((5, 3)), o)
    with pytest.raises(TypeError, match="floating"):
        task.termination_fn(np.zeros((4, 12), dtype=np.int64))
    with pytest.raises(TypeError, match="all be numpy arrays or all torch"):
        task.reward_fn(o, torch.zeros(4, 3, dtype=torch.float64), o)
    with pytest.raises(TypeError, match="numpy array or a torch tensor"):
        task.termination_fn([0.0] * 12)


def pendulum_reward(obs, action, next_obs):
    """Pendulum-v1's reward from the observation before the step: [cos th, sin th, thdot]."""
    th = (
        torch.atan2(obs[..., 1], obs[..., 0])
        if isinstance(obs, torch.Tensor)
        else np.arctan2(obs[..., 1], obs[..., 0])
    )
    u = action[..., 0].clip(-2.0, 2.0)
    return -(th**2 + 0.1 * obs[..., 2] ** 2 + 0.001 * u**2)


def test_register_own_task():
    register_task("MyPendulum", "Pendulum-v1", pendulum_reward, overwrite=True)
    assert "MyPendulum" in available_tasks()
    task = mbpge.make_task("MyPendulum", horizon=50)
    obs, act, next_obs, rew, term = random_transitions(task, 300, seed=3)
    np.testing.assert_allclose(task.reward_fn(obs, act, next_obs), rew, rtol=1e-5, atol=1e-6)
    assert not task.termination_fn(next_obs).any() and not term.any()
    with pytest.raises(ValueError, match="already registered"):
        register_task("MyPendulum", "Pendulum-v1", pendulum_reward)
    with pytest.raises(ValueError, match="not a registered Gymnasium"):
        register_task("Nope", "NoSuchEnv-v0", pendulum_reward)
    assert gym.spec("Pendulum-v1") is not None


def test_mujoco_warnings_leave_no_log_file_and_only_unknown_ones_show(tmp_path):
    """Building HalfCheetah prints nothing and writes no MUJOCO_LOG.TXT into the working folder
    (issue 52 item 18: Gymnasium's own model's settotalmass deprecation); another MuJoCo warning
    is a Python RuntimeWarning."""
    import warnings

    from mbpge.tasks.base import _mujoco_warning

    code = "import mbpge; mbpge.make_task('HalfCheetah').make_env(seed=0).reset()"
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True,
                         text=True, timeout=120)  # fmt: skip
    assert out.returncode == 0, out.stderr
    assert "settotalmass" not in out.stderr and not (tmp_path / "MUJOCO_LOG.TXT").exists()
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        _mujoco_warning("compiler attribute 'settotalmass' is deprecated and will be removed")
        _mujoco_warning("Nan, Inf or huge value in QACC at DOF 0")
    assert [str(w.message) for w in seen] == ["MuJoCo: Nan, Inf or huge value in QACC at DOF 0"]


def test_a_mujoco_gl_mujoco_refuses_stops_only_rendering():
    """Issue 52 item 15: ``MUJOCO_GL=bogus`` made ``import mbpge`` (so every command) a MuJoCo
    RuntimeError traceback. Now everything but rendering works, and a video is refused in one
    line naming the allowed values; the user's value is left as it was."""
    import os

    code = (
        "import os, mbpge\n"
        "from mbpge.errors import RenderError\n"
        "from mbpge.reporting.video import render_env\n"
        "mbpge.make_task('Hopper').make_env(seed=0).reset()\n"
        "assert os.environ['MUJOCO_GL'] == 'bogus'\n"
        "try:\n"
        "    render_env(mbpge.make_task('Hopper'), 0, 32, 32)\n"
        "except RenderError as e:\n"
        "    print(e)\n"
    )
    env = {**os.environ, "MUJOCO_GL": "bogus"}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120, env=env)  # fmt: skip
    assert out.returncode == 0, out.stderr
    assert "MUJOCO_GL=bogus is not an OpenGL backend MuJoCo knows" in out.stdout
    assert "allowed: egl, osmesa" in out.stdout and out.stderr == ""


class ShortResetEnv(InvertedPendulumEnv):
    def reset(self, **kwargs):
        obs, info = super().reset(**kwargs)
        return obs[:-1], info


if "MbpgeTest/ShortReset-v0" not in gym.registry:
    gym.register("MbpgeTest/ShortReset-v0", entry_point=ShortResetEnv, max_episode_steps=50)
    gym.register("MbpgeTest/Gone-v0", entry_point="no_such_module_xyz:Env", max_episode_steps=50)


@pytest.mark.parametrize(
    ("task", "says"),
    [("MbpgeTest/ShortReset-v0", "reset() returned an observation of shape (3,), its "
      "observation space declares (4,)"),
     ("MbpgeTest/Gone-v0", "its entry point failed (ModuleNotFoundError")],
)  # fmt: skip
def test_a_broken_env_is_one_line_before_anything_is_written(tmp_path, capsys, task, says):
    assert main(tiny_train(tmp_path, task=task)) == 2
    assert says in one_line(capsys)
    assert not tmp_path.joinpath(task).exists() and not list(tmp_path.iterdir())
