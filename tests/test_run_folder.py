"""Run folders you can trust: one writer per folder, progress rebuilt on resume whatever state
the files were left in, checkpoint fallback, and user mistakes answered in one line."""

import csv
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from conftest import TINY_MB
from mbpge.checkpoint import load_checkpoint, temp_name
from mbpge.cli import main
from mbpge.config import ConfigError
from mbpge.running.run_folder import RunFolder

PPO_SETS = ["t_min=256", "hidden=[16]", "n_epochs=1"]
ENV = {**os.environ, "PYTHONWARNINGS": "ignore"}


def ppo_args(out, steps=8000, *extra):
    return [
        "train",
        "--algo",
        "ppo",
        "--task",
        "Hopper",
        "--steps",
        str(steps),
        "--seed",
        "2",
        "--out",
        str(out),
        "--no-progress",
        *extra,
        "--set",
        *PPO_SETS,
    ]


def folder_of(out) -> Path:
    return Path(out) / "Hopper" / "ppo" / "seed2"


def rows(folder: Path) -> list[dict]:
    """progress.csv without its timing cells."""
    with open(folder / "progress.csv", newline="") as f:
        return [
            {k: v for k, v in r.items() if k != "wall_s" and not k.startswith("time_")}
            for r in csv.DictReader(f)
        ]


def start(args) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "mbpge.cli", *args],
        env=ENV,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def wait_for_rows(proc, folder: Path, n: int) -> None:
    deadline = time.time() + 120
    while time.time() < deadline:
        p = folder / "progress.csv"
        if p.exists() and len(p.read_text().splitlines()) > n:
            return
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.01)
    raise AssertionError("the run wrote no rows in time")


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    out = tmp_path_factory.mktemp("once")
    assert main(ppo_args(out)) == 0
    return folder_of(out)


