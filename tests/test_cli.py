from __future__ import annotations

import json
import shutil
import subprocess
import sys
import warnings

import numpy as np
import pytest
import torch
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import mbpge
from conftest import (
    FAULTY,
    RESULTS,
    TINY_MB,
    TINY_PPO,
    TINY_TRPO,
    faulty_folder,
    faulty_run,
    one_line,
    tiny_train,
)
from mbpge.cli import main, parse_set, read_config_file
from mbpge.config import ConfigError
from mbpge.reporting.loading import find_runs
from mbpge.reporting.tables import rliable_table, summary_table
from mbpge.running.spec import run_config


def test_parse_set_nested_yaml_values():
    assert parse_set(["alpha=0.8", "ppo.lr=1e-4", "model.hidden=[32, 32]"]) == {
        "alpha": 0.8,
        "ppo": {"lr": 1e-4},
        "model": {"hidden": [32, 32]},
    }
    assert parse_set(["model.max_steps=null", "model.bf16=auto"]) == {
        "model": {"max_steps": None, "bf16": "auto"}
    }
    for bad in (["alpha"], ["=1"], ["model..lr=1"]):
        with pytest.raises(ConfigError, match="key=value"):
            parse_set(bad)


@pytest.mark.parametrize(
    "algo,sets",
    [("ppo", TINY_PPO), ("trpo", TINY_TRPO), ("mbpge", TINY_MB), ("mbpge-det", TINY_MB)],
)
def test_train_every_algo_tiny(tmp_path, algo, sets):
    rc = main(
        [
            "train",
            "--algo",
            algo,
            "--steps",
            "200",
            "--seed",
            "1",
            "--out",
            str(tmp_path),
            "--no-progress",
            "--set",
            *sets,
        ]
    )
    assert rc == 0
    folder = tmp_path / "Hopper" / algo / "seed1"
    meta = yaml.safe_load((folder / "config.yaml").read_text())
    assert meta["algo"] == algo and meta["steps"] == 200
    summary = json.loads((folder / "summary.json").read_text())
    assert summary["real_steps"] >= 200
    assert (folder / "checkpoints" / "latest.pt").exists()
    if algo == "mbpge-det":
        assert meta["config"]["deterministic_model"] is True
    lines = (folder / "progress.csv").read_text().splitlines()
    assert len(lines) >= 2 and "return_real_mean" in lines[0]
    # provenance: the code's commit, versions, hardware and threads, in both files
    head = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True)
    prov = meta["provenance"]
    if head.returncode == 0:
        assert prov["commit"] == head.stdout.strip() and isinstance(prov["dirty"], bool)
    else:  # outside a git checkout the record says so rather than naming a commit
        assert prov["commit"] == "unknown"
    assert set(prov["versions"]) >= {"mbpge", "torch", "gymnasium", "mujoco"}
    assert prov["threads"] == 1 and prov["device"] == "cpu" and prov["hardware"]
    assert summary["provenance"] == prov
    if algo == "mbpge":  # 'auto' precision is resolved into the recorded config
        assert isinstance(meta["config"]["model"]["bf16"], bool)


@pytest.mark.slow
def test_plot_and_tables(tmp_path):
    for algo, sets in (("ppo", TINY_PPO), ("mbpge", TINY_MB)):
        for seed in (0, 1):
            assert (
                main(
                    [
                        "train",
                        "--algo",
                        algo,
                        "--steps",
                        "300",
                        "--seed",
                        str(seed),
                        "--out",
                        str(tmp_path),
                        "--no-progress",
                        "--set",
                        *sets,
                    ]
                )
                == 0
            )
    png, md = tmp_path / "c.png", tmp_path / "t.md"
    assert main(["plot", str(tmp_path), "--out", str(png), "--table", str(md)]) == 0
    assert png.stat().st_size > 10_000 and png.read_bytes()[:4] == b"\x89PNG"
    runs = find_runs([tmp_path])
    assert len(runs) == 4
    assert "| Hopper | mbpge | 2 |" in md.read_text()
    table = summary_table(runs, at=(100, 200))
    assert "| Hopper | ppo | 2 |" in table
    head = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True)
    if head.returncode == 0:  # the table names the commit that made the runs
        assert head.stdout.strip()[:7] in table.splitlines()[2]
    assert "P(algo > ppo)" in rliable_table(runs)


