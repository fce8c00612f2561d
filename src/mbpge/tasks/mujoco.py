"""The paper's five MuJoCo tasks (Appendix A.1) on Gymnasium v5.

Every task keeps the absolute x position in the observation (``obs[..., 0]``) so that the forward
reward ``(x_t - x_{t-1}) / dt`` is a function of observations. Gymnasium's switch
``exclude_current_positions_from_observation=False`` adds all root positions that the default
observation drops: x for Hopper, Walker2d and HalfCheetah, x and y for Swimmer and Ant.

Known differences between the observation-based functions and the simulator, by design of the
simulator's observation (Gymnasium clips Hopper and Walker2d velocities to [-10, 10]):

* Hopper's health check also requires every ``qvel`` to lie in (-100, 100). The observation carries
  ``clip(qvel, -10, 10)``, so a termination caused only by ``|qvel| >= 100`` (with the body still
  upright and high) is invisible to :func:`hopper_termination`, and its healthy bonus is then
  counted as 1 instead of 0. This needs a velocity of 100 rad/s or m/s, which a Hopper does not
  reach before falling; the tests count such transitions (zero in 10k random steps).
* Swimmer and Ant observe x and y in the default profile (Gymnasium's switch adds both); the
  paper adds x only (9 and 28 dimensions), which the 'paper' profile's variants do
  (``mbpge/PaperSwimmer-v5``, ``mbpge/PaperAnt-v5`` with ``include_y=False``).
* Ant (our ``mbpge/PaperAnt-v5``): Gymnasium's Ant-v5 measures forward speed with the torso body's
  ``xpos``, which MuJoCo computes before the last integration substep, so it lags ``qpos[0]`` by one
  substep. The paper defines ``x = sim.data.qpos[0]``; our Ant subclass uses exactly that, has no
  contact cost and no contact forces in the observation, and keeps Ant-v5's health check.
"""

from __future__ import annotations

from functools import partial

import gymnasium as gym
import numpy as np
import torch
from gymnasium.envs.mujoco.ant_v5 import AntEnv
from gymnasium.envs.mujoco.swimmer_v5 import SwimmerEnv
from gymnasium.spaces import Box

from mbpge.tasks.base import Array, isfinite, never_terminates, register_task


def _as_float(mask: Array, like: Array) -> Array:
    if isinstance(mask, torch.Tensor):
        return mask.to(like.dtype)
    return mask.astype(like.dtype)


def _forward_reward(obs: Array, next_obs: Array, dt: float) -> Array:
    return (next_obs[..., 0] - obs[..., 0]) / dt


def _ctrl_cost(action: Array, weight: float) -> Array:
    return weight * (action * action).sum(-1)


# --- Hopper ------------------------------------------------------------------------------------
# obs = [x, z, angle, 3 joint angles, 6 clipped velocities]
HOPPER = dict(
    dt=0.008,
    ctrl=1e-3,
    healthy=1.0,
    z=(0.7, float("inf")),
    angle=(-0.2, 0.2),
    state=(-100.0, 100.0),
)


def hopper_healthy(next_obs: Array) -> Array:
    """Gymnasium Hopper-v5 ``is_healthy`` from an observation (strict inequalities)."""
    z, angle, state = next_obs[..., 1], next_obs[..., 2], next_obs[..., 2:]
    lo, hi = HOPPER["state"]
    healthy_state = ((lo < state) & (state < hi)).all(-1)
    healthy_z = (HOPPER["z"][0] < z) & (z < HOPPER["z"][1])
    healthy_angle = (HOPPER["angle"][0] < angle) & (angle < HOPPER["angle"][1])
    return healthy_state & healthy_z & healthy_angle


def hopper_reward(obs: Array, action: Array, next_obs: Array) -> Array:
    """``dx/dt + 1[healthy] - 1e-3 |a|^2`` (healthy bonus only on healthy steps, as in v5)."""
    healthy = _as_float(hopper_healthy(next_obs), next_obs) * HOPPER["healthy"]
    return (
        _forward_reward(obs, next_obs, HOPPER["dt"]) + healthy - _ctrl_cost(action, HOPPER["ctrl"])
    )


def hopper_termination(next_obs: Array) -> Array:
    return ~hopper_healthy(next_obs)


# --- Walker2d ----------------------------------------------------------------------------------
# obs = [x, z, angle, 6 joint angles, 9 clipped velocities]
WALKER = dict(dt=0.008, ctrl=1e-3, healthy=1.0, z=(0.8, 2.0), angle=(-1.0, 1.0))