@pytest.mark.slow
def test_second_writer_is_refused_in_one_line_before_writing(tmp_path, uninterrupted):
    a = start(ppo_args(tmp_path, 10_000_000))  # runs until stopped
    folder = folder_of(tmp_path)
    wait_for_rows(a, folder, 2)
    b = subprocess.run(
        [sys.executable, "-m", "mbpge.cli", *ppo_args(tmp_path, 10_000_000)],
        env=ENV,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert a.poll() is None  # the first run was still writing
    assert b.returncode == 2
    assert b.stderr.strip().count("\n") == 0, b.stderr  # one line, no traceback
    assert f"pid {a.pid}" in b.stderr and str(folder) in b.stderr
    a.send_signal(signal.SIGTERM)
    _, err = a.communicate(timeout=120)
    assert a.returncode == 128 + signal.SIGTERM, err[-2000:]
    written, ref = rows(folder), rows(uninterrupted)  # one header, every iteration once
    assert [float(r["iteration"]) for r in written] == list(range(1, len(written) + 1))
    n = min(len(written), len(ref))
    assert n >= 2 and written[:n] == ref[:n]
    assert not list(folder.rglob("*.tmp"))


@pytest.mark.slow
def test_sigkill_then_resume_rebuilds_progress_in_every_state(tmp_path, uninterrupted):
    proc = start(ppo_args(tmp_path, 8000, "--checkpoint-every", "4"))
    folder = folder_of(tmp_path)
    wait_for_rows(proc, folder, 11)
    proc.send_signal(signal.SIGKILL)  # no handler runs: the lock dies with the process
    proc.communicate(timeout=60)
    killed = rows(folder)
    ckpt = load_checkpoint(folder / "checkpoints" / "latest.pt")
    assert len(killed) > ckpt["iteration"]  # rows written after the last checkpoint
    last_wall = float(
        list(csv.DictReader(open(folder / "progress.csv")))[ckpt["iteration"] - 1]["wall_s"]
    )
    variants = {}
    for name in ("extra_rows", "deleted", "torn"):
        variants[name] = tmp_path / name
        shutil.copytree(tmp_path, variants[name], ignore=shutil.ignore_patterns(*variants))
    (folder_of(variants["deleted"]) / "progress.csv").unlink()
    torn = folder_of(variants["torn"]) / "progress.csv"
    text = torn.read_text()
    torn.write_text(text[: len(text) - len(text.splitlines()[-1]) // 2 - 1])  # half a row
    for name, out in variants.items():
        assert main(ppo_args(out, 8000, "--resume")) == 0, name
        f = folder_of(out)
        assert rows(f) == rows(uninterrupted), name
        summary = yaml.safe_load((f / "summary.json").read_text())
        assert summary["wall_s"] > last_wall, name  # the wall clock goes on, not from 0
    # TensorBoard shows every iteration once
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    f = folder_of(variants["extra_rows"])
    acc = EventAccumulator(str(f / "tensorboard"))
    acc.Reload()
    steps = [e.step for e in acc.Scalars("return_real_mean")]
    assert steps == [int(float(r["real_steps"])) for r in rows(f)]
    assert len(list((f / "tensorboard").glob("events.*"))) == 1


def test_damaged_latest_falls_back_to_previous(tmp_path, uninterrupted, caplog):
    out = tmp_path / "a"
    shutil.copytree(uninterrupted.parents[2], out)
    folder = folder_of(out)
    (folder / "summary.json").unlink()
    latest, previous = folder / "checkpoints" / "latest.pt", folder / "checkpoints" / "previous.pt"
    data = latest.read_bytes()
    latest.write_bytes(data[: len(data) // 2])  # truncated
    with caplog.at_level("WARNING", logger="mbpge"):
        assert main(ppo_args(out, 8000, "--resume")) == 0
    warning = [r.getMessage() for r in caplog.records if "resuming from" in r.getMessage()]
    assert len(warning) == 1 and "\n" not in warning[0]
    assert str(latest) in warning[0] and str(previous) in warning[0]
    assert rows(folder) == rows(uninterrupted)


def test_crash_between_the_renames_resumes_and_train_agrees(tmp_path, uninterrupted):
    out = tmp_path / "b"
    shutil.copytree(uninterrupted.parents[2], out)
    folder = folder_of(out)
    (folder / "summary.json").unlink()
    latest = folder / "checkpoints" / "latest.pt"
    # the state save_checkpoint leaves between its renames: previous.pt and the temp file
    os.replace(latest, temp_name(latest))
    assert main(ppo_args(out)) == 2  # train: an unfinished run is here
    assert main(ppo_args(out, 8000, "--resume")) == 0  # and --resume takes it up
    assert rows(folder) == rows(uninterrupted)
    assert not list(folder.rglob("*.tmp"))


def test_files_get_the_users_umask(tmp_path):
    old = os.umask(0o022)
    try:
        assert main(ppo_args(tmp_path, 600)) == 0
    finally:
        os.umask(old)
    folder = folder_of(tmp_path)
    for name in ("config.yaml", "progress.csv", "summary.json", "checkpoints/latest.pt"):
        assert (folder / name).stat().st_mode & 0o777 == 0o644, name


def test_temp_names_are_unique():
    p = Path("/x/latest.pt")
    assert temp_name(p) != temp_name(p)
    assert str(os.getpid()) in temp_name(p).name


# --- the config that ran ----------------------------------------------------------------------
def tiny_mb_run(out, task, *sets):
    args = ["train", "--algo", "mbpge", "--task", task, "--steps", "150", "--seed", "0"]
    assert main([*args, "--out", str(out), "--no-progress", "--set", *TINY_MB, *sets]) == 0
    return Path(out) / task / "mbpge" / "seed0"


@pytest.mark.parametrize(
    "task,sets",
    [("InvertedPendulum-v5", []), ("Hopper", ["model.bf16=auto"])],
    ids=["own-env", "bf16-auto"],
)
def test_config_yaml_equals_the_checkpoints_config(tmp_path, task, sets):
    from mbpge.hardware import native_bf16

    folder = tiny_mb_run(tmp_path, task, *sets)
    record = yaml.safe_load((folder / "config.yaml").read_text())
    ckpt = load_checkpoint(folder / "checkpoints" / "latest.pt")
    assert record["config"] == yaml.safe_load(yaml.safe_dump(ckpt["config"]))
    model = record["config"]["model"]
    assert model["hidden"] == [16]
    if task == "InvertedPendulum-v5":  # no hand-written functions: both heads learned
        assert model["learn_reward"] is True and model["learn_termination"] is True
    else:
        assert model["bf16"] is native_bf16()


def test_mbpge_config_resolves_the_paper_model(capsys):
    assert main(["config", "--algo", "mbpge", "--task", "Walker2d", "--profile", "paper"]) == 0
    record = yaml.safe_load(capsys.readouterr().out)
    assert record["config"]["model"]["hidden"] == [1000, 900, 800, 700]
    assert record["config"]["alpha"] == 0.8


def test_train_help_shows_the_resolved_defaults(capsys):
    with pytest.raises(SystemExit):
        main(["train", "--help"])
    text = capsys.readouterr().out
    mbpge_part = text[text.index("mbpge (MBPGEConfig)") :]
    assert "  model.max_steps = 100:" in mbpge_part
    assert "  model.hidden = (200, 200, 200, 200):" in mbpge_part
    assert "defaults: the paper's Appendix A.2" not in text  # the old, wrong heading
    assert "shown with the value a run of --profile default resolves them to" in text
    for option, default in (("--steps", "100000"), ("--seed", "0"), ("--out", "runs")):
        block = text[text.index(f"  {option} ") :].split("\n  -")[0]
        assert f"(default: {default})" in " ".join(block.split()), option


def test_config_file_and_set_merge_deeply(tmp_path, capsys):
    cfg = tmp_path / "o.yaml"
    cfg.write_text("ppo: {lr: 0.000123}\n")
    args = ["config", "--algo", "mbpge", "--config", str(cfg), "--set", "ppo.clip_eps=0.15"]
    assert main(args) == 0
    ppo = yaml.safe_load(capsys.readouterr().out)["config"]["ppo"]
    assert ppo["lr"] == 0.000123 and ppo["clip_eps"] == 0.15


# --- every user mistake: one line, exit 2, nothing written ----------------------------------------
def mistakes(tmp_path: Path) -> dict[str, list[str]]:
    (tmp_path / "list.yaml").write_text("- 1\n- 2\n")
    (tmp_path / "str.yaml").write_text("just a string\n")
    (tmp_path / "bad.yaml").write_text("ppo: {lr: [1, 2\n")
    (tmp_path / "afile").write_text("x")
    out = str(tmp_path / "out")

    def train(*extra, out=out):
        return ["train", "--steps", "100", "--out", out, "--no-progress", *extra]

    return {
        "config missing": train("--config", str(tmp_path / "nope.yaml")),
        "config a folder": train("--config", str(tmp_path)),
        "config bad yaml": train("--config", str(tmp_path / "bad.yaml")),
        "config a list": train("--config", str(tmp_path / "list.yaml")),
        "config a string": train("--config", str(tmp_path / "str.yaml")),
        "section as scalar": train("--algo", "mbpge", "--set", "ppo=3"),
        "out a file": train(out=str(tmp_path / "afile")),
        "out under a file": train(out=str(tmp_path / "afile" / "sub")),
        "out unwritable": train(out="/proc/mbpge-cannot-write-here"),
        "threads 0": train("--threads", "0"),
        "threads negative": train("--threads", "-2"),
        "CartPole": train("--task", "CartPole-v1"),
        "Blackjack": train("--task", "Blackjack-v1"),
        "CarRacing": train("--task", "CarRacing-v3"),
        "resume nothing": train("--resume"),
    }


def test_every_cli_mistake_is_one_line_and_writes_nothing(tmp_path, capsys):
    for name, argv in mistakes(tmp_path).items():
        before = sorted(tmp_path.rglob("*"))
        assert main(argv) == 2, name
        err = capsys.readouterr().err.strip()
        assert err.startswith("error: ") and "\n" not in err, (name, err)
        assert sorted(tmp_path.rglob("*")) == before, name


@pytest.mark.slow
@pytest.mark.parametrize("name", ["config bad yaml", "CarRacing", "out unwritable"])
def test_a_cli_mistake_in_a_fresh_process_prints_only_its_line(tmp_path, name):
    """The same in a process of its own: nothing an import prints joins the one line (the
    in-process test above runs every case; these three stand for the rest, at ~3 s each)."""
    argv = mistakes(tmp_path)[name]
    before = sorted(tmp_path.rglob("*"))
    proc = subprocess.run([sys.executable, "-m", "mbpge.cli", *argv], env=ENV,
                          capture_output=True, text=True, timeout=120)  # fmt: skip
    assert proc.returncode == 2, (name, proc.stderr[-1500:])
    err = proc.stderr.strip()
    assert err.startswith("error: ") and "\n" not in err, (name, err)
    assert sorted(tmp_path.rglob("*")) == before, name


@pytest.mark.parametrize("damage", ["corrupt", "empty", "missing", "a list"])
def test_resume_with_a_damaged_config_yaml_rebuilds_it_from_the_checkpoint(
    tmp_path, uninterrupted, damage, capsys, caplog
):
    """Issue 32: the checkpoint holds the run, so --resume rebuilds its record (with one
    warning line) and finishes it as the run made in one go; without --resume the damaged
    record is one line that names the way out, and nothing is written."""
    out = tmp_path / "c"
    shutil.copytree(uninterrupted.parents[2], out)
    folder = folder_of(out)
    (folder / "summary.json").unlink()
    record = folder / "config.yaml"
    if damage == "missing":
        record.unlink()
    else:
        record.write_text({"corrupt": "algo: [ppo\n", "empty": "", "a list": "- 1\n"}[damage])
    before = {p: p.read_bytes() for p in folder.rglob("*") if p.is_file()}
    if damage != "missing":  # a folder without its record is not a run to start over
        assert main(ppo_args(out, 8000)) == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith("error: ") and "\n" not in err and "config.yaml" in err
        assert "--resume rebuilds it" in err
        assert {p: p.read_bytes() for p in folder.rglob("*") if p.is_file()} == before
    assert main(ppo_args(out, 8000, "--resume")) == 0
    warned = [r.getMessage() for r in caplog.records if "rebuilt from" in r.getMessage()]
    assert len(warned) == 1 and "config.yaml" in warned[0] and "\n" not in warned[0]
    own = yaml.safe_load((uninterrupted / "config.yaml").read_text())
    assert yaml.safe_load(record.read_text())["config"] == own["config"]
    assert rows(folder) == rows(uninterrupted)


def test_python_api_mistakes_are_config_errors(tmp_path):
    import torch

    import mbpge
    from mbpge.checkpoint import CheckpointError

    with pytest.raises(ConfigError, match="task must be a task name"):
        mbpge.MBPGE(5)
    with pytest.raises(ConfigError, match=r"MBPGEConfig.ppo must be a PPOConfig, got dict"):
        mbpge.MBPGE("Hopper", mbpge.MBPGEConfig(ppo={"lr": 1e-4}))
    agent = mbpge.PPO("Hopper", mbpge.PPOConfig(t_min=64, hidden=(8,)), seed=0)
    state = agent.state_dict()
    del state["config"]
    torch.save(state, tmp_path / "k.pt")
    with pytest.raises(CheckpointError, match=r"lacks \['config'\]"):
        mbpge.PPO.load(tmp_path / "k.pt")


def test_a_box_observation_of_more_dimensions_is_flattened():
    import gymnasium as gym
    import numpy as np

    import mbpge

    gym.register("MbpgeTest/Matrix-v0", entry_point=MatrixEnv, max_episode_steps=50)
    task = mbpge.make_task("MbpgeTest/Matrix-v0", horizon=20)
    assert task.obs_dim == 6 and task.flatten_obs
    agent = mbpge.PPO(task, mbpge.PPOConfig(t_min=40, hidden=(8,), n_epochs=1), seed=0)
    agent.learn(40)
    assert agent.real_steps >= 40 and np.isfinite(agent.history[-1]["return_real_mean"])
    assert agent.predict(np.zeros(6)).shape == (1,)


class MatrixEnv:  # a 2 x 3 observation box
    def __new__(cls, **kwargs):
        import gymnasium as gym
        import numpy as np

        class _Env(gym.Env):
            observation_space = gym.spaces.Box(-1.0, 1.0, (2, 3), dtype=np.float64)
            action_space = gym.spaces.Box(-1.0, 1.0, (1,), dtype=np.float64)

            def reset(self, seed=None, options=None):
                super().reset(seed=seed)
                return self.np_random.uniform(-1, 1, (2, 3)), {}

            def step(self, action):
                obs = self.np_random.uniform(-1, 1, (2, 3))
                return obs, float(-abs(action[0])), False, False, {}

        return _Env()


# --- analysis and predict -------------------------------------------------------------------------
def test_plot_skips_a_bad_folder_and_validates_first(tmp_path, uninterrupted, caplog):
    runs = tmp_path / "runs"
    shutil.copytree(uninterrupted.parents[2], runs / "good")
    bad_yaml = runs / "bad1" / "Hopper" / "ppo" / "seed0"
    bad_csv = runs / "bad2" / "Hopper" / "ppo" / "seed1"
    partial = runs / "bad3" / "Hopper" / "ppo" / "seed2"  # a progress.csv without its record
    for f in (bad_yaml, bad_csv, partial):
        shutil.copytree(uninterrupted, f)
    (bad_yaml / "config.yaml").write_text("algo: [\n")
    (bad_csv / "progress.csv").write_text("iteration,real_steps\n1,abc\n")
    (partial / "config.yaml").unlink()
    png = tmp_path / "c.png"
    for bad in (["--window", "0"], ["--window", "-2"], ["--at", "0"], ["--at", "-5"]):
        assert main(["plot", str(runs), "--out", str(png), *bad]) == 2
        assert not png.exists(), bad
    with caplog.at_level("WARNING", logger="mbpge"):
        assert main(["plot", str(runs), "--out", str(png), "--at", "4000"]) == 0
    assert png.exists()
    skipped = [r.getMessage() for r in caplog.records if r.getMessage().startswith("warning")]
    assert len(skipped) == 3 and all("\n" not in m for m in skipped)
    for bad in (bad_yaml, bad_csv, partial):
        assert any(str(bad) in m for m in skipped)


def test_a_refused_command_leaves_the_lock_and_the_folders_as_they_were(tmp_path):
    """Issue 52: a refusal inside the lock rewrote ``.lock`` (its pid) and left the folders it
    made. A lock that was there gets back its bytes and times; one a process made, with the
    folders made for it, is gone where nothing else was written."""
    import os

    folder = RunFolder(tmp_path / "out" / "Hopper" / "ppo" / "seed0")
    with folder.lock():
        assert folder.lock_path.read_text() == f"{os.getpid()}\n"
    assert not (tmp_path / "out").exists()  # nothing written: nothing left
    folder.path.mkdir(parents=True)
    folder.lock_path.write_text("12345\n")
    os.utime(folder.lock_path, ns=(1_000_000_000, 2_000_000_000))
    with pytest.raises(ValueError, match="refused"), folder.lock():
        raise ValueError("refused")
    assert folder.lock_path.read_text() == "12345\n"
    assert folder.lock_path.stat().st_mtime_ns == 2_000_000_000
    with folder.lock():  # a run that writes keeps its folder
        folder.write_summary({"real_steps": 1})
    assert folder.summary_path.exists()


def test_a_folder_another_process_wrote_into_meanwhile_is_kept_and_the_error_is_ours(tmp_path):
    """The lock's clean-up removes only empty folders it made; where another run wrote beside
    it meanwhile (a sibling label), the rest is kept, and the refusal raised inside the lock
    is what the caller sees (not the clean-up's OSError)."""
    folder = RunFolder(tmp_path / "out" / "Hopper" / "ppo" / "seed0")
    with pytest.raises(ValueError, match="refused"), folder.lock():
        (tmp_path / "out" / "Hopper" / "sac").mkdir()  # another run's folder, made meanwhile
        raise ValueError("refused")
    assert not (tmp_path / "out" / "Hopper" / "ppo").exists()  # ours, empty: gone
    assert sorted(p.name for p in (tmp_path / "out" / "Hopper").iterdir()) == ["sac"]


def test_a_lock_that_is_a_symbolic_link_is_refused_and_its_target_untouched(tmp_path):
    """QA (issue 52): ``.lock`` linked to a file outside the folder had that file overwritten
    with the pid."""
    outside = tmp_path / "afile"
    outside.write_text("hi")
    folder = RunFolder(tmp_path / "run")
    folder.path.mkdir()
    folder.lock_path.symlink_to(outside)
    with pytest.raises(ConfigError, match="symbolic link"), folder.lock():
        pass
    assert outside.read_text() == "hi" and folder.lock_path.is_symlink()
    folder.lock_path.unlink()
    folder.lock_path.mkdir()  # a folder where the lock file goes
    with (
        pytest.raises(ConfigError, match=r"\.lock is a folder; a run folder's lock"),
        folder.lock(),
    ):
        pass