@pytest.mark.slow
def test_invalid_configs_fail_before_training(tmp_path, capsys):
    cases = [
        (["--algo", "mbpge", "--set", "alpha=1.5"], "alpha"),
        (["--algo", "mbpge", "--set", "alpha=2"], "MBPGEConfig.alpha = 2 is invalid"),
        (["--algo", "ppo", "--set", "target_kl=-1"], "target_kl"),
        (["--algo", "mbpge", "--set", "model.variance=full"], "variance"),
        (["--algo", "mbpge", "--set", "n_r=0"], "n_r"),
        (["--algo", "mbpge", "--set", "n_r=3", "n_min=5"], "n_min"),
        (["--algo", "ppo", "--set", "bogus=1"], "unknown PPOConfig keys"),
        (["--algo", "ppo", "--steps", "-5"], "steps"),
        (["--task", "Hoppper"], "unknown task"),
        (["--algo", "mbpge", "--set", "model.preset=huge"], "DynamicsConfig.preset"),
        (["--algo", "mbpge", "--set", "model.holdout_every=0"], "holdout_every"),
        (["--algo", "mbpge", "--set", "model.noise_var=-1"], "noise_var"),
        (["--algo", "mbpge", "--set", "model.ensemble_size=0"], "ensemble_size"),
        (["--algo", "mbpge", "--set", "model.bf16=maybe"], "bf16"),
        (["--algo", "mbmpo", "--set", "model.max_steps=0"], "max_steps"),
    ]
    if not torch.cuda.is_available():
        cases.append((["--device", "cuda"], "device"))
    for extra, msg in cases:
        assert main(["train", "--out", str(tmp_path), "--no-progress", *extra]) == 2
        assert msg in capsys.readouterr().err
    assert not any(tmp_path.iterdir())  # nothing was written


def test_config_command_prints_the_resolved_config(capsys, tmp_path):
    assert main(["config", "--algo", "mbpge", "--task", "Walker2d", "--set", "ppo.lr=1e-4"]) == 0
    out = yaml.safe_load(capsys.readouterr().out)
    cfg = out["config"]
    assert out["task"] == "Walker2d" and cfg["alpha"] == 0.8 and cfg["ppo"]["lr"] == 1e-4
    assert cfg["model"]["preset"] == "fast" and isinstance(cfg["model"]["bf16"], bool)
    assert main(["config", "--algo", "mbpge", "--set", "model.ensemble_size=0"]) == 2
    assert "ensemble_size" in capsys.readouterr().err
    assert not any(tmp_path.iterdir())


def test_walker_default_alpha():

    assert mbpge.MBPGE("Walker2d").config.alpha == 0.8  # the Python API agrees with the CLI
    assert mbpge.MBPGE("Hopper").config.alpha == 1.0
    _, cfg = run_config("mbpge", task="Walker2d")
    assert cfg.alpha == 0.8
    _, cfg = run_config("mbpge", {"alpha": 0.6}, task="Walker2d")
    assert cfg.alpha == 0.6