def walker_healthy(next_obs: Array) -> Array:
    z, angle = next_obs[..., 1], next_obs[..., 2]
    healthy_z = (WALKER["z"][0] < z) & (z < WALKER["z"][1])
    healthy_angle = (WALKER["angle"][0] < angle) & (angle < WALKER["angle"][1])
    return healthy_z & healthy_angle


def walker_reward(obs: Array, action: Array, next_obs: Array) -> Array:
    healthy = _as_float(walker_healthy(next_obs), next_obs) * WALKER["healthy"]
    return (
        _forward_reward(obs, next_obs, WALKER["dt"]) + healthy - _ctrl_cost(action, WALKER["ctrl"])
    )


def walker_termination(next_obs: Array) -> Array:
    return ~walker_healthy(next_obs)


# --- HalfCheetah and Swimmer (no early termination) -------------------------------------------
def forward_minus_ctrl_reward(
    obs: Array, action: Array, next_obs: Array, *, dt: float, ctrl: float
) -> Array:
    """``dx/dt - ctrl |a|^2``: HalfCheetah (ctrl 0.1) and Swimmer (ctrl 1e-4)."""
    return _forward_reward(obs, next_obs, dt) - _ctrl_cost(action, ctrl)


CHEETAH = dict(dt=0.05, ctrl=0.1)
SWIMMER = dict(dt=0.04, ctrl=1e-4)


# --- Ant ---------------------------------------------------------------------------------------
# obs = [x, y, z, quaternion (4), 8 joint angles, 14 velocities]; no contact forces
# (the paper's variant has no y: z is obs[1])
ANT = dict(dt=0.05, ctrl=0.5, healthy=1.0, z=(0.2, 1.0))


def ant_healthy(next_obs: Array, z_index: int = 2) -> Array:
    z = next_obs[..., z_index]
    return isfinite(next_obs).all(-1) & (ANT["z"][0] <= z) & (z <= ANT["z"][1])


def ant_reward(obs: Array, action: Array, next_obs: Array, z_index: int = 2) -> Array:
    """``dx/dt + 1[healthy] - 0.5 |a|^2``, x = qpos[0], no contact cost (Appendix A.1)."""
    healthy = _as_float(ant_healthy(next_obs, z_index), next_obs) * ANT["healthy"]
    return _forward_reward(obs, next_obs, ANT["dt"]) + healthy - _ctrl_cost(action, ANT["ctrl"])


def ant_termination(next_obs: Array, z_index: int = 2) -> Array:
    return ~ant_healthy(next_obs, z_index)


def _one_dim_less(space: Box) -> Box:
    """The observation box once y (``obs[1]``) is left out: the paper's tasks add only x to the
    default observation (Appendix A.1), Gymnasium's switch adds x and y."""
    return Box(low=-np.inf, high=np.inf, shape=(space.shape[0] - 1,), dtype=np.float64)


class PaperSwimmerEnv(SwimmerEnv):
    """Swimmer-v5 observing x, the 3 angles and 5 velocities (9 dims; the paper's Swimmer)."""

    def __init__(self, **kwargs):
        kwargs.setdefault("exclude_current_positions_from_observation", False)
        super().__init__(**kwargs)
        self.observation_space = _one_dim_less(self.observation_space)

    def _get_obs(self):
        return np.delete(super()._get_obs(), 1)


class PaperAntEnv(AntEnv):
    """Ant-v5 as in the paper: forward speed from ``qpos[0]``, no contact cost or contact states;
    ``include_y=False`` also leaves y out of the observation (the paper's 28 dims)."""

    def __init__(self, include_y: bool = True, **kwargs):
        self._include_y = include_y
        kwargs.setdefault("exclude_current_positions_from_observation", False)
        kwargs.setdefault("include_cfrc_ext_in_observation", False)
        kwargs.setdefault("contact_cost_weight", 0.0)
        kwargs.setdefault("ctrl_cost_weight", ANT["ctrl"])
        kwargs.setdefault("healthy_reward", ANT["healthy"])
        kwargs.setdefault("healthy_z_range", ANT["z"])
        super().__init__(**kwargs)
        if not include_y:
            self.observation_space = _one_dim_less(self.observation_space)

    def _get_obs(self):
        obs = super()._get_obs()
        return obs if self._include_y else np.delete(obs, 1)

    def step(self, action):
        x_before = self.data.qpos[0]
        self.do_simulation(action, self.frame_skip)
        x_after = self.data.qpos[0]
        x_velocity = (x_after - x_before) / self.dt
        observation = self._get_obs()
        reward, reward_info = self._get_rew(x_velocity, action)
        terminated = (not self.is_healthy) and self._terminate_when_unhealthy
        info = {"x_position": x_after, "x_velocity": x_velocity, **reward_info}
        return observation, reward, terminated, False, info


