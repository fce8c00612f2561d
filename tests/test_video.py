"""``mbpge evaluate RUN --video FILE`` (issue 43): frames of deterministic episodes, rendered
headless, checked for count, size and content; the error where no OpenGL backend renders."""

import json

import gymnasium as gym
import numpy as np
import pytest

from conftest import TINY_PPO
from mbpge.cli import main

imageio = pytest.importorskip("imageio.v3")


@pytest.fixture(scope="module")
def trained_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("runs")
    args = ["train", "--algo", "ppo", "--task", "Hopper", "--steps", "200", "--out", str(out)]
    assert main([*args, "--no-progress", "--set", *TINY_PPO]) == 0
    return out / "Hopper" / "ppo" / "seed0"


def renders() -> str | None:
    """Why no backend renders here, or None where one does."""
    import mbpge
    from mbpge.errors import RenderError
    from mbpge.reporting.video import render_env

    try:
        env, _ = render_env(mbpge.make_task("Hopper"), 0, 32, 32)
    except RenderError as e:
        return str(e)
    env.close()
    return None


@pytest.mark.parametrize("suffix", [".gif", ".mp4"])
def test_a_video_holds_one_frame_per_step_of_the_size_asked_and_shows_something(
    trained_run, tmp_path, capsys, suffix
):
    why = renders()
    if why:
        pytest.skip(why)
    if suffix == ".mp4":
        pytest.importorskip("imageio_ffmpeg")
    video = tmp_path / f"hopper{suffix}"
    capsys.readouterr()
    code = main(["evaluate", str(trained_run), "--video", str(video), "--size", "64",
                 "--video-steps", "12", "--episodes", "2"])  # fmt: skip
    assert code == 0
    out = json.loads(capsys.readouterr().out)
    frames = imageio.imread(video, index=None)
    # each episode: its first frame after reset and one per step (at most 12 steps)
    assert out["frames"] == len(frames) and 4 <= len(frames) <= 2 * 13
    assert frames.shape[1:] == (64, 64, 3) and out["size"] == [64, 64]
    assert frames.std() > 10  # not a blank image: floor, sky and the hopper
    assert np.abs(frames[0].astype(int) - frames[-1].astype(int)).mean() > 0.1  # it moves
    again = tmp_path / f"again{suffix}"
    main(["evaluate", str(trained_run), "--video", str(again), "--size", "64",
          "--video-steps", "12", "--episodes", "2"])  # fmt: skip
    assert json.loads(capsys.readouterr().out)["returns"] == out["returns"]  # deterministic