@pytest.mark.slow
def test_console_script_help():
    out = subprocess.run(
        [sys.executable, "-m", "mbpge.cli", "train", "--help"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    assert "--algo" in out and "mbpge-det" in out and "--profile {default,paper}" in out
    # every config key is listed with its default and the docstring of its dataclass field
    assert "alpha = 1.0: alpha in [0, 1]" in out
    assert "model.noise_var = 1e-05: sigma_epsilon^2" in out
    assert "inner_lr = 0.001" in out and "clip_eps = 0.2: epsilon of the clipped" in out


def test_evaluate_command(tmp_path, capsys):
    assert (
        main(
            [
                "train",
                "--algo",
                "ppo",
                "--steps",
                "200",
                "--out",
                str(tmp_path),
                "--no-progress",
                "--set",
                *TINY_PPO,
            ]
        )
        == 0
    )
    capsys.readouterr()
    assert main(["evaluate", str(tmp_path / "Hopper" / "ppo" / "seed0"), "--episodes", "2"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["real_steps"] >= 200 and "return_mean" in out
    assert main(["evaluate", str(tmp_path / "nope")]) == 2


@pytest.mark.parametrize(
    "argv",
    [
        ["reproduce", "figure1", "--tasks", "--out", "o"],
        ["confirm", "plan.yaml", "--labels", "--dry-run"],
        ["confirm", "plan.yaml", "--tasks"],
        ["confirm", "plan.yaml", "--seeds", "--dry-run"],
        ["train", "--set", "--steps", "10"],
        ["config", "--set"],
    ],
)
def test_every_list_option_refuses_an_empty_list(argv, capsys, tmp_path, monkeypatch):
    """An option that takes a list, given with no value, is a usage mistake (exit 2, one line),
    never read as 'not given' (issue 52: `--tasks` with nothing launched every task)."""
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as e:
        main(argv)
    assert e.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "expected at least one argument" in err[0]
    assert list(tmp_path.iterdir()) == []  # nothing written


@pytest.mark.parametrize("seed", ["99999999999999999999", "4294967296", "-1"])
@pytest.mark.parametrize("algo", ["ppo", "sb3-ppo"])
def test_a_seed_out_of_range_is_one_line_and_writes_nothing(seed, algo, tmp_path, capsys):
    """Every generator of a run (ours, NumPy's legacy seeding of the peers) takes 0..2**32-1:
    a seed outside is refused before the run folder exists (issue 52 item 13)."""
    argv = ["--algo", algo, "--seed", seed, "--steps", "10", "--out", str(tmp_path)]
    if algo.startswith("sb3-"):
        pytest.importorskip("stable_baselines3")
        argv += ["--eval-every", "5"]
    assert main(["train", *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "from 0 to 4294967295" in err[0]
    assert list(tmp_path.iterdir()) == []


def test_plot_and_diagnose_check_where_they_write_before_any_work(tmp_path, capsys):
    """A --table in a missing folder, or an --out whose .md is a folder, is refused in one line
    before anything is written (issue 52 item 20: the PNG was written first)."""
    (tmp_path / "runs").mkdir()
    out = tmp_path / "c.png"
    table = str(tmp_path / "no" / "t.md")
    argv = ["plot", str(tmp_path / "runs"), "--out", str(out), "--table", table]
    assert main(argv) == 2
    assert "no folder" in capsys.readouterr().err and not out.exists()
    (tmp_path / "X.md").mkdir()
    assert main(["diagnose", str(tmp_path / "runs"), "--logs", "--out", str(tmp_path / "X")]) == 2
    assert "is a folder" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["X.md", "runs"]


def test_evaluate_refuses_a_checkpoint_made_by_another_run(tmp_path, capsys):
    """Seed 1's checkpoints copied into seed 0's folder are not reported as seed 0's agent
    (issue 52 item 9), as --resume refuses them."""
    import shutil

    base = ["train", "--algo", "ppo", "--steps", "200", "--out", str(tmp_path), "--no-progress"]
    for seed in ("0", "1"):
        assert main([*base, "--seed", seed, "--set", *TINY_PPO]) == 0
    runs = tmp_path / "Hopper" / "ppo"
    shutil.rmtree(runs / "seed0" / "checkpoints")
    shutil.copytree(runs / "seed1" / "checkpoints", runs / "seed0" / "checkpoints")
    capsys.readouterr()
    assert main(["evaluate", str(runs / "seed0"), "--episodes", "1"]) == 2
    err = capsys.readouterr().err
    assert "made by another run (seed: 1 vs 0" in err and len(err.strip().splitlines()) == 1
    assert main(["evaluate", str(runs / "seed1"), "--episodes", "1"]) == 0


def test_evaluate_reads_a_named_variant_s_run_and_refuses_another_config_s_agent(tmp_path, capsys):
    """A variant's folder holds its algorithm's agent (it was refused: 'mbpge' vs
    'mbpge-plus'); checkpoints of a run with another config (t_min) are refused, as --resume
    refuses them (the QA probe of issue 52)."""
    import shutil

    base = ["train", "--steps", "200", "--out", str(tmp_path), "--no-progress"]
    assert main([*base, "--algo", "mbpge-plus", "--set", *TINY_MB]) == 0
    assert main(["evaluate", str(tmp_path / "Hopper" / "mbpge-plus" / "seed0"),
                 "--episodes", "1"]) == 0  # fmt: skip
    assert main([*base, "--algo", "ppo", "--set", *TINY_PPO]) == 0
    other = tmp_path / "other"
    sets = [s for s in TINY_PPO if not s.startswith("t_min=")] + ["t_min=96"]  # each key once
    assert main([*base[:-2], str(other), "--no-progress", "--algo", "ppo", "--set", *sets]) == 0
    mine = tmp_path / "Hopper" / "ppo" / "seed0"
    shutil.rmtree(mine / "checkpoints")
    shutil.copytree(other / "Hopper" / "ppo" / "seed0" / "checkpoints", mine / "checkpoints")
    capsys.readouterr()
    assert main(["evaluate", str(mine), "--episodes", "1"]) == 2
    assert "made by another run (config.t_min" in capsys.readouterr().err


def test_no_report_writes_into_a_run_folder_nor_over_its_own_figure(tmp_path, capsys):
    """``plot --table RUN/progress.csv`` replaced the run's log with markdown (exit 0), and
    ``--table`` equal to ``--out`` left a text file named .png (the QA probe of issue 52)."""
    import shutil

    run = tmp_path / "r" / "seed0"
    shutil.copytree(RESULTS / "beyond" / "standard" / "runs" / "Hopper" / "ppo" / "seed0", run)
    before = {p.name: p.read_bytes() for p in run.iterdir() if p.is_file()}
    for args, says in (
        (["--out", str(tmp_path / "c.png"), "--table", str(run / "progress.csv")],
         "inside the run folder"),
        (["--out", str(run / "c.png")], "inside the run folder"),
        (["--out", str(tmp_path / "c.png"), "--table", str(tmp_path / "c.png")],
         "is --out's file"),
        (["--evaluations", "--out", str(run)], "is a run folder"),
    ):  # fmt: skip
        assert main(["plot", str(run), *args]) == 2
        assert says in capsys.readouterr().err
    assert {p.name: p.read_bytes() for p in run.iterdir() if p.is_file()} == before
    assert not (tmp_path / "c.png").exists()


@pytest.mark.parametrize("seed", ["-1", "4294967296"])
def test_diagnose_and_tune_refuse_a_seed_out_of_range_before_any_work(tmp_path, capsys, seed):
    run = RESULTS / "beyond" / "standard" / "runs" / "Hopper" / "ppo" / "seed0"
    assert main(["diagnose", str(run), "--seed", seed, "--out", str(tmp_path / "d")]) == 2
    assert "an integer from 0 to 4294967295" in capsys.readouterr().err
    (tmp_path / "s.yaml").write_text("lr: {uniform: [0.0001, 0.001]}\n")
    assert main(["tune", "--algo", "ppo", "--task", "Hopper", "--space", str(tmp_path / "s.yaml"),
                 "--trials", "2", "--steps", "300", "--out", str(tmp_path / "t"),
                 "--seed", seed]) == 2  # fmt: skip
    assert "an integer from 0 to 4294967295" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.yaml"]


@pytest.mark.parametrize(
    "argv",
    [["train", "--out", ""], ["train", "--config", ""], ["config", "--config", " "],
     ["plot", "", "--out", "x.png"], ["plot", "r", "--evaluations", "--out", ""],
     ["diagnose", "r", "--out", ""], ["reproduce", "figure1", "--out", ""], ["evaluate", ""],
     ["confirm", ""], ["tune", "--algo", "ppo", "--task", "Hopper", "--space", "", "--trials",
                       "1", "--steps", "10"]],
)  # fmt: skip
def test_an_empty_path_is_a_mistake_not_here(argv, tmp_path, capsys, monkeypatch):
    """``--out ''`` trained into the current folder, ``--config ''`` ran the defaults (the QA
    probe of issue 52): every path option refuses an empty value."""
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as e:
        main(argv)
    assert e.value.code == 2 and "an empty path" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    ("argv", "says"),
    [(["plot", "r", "--evaluations", "--out", "o", "--table", "t.md"], "leave them out"),
     (["plot", "r", "--evaluations", "--out", "o", "--at", "5000"], "leave them out"),
     (["plot", "r", "--evaluations", "--out", "o", "--window", "3"], "leave them out"),
     (["plot", "r", "--evaluations", "--out", "o", "--label-by", "alpha"], "leave them out"),
     (["reproduce", "figure1", "--address", "auto", "--out", "o"], "with --launcher ray"),
     (["diagnose", "r", "--logs", "--episodes", "3", "--out", "d"], "(leave them out)"),
     (["train", "--threads", "100000", "--out", "o"], "from 1 to 1024"),
     (["train", "--eval-every", "5000", "--steps", "300", "--out", "o"], "never evaluate"),
     (["train", "--steps", "99999999999999999999", "--out", "o"], "from 1 to 1e+12")],
)  # fmt: skip
def test_an_option_its_command_would_ignore_is_refused(argv, says, tmp_path, capsys,
                                                      monkeypatch):  # fmt: skip
    monkeypatch.chdir(tmp_path)
    (tmp_path / "r").mkdir()
    assert main(argv) == 2
    assert says in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r"]


def test_evaluate_names_a_missing_folder_and_a_peer_run_for_what_they_are(tmp_path, capsys):
    """Issue 52 item 21: both were "has no checkpoint"."""
    peer = RESULTS / "beyond" / "standard" / "runs" / "Hopper" / "sb3-ppo" / "seed0"
    peer_says = "is a run of an SB3 peer (sb3-ppo): it keeps no mbpge checkpoint"
    for run, says in ((tmp_path / "nope", "no such run folder"), (peer, peer_says)):
        assert main(["evaluate", str(run)]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and says in err[0]


def test_a_horizon_past_the_limit_is_one_line_and_writes_nothing(tmp_path, capsys):
    huge = str(10**20)
    assert main(["train", "--algo", "mbpge", "--horizon", huge, "--out", str(tmp_path / "o")]) == 2
    assert "horizon must be an integer from 1 to 2147483647" in one_line(capsys)
    assert not (tmp_path / "o").exists()


def test_evaluate_of_a_run_whose_module_cannot_be_imported_is_one_line(tmp_path, capsys):
    mod = tmp_path / "mod"
    mod.mkdir()
    (mod / "careful_env_mod.py").write_text(
        "import gymnasium as gym\n"
        "if 'CarefulMod-v0' not in gym.registry:\n"
        "    gym.register('CarefulMod-v0', entry_point="
        "'gymnasium.envs.mujoco.inverted_pendulum_v5:InvertedPendulumEnv', max_episode_steps=50)\n"
    )
    sys.path.insert(0, str(mod))
    try:
        assert main(tiny_train(tmp_path / "o", task="careful_env_mod:CarefulMod-v0")) == 0
    finally:
        sys.path.remove(str(mod))
        sys.modules.pop("careful_env_mod", None)
    shutil.rmtree(mod)
    capsys.readouterr()
    run = tmp_path / "o" / "careful_env_mod:CarefulMod-v0" / "ppo" / "seed0"
    assert main(["evaluate", str(run)]) == 2
    assert "importing module 'careful_env_mod' failed" in one_line(capsys)


@pytest.mark.parametrize("bad", [["--horizon", "abc"], ["--eval-every", "2e3"]])
def test_a_type_error_of_an_option_is_one_line(capsys, bad):
    with pytest.raises(SystemExit) as e:
        main(["train", *bad])
    assert e.value.code == 2
    assert "invalid int value" in one_line(capsys)


def test_failures_leave_no_folder_behind(tmp_path, capsys):
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main(["plot", str(empty), "--evaluations", "--out", str(tmp_path / "rep")]) == 2
    assert not (tmp_path / "rep").exists()
    assert main(tiny_train(tmp_path / "o", "--label", "x" * 300)) == 2
    assert "at most 255 bytes" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_an_infinite_or_nan_setting_is_refused(capsys):
    for value in (".inf", "-.inf", ".nan", "1e999"):
        assert main(["config", "--algo", "ppo", "--set", f"lr={value}"]) == 2
        assert "lr" in capsys.readouterr().err
    with pytest.raises(ConfigError, match="state_bound_factor"):
        run_config("mbpge", {"state_bound_factor": float("inf")})


def test_config_file_numbers_parse_as_set_does(tmp_path, capsys):
    f = tmp_path / "o.yaml"
    f.write_text("ppo: {lr: 1e-4, t_min: 1_000}\nn_r: 5\n")
    assert main(["config", "--algo", "mbpge", "--config", str(f)]) == 0
    cfg = yaml.safe_load(capsys.readouterr().out)["config"]
    assert cfg["ppo"]["lr"] == 1e-4 and cfg["ppo"]["t_min"] == 1000 and cfg["n_r"] == 5
    assert read_config_file(str(f)) == parse_set(["ppo.lr=1e-4", "ppo.t_min=1_000", "n_r=5"])


def test_a_label_cannot_leave_out(tmp_path, capsys):
    for label in ("../../../x", "a/b", "..", ""):
        assert main(faulty_run(tmp_path / "o", 300, "--label", label)) == 2
        assert "--label" in capsys.readouterr().err
    assert not any(tmp_path.rglob("x")) and not (tmp_path / "o").exists()


def test_plot_writes_the_path_it_prints(tmp_path, reference, capsys):
    assert main(["plot", str(reference["out"]), "--out", str(tmp_path / "curves")]) == 2
    assert main(["plot", str(reference["out"]), "--out", str(tmp_path)]) == 2
    assert ".png" in capsys.readouterr().err
    with warnings.catch_warnings(record=True) as seen:  # and no dependency's FutureWarning
        warnings.simplefilter("always")
        assert main(["plot", str(reference["out"]), "--out", str(tmp_path / "c.png")]) == 0
    assert (tmp_path / "c.png").is_file()
    assert not [w for w in seen if issubclass(w.category, FutureWarning)]


def test_evaluate_falls_back_without_saying_resuming(reference, tmp_path, caplog, capsys):
    shutil.copytree(reference["out"], tmp_path / "r", dirs_exist_ok=True)
    folder = faulty_folder(tmp_path / "r")
    (folder / "checkpoints" / "latest.pt").write_bytes(b"damaged")
    assert main(["evaluate", str(folder), "--episodes", "1"]) == 0
    msgs = [r.getMessage() for r in caplog.records if "previous.pt" in r.getMessage()]
    assert msgs and not any("resuming" in m for m in msgs)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.text(max_size=12))
def test_any_set_value_parses_or_is_one_config_error(value):
    try:
        out = parse_set([f"ppo.lr={value}"])
    except ConfigError:
        return
    assert set(out) == {"ppo"} and set(out["ppo"]) == {"lr"}
    try:
        cls, config = run_config("mbpge", out)
    except ConfigError:
        return
    lr = config.ppo.lr
    assert isinstance(lr, int | float) and np.isfinite(lr) and lr > 0


@settings(deadline=None)
@given(st.floats(min_value=1e-12, max_value=1e6, allow_nan=False))
def test_a_number_parses_to_what_was_written(x):
    assert parse_set([f"ppo.lr={x!r}"]) == {"ppo": {"lr": x}}
    assert parse_set([f"ppo.lr={x:e}"]) == {"ppo": {"lr": float(f"{x:e}")}}


def test_two_set_flags_add_up(capsys):
    """``--set a=1 --set b=2`` is both, not the last one alone."""
    assert main(["config", "--algo", "ppo", "--set", "lr=1e-4", "--set", "t_min=128"]) == 0
    cfg = yaml.safe_load(capsys.readouterr().out)["config"]
    assert cfg["lr"] == 1e-4 and cfg["t_min"] == 128


def test_plot_names_a_run_it_skips_for_having_no_rows(tmp_path, reference, caplog):
    shutil.copytree(reference["out"], tmp_path / "r", dirs_exist_ok=True)
    progress = faulty_folder(tmp_path / "r") / "progress.csv"
    progress.write_text(progress.read_text().split("\n")[0] + "\n")  # header only
    assert main(["plot", str(tmp_path / "r"), "--out", str(tmp_path / "c.png")]) == 2
    assert any("no rows" in r.getMessage() and FAULTY in r.getMessage() for r in caplog.records)


def test_a_label_with_a_newline_or_a_control_character_is_refused(tmp_path, capsys):
    """QA (issue 52): ``--label $'x\\ny'`` made a folder whose name broke the reports'
    markdown rows."""
    for label in ("x\ny", "tab\there", "bell\x07"):
        assert main(tiny_train(tmp_path / "o", "--label", label)) == 2
        assert "is not a folder name" in one_line(capsys)
    # shown as typed: a backslash once (it was doubled, the third QA pass), a newline escaped
    for label, shown in (("a\\b", "'a\\b'"), ("x\ny", "'x\\ny'"), ("a/b", "'a/b'"),
                         (" a ", "' a '")):  # fmt: skip  # spaces at an end: invisible in reports
        assert main(tiny_train(tmp_path / "o", "--label", label)) == 2
        assert one_line(capsys).startswith(f"error: --label {shown} is not a folder name")
    assert not (tmp_path / "o").exists()
    # bytes that are not UTF-8 (the fourth QA pass: a traceback, after train had written its
    # folder; diagnose and tune wrote or started Ray first), in any argument of any command
    for argv in (tiny_train(tmp_path / "o", "--label", "a\udcff/b"),
                 tiny_train(str(tmp_path / "o\udcff")),
                 ["diagnose", str(tmp_path), "--out", str(tmp_path / "d\udcff")],
                 ["tune", "--algo", "ppo", "--space", "s.yaml", "--out", "t\udcff"]):  # fmt: skip
        assert main(argv) == 2
        assert one_line(capsys).startswith("error: the argument b'")
    assert list(tmp_path.iterdir()) == []
    # from Python (no argv), a label the shell could not give is refused by the spec itself
    from mbpge.running.spec import check_label

    with pytest.raises(ConfigError, match=r"--label b'a\\xff/b' is not a folder name"):
        check_label("a\udcff/b")


def test_plot_refuses_a_path_that_is_not_a_folder_and_a_label_by_key_no_run_has(tmp_path, capsys):
    """QA (issue 52): ``plot RUNS afile`` left the file out silently; ``--label-by nosuch``
    changed nothing and said nothing."""
    runs = RESULTS / "beyond" / "standard" / "runs" / "Hopper" / "ppo"
    (tmp_path / "afile").write_text("")
    for extra, says in (
        ([str(tmp_path / "afile")], "afile is not a folder"),
        (["--label-by", "nosuch"], "--label-by 'nosuch': no run's config"),
    ):
        argv = ["plot", str(runs), *extra, "--out", str(tmp_path / "c.png")]
        assert main(argv) == 2
        assert says in one_line(capsys)
    assert not (tmp_path / "c.png").exists()
    assert main(["plot", str(runs), "--label-by", "lr", "--out", str(tmp_path / "c.png")]) == 0


def test_a_refused_first_checkpoint_says_there_is_none_to_resume_from(tmp_path):
    from mbpge.cli import kept_checkpoint

    ckpt = tmp_path / "run" / "checkpoints" / "latest.pt"
    assert "no complete checkpoint yet" in kept_checkpoint(str(ckpt))
    ckpt.parent.mkdir(parents=True)
    ckpt.write_bytes(b"x")
    assert "last complete checkpoint is kept" in kept_checkpoint(str(ckpt))
    assert "last complete checkpoint is kept" in kept_checkpoint(str(tmp_path / "run" / "p.csv"))
    assert "if it had one" in kept_checkpoint(None)


def test_an_empty_video_path_is_refused(tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        main(["evaluate", str(tmp_path), "--video", ""])
    assert e.value.code == 2 and "--video" in capsys.readouterr().err


def test_a_set_key_given_twice_is_refused_as_in_a_config_file(capsys):
    """QA (issue 52): ``--set lr=1e-3 lr=2e-3`` kept the last; ``--config`` refuses a key
    twice."""
    assert main(["config", "--algo", "ppo", "--set", "lr=1e-3", "lr=2e-3"]) == 2
    assert "--set gives lr and lr, the same key twice" in one_line(capsys)
    assert main(["config", "--algo", "ppo", "--set", "lr=1e-3", "--set", "lr=2e-3"]) == 2
    assert "the same key twice" in one_line(capsys)  # across two --set flags too
    # spelled two ways: dotted, and as a section (the third QA pass)
    assert main(["config", "--algo", "mbpge", "--set", "ppo.lr=1e-3", "ppo={lr: 2e-3}"]) == 2
    assert "--set gives ppo and ppo.lr, the same key twice" in one_line(capsys)


def test_a_count_setting_past_2_31_or_a_number_past_float_is_refused_before_any_write(
    tmp_path, capsys
):
    """The fifth QA pass: model.max_epochs = 1e12 passed the config and was refused by the fit
    after the run folder was written, naming 'epochs'; a 401-digit noise_var was an
    OverflowError deep in the model (and `mbpge config` printed it)."""
    for key in ("model.max_epochs=1000000000000", f"model.noise_var={10**400}"):
        assert main(["config", "--algo", "mbpge", "--task", "Hopper", "--set", key]) == 2
        assert f"DynamicsConfig.{key.split('.')[1].split('=')[0]} = " in one_line(capsys)
        argv = ["train", "--algo", "mbpge", "--task", "Hopper", "--steps", "200", "--set", key]
        assert main([*argv, "--out", str(tmp_path / "o"), "--no-progress"]) == 2
        assert "is invalid; allowed" in one_line(capsys)
    assert not (tmp_path / "o").exists()


def test_plot_refuses_a_mark_past_the_step_limit_before_writing(tmp_path, capsys):
    runs = RESULTS / "beyond" / "standard" / "runs" / "Hopper" / "ppo"
    argv = ["plot", str(runs), "--at", "99999999999999999999999", "--out", str(tmp_path / "x.png")]
    assert main(argv) == 2
    assert "--at takes real-step counts from 1 to" in one_line(capsys)
    assert not (tmp_path / "x.png").exists()
    # a step given twice made two equal columns (the third QA pass)
    argv = ["plot", str(runs), "--at", "400", "800", "400", "--out", str(tmp_path / "x.png")]
    assert main(argv) == 2
    assert "--at names 400 twice; give each step once" in one_line(capsys)
    assert not (tmp_path / "x.png").exists()
