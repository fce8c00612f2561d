"""Plans before runs: a study that confirms a choice commits ``plan.yaml`` first, and
:func:`check_plan` says whether its committed runs are the planned ones, made after the plan.

A plan is a YAML mapping (an example: ``docs/plans.md``)::

    study: what is confirmed, in one line
    compared:                       # one entry per method: its label, and how it is made
      - {label: mbpge-x, algo: mbpge-plus-nr5, set: {fict_multiplier: 4}}
      - {label: sb3-sac, algo: sb3-sac, seeds: [20]}  # optional: a subset of the plan's seeds
    tasks: [Hopper, Walker2d, HalfCheetah]
    horizon: 1000
    steps: 100000
    eval_every: 5000
    seeds: [20, 21, 22, 23, 24]     # the confirmation's seeds
    screen_seeds: [10, 11]          # the seeds the choice was screened on: disjoint from seeds
    marks: [25000, 50000, 100000]
    statistics: how the runs are summarised and compared
    goals: [{name: ..., reading: how the goal is read, from which numbers}]
    runs: runs                      # the run folders, relative to the plan

A run matches the plan where its record (``config.yaml``) names a planned label, algo, task,
seed, horizon, steps and evaluation interval, and its config holds each planned ``set`` value;
it follows the plan where the last commit that changed ``plan.yaml`` is an ancestor of the
commit the run was made at (``git merge-base --is-ancestor``).
"""

from __future__ import annotations

import subprocess
from pathlib import Path

import yaml

from mbpge.config import nested, positive_int, seed_value, step_count
from mbpge.reporting.loading import config_value, run_folders
from mbpge.running.peers import is_peer
from mbpge.running.run_folder import RunFolder
from mbpge.running.spec import FOLDER_NAME, is_folder_name, shown_name

REQUIRED = ("study", "compared", "tasks", "horizon", "steps", "seeds", "screen_seeds", "marks")
REQUIRED += ("statistics", "goals", "runs")
OPTIONAL = ("eval_every", "reused")
"""The keys a plan may hold beyond :data:`REQUIRED`; any other (a misspelling) is refused."""
ENTRY_KEYS = ("label", "algo", "set", "seeds")
"""The keys of one compared method."""
RESERVED_SEEDS = 100
"""Seeds from here up are kept for independent checks: no plan may use them."""


class PlanError(ValueError):
    """A plan file that cannot be checked (missing keys, overlapping seeds, not committed)."""


def read_plan(path: str | Path) -> dict:
    """The plan at ``path``, its keys and seeds checked; raises :class:`PlanError`."""
    from omegaconf import OmegaConf

    try:  # OmegaConf's YAML, as --config, --set and --space read theirs: 1e-4 is a number, a
        # key twice is refused
        plan = OmegaConf.to_container(OmegaConf.create(Path(path).read_text()))
    except Exception as e:  # YAML and OmegaConf errors, undecodable bytes, an unreadable file
        said = " ".join(str(e).split())[:200] or type(e).__name__
        raise PlanError(f"{path}: cannot be read as a YAML plan ({said})") from None
    if not isinstance(plan, dict):
        raise PlanError(f"{path}: a plan is a YAML mapping with keys {', '.join(REQUIRED)}")
    missing = [k for k in REQUIRED if k not in plan]
    if missing:
        raise PlanError(
            f"{path}: missing {', '.join(missing)} (a plan needs {', '.join(REQUIRED)})"
        )
    unknown = sorted(set(plan) - set(REQUIRED) - set(OPTIONAL))
    if unknown:
        allowed = ", ".join(REQUIRED + OPTIONAL)
        raise PlanError(f"{path}: unknown keys {unknown}; allowed: {allowed}")
    check_fields(path, plan)
    for entry in plan["compared"]:
        off = sorted(set(entry.get("seeds", plan["seeds"])) - set(plan["seeds"]))
        if off:
            raise PlanError(
                f"{path}: {entry.get('label')!r} lists seeds {off} that are not the plan's "
                f"seeds {plan['seeds']}; allowed: a subset of them"
            )
    seeds, screens = set(plan["seeds"]), set(plan["screen_seeds"])
    if seeds & screens:
        raise PlanError(f"{path}: seeds {sorted(seeds & screens)} are both screen and plan seeds")
    if any(s >= RESERVED_SEEDS for s in seeds | screens):
        raise PlanError(
            f"{path}: seeds from {RESERVED_SEEDS} up are reserved for independent checks"
        )
    return plan


