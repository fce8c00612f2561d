"""Plans before runs (experiments.plans): a confirmation's runs match its committed plan and
were made after it; the check fails on a run made before its plan or off the plan."""

import subprocess
from pathlib import Path

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from conftest import RESULTS
from mbpge.workflows.confirm import PlanError, check_plan, planned_runs, read_plan

REPO = Path(__file__).resolve().parents[1]
PLAN = {
    "study": "a hand-made confirmation",
    "compared": [
        {"label": "mbpge-x", "algo": "mbpge-plus-nr5", "set": {"ppo.target_kl": 0.05}},
        {"label": "sb3-sac", "algo": "sb3-sac"},
    ],
    "tasks": ["Hopper"],
    "horizon": 1000,
    "steps": 100000,
    "eval_every": 5000,
    "seeds": [20, 21],
    "screen_seeds": [10],
    "marks": [50000, 100000],
    "statistics": "IQM, stratified bootstrap",
    "goals": [{"name": "floor", "reading": "IQM at 100k >= 2320"}],
    "runs": "runs",
}


def git(repo: Path, *args: str) -> str:
    env = {"GIT_AUTHOR_NAME": "t", "GIT_AUTHOR_EMAIL": "t@t", "GIT_COMMITTER_NAME": "t",
           "GIT_COMMITTER_EMAIL": "t@t", "PATH": "/usr/bin:/bin"}  # fmt: skip
    out = subprocess.run(["git", "-C", str(repo), *args], env=env, check=True,
                         capture_output=True, text=True)  # fmt: skip
    return out.stdout.strip()


def commit_all(repo: Path, message: str) -> str:
    git(repo, "add", "-A")
    git(repo, "commit", "-q", "-m", message)
    return git(repo, "rev-parse", "HEAD")


def write_run(study: Path, name: str, seed: int, commit: str, **changes) -> None:
    label = name
    algo = next(e["algo"] for e in PLAN["compared"] if e["label"] == label)
    folder = study / "runs" / "Hopper" / label / f"seed{seed}"
    record = {"algo": algo, "label": label, "task": "Hopper", "seed": seed, "horizon": 1000,
              "steps": 100000, "eval_every": 5000, "config": {"ppo": {"target_kl": 0.05}},
              "provenance": {"commit": commit, "dirty": False}}  # fmt: skip
    record.update(changes)
    folder.mkdir(parents=True)
    (folder / "config.yaml").write_text(yaml.safe_dump(record))


@pytest.fixture
def study(tmp_path):
    git(tmp_path, "init", "-q")
    (tmp_path / "README.md").write_text("a study\n")
    before = commit_all(tmp_path, "before the plan")
    (tmp_path / "plan.yaml").write_text(yaml.safe_dump(PLAN))
    after = commit_all(tmp_path, "the plan")
    return tmp_path, before, after


def test_runs_made_after_their_plan_and_on_it_pass(study):
    folder, _, after = study
    write_run(folder, "mbpge-x", 20, after)
    write_run(folder, "sb3-sac", 21, after)
    commit_all(folder, "runs")
    assert check_plan(folder / "plan.yaml") == []
    assert len(planned_runs(read_plan(folder / "plan.yaml"))) == 4  # 2 methods x 1 task x 2 seeds


def test_a_run_made_before_its_plan_fails_the_check(study):
    folder, before, _ = study
    write_run(folder, "mbpge-x", 20, before)
    problems = check_plan(folder / "plan.yaml")
    assert len(problems) == 1 and "does not follow the plan's commit" in problems[0]


def test_runs_off_the_plan_fail_the_check(study):
    folder, _, after = study
    write_run(folder, "mbpge-x", 10, after)  # a screen seed
    write_run(folder, "sb3-sac", 20, after, steps=50000)
    write_run(folder, "mbpge-x", 21, after, config={"ppo": {"target_kl": None}})
    write_run(folder, "sb3-sac", 21, after, **{"label": "sb3-ppo", "algo": "sb3-ppo"})
    text = "\n".join(check_plan(folder / "plan.yaml"))
    assert "seed 10 is not a planned seed" in text
    assert "steps 50000, planned 100000" in text
    assert "ppo.target_kl = None, planned 0.05" in text
    assert "label 'sb3-ppo' is not in the plan" in text


