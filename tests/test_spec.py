"""The experiments layer (issue 41): one run spec, one folder formula, study plans read from
data files, no long parameter lists, no long modules."""

import ast
from pathlib import Path

import pytest

from mbpge.experiments import studies
from mbpge.experiments.launch import EXPERIMENTS, plan
from mbpge.experiments.spec import RunSpec, plan_run, run_dir

ROOT = Path(__file__).resolve().parents[1]


def test_a_study_is_its_data_file(monkeypatch):
    assert set(EXPERIMENTS) == {"figure1", "figure2", "standard"} == set(studies.plans())
    standard = studies.load("standard")
    specs, _ = plan("standard")  # the file's seeds, steps, horizon and evaluation
    ours = {s.name for s in specs if not s.algo.startswith("sb3-")}
    assert ours == {f.get("label", f["algo"]) for f in standard["forms"]}
    assert {s.seed for s in specs} == set(range(standard["seeds"]))
    assert {(s.steps, s.horizon, s.eval_every) for s in specs} == {(100_000, 1000, 5000)}
    # a form added to the file is planned, the launcher unchanged
    extra = {**standard, "forms": [*standard["forms"], {"algo": "trpo", "tasks": ["Hopper"]}]}
    monkeypatch.setattr(studies, "load", lambda name: extra)
    specs, _ = plan("standard", 1, 1000, "/tmp/x")
    assert [s.task for s in specs if s.algo == "trpo"] == ["Hopper"]


def test_one_run_spec_and_one_folder_formula_for_every_caller():
    spec = RunSpec("mbpge", "Hopper", seed=3, steps=1000, out="/tmp/o", label="x",
                   overrides={"n_r": 4})  # fmt: skip
    assert spec.folder == run_dir("/tmp/o", "Hopper", "x", 3) == Path("/tmp/o/Hopper/x/seed3")
    assert RunSpec("ppo", "Hopper", seed=0, steps=10).folder == Path("runs/Hopper/ppo/seed0")
    assert plan_run(spec).steps == 1000 and plan_run(spec).record["seed"] == 3
    source = "\n".join(p.read_text() for p in (ROOT / "src").rglob("*.py"))
    assert source.count('f"seed{') == 1  # the formula, written once (run_dir)


def test_a_run_spec_takes_algo_and_task_by_position_and_the_rest_by_name():
    """Issue 51: ``RunSpec(algo, task, seed, steps)`` beside an older ``(..., steps, seed)``
    order was a trap; now a positional seed or steps is a TypeError, as is the older call of
    ``plan_run`` and ``train_run``."""
    from mbpge.experiments.training import train_run

    with pytest.raises(TypeError):
        RunSpec("ppo", "Hopper", 3, 1000)
    with pytest.raises(TypeError):
        plan_run("mbpge", "Hopper", 1000, 3)
    with pytest.raises(TypeError, match="takes a RunSpec"):
        plan_run("mbpge")
    with pytest.raises(TypeError):
        train_run("ppo", "Hopper", 1000, 3)
    assert RunSpec("ppo", "Hopper", seed=3, steps=1000).seed == 3
    from mbpge.experiments.tune import TuneSpec

    with pytest.raises(TypeError):
        TuneSpec("ppo", "Hopper", {"lr": {"uniform": [0.1, 0.2]}}, 2, 100, "out")


def public_functions(path: Path):
    for node in ast.walk(ast.parse(path.read_text())):
        function = isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef)
        if function and not node.name.startswith("_"):
            a = node.args
            names = [x.arg for x in (*a.posonlyargs, *a.args, *a.kwonlyargs)]
            names += ["*"] * (a.vararg is not None) + ["**"] * (a.kwarg is not None)
            yield node.name, [n for n in names if n not in ("self", "cls")]


def test_no_public_function_takes_more_than_8_parameters():
    long = [f"{p.relative_to(ROOT)}:{name} ({len(args)})"
            for p in (ROOT / "src").rglob("*.py") for name, args in public_functions(p)
            if len(args) > 8]  # fmt: skip
    assert long == []


def test_no_module_of_the_experiments_layer_is_over_400_lines():
    long = {p.name: n for p in (ROOT / "src" / "mbpge" / "experiments").rglob("*.py")
            if (n := len(p.read_text().splitlines())) > 400}  # fmt: skip
    assert long == {}
