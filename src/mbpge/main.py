"""`make run`: the library's main job with embedded defaults (see README)."""

from __future__ import annotations

import numpy as np

import mbpge


def main() -> None:
    task = mbpge.make_task("Hopper")
    env = task.make_env(seed=0)
    returns, ret = [], 0.0
    env.reset(seed=0)
    while len(returns) < 10:
        _, r, term, trunc, _ = env.step(env.action_space.sample())
        ret += r
        if term or trunc:
            returns.append(ret)
            ret = 0.0
            env.reset()
    print(f"Hopper random policy, 10 episodes: mean return {np.mean(returns):.2f}")


if __name__ == "__main__":
    main()
