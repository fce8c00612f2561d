"""Task = Gymnasium env factory + reward and termination computed from observations.

Model-based RL scores imagined transitions with the task's own reward and termination, so both
must be functions of observations (and actions) only, batched over any leading shape, for numpy
arrays and torch tensors alike (paper, Appendix A.1).
"""

from __future__ import annotations

import importlib
import logging
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from mbpge.config import as_int
from mbpge.errors import ConfigError

Array = np.ndarray | torch.Tensor
RewardFn = Callable[[Array, Array, Array], Array]
TerminationFn = Callable[[Array], Array]

DEFAULT_HORIZON = 200
"""Episode length of the paper's tasks (Appendix A.1) unless a horizon is asked for; a bare
Gymnasium id defaults to its env's own ``max_episode_steps``."""
PROFILES = ("default", "paper")
"""Setting profiles: 'default' (this project's measured choices) and 'paper' (every setting the
paper states). A task may register a variant per profile (the paper's Swimmer and Ant observe
x but not y); tasks without one are the same in both."""


KNOWN_MUJOCO_WARNINGS = ("compiler attribute 'settotalmass' is deprecated",)
"""MuJoCo warnings about Gymnasium's own model files (HalfCheetah's ``settotalmass``, deprecated
from mujoco 4.1): not the user's to act on, so logged at debug level only."""


def _mujoco_warning(message: str) -> None:
    if message.startswith(KNOWN_MUJOCO_WARNINGS):
        logging.getLogger("mbpge").debug("MuJoCo: %s", message.strip())
    else:  # Python's warnings: shown once per message, and a user may filter them
        warnings.warn(f"MuJoCo: {message.strip()}", RuntimeWarning, stacklevel=2)


MUJOCO_GL_OFF = ("disable", "disabled", "off", "false", "0")
MUJOCO_GL_VALUES = {
    "Linux": ("egl", "osmesa", "glfw", "glx"),
    "Windows": ("glfw", "wgl"),
    "Darwin": ("glfw", "cgl"),
}
"""The OpenGL backends ``MUJOCO_GL`` may name, per system (MuJoCo's own list, less its
on/off spellings)."""


def mujoco_gl_problem() -> str | None:
    """What is wrong with ``MUJOCO_GL`` for MuJoCo on this system, in one line; None where it is
    unset or a value MuJoCo accepts."""
    import os
    import platform

    value = os.environ.get("MUJOCO_GL")
    if value is None:
        return None
    v = value.lower().strip()
    allowed = MUJOCO_GL_VALUES.get(platform.system(), ("glfw",))
    if v in (*allowed, *MUJOCO_GL_OFF, "enable", "enabled", "on", "true", "1", ""):
        return None
    return (
        f"MUJOCO_GL={value} is not an OpenGL backend MuJoCo knows on {platform.system()}; "
        f"allowed: {', '.join(allowed)} (or unset it: egl, then osmesa, are tried)"
    )


def import_mujoco() -> None:
    """Import MuJoCo so that a ``MUJOCO_GL`` it would refuse (:func:`mujoco_gl_problem`) stops
    only rendering, not every command: MuJoCo reads it once, at import, and raises there; here
    it imports with its renderer's context off and the user's value is put back, for the video
    code to name (``experiments.video``)."""
    import os

    if mujoco_gl_problem() is None:
        import mujoco  # noqa: F401

        return
    value = os.environ["MUJOCO_GL"]
    os.environ["MUJOCO_GL"] = "disable"
    try:
        import mujoco  # noqa: F401
    finally:
        os.environ["MUJOCO_GL"] = value


def quiet_mujoco_warnings() -> None:
    """Route MuJoCo's warnings through :func:`_mujoco_warning` instead of the C library's default
    (three lines on stderr and a ``MUJOCO_LOG.TXT`` written into the working folder), unless the
    process already installed a handler of its own; a no-op without mujoco."""
    try:
        import mujoco
    except ImportError:
        return
    if mujoco.get_mju_user_warning() is None:
        mujoco.set_mju_user_warning(_mujoco_warning)


