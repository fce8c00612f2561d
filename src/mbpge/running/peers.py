"""The peers a user would pick instead, from their own libraries, scored as our runs are.

Stable-Baselines3 PPO and SAC (optional extra ``mbpge[bench]``) on the plain Gymnasium env of a
task (``Hopper-v5``: the same simulator, reward, termination and step limit as our ``Hopper``
with ``--horizon 1000``, which only adds x to the observation), with rl-baselines3-zoo's tuned
hyperparameters for that task (:data:`ZOO`, file and commit cited there). Every ``eval_every``
real steps the deterministic policy plays ``eval_episodes`` episodes on a separate env whose
steps are not counted (SB3's ``evaluate_policy``, the normalisation statistics synced first as
SB3's ``EvalCallback`` does), written to ``evaluations.csv`` in the columns our runs write.

A peer run folder ``OUT/<task>/<sb3-ppo|sb3-sac>/seed<seed>`` holds ``config.yaml`` (the
hyperparameters, their source, the library versions), ``progress.csv`` (one row per finished
training episode), ``evaluations.csv`` and ``summary.json``; ``mbpge plot`` reads it like ours.
A peer run does not resume: an unfinished folder is started again. Run one with
``mbpge train --algo sb3-ppo --task Hopper --horizon 1000 --eval-every 5000 ...``.
"""

from __future__ import annotations

import csv
import io
import logging
import time
from importlib.metadata import version
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
import yaml

from mbpge.checkpoint import write_text_atomic
from mbpge.config import ConfigError, as_int, positive_int, require, seed_value, step_count
from mbpge.running import studies
from mbpge.running.provenance import provenance
from mbpge.running.run_folder import RunFolder, check_writable
from mbpge.running.spec import plain, run_dir
from mbpge.tasks import make_task
from mbpge.tasks.base import MAX_HORIZON, quiet_mujoco_warnings

ZOO_SOURCE: dict[str, str] = studies.load("zoo")["source"]
"""Where :data:`ZOO`'s values come from (``studies/zoo.yaml``)."""
ZOO: dict[str, dict[str, dict[str, Any]]] = studies.load("zoo")["hyperparameters"]
"""rl-baselines3-zoo's hyperparameters per peer and task, as keyword arguments of the SB3
class (``studies/zoo.yaml``, which says what each means and where it comes from)."""

PEERS = tuple(ZOO)
"""The SB3 peers' names (``sb3-ppo``, ``sb3-sac``): the algo of their runs."""


def is_peer(algo: str) -> bool:
    """``algo`` is an SB3 peer (run by :func:`train_peer`), not one of our algorithms."""
    return algo in PEERS


log = logging.getLogger("mbpge")


def _require_sb3():
    try:
        import stable_baselines3  # noqa: F401
    except ImportError:
        raise ConfigError(
            "the peers need the optional extra: pip install 'mbpge[bench]' (stable-baselines3)"
        ) from None


def _kwargs(hyper: dict[str, Any]) -> dict[str, Any]:
    """The SB3 constructor's keyword arguments of a :data:`ZOO` entry."""
    out = {k: v for k, v in hyper.items() if k != "normalize"}
    if "policy_kwargs" in out:
        pk = dict(out["policy_kwargs"])
        if "activation_fn" in pk:
            pk["activation_fn"] = getattr(torch.nn, pk["activation_fn"])
        out["policy_kwargs"] = pk
    return out


def first_update(algo: str, hyper: dict[str, Any]) -> tuple[int, str]:
    """The real step after which a peer first updates its policy, and why (SB3's rules): PPO
    after its first whole rollout of ``n_steps`` (one env), SAC at the first step past
    ``learning_starts``. A shorter run would never update."""
    if algo == "sb3-ppo":
        n = hyper.get("n_steps", 2048)  # SB3 PPO's default
        return n, f"SB3 PPO updates after whole rollouts of n_steps = {n}"
    n = hyper.get("learning_starts", 100)  # SB3 SAC's default
    return n + 1, f"SB3 SAC takes no gradient step until past learning_starts = {n}"


def plain_env_id(task: str) -> str:
    """The plain Gymnasium id of one of our tasks (``Hopper`` -> ``Hopper-v5``)."""
    return make_task(task).env_id


