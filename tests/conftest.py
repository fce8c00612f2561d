import warnings

import numpy as np
import pytest

warnings.filterwarnings("ignore", message=".*settotalmass.*")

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


@pytest.fixture(scope="session")
def hopper_random_data():
    import mbpge

    task = mbpge.make_task("Hopper")
    return task, random_transitions(task, 4000, seed=0)