def check_profile(profile: Any) -> str:
    """``profile`` if it is one of :data:`PROFILES`, else the one error every entry point gives."""
    if profile not in PROFILES:
        raise ConfigError(f"unknown profile {profile!r}; allowed: {', '.join(PROFILES)}")
    return profile


def isfinite(x: Array) -> Array:
    """Elementwise finiteness for numpy or torch."""
    return torch.isfinite(x) if isinstance(x, torch.Tensor) else np.isfinite(x)


def _check_array(name: str, x: Any, dim: int, expected_dim_name: str) -> None:
    if not isinstance(x, np.ndarray | torch.Tensor):
        raise TypeError(f"{name} must be a numpy array or a torch tensor, got {type(x).__name__}")
    floating = (
        x.is_floating_point()
        if isinstance(x, torch.Tensor)
        else np.issubdtype(x.dtype, np.floating)
    )
    if not floating:
        raise TypeError(f"{name} must have a floating dtype (float32/float64), got {x.dtype}")
    if x.ndim < 1 or x.shape[-1] != dim:
        raise ValueError(
            f"{name} must have shape [..., {dim}] ({expected_dim_name}), got {tuple(x.shape)}"
        )


@dataclass
class Task:
    """One environment of the library: how to build it and how to score observations.

    ``reward_fn(obs, action, next_obs)`` and ``termination_fn(next_obs)`` accept any leading batch
    shape and return arrays of that leading shape (float reward, bool termination), in the array
    library of their inputs. Inputs are validated (type, dtype, last dimension) before any work.
    A task made from a bare Gymnasium id may lack either function (``has_reward``,
    ``has_termination`` False): model-based algorithms then learn it from D.
    """

    name: str
    env_id: str
    obs_dim: int
    act_dim: int
    dt: float
    horizon: int
    raw_reward_fn: RewardFn | None = field(repr=False)
    raw_termination_fn: TerminationFn | None = field(repr=False)
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    action_low: np.ndarray = field(default=None, repr=False)  # type: ignore[assignment]
    action_high: np.ndarray = field(default=None, repr=False)  # type: ignore[assignment]
    notes: str = ""
    position_dims: tuple[int, ...] = ()
    """Observation indices of absolute root positions (x, y) that dynamics do not depend on."""
    obs_low: np.ndarray = field(default=None, repr=False)  # type: ignore[assignment]
    obs_high: np.ndarray = field(default=None, repr=False)  # type: ignore[assignment]
    """Bounds of the observation function (-inf/inf where it does not clip; Hopper and
    Walker2d clip velocities to [-10, 10])."""
    profile: str = "default"
    """The profile whose variant of the task this is (see :data:`PROFILES`)."""
    flatten_obs: bool = False
    """The env's observation box has more than one dimension: its envs are wrapped in
    Gymnasium's ``FlattenObservation`` so that ``obs_dim`` is its size."""

    def __post_init__(self) -> None:
        if self.obs_low is None:
            self.obs_low = np.full(self.obs_dim, -np.inf)
        if self.obs_high is None:
            self.obs_high = np.full(self.obs_dim, np.inf)

    def make_env(self, seed: int | None = None, render: dict | None = None) -> gym.Env:
        """A Gymnasium env truncated at ``self.horizon``; seeded (reset + action space) if asked;
        ``render``: Gymnasium's render keywords (``render_mode``, ``width``, ``height``)."""
        kwargs = {**self.env_kwargs, **(render or {})}
        quiet_mujoco_warnings()
        env = gym.make(self.env_id, max_episode_steps=self.horizon, **kwargs)
        if self.flatten_obs:
            env = gym.wrappers.FlattenObservation(env)
        if seed is not None:
            env.reset(seed=seed)
            env.action_space.seed(seed)
        return env

    @property
    def has_reward(self) -> bool:
        return self.raw_reward_fn is not None

    @property
    def has_termination(self) -> bool:
        return self.raw_termination_fn is not None

    def reward_fn(self, obs: Array, action: Array, next_obs: Array) -> Array:
        """Reward of the transition ``obs --action--> next_obs``, batched."""
        if self.raw_reward_fn is None:
            raise ValueError(
                f"task {self.name!r} has no reward function; a model-based algorithm learns it "
                "(model.learn_reward)"
            )
        _check_array("obs", obs, self.obs_dim, f"obs_dim of {self.name}")
        _check_array("action", action, self.act_dim, f"act_dim of {self.name}")
        _check_array("next_obs", next_obs, self.obs_dim, f"obs_dim of {self.name}")
        if not (type(obs) is type(action) is type(next_obs)):
            raise TypeError(
                "obs, action and next_obs must all be numpy arrays or all torch tensors"
            )
        if not (obs.shape[:-1] == action.shape[:-1] == next_obs.shape[:-1]):
            raise ValueError(
                "obs, action and next_obs must share their leading shape, got "
                f"{tuple(obs.shape)}, {tuple(action.shape)}, {tuple(next_obs.shape)}"
            )
        return self.raw_reward_fn(obs, action, next_obs)

    def termination_fn(self, next_obs: Array) -> Array:
        """True where ``next_obs`` ends the episode (early termination), batched."""
        if self.raw_termination_fn is None:
            raise ValueError(
                f"task {self.name!r} has no termination function; a model-based algorithm "
                "learns it (model.learn_termination)"
            )
        _check_array("next_obs", next_obs, self.obs_dim, f"obs_dim of {self.name}")
        return self.raw_termination_fn(next_obs)