def peer_record(
    algo: str, task: str, seed: int, steps: int, horizon: int, eval_every: int, eval_episodes: int
) -> dict[str, Any]:
    """``config.yaml`` of a peer run (checked: an unknown peer or task is a ConfigError)."""
    if algo not in ZOO:
        raise ConfigError(f"unknown peer {algo!r}; allowed: {', '.join(PEERS)}")
    if task not in ZOO[algo]:
        raise ConfigError(
            f"{algo} has no tuned hyperparameters for {task!r}; allowed: {', '.join(ZOO[algo])}"
        )
    versions = {p: version(p) for p in ("stable-baselines3", "gymnasium", "mujoco", "torch")}
    return {
        "algo": algo,
        "label": algo,
        "task": task,
        "env_id": plain_env_id(task),
        "seed": seed,
        "horizon": horizon,
        "eval_every": eval_every,
        "eval_episodes": eval_episodes,
        "hyperparameters": ZOO[algo][task],
        "hyperparameters_source": ZOO_SOURCE[algo],
        "versions": versions,
        "steps": steps,
    }


def _make_envs(record: dict[str, Any]):
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    def make():
        quiet_mujoco_warnings()
        return Monitor(gym.make(record["env_id"], max_episode_steps=record["horizon"]))

    env, eval_env = DummyVecEnv([make]), DummyVecEnv([make])
    if record["hyperparameters"].get("normalize"):
        gamma = record["hyperparameters"].get("gamma", 0.99)
        env = VecNormalize(env, gamma=gamma)
        eval_env = VecNormalize(eval_env, training=False, norm_reward=False, gamma=gamma)
    eval_env.seed(record["seed"] + 1_000_003)  # the seed our evaluations use
    return env, eval_env


