"""``mbpge tune`` (issue 43): bad spaces are one line before anything starts; end to end, two
trials of a tiny search, one stopped early by ASHA, each a normal run folder."""

import csv

import pytest
import yaml

from conftest import TINY_PPO
from mbpge.cli import main


@pytest.mark.parametrize(
    "space, why",
    [
        ({"no_such_key": {"uniform": [0.1, 0.2]}}, "no_such_key: the value 0.1 is refused"),
        ({"lr": {"uniform": [0.2, 0.1]}}, "the range [0.2, 0.1] is empty"),
        ({"lr": {"log_uniform": [0.0, 0.1]}}, "log_uniform needs low > 0"),
        ({"n_epochs": {"int": [0, 3]}}, "n_epochs: the value 0 is refused"),
        ({"lr": {"normal": [0, 1]}}, "one of uniform, log_uniform, int, choice"),
        ({"lr": {"choice": []}}, "choice takes a non-empty list"),
        ({}, "a mapping of config keys to distributions"),
    ],
)
def test_a_bad_space_is_one_line_before_anything_starts(tmp_path, capsys, space, why):
    (tmp_path / "space.yaml").write_text(yaml.safe_dump(space))
    out = tmp_path / "out"
    args = ["tune", "--algo", "ppo", "--task", "Hopper", "--space", str(tmp_path / "space.yaml")]
    assert main([*args, "--trials", "2", "--steps", "100", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and why in err
    assert not out.exists()  # nothing started, nothing written


@pytest.mark.slow
def test_tune_runs_two_trials_and_asha_stops_the_worse_one_early(tmp_path, capsys):
    pytest.importorskip("optuna")
    pytest.importorskip("ray.tune")
    # a learning rate that wrecks the policy at its first update, and a sane one; Optuna's
    # seeded sampler proposes the sane one first, so ASHA judges the other at the first rung
    (tmp_path / "space.yaml").write_text("lr: {choice: [0.0003, 0.3]}\n")
    out = tmp_path / "out"
    args = ["tune", "--algo", "ppo", "--task", "Hopper", "--space", str(tmp_path / "space.yaml")]
    args += ["--trials", "2", "--steps", "900", "--eval-every", "300", "--out", str(out)]
    import glob
    import tempfile

    sessions = set(glob.glob(f"{tempfile.gettempdir()}/mbpge-ray-*"))
    assert main([*args, "--set", *TINY_PPO]) == 0
    assert "2 trials (1 stopped early by ASHA)" in capsys.readouterr().out
    # Ray's session files went to a folder of their own, removed with the session
    assert set(glob.glob(f"{tempfile.gettempdir()}/mbpge-ray-*")) == sessions
    with open(out / "trials.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["lr"] for r in rows] == ["0.0003", "0.3"]  # best first
    assert [r["stopped_early"] for r in rows] == ["False", "True"]
    assert int(rows[0]["real_steps"]) >= 900 > 300 <= int(rows[1]["real_steps"]) < 600
    for r in rows:  # each trial is a normal run folder: recorded, evaluated, resumable
        folder = out / r["folder"]
        record = yaml.safe_load((folder / "config.yaml").read_text())
        assert record["config"]["lr"] == float(r["lr"]) and record["seed"] == 10
        assert (folder / "evaluations.csv").exists()
        assert (folder / "checkpoints" / "latest.pt").exists()
    finished = [(out / r["folder"] / "summary.json").exists() for r in rows]
    assert finished == [True, False]  # the one ASHA let run finished as a run does
    # the shared --set values with the best trial's over them: it trains that trial
    best = {"t_min": 128, "hidden": [16], "n_epochs": 1, "lr": 0.0003}
    assert yaml.safe_load((out / "best.yaml").read_text()) == best


@pytest.mark.parametrize(
    ("text", "extra", "why"),
    [
        ("lr: {uniform: [0.1, 0.2]}\nlr: {uniform: [0.3, 0.4]}\n", [], "found duplicate key lr"),
        (b"lr: {uniform: [0.1, 0.2]}  # \xff\n", [], "cannot be read as YAML"),
        ("lr: {uniform: [0.0001, 0.001]}\n", ["--set", "lr=0.001"], "lr is both in --space"),
    ],
)
def test_a_space_key_twice_undecodable_or_also_set_is_refused(tmp_path, capsys, text, extra, why):
    """A key listed twice (the second used to win), a non-UTF-8 file (a traceback) and a key
    both searched and fixed by --set (silently overridden) are one line each (issue 52 items 6,
    7, 16), before anything starts."""
    space = tmp_path / "space.yaml"
    space.write_bytes(text if isinstance(text, bytes) else text.encode())
    out = tmp_path / "out"
    args = ["tune", "--algo", "ppo", "--task", "Hopper", "--space", str(space), *extra]
    assert main([*args, "--trials", "2", "--steps", "100", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and why in err
    assert not out.exists()


def test_the_space_reads_numbers_as_config_and_set_do():
    """``1e-4`` is a number in a space file as in --config and --set (YAML 1.1 alone reads it as
    text)."""
    import tempfile
    from pathlib import Path

    from mbpge.workflows.tune import read_space

    with tempfile.TemporaryDirectory() as d:
        (Path(d) / "s.yaml").write_text("lr: {log_uniform: [1e-5, 1e-3]}\n")
        space = read_space(Path(d) / "s.yaml", "ppo", "Hopper", None)
    assert space == {"lr": {"log_uniform": [1e-5, 1e-3]}}


def test_best_yaml_holds_the_shared_settings_under_the_best_values(tmp_path):
    """best.yaml trains the best trial: the search's --set values with the best trial's values
    over them (issue 52 item 4: t_min=200 was lost, training then used 2048)."""
    from mbpge.workflows.tune import METRIC, write_results

    run = {"real_steps": 100, "stopped_early": False}
    rows = [{"lr": 1e-3, METRIC: 5.0, **run, "folder": "a"},
            {"lr": 1e-4, METRIC: 9.0, **run, "folder": "b"}]  # fmt: skip
    write_results(rows, ["lr"], tmp_path, {"t_min": 200, "lr": 0.5})
    assert yaml.safe_load((tmp_path / "best.yaml").read_text()) == {"t_min": 200, "lr": 1e-4}


def test_space_values_are_checked_with_the_shared_settings():
    """Issue 52 item 10: each value was checked alone, so a value the shared settings make
    invalid failed inside every trial (~130 lines of Ray), and one they make valid was refused."""
    import tempfile
    from pathlib import Path

    from mbpge.config import ConfigError
    from mbpge.workflows.tune import read_space

    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "s.yaml"
        path.write_text("n_r: {int: [3, 10]}\n")
        with pytest.raises(ConfigError, match="n_r: the value 3 is refused"):
            read_space(path, "mbpge", "Hopper", None, {"n_min": 5})
        assert read_space(path, "mbpge", "Hopper", None, {"n_min": 3})
        path.write_text("target_entropy: {uniform: [-1.0, 0.0]}\n")
        with pytest.raises(ConfigError, match="entropy_coef > 0"):
            read_space(path, "ppo", "Hopper", None)
        assert read_space(path, "ppo", "Hopper", None, {"entropy_coef": 0.01})


@pytest.mark.parametrize(
    ("extra", "why"),
    [
        (["--eval-every", "5000"], "--eval-every 5000 is past --steps 300"),
        (["--grace", "600"], "--grace 600 is past --steps 300"),
        (["--out", "FULL"], "is not empty (a search there already?)"),
        (["--out", "FILE"], "is a file; give a folder"),
    ],
)
def test_a_search_that_cannot_run_is_one_line_before_ray_starts(tmp_path, capsys, extra, why):
    """Issue 52 items 10, 12 and 20: a search into its own --out, and one whose trials never
    evaluate, were Ray tracebacks; --out a file started Ray first."""
    (tmp_path / "space.yaml").write_text("lr: {uniform: [0.0001, 0.001]}\n")
    (tmp_path / "FULL").mkdir()
    (tmp_path / "FULL" / "trials.csv").write_text("lr\n")
    (tmp_path / "FILE").write_text("")
    extra = [str(tmp_path / e) if e in ("FULL", "FILE") else e for e in extra]
    out = [] if "--out" in extra else ["--out", str(tmp_path / "out")]
    args = ["tune", "--algo", "ppo", "--task", "Hopper", "--space", str(tmp_path / "space.yaml")]
    assert main([*args, "--trials", "2", "--steps", "300", *out, *extra]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and why in err
    assert not (tmp_path / "out").exists() and (tmp_path / "FULL" / "trials.csv").read_text()


def test_a_trial_lays_its_values_over_the_shared_settings_key_by_key(monkeypatch):
    """A searched ``ppo.clip_eps`` replaced the whole shared ``ppo`` section (``ppo.lr`` lost),
    while best.yaml merged them: the trial trained another config than best.yaml holds (the
    QA probe of issue 52)."""
    import dataclasses

    import mbpge.workflows.tune as tune
    from mbpge.running.spec import RunSpec

    seen = []
    monkeypatch.setattr(tune, "run_spec", lambda spec, on_iteration: seen.append(spec))
    shared = {"ppo": {"lr": 0.001}, "model": {"hidden": [16]}, "n_r": 3}
    spec = RunSpec("mbpge", "Hopper", seed=10, steps=300, overrides=shared)
    tune._trial({"spec": dataclasses.asdict(spec),
                 "params": {"ppo.clip_eps": 0.1, "model.lr": 0.01}})  # fmt: skip
    assert seen[0].overrides == {"ppo": {"lr": 0.001, "clip_eps": 0.1},
                                 "model": {"hidden": [16], "lr": 0.01}, "n_r": 3}  # fmt: skip


def test_space_values_refused_together_are_one_line_before_ray(tmp_path, capsys):
    """n_r in [3, 15] and n_min in [1, 10]: each end is valid alone, n_r 3 with n_min 10 is
    not; every such trial raised inside Ray (the QA probe of issue 52)."""
    (tmp_path / "space.yaml").write_text("n_r: {int: [3, 15]}\nn_min: {int: [1, 10]}\n")
    out = tmp_path / "out"
    args = ["tune", "--algo", "mbpge", "--task", "Hopper", "--space", str(tmp_path / "space.yaml")]
    assert main([*args, "--trials", "2", "--steps", "300", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "refused together" in err and "'n_r': 3" in err
    assert not out.exists()


def test_the_evaluation_past_the_budget_is_reported_once_the_run_has_finished():
    """QA (issue 52): a 400-step trial whose first iteration ended at 2,200 real steps
    reported past ASHA's max_t from inside the run, which Tune then stopped before its
    summary.json: such a trial ran its budget yet stayed unfinished. Inside the budget each
    evaluation is reported at once; the one at or past it only after the run ends."""
    from mbpge.workflows.tune import METRIC, Reporter

    seen = []
    r = Reporter(400, seen.append)
    r({"real_steps": 100})  # an iteration without an evaluation: nothing to report
    r({METRIC: 1.0, "real_steps": 200})
    r({METRIC: 2.0, "real_steps": 2200})
    assert seen == [{METRIC: 1.0, "real_steps": 200}]  # the last waits for the run's end
    r.finish()
    assert seen[-1] == {METRIC: 2.0, "real_steps": 2200} and len(seen) == 2
    quiet = Reporter(400, seen.append)
    quiet.finish()  # nothing past the budget: nothing more
    assert len(seen) == 2


@pytest.mark.slow
def test_a_trial_whose_iteration_overshoots_its_budget_finishes(tmp_path, capsys):
    """QA (issue 52): Pendulum-v1's first PPO iteration (2,200 real steps) overshot a 400-step
    budget by more than an evaluation interval; ASHA's max_t then cut the trial before its
    summary.json."""
    pytest.importorskip("optuna")
    pytest.importorskip("ray.tune")
    (tmp_path / "space.yaml").write_text("gamma: {choice: [0.99]}\n")
    out = tmp_path / "out"
    space = str(tmp_path / "space.yaml")
    argv = ["tune", "--algo", "ppo", "--task", "Pendulum-v1", "--space", space, "--trials", "1",
            "--steps", "400", "--eval-every", "40", "--out", str(out)]  # fmt: skip
    assert main(argv) == 0
    with open(out / "trials.csv", newline="") as fh:
        (row,) = list(csv.DictReader(fh))
    assert int(row["real_steps"]) > 440 and row["stopped_early"] == "False"
    assert (out / row["folder"] / "summary.json").exists()