def test_a_plan_must_be_committed_and_keep_its_seeds_apart(tmp_path):
    git(tmp_path, "init", "-q")
    (tmp_path / "plan.yaml").write_text(yaml.safe_dump(PLAN))
    with pytest.raises(PlanError, match="not committed"):
        check_plan(tmp_path / "plan.yaml")
    for seeds, why in (([10, 20], "both screen and plan seeds"), ([100], "reserved")):
        (tmp_path / "plan.yaml").write_text(yaml.safe_dump({**PLAN, "seeds": seeds}))
        with pytest.raises(PlanError, match=why):
            read_plan(tmp_path / "plan.yaml")
    (tmp_path / "plan.yaml").write_text(yaml.safe_dump({"study": "x"}))
    with pytest.raises(PlanError, match="missing compared"):
        read_plan(tmp_path / "plan.yaml")


IN_PROGRESS: set[str] = set()
"""Committed plans whose runs are still coming (results/<study>/confirm), by folder; every
other plan must be carried out whole."""


def test_every_committed_plan_is_kept_by_its_runs():
    """Each committed plan: no run off it or made before it, and every planned run finished
    (issue 51: a missing run passed)."""
    from mbpge.workflows.confirm import unfinished_runs

    if not (REPO / ".git").exists():
        pytest.skip("not a git checkout: commits cannot be compared")
    plans = sorted(RESULTS.glob("**/plan.yaml"))
    assert len(plans) >= 3
    for plan in plans:
        assert check_plan(plan) == [], plan
        if str(plan.parent.relative_to(REPO)) not in IN_PROGRESS:
            assert unfinished_runs(plan) == [], plan


def test_a_planned_run_that_is_missing_or_unfinished_is_named(study):
    from mbpge.workflows.confirm import unfinished_runs

    folder, _, after = study
    write_run(folder, "mbpge-x", 20, after)
    (folder / "runs" / "Hopper" / "mbpge-x" / "seed20" / "summary.json").write_text("{}")
    write_run(folder, "sb3-sac", 20, after)  # started, not finished
    assert unfinished_runs(folder / "plan.yaml") == [
        "Hopper sb3-sac seed 20", "Hopper mbpge-x seed 21", "Hopper sb3-sac seed 21"
    ]  # fmt: skip


def test_plan_specs_are_the_planned_runs_in_batches_and_refuse_what_is_not_planned(study):
    from mbpge.workflows.confirm import plan_specs

    folder, _, _ = study
    specs = plan_specs(folder / "plan.yaml")
    assert [(s.name, s.seed) for s in specs] == [  # per task and seed, the plan's methods
        ("mbpge-x", 20), ("sb3-sac", 20), ("mbpge-x", 21), ("sb3-sac", 21)]  # fmt: skip
    first = specs[0]
    assert first.overrides == {"ppo": {"target_kl": 0.05}} and first.algo == "mbpge-plus-nr5"
    assert (first.steps, first.horizon, first.eval_every) == (100000, 1000, 5000)
    assert first.folder == folder / "runs" / "Hopper" / "mbpge-x" / "seed20"
    assert [s.seed for s in plan_specs(folder / "plan.yaml", ["sb3-sac"], None, [21])] == [21]
    for asked, why in (((["x"], None, None), "labels"), ((None, ["Ant"], None), "tasks"),
                       ((None, None, [10]), "seeds")):  # fmt: skip
        with pytest.raises(PlanError, match=f"{why} .* not in the plan; allowed"):
            plan_specs(folder / "plan.yaml", *asked)