# Gymnasium's viewer, whose context was never made, complains as it is collected
@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")
def test_no_opengl_backend_is_one_line_naming_mujoco_gl(trained_run, tmp_path, capsys,
                                                         monkeypatch):  # fmt: skip
    import mbpge.reporting.video as video

    monkeypatch.delenv("MUJOCO_GL", raising=False)
    monkeypatch.setattr(video, "GL_BACKENDS", ("no-such-backend",))
    capsys.readouterr()
    assert main(["evaluate", str(trained_run), "--video", str(tmp_path / "v.gif")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "MUJOCO_GL=no-such-backend" in err
    assert "install EGL" in err and not (tmp_path / "v.gif").exists()
    import os

    assert "MUJOCO_GL" not in os.environ  # the failed tries leave the variable as it was


def test_bad_video_arguments_are_refused_before_the_checkpoint_loads(tmp_path, capsys):
    (tmp_path / "old.gif").write_bytes(b"GIF89a")
    for args, why in (
        (["--video", str(tmp_path / "v.avi")], "allowed formats are .mp4, .gif"),
        (["--video", str(tmp_path / "old.gif")], "exists"),
        (["--video", str(tmp_path / "v.gif"), "--size", "0"], "--size must be"),
        (["--video", str(tmp_path / "v.gif"), "--size", "100000"], "from 1 to 4096"),
        (["--video", str(tmp_path / "v.gif"), "--stochastic"], "mean action"),
        (["--size", "64"], "give --video FILE with them"),
        (["--video-steps", "5"], "give --video FILE with them"),
    ):
        assert main(["evaluate", str(tmp_path / "no-run"), *args]) == 2
        assert why in capsys.readouterr().err
    assert (tmp_path / "old.gif").read_bytes() == b"GIF89a"  # never overwritten


def test_an_mp4_reports_the_size_it_was_written_at(trained_run, tmp_path, capsys):
    """``--size 33``: the JSON says the frame size the file holds (issue 52 item 24: it said
    33 x 33 where the encoder wrote 48 x 48)."""
    why = renders()
    if why:
        pytest.skip(why)
    pytest.importorskip("imageio_ffmpeg")
    video = tmp_path / "odd.mp4"
    capsys.readouterr()
    assert main(["evaluate", str(trained_run), "--video", str(video), "--size", "33",
                 "--video-steps", "3"]) == 0  # fmt: skip
    out = json.loads(capsys.readouterr().out)
    assert out["size"] == list(imageio.imread(video, index=None).shape[1:3])


class NoFrames(gym.Env):
    """A user env that declares no render mode (Gymnasium's default)."""

    observation_space = gym.spaces.Box(-1.0, 1.0, (2,))
    action_space = gym.spaces.Box(-1.0, 1.0, (1,))

    def __init__(self, render_mode=None):
        self.render_mode = render_mode

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        return np.zeros(2, dtype=np.float32), {}

    def step(self, action):
        return np.zeros(2, dtype=np.float32), 0.0, False, False, {}


class EmptyFrames(NoFrames):
    """A user env that declares rgb_array frames, and whose render() gives None."""

    metadata = {"render_modes": ["rgb_array"]}

    def render(self):
        return None


if "MbpgeTest/NoFrames-v0" not in gym.registry:
    gym.register("MbpgeTest/NoFrames-v0", entry_point=NoFrames, max_episode_steps=5)
    gym.register("MbpgeTest/EmptyFrames-v0", entry_point=EmptyFrames, max_episode_steps=5)


def test_an_env_that_renders_no_frame_is_one_error_that_says_so_not_a_backend_one():
    """Issue 52 items 14 and 21: a non-MuJoCo env got MuJoCo's width / height (TypeError), and
    one without frames was told to install EGL."""
    import mbpge
    from mbpge.errors import RenderError
    from mbpge.reporting.video import render_env

    with pytest.raises(RenderError, match=r"render_modes are \[\], a video needs 'rgb_array'"):
        render_env(mbpge.make_task("MbpgeTest/NoFrames-v0"), 0, 32, 32)
    with pytest.raises(RenderError, match="renders no RGB frame .* gave NoneType"):
        render_env(mbpge.make_task("MbpgeTest/EmptyFrames-v0"), 0, 32, 32)


def test_a_failed_backend_prints_nothing_but_its_one_line(trained_run, tmp_path):
    """Issue 52 item 21: a backend whose library is missing printed 17 lines of its objects'
    destructors' errors before the one-line error."""
    import os
    import subprocess
    import sys

    code = "import sys; from mbpge.cli import main; sys.exit(main(sys.argv[1:]))"
    # osmesa: its library missing; glfw without a display: GLFW's own warnings too
    failed = 0
    for backend in ("osmesa", "glfw"):
        env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
        out = subprocess.run([sys.executable, "-c", code, "evaluate", str(trained_run), "--video",
                              str(tmp_path / "v.gif"), "--video-steps", "2"], capture_output=True,
                             text=True, timeout=300, env={**env, "MUJOCO_GL": backend})  # fmt: skip
        if out.returncode != 0:
            failed += 1
            assert out.returncode == 2 and len(out.stderr.strip().splitlines()) == 1, out.stderr
            assert f"MUJOCO_GL={backend}" in out.stderr
    if not failed:
        pytest.skip("OSMesa and GLFW both render here: no backend fails")