PAPER_ANT_ID = "mbpge/PaperAnt-v5"
PAPER_SWIMMER_ID = "mbpge/PaperSwimmer-v5"


def register_paper_tasks() -> None:
    """Register Hopper, Walker2d, HalfCheetah, Swimmer and Ant (idempotent), with the paper's
    variants of Swimmer and Ant (x but not y observed) for the 'paper' profile."""
    if PAPER_ANT_ID not in gym.registry:
        gym.register(PAPER_ANT_ID, entry_point=PaperAntEnv)
    if PAPER_SWIMMER_ID not in gym.registry:
        gym.register(PAPER_SWIMMER_ID, entry_point=PaperSwimmerEnv)
    _register_walkers()
    _register_runners()
    _register_ant()


KEEP_X = {"exclude_current_positions_from_observation": False}
"""Gymnasium option that keeps the root x position in the observation (paper Appendix A.1)."""


def _register_walkers() -> None:
    """Hopper and Walker2d: terminate when unhealthy, velocities clipped in the observation."""
    register_task(
        "Hopper",
        "Hopper-v5",
        hopper_reward,
        hopper_termination,
        env_kwargs={
            **KEEP_X,
            "ctrl_cost_weight": HOPPER["ctrl"],
            "healthy_reward": HOPPER["healthy"],
            "healthy_z_range": HOPPER["z"],
            "healthy_angle_range": HOPPER["angle"],
            "healthy_state_range": HOPPER["state"],
            "terminate_when_unhealthy": True,
        },
        notes="termination from |qvel| >= 100 is invisible in the clipped observation",
        position_dims=(0,),
        clipped_dims=tuple(range(6, 12)),  # qvel, clipped by Hopper-v5's observation
        clip_value=10.0,
        overwrite=True,
    )
    register_task(
        "Walker2d",
        "Walker2d-v5",
        walker_reward,
        walker_termination,
        env_kwargs={
            **KEEP_X,
            "ctrl_cost_weight": WALKER["ctrl"],
            "healthy_reward": WALKER["healthy"],
            "healthy_z_range": WALKER["z"],
            "healthy_angle_range": WALKER["angle"],
            "terminate_when_unhealthy": True,
        },
        position_dims=(0,),
        clipped_dims=tuple(range(9, 18)),  # qvel, clipped by Walker2d-v5's observation
        clip_value=10.0,
        overwrite=True,
    )


def _register_runners() -> None:
    """HalfCheetah and Swimmer (both profiles): forward speed minus control cost, no end."""
    register_task(
        "HalfCheetah",
        "HalfCheetah-v5",
        partial(forward_minus_ctrl_reward, **CHEETAH),
        never_terminates,
        env_kwargs={**KEEP_X, "ctrl_cost_weight": CHEETAH["ctrl"]},
        position_dims=(0,),
        overwrite=True,
    )
    register_task(
        "Swimmer",
        "Swimmer-v5",
        partial(forward_minus_ctrl_reward, **SWIMMER),
        never_terminates,
        env_kwargs={**KEEP_X, "ctrl_cost_weight": SWIMMER["ctrl"]},
        notes="observation holds x and y (Gymnasium adds both root positions)",
        position_dims=(0, 1),
        overwrite=True,
    )
    register_task(
        "Swimmer",
        PAPER_SWIMMER_ID,
        partial(forward_minus_ctrl_reward, **SWIMMER),
        never_terminates,
        env_kwargs={"ctrl_cost_weight": SWIMMER["ctrl"]},
        notes="the paper's observation: x added, y not (9 dims)",
        position_dims=(0,),
        overwrite=True,
        profile="paper",
    )


def _register_ant() -> None:
    """Ant in both profiles (the paper's observes x but not y)."""
    register_task(
        "Ant",
        PAPER_ANT_ID,
        ant_reward,
        ant_termination,
        notes="x = qpos[0]; observation holds x and y, no contact forces; no contact cost",
        position_dims=(0, 1),
        overwrite=True,
    )
    register_task(
        "Ant",
        PAPER_ANT_ID,
        partial(ant_reward, z_index=1),
        partial(ant_termination, z_index=1),
        env_kwargs={"include_y": False},
        notes="the paper's observation: x added, y not, no contact forces (28 dims)",
        position_dims=(0,),
        overwrite=True,
        profile="paper",
    )
