import csv
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.envs.mujoco.inverted_pendulum_v5 import InvertedPendulumEnv

import mbpge
from mbpge.cli import main, parse_set

warnings.filterwarnings("ignore", message=".*settotalmass.*")
torch.set_num_threads(1)  # small nets: threads only add overhead, and results stay comparable

# tiny --set overrides for end-to-end CLI runs that finish in seconds
TINY_PPO = ["t_min=128", "hidden=[16]", "n_epochs=1"]
TINY_TRPO = ["t_min=128", "hidden=[16]", "value_epochs=1"]
TINY_MB = [
    "n_r=3",
    "ppo.hidden=[16]",
    "ppo.n_epochs=1",
    "model.hidden=[16]",
    "model.first_hidden=[8]",
    "model.max_epochs=2",
    "model.max_steps=3",
]

PAPER_TASKS = ["Hopper", "Walker2d", "HalfCheetah", "Swimmer", "Ant"]


def random_transitions(task, n_steps: int, seed: int):
    """Random-policy transitions from the simulator: (obs, act, next_obs, reward, terminated)."""
    env = task.make_env(seed=seed)
    obs, _ = env.reset(seed=seed)
    rows = []
    while len(rows) < n_steps:
        act = env.action_space.sample().astype(np.float64)  # env scores it in float64 too
        next_obs, rew, term, trunc, _ = env.step(act)
        rows.append((obs, act, next_obs, rew, term))
        obs = next_obs
        if term or trunc:
            obs, _ = env.reset()
    env.close()
    o, a, no, r, t = (np.array(x) for x in zip(*rows, strict=True))
    return o, a.astype(np.float64), no, r, t


def policy_dataset(task, n_steps: int, seed: int = 0, **policy_kwargs):
    """A dataset D of whole real episodes of a randomly initialised Gaussian policy."""
    from mbpge.collect import collect_real
    from mbpge.data import TransitionDataset
    from mbpge.nets import GaussianPolicy

    env = task.make_env(seed=seed)
    gen = torch.Generator().manual_seed(seed)
    pol = GaussianPolicy(task.obs_dim, task.act_dim, generator=gen, **policy_kwargs)
    trajs = collect_real(env, pol, np.random.default_rng(seed), min_steps=n_steps)
    D = TransitionDataset()
    D.add(trajs, task.action_low, task.action_high)
    return D


@pytest.fixture(scope="session")
def hopper_random_data():

    task = mbpge.make_task("Hopper")
    return task, random_transitions(task, 4000, seed=0)


def inverted_pendulum_termination(next_obs):
    """InvertedPendulum-v5 ends when the pole leaves |angle| <= 0.2 or the state is not finite."""
    from mbpge.tasks.base import isfinite

    return ~isfinite(next_obs).all(-1) | (abs(next_obs[..., 1]) > 0.2)


def inverted_pendulum_reward(obs, action, next_obs):
    alive = ~inverted_pendulum_termination(next_obs)
    return alive.to(next_obs.dtype) if hasattr(alive, "to") else alive.astype(next_obs.dtype)


@pytest.fixture(scope="session")
def inverted_pendulum():
    """A task PPO learns in seconds: InvertedPendulum-v5, 100-step horizon."""

    mbpge.register_task(
        "InvertedPendulum",
        "InvertedPendulum-v5",
        inverted_pendulum_reward,
        inverted_pendulum_termination,
        overwrite=True,
    )
    return mbpge.make_task("InvertedPendulum", horizon=100)


class DriftModel:
    """A stand-in dynamics model: s_{t+1} = s_t + drift (+ noise if sampling)."""

    def __init__(self, drift, noise=0.0, nan_after=None):
        self.drift, self.noise, self.nan_after, self.calls = drift, noise, nan_after, 0
        self.device = torch.device("cpu")

    def step(self, s, a, s_prev=None, a_prev=None, sample=True, generator=None):
        self.calls += 1
        out = s + self.drift
        if sample and self.noise:
            out = out + self.noise * torch.randn(s.shape, generator=generator)
        if self.nan_after is not None and self.calls > self.nan_after:
            out[::2] = float("nan")  # every other trajectory diverges
        return out


def policy_for(task, seed=0):
    from mbpge.nets import GaussianPolicy

    return GaussianPolicy(task.obs_dim, task.act_dim, generator=torch.Generator().manual_seed(seed))


@pytest.fixture(scope="session")
def hopper_narrow_dataset():
    """~6k real Hopper transitions of a narrow random policy (std 0.5, near-zero mean)."""

    task = mbpge.make_task("Hopper")
    return task, policy_dataset(task, 6000, init_std=0.5, output_scale=0.01)