def check_entry(path, plan: dict, entry) -> None:
    """One compared method, in one line where it is wrong: a mapping of known keys, a label and
    an algo that are names (an SB3 peer's label its algo, and no set), its own seeds a
    non-empty list of seeds each once, its set a mapping."""
    if not isinstance(entry, dict) or not {"label", "algo"} <= set(entry):
        raise PlanError(f"{path}: compared entry {entry!r}; allowed: a mapping with label, "
                        "algo (and set, seeds)")  # fmt: skip
    extra = sorted(set(entry) - set(ENTRY_KEYS))
    if extra:
        raise PlanError(f"{path}: compared entry {entry!r} has unknown keys {extra}; "
                        f"allowed: {', '.join(ENTRY_KEYS)}")  # fmt: skip
    for key in ("label", "algo"):
        if not isinstance(entry[key], str) or not entry[key].strip():
            raise PlanError(f"{path}: compared entry {entry!r}: {key} = {entry[key]!r}; "
                            "allowed: a non-empty name")  # fmt: skip
    if not is_folder_name(entry["label"]):
        raise PlanError(f"{path}: label {shown_name(entry['label'])} is not a folder name; "
                        f"allowed: {FOLDER_NAME} (it names the method's run folders)")  # fmt: skip
    peer = is_peer(entry["algo"])
    if peer and (entry["label"] != entry["algo"] or entry.get("set")):
        raise PlanError(f"{path}: {entry['label']!r}: an SB3 peer runs the zoo's values in "
                        f"a folder named {entry['algo']}; allowed: label = algo, no "
                        "set")  # fmt: skip
    own = entry.get("seeds", plan["seeds"])
    if not (isinstance(own, list) and own and all(map(seed_value, own))) or len(set(own)) != len(
        own
    ):
        raise PlanError(f"{path}: {entry['label']!r} seeds = {own!r}; allowed: a non-empty "
                        f"list, each seed once, each {seed_value.allowed}")  # fmt: skip
    if not isinstance(entry.get("set", {}), dict):
        raise PlanError(f"{path}: {entry['label']!r} set = {entry['set']!r}; allowed: a "
                        "mapping of config keys to values")  # fmt: skip


def check_fields(path, plan: dict) -> None:
    """The plan's values, each in one line: seeds integers >= 0 and each once; steps, horizon
    and eval_every integers >= 1 (eval_every and every mark within steps); tasks and marks each
    once; every compared method as :func:`check_entry` checks it, each label once."""
    for key in ("seeds", "screen_seeds"):
        seeds = plan[key]
        if not isinstance(seeds, list) or not seeds or not all(map(seed_value, seeds)):
            raise PlanError(
                f"{path}: {key} = {seeds!r}; allowed: a non-empty list, each {seed_value.allowed}"
            )
        twice = sorted({x for x in seeds if seeds.count(x) > 1})
        if twice:
            raise PlanError(f"{path}: {key} lists {twice} more than once; allowed: each seed once")
    for key, rule in (
        ("steps", step_count),
        ("horizon", positive_int),
        ("eval_every", step_count),
    ):
        value = plan.get(key)
        if (key != "eval_every" or value is not None) and not rule(value):
            raise PlanError(f"{path}: {key} = {value!r}; allowed: {rule.allowed}")
    tasks, marks, runs = plan["tasks"], plan["marks"], plan["runs"]
    if not isinstance(tasks, list) or not tasks or not all(isinstance(t, str) for t in tasks):
        raise PlanError(f"{path}: tasks = {tasks!r}; allowed: a non-empty list of task names")
    if len(set(tasks)) != len(tasks):
        raise PlanError(f"{path}: tasks = {tasks!r} lists a task twice; allowed: each task once")
    if not is_folder_name(runs) or (Path(path).parent / runs).is_file():
        raise PlanError(f"{path}: runs = {runs!r}; allowed: the name of the folder of the "
                        f"plan's run folders, beside the plan ({FOLDER_NAME})")  # fmt: skip
    if not isinstance(marks, list) or not marks or not all(map(step_count, marks)):
        raise PlanError(f"{path}: marks = {marks!r}; allowed: a non-empty list of real-step "
                        f"counts, each {step_count.allowed}")  # fmt: skip
    if len(set(marks)) != len(marks) or max(marks) > plan["steps"]:
        raise PlanError(f"{path}: marks = {marks!r}; allowed: each once, none past steps = "
                        f"{plan['steps']}")  # fmt: skip
    if (plan.get("eval_every") or 0) > plan["steps"]:
        raise PlanError(f"{path}: eval_every = {plan['eval_every']} is past steps = "
                        f"{plan['steps']}: no run would evaluate")  # fmt: skip
    entries = plan["compared"]
    if not isinstance(entries, list) or not entries:
        raise PlanError(f"{path}: compared = {entries!r}; allowed: a non-empty list of methods")
    for entry in entries:
        check_entry(path, plan, entry)
    labels = [entry["label"] for entry in entries]
    twice = sorted({x for x in labels if labels.count(x) > 1})
    if twice:
        raise PlanError(f"{path}: label {', '.join(map(repr, twice))} twice in compared; allowed: "
                        "each label once (a label names one method's run folders)")  # fmt: skip