@dataclass(frozen=True)
class TaskSpec:
    """What :func:`register_task` stores; :func:`make_task` turns it into a :class:`Task`."""

    env_id: str
    reward_fn: RewardFn
    termination_fn: TerminationFn
    env_kwargs: dict[str, Any]
    notes: str = ""
    position_dims: tuple[int, ...] = ()
    clipped_dims: tuple[int, ...] = ()
    clip_value: float = np.inf


_REGISTRY: dict[tuple[str, str], TaskSpec] = {}  # (name, profile) -> spec


TASK_DESCRIPTION = {
    "env_kwargs": None,
    "notes": "",
    "position_dims": (),
    "clipped_dims": (),
    "clip_value": np.inf,
}
"""What :func:`register_task` takes as keywords to describe an env, with their defaults."""


def register_task(
    name: str,
    env_id: str,
    reward_fn: RewardFn,
    termination_fn: TerminationFn | None = None,
    *,
    overwrite: bool = False,
    profile: str = "default",
    **description: Any,
) -> None:
    """Register a Gymnasium env (by its registered id) under ``name`` for :func:`make_task`.

    ``reward_fn(obs, action, next_obs)`` and ``termination_fn(next_obs)`` must be batched over
    leading dimensions and work for numpy and torch inputs; ``termination_fn=None`` means the
    task never terminates early (only the horizon truncates it). ``profile='paper'`` registers
    the paper's variant of an already registered task. The env's description, as keywords
    (:data:`TASK_DESCRIPTION`): ``env_kwargs`` for ``gym.make``; ``notes``; ``position_dims``,
    the observation indices of absolute positions a dynamics model may leave out of its
    inputs; ``clipped_dims``, those the env's observation clips to ``[-clip_value,
    clip_value]``.
    """
    unknown = set(description) - set(TASK_DESCRIPTION)
    if unknown:
        raise TypeError(f"register_task got {sorted(unknown)}; it describes an env with "
                        f"{', '.join(TASK_DESCRIPTION)}")  # fmt: skip
    d = {**TASK_DESCRIPTION, **description}
    if not isinstance(name, str) or not name:
        raise ValueError("task name must be a non-empty string")
    check_profile(profile)
    if profile != "default" and (name, "default") not in _REGISTRY:
        raise ValueError(f"register the default variant of {name!r} before its {profile!r} one")
    if (name, profile) in _REGISTRY and not overwrite:
        raise ValueError(f"task {name!r} is already registered; pass overwrite=True to replace it")
    if env_id not in gym.registry:
        raise ValueError(
            f"env_id {env_id!r} is not a registered Gymnasium environment; register it with "
            "gymnasium.register(...) first"
        )
    if not callable(reward_fn):
        raise TypeError("reward_fn must be callable: reward_fn(obs, action, next_obs)")
    if termination_fn is None:
        termination_fn = never_terminates
    _REGISTRY[(name, profile)] = TaskSpec(
        env_id,
        reward_fn,
        termination_fn,
        dict(d["env_kwargs"] or {}),
        d["notes"],
        tuple(d["position_dims"]),
        tuple(d["clipped_dims"]),
        float(d["clip_value"]),
    )