@pytest.fixture(scope="session")
def hopper_wide_dataset():
    """~6k real Hopper transitions of a random Gaussian policy (falls every ~20-40 steps)."""

    task = mbpge.make_task("Hopper")
    return task, policy_dataset(task, 6000)


# --- one place for what many test files share: the committed results, tiny runs, faults ------
RESULTS = Path(__file__).resolve().parents[1] / "results"
"""The committed results; tests read them through this one path."""
STANDARD = RESULTS / "beyond" / "standard" / "runs"
"""The standard benchmark's committed runs (1000-step episodes, seeds 0-2)."""

TINY = ["--set", *TINY_PPO]
"""``--set`` of a PPO run that finishes in seconds."""


def tiny_mbpge_config(**kw):
    """The one tiny MBPGE config of the Python tests: :data:`TINY_MB`'s values (the CLI tests'
    ``--set``), with ``kw`` laid over Algorithm 2's other settings."""
    from mbpge.config import config_from_dict, deep_update

    return config_from_dict(mbpge.MBPGEConfig, deep_update(parse_set(TINY_MB), kw))


def one_line(capsys) -> str:
    """The one line a refused command printed to stderr (fails on more or none)."""
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    return err[0]


def tiny_train(out, *extra, task="InvertedPendulum-v5", steps=300):
    """``mbpge train`` of a tiny PPO run into ``out``."""
    return ["train", "--algo", "ppo", "--task", task, "--steps", str(steps), "--out", str(out),
            "--no-progress", *extra, *TINY]  # fmt: skip


def untimed(folder) -> list[dict[str, str]]:
    """``progress.csv``'s rows of a run folder (a path or a RunFolder), timings left out: what
    two runs of one seed must share exactly."""
    path = Path(getattr(folder, "path", folder)) / "progress.csv"
    with open(path, newline="") as f:
        return [{k: v for k, v in r.items() if not k.startswith(("time_", "wall_s"))}
                for r in csv.DictReader(f)]  # fmt: skip


def files(folder) -> dict:
    """Every file of a folder and its bytes (the lock aside): what a refused command must leave."""
    return {p: p.read_bytes() for p in folder.rglob("*") if p.is_file() and p.name != ".lock"}


FAULTY = "MbpgeTest/Faulty-v0"
"""A user env that breaks once where a test says (:data:`FAULT`)."""
FAULT: dict = {"at": None, "what": None}
"""The next fault of :class:`FaultyEnv`: at its ``at``-th step (counted over every instance),
``what`` is 'observation' or 'reward' (NaN), 'shape' (one value short) or 'raise'; one-shot,
then the env is healthy."""


class FaultyEnv(InvertedPendulumEnv):
    steps = 0

    def step(self, action):
        obs, reward, term, trunc, info = super().step(action)
        FaultyEnv.steps += 1
        if FAULT["at"] is not None and FaultyEnv.steps >= FAULT["at"]:
            what, FAULT["at"] = FAULT["what"], None
            if what == "raise":
                raise RuntimeError("the simulator broke")
            if what == "shape":
                obs = obs[:-1]
            elif what == "observation":
                obs = obs.copy()
                obs[2] = np.nan
            else:
                reward = float("inf")
        return obs, reward, term, trunc, info


if FAULTY not in gym.registry:
    gym.register(FAULTY, entry_point=FaultyEnv, max_episode_steps=50)


def faulty_run(out, steps=1000, *extra):
    """``mbpge train`` of a tiny PPO run on :data:`FAULTY`, seed 1, a checkpoint every 2
    iterations."""
    return ["train", "--algo", "ppo", "--task", FAULTY, "--steps", str(steps), "--seed", "1",
            "--out", str(out), "--no-progress", "--checkpoint-every", "2",
            *extra, *TINY]  # fmt: skip


def faulty_folder(out):
    return out / FAULTY / "ppo" / "seed1"


@pytest.fixture(scope="session")
def reference(tmp_path_factory):
    """The :func:`faulty_run` never interrupted (no fault), to 1000 and to 2000 real steps."""

    out = tmp_path_factory.mktemp("reference")
    assert main(faulty_run(out)) == 0
    long = tmp_path_factory.mktemp("reference_long")
    assert main(faulty_run(long, 2000)) == 0
    return {1000: untimed(faulty_folder(out)), 2000: untimed(faulty_folder(long)), "out": out}
