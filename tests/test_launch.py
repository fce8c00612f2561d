from __future__ import annotations

import csv
import importlib.util

import pytest
import yaml

from conftest import TINY_MB, one_line
from mbpge.cli import main
from mbpge.config import ConfigError
from mbpge.running.launch import RunSpec, launch_local, launch_ray, study_runs
from mbpge.running.spec import run_config

TINY = {"t_min": 128, "hidden": [16], "n_epochs": 1}


def rows(folder):
    with open(folder / "progress.csv", newline="") as f:
        return [
            {k: v for k, v in r.items() if k != "wall_s" and not k.startswith("time_")}
            for r in csv.DictReader(f)
        ]


def tiny_specs(out):
    return [
        RunSpec("ppo", "Hopper", seed=seed, steps=300, out=str(out), label="ppo", overrides=TINY)
        for seed in (0, 1)
    ]


def test_the_figures_study_runs_are_every_method_on_every_task():
    specs, notes = study_runs("figure1", 2, 1000, "/tmp/x")
    assert {s.task for s in specs} == {"Hopper", "Walker2d", "HalfCheetah", "Swimmer"}
    assert {s.label for s in specs} >= {"ppo", "trpo", "mbpge", "mbpge-det"}
    assert len({(s.task, s.label, s.seed) for s in specs}) == len(specs)
    assert {s.algo for s in specs} == {"ppo", "trpo", "mbmpo", "mbpge", "mbpge-det"} and notes == []
    walker = [s for s in specs if s.task == "Walker2d" and s.label == "mbpge"]
    assert len(walker) == 2  # two seeds
    for s in walker:  # Walker2d MBPGE gets the paper's alpha = 0.8 when resolved
        assert run_config(s.algo, s.overrides, s.task, profile=s.profile)[1].alpha == 0.8
    specs2, _ = study_runs("figure2", 3, 1000, "/tmp/x")
    assert sorted({s.label for s in specs2}) == ["mbpge-alpha0.6", "mbpge-alpha0.8", "mbpge-alpha1"]
    with pytest.raises(ValueError, match="seeds"):
        study_runs("figure1", 0, 1000, "/tmp/x")
    with pytest.raises(ValueError, match="alpha"):
        study_runs("figure1", 1, 1000, "/tmp/x", overrides={"alpha": 2.0})
    paper, _ = study_runs("figure1", 1, 1000, "/tmp/x", tasks=("Swimmer",), profile="paper")
    assert {s.profile for s in paper} == {"paper"} and {s.profile for s in specs} == {"default"}
    with pytest.raises(ConfigError, match="unknown profile"):
        study_runs("figure2", 1, 1000, "/tmp/x", profile="fast")


@pytest.mark.slow
def test_local_pool_equals_sequential_and_skips_finished(tmp_path):
    seq = launch_local(tiny_specs(tmp_path / "seq"))
    pool = launch_local(tiny_specs(tmp_path / "pool"), workers=2)
    for a, b in zip(seq, pool, strict=True):
        assert rows(tmp_path / a) == rows(tmp_path / b)
    before = (tmp_path / seq[0] / "summary.json").read_text()
    launch_local(tiny_specs(tmp_path / "seq"))  # finished runs are skipped, not retrained
    assert (tmp_path / seq[0] / "summary.json").read_text() == before


@pytest.mark.slow
@pytest.mark.skipif(importlib.util.find_spec("ray") is None, reason="ray extra not installed")
def test_ray_launcher_writes_the_same_run_folders(tmp_path):
    import ray

    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        ray_folders = launch_ray(tiny_specs(tmp_path / "ray"))
    finally:
        ray.shutdown()
    local_folders = launch_local(tiny_specs(tmp_path / "local"))
    assert len(ray_folders) == 2
    for a, b in zip(ray_folders, local_folders, strict=True):
        assert rows(tmp_path / a) == rows(tmp_path / b)
        meta_a = yaml.safe_load((tmp_path / a / "config.yaml").read_text())
        meta_b = yaml.safe_load((tmp_path / b / "config.yaml").read_text())
        assert meta_a == meta_b
        assert (tmp_path / a / "summary.json").exists()


