"""Real collection: whole episodes in the simulator with the current policy.

(Imagined trajectories on a learned model live in :mod:`mbpge.imagine`; the two never share a
name: ``collect_real`` touches the simulator, ``imagine`` never does.)
"""

from __future__ import annotations

import traceback

import gymnasium as gym
import numpy as np

from mbpge.config import as_int, positive_int, require
from mbpge.data import Trajectory
from mbpge.errors import EnvError, NonFiniteError
from mbpge.nets import LOG_2PI, GaussianPolicy, NumpyPolicy


def collect_real(
    env: gym.Env,
    policy: GaussianPolicy | NumpyPolicy,
    rng: np.random.Generator,
    n_trajectories: int | None = None,
    min_steps: int | None = None,
) -> list[Trajectory]:
    """Roll out whole episodes until ``n_trajectories`` episodes and ``min_steps`` steps are
    done (each one that is given; at least one must be). An episode ends at the
    simulator's termination (``terminated=True``) or at the env's time limit (``truncated=True``);
    it is never cut in the middle, so ``min_steps`` is a lower bound. Actions are sampled
    from the Gaussian policy with ``rng``, clipped to the action box for the simulator and stored
    unclipped with their log-probabilities.
    """
    if n_trajectories is None and min_steps is None:
        raise ValueError("give n_trajectories, min_steps or both")
    for name, value in (("n_trajectories", n_trajectories), ("min_steps", min_steps)):
        if value is not None:
            require(as_int(value), positive_int, name)
    if isinstance(policy, GaussianPolicy):
        policy = policy.numpy_snapshot()
    trajectories: list[Trajectory] = []
    steps = 0
    while (n_trajectories is not None and len(trajectories) < n_trajectories) or (
        min_steps is not None and steps < min_steps
    ):
        trajectories.append(run_episode(env, policy, rng))
        steps += len(trajectories[-1])
    return trajectories


def run_episode(
    env: gym.Env,
    policy: NumpyPolicy,
    rng: np.random.Generator | None,
    deterministic: bool = False,
    frames: list | None = None,
    max_steps: int | None = None,
) -> Trajectory:
    """One whole episode from ``env.reset()``: actions sampled with ``rng`` (stored unclipped,
    clipped for the simulator), or with ``deterministic`` the policy's mean (log-probability
    that of the mean; no random draw). ``frames``: a list that gets ``env.render()`` after the
    reset and after every step; ``max_steps``: stop (truncated) after that many steps. An
    exception the env raises is an :class:`EnvError` naming the env and where it raised."""
    try:
        return _run_episode(env, policy, rng, deterministic, frames, max_steps)
    except (EnvError, NonFiniteError):
        raise
    except Exception as e:
        where = raised_in_env(e)
        if where is None:  # this library's own failure: its traceback is the report
            raise
        first = (str(e).splitlines() or [""])[0]
        raise EnvError(
            f"env {env_name(env)!r} raised {type(e).__name__}: {first} ({where}); the run "
            "stops, its last checkpoint is kept"
        ) from e


def raised_in_env(e: BaseException) -> str | None:
    """``file:line`` where ``e`` was raised when it came out of a call of the env's own
    (``env.reset``, ``env.step``, ``env.render`` in :func:`_run_episode`), else None."""
    frames = traceback.extract_tb(e.__traceback__)
    ours = [i for i, f in enumerate(frames) if f.name == "_run_episode" and f.filename == __file__]
    if not ours or ours[-1] == len(frames) - 1 or "env." not in (frames[ours[-1]].line or ""):
        return None
    return f"{frames[-1].filename}:{frames[-1].lineno}"


def _run_episode(env, policy, rng, deterministic, frames, max_steps) -> Trajectory:
    low, high = env.action_space.low, env.action_space.high
    mean_logp = -policy.log_std.sum() - 0.5 * len(policy.std) * LOG_2PI  # log pi(mean | s)
    obs, _ = env.reset()
    if frames is not None:
        frames.append(env.render())
    check_shape(env, 0, "observation of reset()", obs)
    check_finite(env, 0, "observation of reset()", obs)
    observations, actions, rewards, log_probs = [obs], [], [], []
    while True:
        if deterministic:
            action, logp = policy.mean(obs), mean_logp
        else:
            action, logp = policy.sample(obs, rng)
        check_finite(env, len(actions), "action of the policy", action)
        obs, reward, terminated, truncated, _ = env.step(np.clip(action, low, high))
        check_shape(env, len(actions) + 1, "observation", obs)
        check_finite(env, len(actions) + 1, "observation", obs)
        check_finite(env, len(actions) + 1, "reward", reward)
        observations.append(obs)
        actions.append(action)
        rewards.append(reward)
        log_probs.append(logp)
        if frames is not None:
            frames.append(env.render())
        truncated = truncated or (max_steps is not None and len(actions) >= max_steps)
        if terminated or truncated:
            break
    return Trajectory(
        observations=np.asarray(observations, dtype=np.float64),
        actions=np.asarray(actions, dtype=np.float64),
        rewards=np.asarray(rewards, dtype=np.float64),
        log_probs=np.asarray(log_probs, dtype=np.float64),
        terminated=bool(terminated),
        truncated=bool(truncated and not terminated),
        source="real",
    )


def env_name(env: gym.Env) -> str:
    return env.spec.id if env.spec is not None else type(env.unwrapped).__name__


def check_shape(env: gym.Env, step: int, field: str, obs) -> None:
    """:class:`EnvError` naming the env, the step and both shapes where an observation is not
    of the shape the env's observation space declares."""
    shape = np.shape(obs)
    if shape != env.observation_space.shape:
        raise EnvError(
            f"env {env_name(env)!r} gave an {field} of shape {shape} at step {step} of an "
            f"episode, its observation space declares {env.observation_space.shape}; the run "
            "stops, its last checkpoint is kept"
        )


def check_finite(env: gym.Env, step: int, field: str, x) -> None:
    """:class:`NonFiniteError` naming the env, the step of the episode and the field where
    ``x`` holds a NaN or inf: a real transition that no update may learn from."""
    x = np.asarray(x, dtype=np.float64)
    if np.isfinite(x).all():
        return
    bad = np.flatnonzero(~np.isfinite(x.ravel()))
    where = f" at index {int(bad[0])}" if x.ndim else ""
    raise NonFiniteError(
        f"env {env_name(env)!r} gave a non-finite {field} at step {step} of an episode "
        f"({x.ravel()[bad[0]]}{where}); the run stops, its last checkpoint is kept"
    )
