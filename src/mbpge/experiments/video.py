"""Videos of a trained policy: deterministic episodes (the policy's mean action) of a run's
task, rendered headless by MuJoCo through Gymnasium's ``rgb_array`` mode and written by imageio
(``.mp4`` through imageio-ffmpeg, ``.gif`` through Pillow).

The OpenGL backend is the one ``MUJOCO_GL`` names; unset, EGL and then OSMesa are tried in
turn (Gymnasium reads ``MUJOCO_GL`` when it makes the renderer), and where none renders the
error names ``MUJOCO_GL`` and what to install.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from mbpge.collect import run_episode
from mbpge.errors import ConfigError, RenderError

FORMATS = (".mp4", ".gif")
GL_BACKENDS = ("egl", "osmesa")
"""Headless backends tried, in order, where ``MUJOCO_GL`` is not set."""


def check_video_path(path: str | Path) -> Path:
    """The video's path, checked before any episode runs: a known format, and a file that does
    not exist yet (a video already written is never overwritten)."""
    path = Path(path)
    if path.suffix.lower() not in FORMATS:
        raise ConfigError(f"--video {path}: allowed formats are {', '.join(FORMATS)}")
    if path.exists():
        raise ConfigError(f"--video {path} exists; give a new file name (nothing is overwritten)")
    if path.parent != Path("") and not path.parent.is_dir():
        raise ConfigError(f"--video {path}: the folder {path.parent} does not exist")
    return path


TRACK = "track"
"""The name of the camera that follows the body in Gymnasium's MuJoCo models (Hopper, Walker2d,
HalfCheetah, ...); the free camera where a model has none."""


def camera_names(env) -> list[str]:
    """The named cameras of a MuJoCo env's model (none for another env)."""
    import mujoco

    model = getattr(env.unwrapped, "model", None)
    if not isinstance(model, mujoco.MjModel):
        return []
    return [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_CAMERA, i) for i in range(model.ncam)]


def render_env(task, seed: int, width: int, height: int):
    """The task's env rendering ``rgb_array`` frames of ``width`` x ``height``, reset once to
    prove a backend works: ``(env, backend)``; raises :class:`RenderError` where none does."""
    asked = os.environ.get("MUJOCO_GL")
    tried, errors = (asked,) if asked else GL_BACKENDS, []
    for backend in tried:
        os.environ["MUJOCO_GL"] = backend
        render = {"render_mode": "rgb_array", "width": width, "height": height}
        env = task.make_env(seed=seed, render=render)
        if TRACK in camera_names(env):  # the camera that follows the body, where there is one
            env.close()
            env = task.make_env(seed=seed, render={**render, "camera_name": TRACK})
        try:
            env.reset(seed=seed)
            env.render()
            return env, backend
        except Exception as e:  # noqa: BLE001 - any failure to make a GL context: try the next
            first = (str(e).splitlines() or [""])[0]
            errors.append(f"{backend}: {type(e).__name__}: {first}")
            env.close()
    if not asked:
        del os.environ["MUJOCO_GL"]
    raise RenderError(
        f"no OpenGL backend renders here (tried MUJOCO_GL={', '.join(tried)}: "
        f"{'; '.join(errors)}); install EGL (libegl1) or OSMesa (libosmesa6), or set MUJOCO_GL "
        "to a backend that works on this machine"
    )


def record_video(
    agent, path: str | Path, episodes: int = 1, size: int = 480, max_steps: int | None = None,
    fps: int = 30,
) -> dict:  # fmt: skip
    """Render ``episodes`` deterministic episodes of ``agent`` (at most ``max_steps`` steps
    each) into ``path``; returns what was written (frames, returns, backend)."""
    import imageio.v3 as iio

    path = check_video_path(path)
    env, backend = render_env(agent.task, agent.seed + 2_000_003, size, size)
    policy, frames, returns = agent.policy.numpy_snapshot(), [], []
    try:
        for _ in range(episodes):
            shown: list[np.ndarray] = []
            episode = run_episode(env, policy, None, deterministic=True, frames=shown,
                                  max_steps=max_steps)  # fmt: skip
            frames += shown
            returns.append(float(episode.rewards.sum()))
    finally:
        env.close()
    video = np.stack(frames).astype(np.uint8)
    if path.suffix.lower() == ".gif":
        iio.imwrite(path, video, duration=1000 / fps, loop=0)
    else:
        iio.imwrite(path, video, extension=".mp4", fps=fps)
    # the size written, read back: an MP4 encoder may round the frame up (to macroblocks)
    written = list(iio.improps(path, index=0).shape[:2]) if path.suffix.lower() == ".mp4" else None
    return {"video": str(path), "frames": len(video), "size": written or list(video.shape[1:3]),
            "episodes": episodes, "returns": returns, "MUJOCO_GL": backend}  # fmt: skip
