"""``mbpge tune``: a search over config keys with Optuna's sampler inside Ray Tune, trials
stopped early by ASHA on the periodic evaluation, locally or on a Ray cluster.

Every trial is a normal run folder (``OUT/<task>/<label>/seed<seed>``, resumable, recorded),
its label the algorithm's and a digest of its values, so a trial asked for again is the same
run. The result: ``trials.md`` and ``trials.csv`` (one row per trial: its values, the last
evaluation return, the real steps it reached, whether ASHA stopped it) and ``best.yaml``, the
best finished trial's values as a ``--config`` file.

A space file is a YAML mapping of config keys (dotted for nested ones) to one distribution
each (``docs/tuning.md``)::

    ppo.lr: {log_uniform: [1.0e-5, 1.0e-3]}
    n_r: {int: [3, 15]}
    ppo.init_std: {uniform: [0.2, 1.0]}
    imagine_start: {choice: [initial, visited]}
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import json
import math
from dataclasses import KW_ONLY, dataclass, field
from pathlib import Path
from typing import Any

import yaml

from mbpge.config import ConfigError, deep_update, nested
from mbpge.reporting.tables import markdown_table
from mbpge.running.launch import RunSpec, ray_session, run_spec
from mbpge.running.spec import run_config, run_dir

KINDS = ("uniform", "log_uniform", "int", "choice")
METRIC = "eval_return_mean"


def read_space(
    path: str | Path, algo: str, task: str, horizon: int | None, shared: dict | None = None
) -> dict[str, dict]:
    """The space file at ``path``, every key and value checked against ``algo``'s config on
    ``task`` with the search's ``shared`` settings (nested overrides) before anything runs; a
    ConfigError names the key and what is wrong."""
    from omegaconf import OmegaConf

    try:  # OmegaConf's YAML, as --config and --set read theirs: 1e-4 is a number, a key twice
        # is refused
        space = OmegaConf.to_container(OmegaConf.load(Path(path)))
    except Exception as e:  # YAML and OmegaConf errors, undecodable bytes, an unreadable file
        first = " ".join(str(e).split())[:240] or type(e).__name__  # one line, the key named
        raise ConfigError(f"--space {path}: cannot be read as YAML ({first})") from None
    if not isinstance(space, dict) or not space:
        raise ConfigError(f"--space {path}: a mapping of config keys to distributions, e.g. "
                          "'ppo.lr: {log_uniform: [1.0e-5, 1.0e-3]}'")  # fmt: skip
    for key, dist in space.items():
        where = f"--space {path}: {key}"
        if not isinstance(dist, dict) or len(dist) != 1 or next(iter(dist)) not in KINDS:
            raise ConfigError(f"{where}: one of {', '.join(KINDS)} with its values, got {dist!r}")
        ((kind, values),) = dist.items()
        for value in bounds(where, kind, values):
            try:
                run_config(algo, deep_update(shared or {}, nested({key: value})), task,
                           horizon=horizon)  # fmt: skip
            except ConfigError as e:
                raise ConfigError(f"{where}: the value {value!r} is refused: {e}") from None
    check_corners(path, space, algo, task, horizon, shared or {})
    return space


MAX_CORNERS = 256
"""The most combinations of the space's ends :func:`check_corners` tries."""


def check_corners(path, space: dict, algo: str, task: str, horizon, shared: dict) -> None:
    """Every combination of the space's ends (a range's two, a choice's every value) checked
    together with the shared settings: values each valid alone may be refused together (n_r 3
    with n_min 10), which every such trial would then raise inside Ray. Past
    :data:`MAX_CORNERS` combinations, the all-low and all-high corners only."""
    import itertools

    ends = {k: bounds(k, *next(iter(d.items()))) for k, d in space.items()}
    combos = math.prod(len(v) for v in ends.values())
    if combos <= MAX_CORNERS:
        corners = itertools.product(*ends.values())
    else:
        corners = iter([[v[0] for v in ends.values()], [v[-1] for v in ends.values()]])
    for values in corners:
        point = dict(zip(ends, values, strict=True))
        try:
            run_config(algo, deep_update(shared, nested(point)), task, horizon=horizon)
        except ConfigError as e:
            raise ConfigError(f"--space {path}: the values {point} are refused together: "
                              f"{e}") from None  # fmt: skip