def never_terminates(next_obs: Array) -> Array:
    """Termination function of tasks without early termination."""
    if isinstance(next_obs, torch.Tensor):
        return torch.zeros(next_obs.shape[:-1], dtype=torch.bool, device=next_obs.device)
    return np.zeros(next_obs.shape[:-1], dtype=bool)


def available_tasks() -> list[str]:
    """Names accepted by :func:`make_task`."""
    return sorted({name for name, _ in _REGISTRY})


def is_task(name: str) -> bool:
    """True for a registered task name or any registered Gymnasium id, ``module:id`` included
    (see :func:`make_task`); a ``module:id`` whose module fails to import raises ValueError."""
    if not isinstance(name, str):
        return False
    return (name, "default") in _REGISTRY or gym_id(name) in gym.registry


def gym_id(name: str) -> str:
    """The Gymnasium id of ``name``. ``module:id`` (Gymnasium's own form of ``gym.make``)
    imports ``module`` first, whose import registers ``id``; a failing import is a ValueError
    of one line."""
    if ":" not in name or (name, "default") in _REGISTRY:
        return name
    module, env_id = name.split(":", 1)
    if not module or not env_id:
        raise ValueError(f"task {name!r}: expected module:id, e.g. my_package.envs:MyEnv-v0")
    try:
        importlib.import_module(module)
    except Exception as e:  # any error of the user's module is theirs to see, in one line
        first = str(e).splitlines()[0] if str(e) else ""
        raise ValueError(
            f"task {name!r}: importing module {module!r} failed ({type(e).__name__}: {first})"
        ) from None
    return env_id


def own_horizon(env_id: str) -> int:
    """``max_episode_steps`` of a registered Gymnasium id; a ValueError asking for a horizon
    where the env sets none."""
    steps = gym.spec(env_id).max_episode_steps
    if steps is None:
        raise ValueError(
            f"{env_id!r} registers no max_episode_steps; give the episode length: "
            "horizon=N (--horizon N on the command line)"
        )
    return int(steps)


def _spec_of(
    name: str, profile: str, reward_fn: RewardFn | None, termination_fn: TerminationFn | None
) -> TaskSpec:
    """The registered spec of ``name`` (its ``profile`` variant where it has one), or a spec
    for a bare Gymnasium id with the given (possibly missing) functions."""
    if (name, "default") in _REGISTRY:
        if reward_fn is not None or termination_fn is not None:
            raise ValueError(
                f"task {name!r} is registered with its own functions; pass reward_fn and "
                "termination_fn only with a bare Gymnasium id"
            )
        return _REGISTRY.get((name, profile), _REGISTRY[(name, "default")])
    env_id = gym_id(name) if isinstance(name, str) else name
    if isinstance(env_id, str) and env_id in gym.registry:
        for fn, what in ((reward_fn, "reward_fn"), (termination_fn, "termination_fn")):
            if fn is not None and not callable(fn):
                raise TypeError(f"{what} must be callable or None (learned), got {fn!r}")
        return TaskSpec(env_id, reward_fn, termination_fn, {})  # type: ignore[arg-type]
    raise ValueError(
        f"unknown task {name!r}; available tasks: {', '.join(available_tasks())}, or any "
        "registered Gymnasium id with Box observation and action spaces (module:id imports "
        "module first)"
    )


MAX_HORIZON = 2**31 - 1
"""The longest episode a task takes: step counters and imagined-trajectory indices are int32-
and int64-safe below it (a longer one is no episode that ends)."""