@pytest.mark.slow
def test_mbpge_confirm_runs_a_committed_plan_once_and_refuses_an_uncommitted_one(study, capsys):
    from mbpge.cli import main

    folder, _, _ = study
    tiny = {**PLAN, "compared": [{"label": "ppo-tiny", "algo": "ppo", "set": {"n_epochs": 1}}],
            "horizon": 50, "steps": 300, "eval_every": 150, "seeds": [20],
            "marks": [150, 300]}  # fmt: skip
    (folder / "plan.yaml").write_text(yaml.safe_dump(tiny))
    assert main(["confirm", str(folder / "plan.yaml")]) == 2  # changed since its commit
    assert "commit the plan before its runs" in capsys.readouterr().err
    commit_all(folder, "the tiny plan")
    assert main(["confirm", str(folder / "plan.yaml"), "--dry-run"]) == 0
    assert "1 planned runs, 0 finished, 1 to run" in capsys.readouterr().out
    assert main(["confirm", str(folder / "plan.yaml")]) == 0
    run = folder / "runs" / "Hopper" / "ppo-tiny" / "seed20"
    record = yaml.safe_load((run / "config.yaml").read_text())
    assert (run / "summary.json").exists() and record["config"]["n_epochs"] == 1
    assert main(["confirm", str(folder / "plan.yaml")]) == 0  # finished: nothing runs again
    assert "1 planned runs, 1 finished, 0 to run" in capsys.readouterr().out
    assert main(["confirm", str(folder / "plan.yaml"), "--seeds", "10"]) == 2


def test_issue_39_goal_over_the_tasks_is_read_once_the_tasks_read_decide_it():
    """goals.py reads "on every task" / "on 2 of 3" as met or not met only when the tasks
    read settle it, whatever the unread tasks would give."""
    import importlib.util

    path = RESULTS / "beyond/model_use/confirm/goals.py"
    spec = importlib.util.spec_from_file_location("issue39_goals", path)
    goals = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(goals)
    unread = "not read (1/5 seeds)"
    assert goals.overall(["not met", unread, unread], 3).startswith("not met")
    assert goals.overall(["not met", unread, unread], 2).startswith("not read (1 of 3")
    assert goals.overall(["not met", "not met", unread], 2).startswith("not met")
    assert goals.overall(["met", "met", unread], 2).startswith("met")
    assert goals.overall(["met", "met", unread], 3).startswith("not read (2 of 3")
    assert goals.overall(["met", "met", "not met"], 3).startswith("not met")


def test_a_method_may_run_on_a_subset_of_the_plans_seeds(tmp_path):
    """A costly peer re-run beside one seed only: planned there alone; a run on another seed is
    off the plan; a seed outside the plan's is refused before anything runs."""
    from mbpge.workflows.confirm import off_plan, plan_specs

    plan = {**PLAN, "compared": [PLAN["compared"][0], {**PLAN["compared"][1], "seeds": [21]}]}
    assert planned_runs(plan) == [("mbpge-x", "Hopper", 20), ("mbpge-x", "Hopper", 21),
                                  ("sb3-sac", "Hopper", 21)]  # fmt: skip
    (tmp_path / "plan.yaml").write_text(yaml.safe_dump(plan))
    specs = plan_specs(tmp_path / "plan.yaml")
    assert [(s.name, s.seed) for s in specs] == [("mbpge-x", 20), ("mbpge-x", 21), ("sb3-sac", 21)]
    record = {"algo": "sb3-sac", "label": "sb3-sac", "task": "Hopper", "seed": 20,
              "horizon": 1000, "steps": 100000, "eval_every": 5000}  # fmt: skip
    assert off_plan(record, plan) == ["seed 20 is not a planned seed [21]"]
    assert off_plan({**record, "seed": 21}, plan) == []
    bad = {**plan, "compared": [{**PLAN["compared"][1], "seeds": [22]}]}
    (tmp_path / "plan.yaml").write_text(yaml.safe_dump(bad))
    with pytest.raises(PlanError, match="not the plan's seeds"):
        read_plan(tmp_path / "plan.yaml")