def check_search(out: Path, steps: int, every: int, grace: int | None) -> None:
    """What ``mbpge tune`` checks before Ray starts, beyond the space: ``--out`` is a new or
    empty folder (a search already there is never overwritten, nor mixed with this one), and a
    trial evaluates (ASHA's rungs) before its budget ends."""
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {out} is a file; give a folder for the search")
    if out.is_dir() and any(out.iterdir()):
        raise ConfigError(
            f"--out {out} is not empty (a search there already?); give a new folder: a search "
            "is never written over another"
        )
    for flag, value in (("--eval-every", every), ("--grace", grace)):
        if value is not None and value > steps:
            raise ConfigError(
                f"{flag} {value} is past --steps {steps}: a trial reports to ASHA at its "
                f"evaluations, so it needs one within its budget ({flag} <= --steps)"
            )


def bounds(where: str, kind: str, values: Any) -> list[Any]:
    """The values of a distribution to check against the key's rule: its ends, or its choices;
    a ConfigError where the range is empty or malformed."""
    if kind == "choice":
        if not isinstance(values, list) or not values:
            raise ConfigError(f"{where}: choice takes a non-empty list of values")
        return values
    if not (isinstance(values, list) and len(values) == 2):
        raise ConfigError(f"{where}: {kind} takes [low, high]")
    low, high = values
    numbers = all(isinstance(v, int | float) and not isinstance(v, bool) for v in values)
    if not numbers or not all(math.isfinite(v) for v in values):
        raise ConfigError(f"{where}: {kind} takes two finite numbers, got {values}")
    if kind == "int" and not all(isinstance(v, int) for v in values):
        raise ConfigError(f"{where}: int takes two integers, got {values}")
    if low > high or (kind != "int" and low == high):
        raise ConfigError(f"{where}: the range [{low}, {high}] is empty")
    if kind == "log_uniform" and low <= 0:
        raise ConfigError(f"{where}: log_uniform needs low > 0, got {low}")
    return [low, high]


def tune_distribution(kind: str, values: list[Any]):
    """The Ray Tune search space of one key (OptunaSearch samples it)."""
    from ray import tune

    if kind == "choice":
        return tune.choice(values)
    if kind == "int":
        return tune.randint(values[0], values[1] + 1)  # Tune's upper end is exclusive
    return (tune.loguniform if kind == "log_uniform" else tune.uniform)(*values)


def trial_label(algo: str, values: dict[str, Any]) -> str:
    """The run label of a trial: the algorithm and a digest of its values (same values, same
    folder)."""
    digest = hashlib.sha256(json.dumps(values, sort_keys=True).encode()).hexdigest()[:8]
    return f"{algo}-tune-{digest}"