def make_task(
    name: str,
    horizon: int | None = None,
    profile: str = "default",
    reward_fn: RewardFn | None = None,
    termination_fn: TerminationFn | None = None,
) -> Task:
    """Build the registered task ``name`` with episodes truncated at ``horizon`` steps, in the
    variant of ``profile`` where the task has one (else its default variant). ``horizon=None``:
    :data:`DEFAULT_HORIZON` (200) for the paper's tasks, the env's own ``max_episode_steps``
    for a bare Gymnasium id (Hopper-v5 1000, Reacher-v5 50).

    ``name`` may also be any registered Gymnasium id (e.g. ``"InvertedDoublePendulum-v5"``),
    or ``"module:id"`` to import the module that registers it, with continuous observation and
    action boxes: the task then has the given ``reward_fn`` and ``termination_fn``, and where
    one is None (the default) a model-based algorithm learns it from the real transitions."""
    horizon = as_int(horizon)
    if horizon is not None and (
        not isinstance(horizon, int) or isinstance(horizon, bool) or not 1 <= horizon <= MAX_HORIZON
    ):
        raise ValueError(
            f"horizon must be an integer from 1 to {MAX_HORIZON} (or None), got {horizon!r}"
        )
    check_profile(profile)
    spec = _spec_of(name, profile, reward_fn, termination_fn)
    if horizon is None:
        horizon = DEFAULT_HORIZON if (name, "default") in _REGISTRY else own_horizon(spec.env_id)
    return _task_from_env(name, spec, horizon, profile)


def check_reset(name: str, env: gym.Env) -> None:
    """A ValueError in one line unless ``env.reset()`` returns an observation of the shape its
    observation space declares (a user env's mistake, found before a run writes anything)."""
    try:
        obs, _ = env.reset()
    except Exception as e:
        first = (str(e).splitlines() or [""])[0]
        raise ValueError(f"task {name!r}: reset() failed ({type(e).__name__}: {first})") from None
    shape = np.shape(obs)
    if shape != env.observation_space.shape:
        raise ValueError(
            f"task {name!r}: reset() returned an observation of shape {shape}, its observation "
            f"space declares {env.observation_space.shape}"
        )


def _task_from_env(name: str, spec: TaskSpec, horizon: int, profile: str) -> Task:
    """The :class:`Task` of ``spec``, its dimensions and bounds read off one env of it."""
    try:
        quiet_mujoco_warnings()
        env = gym.make(spec.env_id, **spec.env_kwargs)
    except gym.error.Error as e:  # e.g. DependencyNotInstalled: an optional extra is missing
        raise ValueError(f"task {name!r} cannot be made here: {e}") from e
    except Exception as e:  # the id's entry point: a module that is missing or fails to import
        first = (str(e).splitlines() or [""])[0]
        raise ValueError(
            f"task {name!r} cannot be made: its entry point failed ({type(e).__name__}: {first})"
        ) from None
    try:
        obs_space, act_space = env.observation_space, env.action_space
        if not (isinstance(obs_space, gym.spaces.Box) and isinstance(act_space, gym.spaces.Box)):
            raise TypeError(
                f"task {name!r}: only Box observation and action spaces are supported, got "
                f"{obs_space} and {act_space}"
            )
        if len(act_space.shape) != 1:
            raise TypeError(
                f"task {name!r}: the action box must be one-dimensional, got shape "
                f"{act_space.shape}"
            )
        check_reset(name, env)
        dt = float(getattr(env.unwrapped, "dt", 1.0))
        obs_dim = int(np.prod(obs_space.shape))
        low, high = np.full(obs_dim, -np.inf), np.full(obs_dim, np.inf)
        clipped = list(spec.clipped_dims)
        low[clipped], high[clipped] = -spec.clip_value, spec.clip_value
        return Task(
            name=name,
            env_id=spec.env_id,
            obs_dim=obs_dim,
            act_dim=int(np.prod(act_space.shape)),
            dt=dt,
            horizon=horizon,
            raw_reward_fn=spec.reward_fn,
            raw_termination_fn=spec.termination_fn,
            env_kwargs=dict(spec.env_kwargs),
            action_low=np.asarray(act_space.low, dtype=np.float64),
            action_high=np.asarray(act_space.high, dtype=np.float64),
            notes=spec.notes,
            position_dims=spec.position_dims,
            obs_low=low,
            obs_high=high,
            profile=profile,
            flatten_obs=len(obs_space.shape) != 1,
        )
    finally:
        env.close()