@pytest.mark.slow
def test_reproduce_cli_tiny(tmp_path, capsys):
    rc = main(
        [
            "reproduce",
            "figure2",
            "--seeds",
            "1",
            "--steps",
            "150",
            "--out",
            str(tmp_path),
            "--set",
            *TINY_MB,
        ]
    )
    assert rc == 0
    assert (tmp_path / "figure2.png").stat().st_size > 10_000
    text = (tmp_path / "figure2.md").read_text()
    assert "mbpge-alpha0.6" in text and "IQM" in text


@pytest.mark.parametrize(
    ("address", "why"),
    [("nonsense", "give the Ray head's HOST:PORT"), ("127.0.0.1:99999", "HOST:PORT"),
     ("127.0.0.1:1", "nothing accepts connections there")],
)  # fmt: skip
def test_a_bad_ray_address_is_one_line_before_ray_starts(tmp_path, capsys, address, why):
    """Issue 52 item 21: a malformed address was 22 lines of Ray; a dead one, minutes of Ray
    retrying (both now within seconds, nothing written)."""
    out = tmp_path / "o"
    args = ["reproduce", "figure1", "--launcher", "ray", "--address", address, "--seeds", "1",
            "--steps", "100", "--out", str(out)]  # fmt: skip
    assert main(args) == 2
    cap = capsys.readouterr()
    assert len(cap.err.strip().splitlines()) == 1 and why in cap.err and cap.out == ""
    assert not out.exists()


def test_a_seed_count_past_the_limit_is_refused_before_planning():
    """``reproduce --seeds 10000000`` planned ten million runs in silence (issue 52)."""
    with pytest.raises(ConfigError, match="an integer from 1 to 100"):
        study_runs("standard", seeds=10_000_000)
    assert len({s.seed for s in study_runs("figure1", seeds=100)[0]}) == 100


@pytest.mark.parametrize("option", ["--seeds", "--steps", "--horizon", "--workers"])
def test_reproduce_refuses_zero_instead_of_reading_it_as_not_given(tmp_path, capsys, option):
    out = tmp_path / "o"
    assert main(["reproduce", "standard", option, "0", "--out", str(out)]) == 2
    assert "0" in one_line(capsys) and not out.exists()


def test_a_studys_set_goes_to_the_methods_that_have_the_key():
    """QA (issue 52): ``reproduce figure1 --set`` could never run: every key was laid over
    every method, and no key is in all of PPO's, TRPO's and MBPGE's configs."""
    over = {"n_r": 5, "ppo": {"lr": 1e-4}, "lr": 3e-4}
    specs, notes = study_runs("figure1", 1, 1000, "/tmp/x", ("Hopper",), over)
    got = {s.name: s.overrides for s in specs}
    assert got["mbpge"] == got["mbpge-det"] == {"n_r": 5, "ppo": {"lr": 1e-4}}
    assert got["ppo"] == {"lr": 3e-4} and got["trpo"] == got["mbmpo"] == {}
    assert "--set lr applies to ppo only" in notes
    with pytest.raises(ConfigError, match="--set bogus: no method of this study has it"):
        study_runs("figure1", 1, 1000, "/tmp/x", ("Hopper",), {"bogus": 1})
    with pytest.raises(ConfigError, match="--tasks names Swimmer twice"):
        study_runs("figure1", 1, 1000, "/tmp/x", ("Swimmer", "Swimmer"))


def test_reproduce_into_a_file_says_only_the_error(tmp_path, capsys):
    (tmp_path / "ff").write_text("")
    assert main(["reproduce", "figure1", "--seeds", "1", "--out", str(tmp_path / "ff")]) == 2
    out = capsys.readouterr()
    assert out.out == "" and "is a file" in out.err
