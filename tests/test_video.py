"""``mbpge evaluate RUN --video FILE`` (issue 43): frames of deterministic episodes, rendered
headless, checked for count, size and content; the error where no OpenGL backend renders."""

import json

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
    from mbpge.experiments.video import render_env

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
    import mbpge.experiments.video as video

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