@pytest.mark.parametrize(
    ("change", "why"),
    [
        ({"compared": [PLAN["compared"][0], {"label": "mbpge-x", "algo": "ppo"}]},
         "label 'mbpge-x' twice"),
        ({"seeds": ["thirty"]}, "seeds = \\['thirty'\\]; allowed: a non-empty list, each an"),
        ({"seeds": [20, 20]}, "lists \\[20\\] more than once"),
        ({"seeds": [-1]}, "an integer from 0 to 4294967295"),
        ({"steps": 0}, r"steps = 0; allowed: an integer from 1 to 1e\+12"),
        ({"horizon": "long"}, "horizon = 'long'"),
        ({"eval_every": 0}, "eval_every = 0"),
        ({"compared": [{"algo": "ppo"}]}, "a mapping with label, algo"),
        ({"tasks": "Hopper"}, "tasks = 'Hopper'; allowed: a non-empty list of task names"),
        ({"marks": [0]}, r"marks = \[0\]; allowed: a non-empty list of real-step counts, each"),
        ({"compared": [{"label": "a", "algo": "ppo", "seeds": ["x"]}]}, "'a' seeds = \\['x'\\]"),
        ({"compared": [{"label": "a", "algo": "ppo", "set": [1]}]}, "'a' set = \\[1\\]"),
        ({"tasks": ["Hopper", "Hopper"]}, "lists a task twice"),
        ({"compared": [{"label": None, "algo": "ppo"}]}, "label = None; allowed: a non-empty"),
        ({"compared": [{"label": ["a"], "algo": "ppo"}]}, "label = \\['a'\\]"),
        ({"compared": [{"label": "a", "algo": 5}]}, "algo = 5"),
        ({"compared": [{"label": "a", "algo": "ppo", "sets": {}}]}, "unknown keys \\['sets'\\]"),
        ({"compared": [{"label": "a", "algo": "ppo", "seeds": [20, 20]}]}, "each seed once"),
        ({"compared": [{"label": "a", "algo": "ppo", "seeds": []}]}, "a non-empty list"),
        ({"compared": [{"label": "mine", "algo": "sb3-sac"}]}, "label = algo, no set"),
        ({"compared": [{"label": "sb3-ppo", "algo": "sb3-ppo", "set": {"lr": 5}}]}, "no set"),
        ({"runs": None}, "runs = None"),
        ({"runs": 5}, "runs = 5"),
        ({"runs": "../escape"}, "runs = '../escape'; allowed: the name of the folder"),
        ({"runs": "/tmp/abs_runs"}, "runs = '/tmp/abs_runs'"),
        ({"runs": "."}, "runs = '.'"),
        ({"compared": [{"label": "a/b", "algo": "ppo"}]}, "label 'a/b' is not a folder name"),
        ({"compared": [{"label": "x\ny", "algo": "ppo"}]}, "label 'x.ny' is not a folder"),
        ({"seed": 3}, "unknown keys \\['seed'\\]"),
        ({"marks": [50000, 50000]}, "each once, none past steps"),
        ({"marks": [200000]}, "each once, none past steps"),
        ({"eval_every": 200000}, "no run would evaluate"),
    ],
)  # fmt: skip
def test_a_plan_with_a_bad_value_is_refused_in_one_line(tmp_path, change, why):
    (tmp_path / "plan.yaml").write_text(yaml.safe_dump({**PLAN, **change}))
    with pytest.raises(PlanError, match=why):
        read_plan(tmp_path / "plan.yaml")


