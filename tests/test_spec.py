"""One run spec (:class:`RunSpec`), one folder formula (:func:`run_dir`), and the studies read
from their data files (issues 41, 51)."""

from pathlib import Path

import pytest

from mbpge.running import studies
from mbpge.running.launch import EXPERIMENTS, study_runs
from mbpge.running.spec import RunSpec, resolve_run, run_dir

ROOT = Path(__file__).resolve().parents[1]


def test_a_study_is_its_data_file(monkeypatch):
    assert set(EXPERIMENTS) == {"figure1", "figure2", "standard"} == set(studies.launchable())
    standard = studies.load("standard")
    specs, _ = study_runs("standard")  # the file's seeds, steps, horizon and evaluation
    ours = {s.name for s in specs if not s.algo.startswith("sb3-")}
    assert ours == {f.get("label", f["algo"]) for f in standard["forms"]}
    assert {s.seed for s in specs} == set(range(standard["seeds"]))
    assert {(s.steps, s.horizon, s.eval_every) for s in specs} == {(100_000, 1000, 5000)}
    # a form added to the file is planned, the launcher unchanged
    extra = {**standard, "forms": [*standard["forms"], {"algo": "trpo", "tasks": ["Hopper"]}]}
    monkeypatch.setattr(studies, "load", lambda name: extra)
    specs, _ = study_runs("standard", 1, 1000, "/tmp/x")
    assert [s.task for s in specs if s.algo == "trpo"] == ["Hopper"]


def test_one_run_spec_and_one_folder_formula_for_every_caller():
    spec = RunSpec("mbpge", "Hopper", seed=3, steps=1000, out="/tmp/o", label="x",
                   overrides={"n_r": 4})  # fmt: skip
    assert spec.folder == run_dir("/tmp/o", "Hopper", "x", 3) == Path("/tmp/o/Hopper/x/seed3")
    assert RunSpec("ppo", "Hopper", seed=0, steps=10).folder == Path("runs/Hopper/ppo/seed0")
    assert resolve_run(spec).steps == 1000 and resolve_run(spec).record["seed"] == 3
    # every caller's folder is run_dir's: a study's runs, ours and the peers'
    specs, _ = study_runs("standard", 2, 1000, "/tmp/x")
    assert {s.algo for s in specs} >= {"sb3-ppo", "sb3-sac", "mbpge"}
    for s in specs:
        assert (
            s.folder
            == run_dir("/tmp/x", s.task, s.name, s.seed)
            == Path(f"/tmp/x/{s.task}/{s.name}/seed{s.seed}")
        )


def test_a_run_spec_takes_algo_and_task_by_position_and_the_rest_by_name():
    """Issue 51: ``RunSpec(algo, task, seed, steps)`` beside an older ``(..., steps, seed)``
    order was a trap; now a positional seed or steps is a TypeError, as is the older call of
    ``resolve_run`` and ``train_run``."""
    from mbpge.running.training import train_run

    with pytest.raises(TypeError):
        RunSpec("ppo", "Hopper", 3, 1000)
    with pytest.raises(TypeError):
        resolve_run("mbpge", "Hopper", 1000, 3)
    with pytest.raises(TypeError, match="takes a RunSpec"):
        resolve_run("mbpge")
    with pytest.raises(TypeError):
        train_run("ppo", "Hopper", 1000, 3)
    assert RunSpec("ppo", "Hopper", seed=3, steps=1000).seed == 3
    from mbpge.workflows.tune import TuneSpec

    with pytest.raises(TypeError):
        TuneSpec("ppo", "Hopper", {"lr": {"uniform": [0.1, 0.2]}}, 2, 100, "out")


def test_a_run_builds_its_task_once(monkeypatch):
    """Issue 51: resolving a run built its task (an env) twice, once for the config and once
    for the record."""
    from mbpge.running import spec as spec_module

    calls = []
    real = spec_module.build_task
    monkeypatch.setattr(spec_module, "build_task", lambda *a: calls.append(a) or real(*a))
    resolved = resolve_run(RunSpec("mbpge", "Hopper", seed=0, steps=10))
    assert len(calls) == 1 and resolved.record["horizon"] == 200