def git(repo: Path, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run(["git", "-C", str(repo), *args], capture_output=True, text=True)


def plan_commit(path: Path) -> str:
    """The last commit that changed the plan file; raises :class:`PlanError` if none has."""
    out = git(path.parent, "log", "-1", "--format=%H", "--", path.name)
    if out.returncode or not out.stdout.strip():
        raise PlanError(f"{path}: not committed (a plan is committed before its first run)")
    return out.stdout.strip()


def off_plan(record: dict, plan: dict) -> list[str]:
    """How one run record differs from the plan (empty where it matches)."""
    entries = {e["label"]: e for e in plan["compared"]}
    label = record.get("label", record.get("algo"))
    if label not in entries:
        return [f"label {label!r} is not in the plan ({', '.join(entries)})"]
    entry, why = entries[label], []
    for key, planned, got in (
        ("algo", entry["algo"], record.get("algo")),
        ("horizon", plan["horizon"], record.get("horizon")),
        ("steps", plan["steps"], record.get("steps")),
        ("eval_every", plan.get("eval_every"), record.get("eval_every")),
    ):
        if planned is not None and planned != got:
            why.append(f"{key} {got!r}, planned {planned!r}")
    if record.get("task") not in plan["tasks"]:
        why.append(f"task {record.get('task')!r} is not planned")
    planned_seeds = entry_seeds(entry, plan)
    if record.get("seed") not in planned_seeds:
        why.append(f"seed {record.get('seed')!r} is not a planned seed {planned_seeds}")
    for key, value in (entry.get("set") or {}).items():
        got = config_value(record.get("config") or {}, key, missing=KeyError)
        if got != value:
            why.append(f"{key} = {'missing' if got is KeyError else repr(got)}, planned {value!r}")
    return why


def check_plan(path: str | Path) -> list[str]:
    """Every way the committed runs of the plan at ``path`` break it: a run off the plan, or
    one made at a commit that does not follow the plan's. Empty where they keep to it."""
    path = Path(path).resolve()
    plan = read_plan(path)
    commit = plan_commit(path)
    problems = []
    for folder in run_folders([path.parent / plan["runs"]], RunFolder.RECORD):
        record = yaml.safe_load(RunFolder(folder).record_path.read_text())
        where = folder.relative_to(path.parent)
        problems += [f"{where}: {w}" for w in off_plan(record, plan)]
        made_at = str((record.get("provenance") or {}).get("commit", "unrecorded"))
        if git(path.parent, "merge-base", "--is-ancestor", commit, made_at).returncode:
            problems.append(
                f"{where}: made at {made_at[:7]}, which does not follow the plan's commit "
                f"{commit[:7]} (a run made before its plan, or on another branch)"
            )
    return problems


def unfinished_runs(path: str | Path) -> list[str]:
    """The planned runs of the plan at ``path`` whose folder holds no finished run (no
    ``summary.json``), as ``task label seed``: empty once the plan is carried out."""
    return [f"{s.task} {s.name} seed {s.seed}" for s in plan_specs(path)
            if not RunFolder(s.folder).finished]  # fmt: skip


def entry_seeds(entry: dict, plan: dict) -> list[int]:
    """The seeds a compared method runs on: its own ``seeds`` (a subset of the plan's, e.g. a
    costly peer re-run beside one seed only), else every seed of the plan."""
    return list(entry.get("seeds", plan["seeds"]))


def planned_runs(plan: dict) -> list[tuple[str, str, int]]:
    """(label, task, seed) of every run the plan asks for."""
    return [
        (e["label"], t, s)
        for e in plan["compared"]
        for t in plan["tasks"]
        for s in entry_seeds(e, plan)
    ]


def _subset(name: str, asked, planned: list) -> list:
    if not asked:
        return list(planned)
    off = [a for a in asked if a not in planned]
    if off:
        raise PlanError(f"{name} {off} not in the plan; allowed: {planned}")
    return [p for p in planned if p in asked]


def plan_specs(path: str | Path, labels=None, tasks=None, seeds=None) -> list:
    """The :class:`~mbpge.running.spec.RunSpec` of every run the plan at ``path`` asks for
    (or of the ``labels``, ``tasks`` and ``seeds`` named, each checked against the plan), in
    batches: per task and seed, the methods in the plan's order; their folders are under the
    plan's ``runs``."""
    from mbpge.running.spec import RunSpec

    path = Path(path)
    plan = read_plan(path)
    entries = {e["label"]: e for e in plan["compared"]}
    labels = _subset("labels", labels, list(entries))
    out = str(path.parent / plan["runs"])
    common = {"horizon": plan["horizon"], "eval_every": plan.get("eval_every"), "out": out}
    return [
        RunSpec(entries[label]["algo"], task, seed=seed, steps=plan["steps"], label=label,
                overrides=nested(entries[label].get("set") or {}), **common)
        for task in _subset("tasks", tasks, plan["tasks"])
        for seed in _subset("seeds", seeds, plan["seeds"])
        for label in labels
        if seed in entry_seeds(entries[label], plan)
    ]  # fmt: skip