def test_a_plan_of_many_real_steps_takes_the_runs_bound_not_a_counts(tmp_path):
    """The sixth QA pass: marks, eval_every and a peer's steps past 2^31-1 were refused (the
    count bound), though a run takes up to 1e12 real steps."""
    from mbpge.cli import check_specs
    from mbpge.running.launch import study_runs

    big = {"steps": 10**12, "marks": [25_000, 10**12], "eval_every": 3 * 10**9}
    (tmp_path / "plan.yaml").write_text(yaml.safe_dump({**PLAN, **big}))
    assert read_plan(tmp_path / "plan.yaml")["marks"] == [25_000, 10**12]
    specs, _ = study_runs("standard", 1, 3 * 10**9, tmp_path / "out")
    check_specs(specs, "standard")  # ours and the peers: no refusal
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(
    "text", [b"\xff\xfe not text", b"compared: [\n", b"steps: 300\nsteps: 99999\n"]
)  # a key twice: not the last
def test_a_plan_that_is_not_yaml_text_is_refused_in_one_line(tmp_path, text):
    """Issue 52 item 16: a non-UTF-8 or non-YAML plan was a traceback."""
    (tmp_path / "plan.yaml").write_bytes(text)
    with pytest.raises(PlanError, match="cannot be read as a YAML plan"):
        read_plan(tmp_path / "plan.yaml")


def test_confirm_checks_every_spec_first_and_never_counts_an_off_plan_folder(study, capsys):
    """A mistake in the plan's last method stops the first run from starting (nothing is
    written); a finished folder whose record is not the plan's run (steps changed) is named,
    never counted as done."""
    from mbpge.cli import main

    folder, _, _ = study
    last = {"label": "x", "algo": "ppo", "set": {"no_such_key": 1}}
    bad = {**PLAN, "compared": [{"label": "ppo", "algo": "ppo"}, last]}
    (folder / "plan.yaml").write_text(yaml.safe_dump(bad))
    commit_all(folder, "a plan with a bad set key")
    assert main(["confirm", str(folder / "plan.yaml")]) == 2
    err = capsys.readouterr().err  # one line naming the plan, the method and the task
    assert f"{folder / 'plan.yaml'}: 'x' on Hopper: " in err and "no_such_key" in err
    assert len(err.strip().splitlines()) == 1
    assert not (folder / "runs").exists()
    ok = {**PLAN, "compared": [{"label": "ppo", "algo": "ppo"}], "seeds": [20]}
    (folder / "plan.yaml").write_text(yaml.safe_dump(ok))
    commit_all(folder, "the plan")
    run = folder / "runs" / "Hopper" / "ppo" / "seed20"
    run.mkdir(parents=True)
    record = {"algo": "ppo", "label": "ppo", "task": "Hopper", "seed": 20, "horizon": 1000,
              "steps": 600, "eval_every": 5000, "config": {}}  # fmt: skip
    (run / "config.yaml").write_text(yaml.safe_dump(record))
    (run / "summary.json").write_text("{}")
    assert main(["confirm", str(folder / "plan.yaml"), "--dry-run"]) == 2
    err = capsys.readouterr().err
    assert "not this plan's (steps 600, planned 100000)" in err and str(run) in err
    record["steps"] = 100000
    (run / "config.yaml").write_text(yaml.safe_dump(record))
    assert main(["confirm", str(folder / "plan.yaml"), "--dry-run"]) == 2
    err = capsys.readouterr().err  # the plan's set is empty, but its config is not the run's:
    assert "another config" in err  # a run with other --set values is never counted as done
    from mbpge.running.spec import resolve_run
    from mbpge.workflows.confirm import plan_specs

    (spec,) = plan_specs(folder / "plan.yaml")
    record = {**resolve_run(spec).record, "steps": 100000}
    (run / "config.yaml").write_text(yaml.safe_dump(record))
    assert main(["confirm", str(folder / "plan.yaml"), "--dry-run"]) == 0
    assert "1 planned runs, 1 finished, 0 to run" in capsys.readouterr().out
    (run / "summary.json").write_text("{bad")  # a damaged summary: not a finished run
    assert main(["confirm", str(folder / "plan.yaml"), "--dry-run"]) == 2
    assert "its summary.json does not read" in capsys.readouterr().err
    (run / "summary.json").write_text("{}")
    record["config"] = {**record["config"], "lr": 0.5}
    (run / "config.yaml").write_text(yaml.safe_dump(record))
    assert main(["confirm", str(folder / "plan.yaml"), "--dry-run"]) == 2
    assert "another config: config.lr: 0.5 vs 0.0003" in capsys.readouterr().err