def train_peer(
    algo: str,
    task: str,
    steps: int,
    seed: int,
    out: str | Path,
    eval_every: int = 5000,
    eval_episodes: int = 10,
    horizon: int = 1000,
) -> Path:
    """Train one peer run into ``OUT/<task>/<algo>/seed<seed>`` and return the folder; a
    finished run of the same record is skipped. Every input is checked before anything is
    written, and the folder is written as ours are (:class:`RunFolder`: one writer at a time,
    atomic files)."""
    _require_sb3()
    from stable_baselines3 import PPO, SAC

    for name, value in (("steps", steps), ("eval_every", eval_every)):
        require(as_int(value), step_count, name)  # real steps, as ours
    for name, value in (("eval_episodes", eval_episodes), ("horizon", horizon)):
        require(as_int(value), positive_int, name)
    require(as_int(seed), seed_value, "seed")
    require(as_int(horizon), lambda h: h <= MAX_HORIZON, "horizon", f"at most {MAX_HORIZON}")
    record = peer_record(algo, task, seed, steps, horizon, eval_every, eval_episodes)
    first, why = first_update(algo, record["hyperparameters"])
    if steps < first:  # the run would score the initial policy as if it had trained
        raise ConfigError(f"steps = {steps} is below {algo}'s first update on {task}: {why}; "
                          f"allowed: steps >= {first}")  # fmt: skip
    whole = -(-steps // first) * first  # SB3 PPO ends with a whole rollout
    if algo == "sb3-ppo" and whole != steps:
        log.warning("note: %s trains whole rollouts of %d steps: --steps %d trains %d", algo,
                    first, steps, whole)  # fmt: skip
    if eval_every > steps:  # as our runs: a peer is scored by its periodic evaluation
        raise ConfigError(f"eval_every = {eval_every} is past steps = {steps}: the run would "
                          "never be evaluated")  # fmt: skip
    folder = RunFolder(run_dir(out, task, algo, seed))
    check_writable(folder.path)
    with folder.lock():
        if folder.finished:
            stored = yaml.safe_load(folder.record_path.read_text()) or {}  # no 'config': SB3's
            if {k: v for k, v in stored.items() if k != "provenance"} == plain(record):
                return folder.path
            raise ConfigError(
                f"{folder.path} holds a finished peer run with other settings (nothing was "
                "overwritten)"
            )
        if folder.started:  # an SB3 run cannot resume: it starts again from step 0
            log.warning("note: %s held an unfinished peer run; starting it again", folder.path)
        folder.write_record({**record, "provenance": provenance("cpu")})
        train_into(folder, algo, record, {"sb3-ppo": PPO, "sb3-sac": SAC}[algo])
    return folder.path


def train_into(folder: RunFolder, algo: str, record: dict[str, Any], cls) -> None:
    """The SB3 run itself, its logs and summary written atomically into ``folder``."""
    seed, steps = record["seed"], record["steps"]
    eval_every, eval_episodes = record["eval_every"], record["eval_episodes"]
    env, eval_env = _make_envs(record)
    from stable_baselines3.common.logger import configure

    model = cls("MlpPolicy", env, seed=seed, device="cpu", **_kwargs(record["hyperparameters"]))
    # SB3's own logger writes nothing here (the callback logs), so it gets no folder: unset, it
    # makes an empty /tmp/SB3-<time> folder per run
    model.set_logger(configure(str(folder.path), []))
    log = _logger(eval_env, eval_every, eval_episodes)
    model.learn(total_timesteps=steps, callback=log, progress_bar=False)
    wall = log.training_seconds()
    # as ours: the final policy's score (PPO trains whole rollouts, so it may end past the
    # last periodic evaluation: 1024 steps for --steps 1000)
    final = log.evaluate(model)
    _write_csv(folder.progress_path, log.episodes)
    _write_csv(folder.evaluations_path, log.evaluations)
    summary = {
        "algo": algo,
        "task": record["task"],
        "seed": seed,
        "real_steps": int(model.num_timesteps),
        "wall_s": wall,
        "s_per_10k_real_steps": wall / max(model.num_timesteps, 1) * 1e4,
        "eval_return_mean": final["eval_return_mean"],
        "eval_return_std": final["eval_return_std"],
    }
    folder.write_summary(summary)


def _logger(eval_env, eval_every: int, eval_episodes: int):
    """An SB3 callback that logs every finished training episode and, every ``eval_every``
    steps, the periodic evaluation, in the rows our runs write; its evaluation seconds are kept
    apart from the training seconds."""
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.vec_env import sync_envs_normalization

    class Log(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.episodes: list[dict[str, Any]] = []
            self.evaluations: list[dict[str, Any]] = []
            self.t0, self.eval_s = time.perf_counter(), 0.0

        def training_seconds(self) -> float:
            return time.perf_counter() - self.t0 - self.eval_s

        def _on_step(self) -> bool:
            n = self.num_timesteps
            for info in self.locals.get("infos", []):
                if "episode" in info:
                    row = {"iteration": len(self.episodes) + 1, "real_steps": n}
                    row["return_real_mean"] = info["episode"]["r"]
                    row["length_real_mean"] = info["episode"]["l"]
                    row["wall_s"] = self.training_seconds()
                    self.episodes.append(row)
            if n % eval_every == 0:
                self.evaluations.append(self.evaluate(self.model))
            return True

        def evaluate(self, model) -> dict[str, Any]:
            """A row of ``evaluations.csv`` for ``model`` now (its seconds kept apart)."""
            t = time.perf_counter()
            sync_envs_normalization(model.get_env(), eval_env)
            rets, lens = evaluate_policy(
                model, eval_env, eval_episodes, deterministic=True, return_episode_rewards=True
            )
            dt = time.perf_counter() - t
            self.eval_s += dt
            return {"iteration": len(self.episodes), "real_steps": model.num_timesteps,
                    "eval_return_mean": float(np.mean(rets)),
                    "eval_return_std": float(np.std(rets)),
                    "eval_length_mean": float(np.mean(lens)), "time_eval_s": dt}  # fmt: skip

    return Log()


def _write_csv(path: Path, rows: list[dict[str, Any]]) -> None:
    """``rows`` as a CSV file, written atomically; values as SB3 gives them (integer steps stay
    integers, where :class:`~mbpge.callbacks.CSVLogger` writes floats as our runs log them)."""
    text = io.StringIO()
    if rows:
        w = csv.DictWriter(text, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    write_text_atomic(path, text.getvalue())