@dataclass(frozen=True)
class TuneSpec:
    """One ``mbpge tune`` search: the runs' common settings and the search's own."""

    algo: str
    task: str
    _: KW_ONLY  # the rest by name, as RunSpec's
    space: dict[str, dict]
    trials: int
    steps: int
    out: str
    seed: int = 10
    horizon: int | None = None
    eval_every: int | None = None
    """Real steps between evaluations, ASHA's rungs (None: a tenth of ``steps``)."""
    grace: int | None = None
    """Real steps before ASHA may stop a trial (None: one evaluation)."""
    overrides: dict[str, Any] = field(default_factory=dict)
    workers: int = 1
    address: str | None = None
    first: list[dict[str, Any]] = field(default_factory=list)
    """Values tried first, in order (OptunaSearch's ``points_to_evaluate``)."""

    @property
    def every(self) -> int:
        return self.eval_every or max(1, self.steps // 10)


def _trial(config: dict[str, Any]) -> None:
    """One Ray Tune trial: a normal run whose evaluations are reported to Tune."""
    from ray import tune

    spec = RunSpec(**config["spec"])
    values = dict(config["params"])
    spec = dataclasses.replace(
        spec,
        overrides=deep_update(spec.overrides, nested(values)),  # as best.yaml lays them
        label=trial_label(spec.algo, values),
    )

    reporter = Reporter(spec.steps, tune.report)
    run_spec(spec, on_iteration=reporter)
    reporter.finish()


class Reporter:
    """A trial's evaluations, reported to Tune (ASHA's rungs) while the run is inside its
    budget; the evaluation at or past it is reported once the run has finished (its
    ``summary.json`` written), so that ASHA's stop at ``max_t`` never cuts a trial that ran its
    budget (an iteration may overshoot the budget by more than an evaluation interval)."""

    def __init__(self, steps: int, report) -> None:
        self.steps, self.report, self.last = steps, report, None

    def __call__(self, stats: dict[str, float]) -> None:
        if METRIC not in stats:
            return
        result = {METRIC: stats[METRIC], "real_steps": stats["real_steps"]}
        if result["real_steps"] < self.steps:
            self.report(result)
        else:
            self.last = result

    def finish(self) -> None:
        if self.last is not None:
            self.report(self.last)


def run_search(ts: TuneSpec) -> list[dict[str, Any]]:
    """Run the search; returns one row per trial (values, last evaluation, steps, stopped,
    folder), and writes ``trials.md``, ``trials.csv`` and ``best.yaml`` in ``ts.out``."""
    from ray import tune
    from ray.tune.schedulers import ASHAScheduler
    from ray.tune.search.optuna import OptunaSearch

    out = Path(ts.out).resolve()
    spec = RunSpec(ts.algo, ts.task, seed=ts.seed, steps=ts.steps, out=str(out), label=ts.algo,
                   overrides=dict(ts.overrides),
                   horizon=ts.horizon, eval_every=ts.every)  # fmt: skip
    first = [{"params": p} for p in ts.first] or None
    searcher = OptunaSearch(metric=METRIC, mode="max", seed=ts.seed, points_to_evaluate=first)
    # max_t past the budget: a trial that runs its budget finishes as a run does (summary.json)
    asha = ASHAScheduler(time_attr="real_steps", max_t=ts.steps + ts.every,
                         grace_period=ts.grace or ts.every, reduction_factor=2)  # fmt: skip
    space = {k: tune_distribution(*next(iter(d.items()))) for k, d in ts.space.items()}
    with ray_session(ts.address, ts.workers):
        tuner = tune.Tuner(
            tune.with_resources(_trial, {"cpu": 1}),
            param_space={"spec": dataclasses.asdict(spec), "params": space},
            tune_config=tune.TuneConfig(
                metric=METRIC, mode="max", search_alg=searcher, scheduler=asha,
                num_samples=ts.trials, max_concurrent_trials=ts.workers, reuse_actors=False,
            ),
            run_config=tune.RunConfig(name="tune", storage_path=str(out / "_ray"), verbose=0),
        )  # fmt: skip
        results = tuner.fit()
    rows = []
    for r in results:
        if r.error is not None:  # one line: the trial's own error, its last line
            said = (str(r.error).strip().splitlines() or [type(r.error).__name__])[-1]
            raise ConfigError(f"a trial failed ({said}); its folder is under {out}")
        values = dict(r.config["params"])
        metrics = r.metrics or {}
        steps = int(metrics.get("real_steps", 0))
        folder = run_dir(out, ts.task, trial_label(ts.algo, values), ts.seed)
        rows.append({**values, METRIC: metrics.get(METRIC),
                     "real_steps": steps, "stopped_early": steps < ts.steps,
                     "folder": str(folder.relative_to(out))})  # fmt: skip
    write_results(rows, list(ts.space), out, ts.overrides)
    return rows


def write_results(
    rows: list[dict[str, Any]], keys: list[str], out: Path, shared: dict[str, Any] | None = None
) -> None:
    """``trials.csv``, ``trials.md`` and ``best.yaml`` (the best finished trial's values over
    the search's ``shared`` settings, every trial's ``--set``: a ``--config`` file that trains
    the best trial) in ``out``."""
    cols = [*keys, METRIC, "real_steps", "stopped_early", "folder"]
    rows = sorted(rows, key=lambda r: -(r[METRIC] if r[METRIC] is not None else -math.inf))
    with open(out / "trials.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, cols)
        w.writeheader()
        w.writerows(rows)
    cells = [[f"{r[c]:.4g}" if isinstance(r[c], float) else str(r[c]) for c in cols]
             for r in rows]  # fmt: skip
    (out / "trials.md").write_text(markdown_table(cols, cells))
    finished = [r for r in rows if not r["stopped_early"] and r[METRIC] is not None]
    if finished:
        best = deep_update(shared or {}, nested({k: finished[0][k] for k in keys}))
        (out / "best.yaml").write_text(yaml.safe_dump(best, sort_keys=False))