# --- a property over confirm plans (issue 52) --------------------------------------------------
ALGOS = ("ppo", "mbpge", "no-such-algo")
SET_KEYS = ("lr", "ppo.lr", "n_r", "no_such_key")
SET_VALUES = (0.001, -1.0, 3, 0)


def valid_entry(entry: dict) -> bool:
    """The oracle: the entry's algorithm knows every key of its set and takes its values."""
    from mbpge.config import ConfigError, nested
    from mbpge.running.spec import run_config

    try:
        run_config(entry["algo"], nested(entry.get("set") or {}), "Hopper", horizon=1000)
    except (ConfigError, KeyError, ValueError, TypeError):
        return False
    return True


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    entries=st.lists(
        st.fixed_dictionaries(
            {"label": st.sampled_from(["a", "b", "c"]), "algo": st.sampled_from(ALGOS)},
            optional={"set": st.dictionaries(st.sampled_from(SET_KEYS),
                                             st.sampled_from(SET_VALUES), max_size=2)},
        ),
        min_size=1, max_size=3,
    ),
    seeds=st.lists(st.sampled_from([20, 21, -1, 10, 100]), min_size=1, max_size=3),
    finished=st.lists(st.tuples(st.integers(0, 8), st.booleans()), max_size=4),
)  # fmt: skip
def test_confirm_validates_every_spec_before_any_run_and_counts_only_on_plan_folders(
    tmp_path_factory, entries, seeds, finished
):
    """Whatever the plan: ``confirm --dry-run`` accepts it exactly where every label is once,
    every seed a valid plan seed once, and every method's config valid, and writes nothing
    where it refuses; on an accepted plan a finished folder counts as done exactly where its
    record is the planned run's, and one off the plan (steps changed) is named, never counted."""
    import contextlib
    import io

    from mbpge.cli import main
    from mbpge.running.spec import resolve_run

    folder = tmp_path_factory.mktemp("plan")
    git(folder, "init", "-q")
    plan = {**PLAN, "compared": entries, "seeds": seeds}
    (folder / "plan.yaml").write_text(yaml.safe_dump(plan))
    commit_all(folder, "the plan")
    labels = [e["label"] for e in entries]
    ok = (
        len(set(labels)) == len(labels)
        and len(set(seeds)) == len(seeds)
        and all(0 <= s < 100 and s not in PLAN["screen_seeds"] for s in seeds)
        and all(valid_entry(e) for e in entries)
    )
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = main(["confirm", str(folder / "plan.yaml"), "--dry-run"])
    assert code == (0 if ok else 2), err.getvalue()
    assert not (folder / "runs").exists()
    if not ok:
        assert len(err.getvalue().strip().splitlines()) == 1
        return
    from mbpge.workflows.confirm import plan_specs

    specs = plan_specs(folder / "plan.yaml")
    done, off = set(), set()
    for i, on_plan in finished:
        s = specs[i % len(specs)]
        s.folder.mkdir(parents=True, exist_ok=True)
        record = {**resolve_run(s).record, "steps": s.steps if on_plan else s.steps + 1}
        (s.folder / "config.yaml").write_text(yaml.safe_dump(record))
        (s.folder / "summary.json").write_text("{}")
        (done if on_plan else off).add(s.folder)
        (off if on_plan else done).discard(s.folder)
    out = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
        code = main(["confirm", str(folder / "plan.yaml"), "--dry-run"])
    if off:
        assert code == 2 and "not this plan's (steps" in err.getvalue()
    else:
        assert code == 0
        n = len(specs)
        assert f"{n} planned runs, {len(done)} finished, {n - len(done)} to run" in out.getvalue()


