"""Videos of a trained policy: deterministic episodes (the policy's mean action) of a run's
task, rendered headless by MuJoCo through Gymnasium's ``rgb_array`` mode and written by imageio
(``.mp4`` through imageio-ffmpeg, ``.gif`` through Pillow).

The OpenGL backend is the one ``MUJOCO_GL`` names; unset, EGL and then OSMesa are tried in
turn (Gymnasium reads ``MUJOCO_GL`` when it makes the renderer), and where none renders the
error names ``MUJOCO_GL`` and what to install.
"""

from __future__ import annotations

import contextlib
import gc
import os
import sys
import warnings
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


SIZE_MAX = 4096
"""The largest ``--size`` (a 4096 x 4096 frame): MuJoCo renders into an offscreen framebuffer of
the frame's size, and OpenGL drivers cap it (commonly at 8192 or 16384 pixels a side)."""


def is_mujoco(env) -> bool:
    """Whether ``env`` (or what it wraps) is one of Gymnasium's MuJoCo envs, which render at a
    size they are given and from a named camera."""
    from gymnasium.envs.mujoco.mujoco_env import MujocoEnv

    return isinstance(env.unwrapped, MujocoEnv)


def render_env(task, seed: int, width: int, height: int):
    """The task's env rendering ``rgb_array`` frames, reset and rendered once to prove it works:
    ``(env, backend)``; raises :class:`RenderError` where it does not. A MuJoCo env renders at
    ``width`` x ``height`` (from its tracking camera where it has one) through the OpenGL
    backend ``MUJOCO_GL`` names, or EGL and then OSMesa; another env at its own size (backend
    None)."""
    if not 1 <= min(width, height) <= max(width, height) <= SIZE_MAX:
        raise ConfigError(f"--size must be an integer from 1 to {SIZE_MAX}, got {width}")
    plain = task.make_env()
    modes = list(plain.unwrapped.metadata.get("render_modes") or [])
    plain.close()
    if "rgb_array" not in modes:
        raise RenderError(
            f"the env of {task.name} does not render frames: its metadata's render_modes are "
            f"{modes}, a video needs 'rgb_array'"
        )
    env = task.make_env(seed=seed, render={"render_mode": "rgb_array"})
    if not is_mujoco(env):
        try:
            first_frame(env, seed, task.name)
        except RenderError:
            env.close()
            raise
        except Exception as e:  # noqa: BLE001 - the env's own renderer failed: say what it said
            env.close()
            first = (str(e).splitlines() or [""])[0]
            said = f"{type(e).__name__}: {first}" if first else type(e).__name__
            raise RenderError(f"the env of {task.name} cannot render frames ({said})") from None
        return env, None
    env.close()
    from mbpge.tasks.base import mujoco_gl_problem

    problem = mujoco_gl_problem()
    if problem is not None:
        raise RenderError(problem)
    asked = os.environ.get("MUJOCO_GL")
    if asked:  # as MuJoCo reads it: EGL is egl
        os.environ["MUJOCO_GL"] = asked = asked.lower().strip()
    tried, errors = (asked,) if asked else GL_BACKENDS, []
    for backend in tried:
        os.environ["MUJOCO_GL"] = backend
        with quiet_teardown():  # a backend that fails leaves objects whose __del__ fails too
            try:
                env = mujoco_env(task, seed, width, height)
                first_frame(env, seed, task.name)
                return env, backend
            except RenderError:
                raise
            except Exception as e:  # noqa: BLE001 - any failure to make a GL context: try the next
                first = (str(e).splitlines() or [""])[0]
                errors.append(f"{backend}: {type(e).__name__}: {first}")
                env = None
    if not asked:
        del os.environ["MUJOCO_GL"]
    raise RenderError(
        f"no OpenGL backend renders here (tried MUJOCO_GL={', '.join(tried)}: "
        f"{'; '.join(errors)}); install EGL (libegl1) or OSMesa (libosmesa6), or set MUJOCO_GL "
        "to a backend that works on this machine"
    )


def mujoco_env(task, seed: int, width: int, height: int):
    """The task's MuJoCo env rendering ``width`` x ``height`` frames, from the camera that
    follows the body where the model has one."""
    render = {"render_mode": "rgb_array", "width": width, "height": height}
    env = task.make_env(seed=seed, render=render)
    if TRACK in camera_names(env):
        env.close()
        env = task.make_env(seed=seed, render={**render, "camera_name": TRACK})
    return env


def first_frame(env, seed: int, name: str) -> np.ndarray:
    """Reset ``env`` and render one frame; an env that gives no RGB frame is a RenderError."""
    env.reset(seed=seed)
    frame = env.render()
    shape = getattr(frame, "shape", None)
    if shape is None or len(shape) != 3 or shape[-1] != 3:
        raise RenderError(
            f"the env of {name} renders no RGB frame in render_mode='rgb_array' (render() gave "
            f"{type(frame).__name__}{'' if shape is None else ' of shape ' + str(shape)}): a "
            "video needs an env whose render() returns H x W x 3 arrays"
        )
    return frame


@contextlib.contextmanager
def quiet_teardown():
    """Within: the garbage of a failed OpenGL context is collected without printing its
    destructors' errors ("Exception ignored in ... __del__"), and GLFW's own warnings (no
    DISPLAY, not initialised) are not printed: neither says anything the RenderError does not."""
    hook = sys.unraisablehook
    sys.unraisablehook = lambda unraisable: None
    try:
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", module="glfw")
            yield
    finally:
        gc.collect()
        sys.unraisablehook = hook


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