def test_confirm_names_an_unfinished_folder_of_another_run_before_any_run(study, capsys):
    """A planned folder held an unfinished run of another config: the first method trained
    to its end, then the second exited 2 on --resume's refusal (the QA probe of issue 52)."""
    from mbpge.cli import main

    folder, _, _ = study
    ok = {**PLAN, "compared": [{"label": "ppo", "algo": "ppo"}], "seeds": [20, 21]}
    (folder / "plan.yaml").write_text(yaml.safe_dump(ok))
    commit_all(folder, "the plan")
    run = folder / "runs" / "Hopper" / "ppo" / "seed21"
    run.mkdir(parents=True)
    record = {"algo": "ppo", "label": "ppo", "task": "Hopper", "seed": 21, "horizon": 1000,
              "steps": 100000, "eval_every": 5000, "config": {"lr": 0.5}}  # fmt: skip
    (run / "config.yaml").write_text(yaml.safe_dump(record))
    assert main(["confirm", str(folder / "plan.yaml")]) == 2
    err = capsys.readouterr().err
    assert "holds an unfinished run that is not this plan's (another config" in err
    assert not (folder / "runs" / "Hopper" / "ppo" / "seed20").exists()  # nothing was run


GOALS = sorted(RESULTS.glob("beyond/*/confirm/goals.py"))
"""Every committed confirmation's goal reader (``goals.py`` beside its ``plan.yaml``)."""


def load_goals(path: Path):
    import importlib.util

    spec = importlib.util.spec_from_file_location(f"goals_{path.parts[-3]}", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("path", GOALS, ids=lambda p: p.parts[-3])
def test_a_goal_readers_thresholds_are_its_committed_plans(path):
    """Each target a ``goals.py`` reads against is the number its plan's goal states, task by
    task in the plan's order (a threshold edited with its goals.md fails here); a plan's
    goal that names numbers has its targets in the reader."""
    import re

    goals = load_goals(path)
    plan = yaml.safe_load((path.parent / "plan.yaml").read_text())
    targets = getattr(goals, "TARGETS", {})
    stated = {}
    for g in plan["goals"]:
        m = re.search(r"(\d+) / (\d+) / (\d+)", g["reading"])
        if m:
            stated[g["name"]] = dict(zip(plan["tasks"], map(int, m.groups()), strict=True))
    assert targets == stated
    if path.parts[-3] == "base":
        assert not stated  # its targets are SB3 PPO's IQM, read from the runs
    else:
        assert {"floor", "moonshot"} <= set(stated)


def test_the_published_mbpo_row_a_goal_reader_scores_against_is_the_committed_one():
    from mbpge.reporting.standard import PUBLISHED

    goals = load_goals(RESULTS / "beyond/imagined_batch/confirm/goals.py")
    published = {t: round(v[100_000]) for t, v in PUBLISHED["MBPO (published)"].items()}
    assert goals.MBPO == {t: published[t] for t in goals.MBPO}


@pytest.mark.slow
@pytest.mark.parametrize("path", GOALS, ids=lambda p: p.parts[-3])
def test_every_committed_goals_md_is_what_its_reader_makes_from_the_runs(path, monkeypatch):
    """``goals.md`` edited by hand, or a reader changed without it being made again, fails:
    the reader runs on the committed runs and what it would write is compared byte for byte
    (nothing is written)."""
    written = {}
    real = Path.write_text

    def capture(self, text, *args, **kwargs):
        if self.name == "goals.md":
            written[self] = text
            return len(text)
        return real(self, text, *args, **kwargs)

    goals = load_goals(path)
    monkeypatch.setattr(Path, "write_text", capture)
    goals.main()
    assert list(written) == [path.parent / "goals.md"]
    assert written[path.parent / "goals.md"] == (path.parent / "goals.md").read_text()
