"""Run folders as data: :class:`Run` (a run's ``progress.csv`` columns, summary and commit),
finding and loading them, labels, and grouping by task and method."""

from __future__ import annotations

import csv
import dataclasses
import json
import logging
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from mbpge.running.run_folder import RunFolder

log = logging.getLogger("mbpge")


@dataclass
class Run:
    folder: Path
    task: str
    algo: str
    seed: int
    columns: dict[str, np.ndarray]
    summary: dict = field(default_factory=dict)
    commit: str = "unrecorded"
    """Short commit of the code that made the run (``+dirty`` if the tree was), from its
    config.yaml provenance; ``unrecorded`` for runs made before provenance was written."""
    config: dict = field(default_factory=dict)
    """The run's resolved config (``config.yaml``'s ``config``)."""
    horizon: int | None = None
    """The run's episode horizon (its record's ``horizon``; None where it has none)."""
    settings: str = ""
    """What the run trained with, as canonical JSON (:func:`settings_json`)."""

    @property
    def pool_key(self) -> tuple:
        """Runs pool as seeds of one method only where this agrees (:func:`pooled`)."""
        return (self.horizon, None, self.settings)

    def col(self, name: str) -> np.ndarray:
        return self.columns.get(name, np.full(len(self.columns["real_steps"]), np.nan))

    def updates_so_far(self) -> np.ndarray:
        """The PPO updates made up to each logged iteration (see :func:`policy_updates`)."""
        return np.cumsum(policy_updates(self.columns, self.config))


def policy_updates(columns: dict[str, np.ndarray], config: dict) -> np.ndarray:
    """The PPO updates of each logged iteration: the ``ppo_updates`` column where the run logs
    it (``updates_per_1k_real``: a count per iteration), else ``updates_per_iteration`` (1 in
    Algorithm 2) for every row."""
    if "ppo_updates" in columns:
        return np.nan_to_num(columns["ppo_updates"])
    per_iteration = float(config.get("updates_per_iteration") or 1)
    return np.full(len(columns["real_steps"]), per_iteration)


def find_runs(paths: list[str | Path], label_by: str | None = None) -> list[Run]:
    """Every run folder (one holding ``progress.csv``) under ``paths``; a folder that cannot be
    read (no or a damaged ``config.yaml``, a malformed ``progress.csv``) is skipped with a
    one-line warning that names it, and the rest are returned.

    ``label_by`` names a resolved config value (dotted, e.g. ``alpha`` or ``model.preset``):
    runs whose config has it are labelled ``{algo}-{leaf}{value}``, whatever label they were
    trained under. Figure 2 uses ``alpha``, so that a default-profile ``mbpge`` run shows as
    the alpha its task resolved to (Hopper 1, Walker2d 0.8) next to the ``--set alpha=X`` runs.
    """
    return load_folders(paths, RunFolder.PROGRESS, lambda f: load_run(f, label_by))


UNREADABLE = (OSError, ValueError, KeyError, TypeError, csv.Error, yaml.YAMLError)
"""What reading a damaged run folder raises (ConfigError is a ValueError)."""


def load_folders(paths: list[str | Path], marker: str, load) -> list:
    """``load(folder)`` of every folder under ``paths`` that holds ``marker``; a folder whose
    ``load`` raises one of :data:`UNREADABLE`, or gives None (no rows yet), is skipped with a
    one-line warning naming it."""
    out = []
    for f in run_folders(paths, marker):
        try:
            item = load(f)
        except UNREADABLE as e:
            why = (str(e).splitlines() or [""])[0]
            log.warning("warning: skipped %s (%s: %s)", f, type(e).__name__, why)
            continue
        if item is None:
            log.warning("warning: skipped %s (%s has no rows yet)", f, marker)
            continue
        out.append(item)
    return out


def run_folders(paths: list[str | Path], marker: str) -> list[Path]:
    """The folders at or under ``paths`` that hold a file named ``marker``, sorted by where
    they are (their resolved path), so that a report reads them in one order however its
    paths were spelled."""
    folders = set()
    for p in map(Path, paths):
        if (p / marker).exists():
            folders.add(p)
        folders.update(f.parent for f in p.rglob(marker))
    return sorted(folders, key=lambda f: f.resolve())


def read_folder(folder: Path, log_file: str) -> tuple[dict, list[dict[str, str]]]:
    """A run folder's record (``config.yaml``) and the rows of one of its CSV logs; raises on
    a damaged record."""
    meta = yaml.safe_load(RunFolder(folder).record_path.read_text())
    if not isinstance(meta, dict):
        raise ValueError("config.yaml is not a run record")
    with open(folder / log_file, newline="") as fh:
        reader = csv.DictReader(fh)
        rows = list(reader)
        names = list(reader.fieldnames or [])  # read while open: an empty file has none
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise ValueError(f"{log_file} has the column {twice[0]} twice")
    if any(None in r or None in r.values() for r in rows):
        raise ValueError(f"{log_file} has a row of another length (torn?)")
    return meta, rows


def load_run(folder: Path, label_by: str | None = None) -> Run | None:
    """The run in ``folder`` (None if it has no iteration yet); raises on a damaged file."""
    meta, rows = read_folder(folder, RunFolder.PROGRESS)
    if not rows:
        return None
    cols = {k: np.array([float(r[k]) if r[k] != "" else np.nan for r in rows]) for k in rows[0]}
    for key in ("real_steps", "return_real_mean"):  # what every curve and table reads
        if key not in cols:
            raise ValueError(f"progress.csv has no {key} column")
        if not np.isfinite(cols[key]).all():
            raise ValueError(f"progress.csv's {key} holds a value that is not a finite number")
    if (np.diff(cols["real_steps"]) <= 0).any():
        raise ValueError("progress.csv's real_steps do not increase row by row (out of order?)")
    summary_path = RunFolder(folder).summary_path
    summary = json.loads(summary_path.read_text()) if summary_path.exists() else {}
    label = meta.get("label", meta["algo"])
    if label_by is not None:
        value = config_value(meta.get("config") or {}, label_by)
        if value is not None:
            label = variant_label(meta["algo"], label_by, value)
    prov = meta.get("provenance") or {}
    commit = str(prov.get("commit", "unrecorded"))
    commit = (commit[:7] if commit != "unrecorded" else commit) + (
        "+dirty" if prov.get("dirty") else ""
    )
    config = meta.get("config") or {}
    try:
        settings = settings_json(meta)
    except (ValueError, TypeError):  # a config of another version: pooled by its raw values
        settings = json.dumps(config, sort_keys=True, default=str)
    return Run(folder, meta["task"], label, int(meta["seed"]), cols, summary, commit, config,
               horizon=meta.get("horizon"), settings=settings)  # fmt: skip


def settings_json(meta: dict) -> str:
    """What a run trained with, as canonical JSON: our config read back through its dataclass
    (a record from before a key existed gets the key's default, as ``--resume`` reads it), or
    the peers' hyperparameters."""
    from mbpge.algorithms import ALGO_VARIANTS, ALGORITHMS
    from mbpge.config import config_from_dict

    if "hyperparameters" in meta or meta.get("algo") not in ALGO_VARIANTS or "config" not in meta:
        settings = meta.get("hyperparameters", meta.get("config"))
    else:
        cls = ALGORITHMS[ALGO_VARIANTS[meta["algo"]][0]]
        settings = dataclasses.asdict(config_from_dict(cls.config_cls, meta["config"]))
    return json.dumps(settings, sort_keys=True, default=str)


def pooled(items: list, label: str = "label") -> tuple[list, list[str]]:
    """Runs or evaluation curves (anything with ``task``, ``seed``, ``folder``, ``pool_key``
    and the field ``label`` names) relabelled so that one label pools only comparable runs (the
    same horizon, evaluation episodes and settings), each seed once (the first folder in
    :func:`run_folders`' order); and notes saying what was kept apart or left out, naming
    folders as their paths were given."""
    notes: list[str] = []
    groups: dict[tuple[str, str], dict[tuple, list]] = {}
    for c in items:
        groups.setdefault((c.task, getattr(c, label)), {}).setdefault(c.pool_key, []).append(c)
    out: list = []
    for (task, name), kinds in sorted(groups.items()):
        for i, (key, cs) in enumerate(sorted(kinds.items(), key=lambda kv: -len(kv[1]))):
            shown = name if len(kinds) == 1 else f"{name} ({describe_key(key, kinds, i)})"
            seen: dict[int, object] = {}
            for c in cs:
                if c.seed in seen:
                    first, second = seen[c.seed].folder, c.folder
                    notes.append(f"{task} {shown}: seed {c.seed} twice ({first} and {second}); "
                                 "the second left out")  # fmt: skip
                    continue
                seen[c.seed] = c
                out.append(dataclasses.replace(c, **{label: shown}))
        if len(kinds) > 1:
            notes.append(
                f"{task} {name}: runs of {len(kinds)} different settings (horizon, evaluation "
                "episodes or config) are reported apart"
            )
    return out, notes


def describe_key(key: tuple, kinds: dict[tuple, list], i: int) -> str:
    """What tells this group of one label from the others: horizon, episodes, or a number."""
    horizon, episodes, _ = key
    if len({k[0] for k in kinds}) > 1:
        return f"horizon {horizon}"
    if len({k[1] for k in kinds}) > 1:
        return f"{episodes} eval episodes"
    return f"settings {i + 1}"


def comparable(runs: list[Run]) -> tuple[list[Run], list[str]]:
    """What the learning-curve report compares, as ``--evaluations`` reports do: each horizon
    a task of its own (:func:`horizons_apart`), a method's seeds pooled only where their
    settings agree and each seed once (:func:`pooled`); and the notes of both."""
    runs, apart = horizons_apart(runs)
    runs, left = pooled(runs, label="algo")
    return runs, apart + left


def by_number(h) -> tuple:
    """Sort key of horizons (or episode counts): by value, an unrecorded one (None) last."""
    return (h is None, h or 0)


def horizons_apart(items: list) -> tuple[list, list[str]]:
    """Runs or curves with each task that has runs at more than one horizon split into one
    task per horizon (``Hopper (horizon 200)``), so that no table pools, compares or ranks a
    200-step run with a 1000-step one; and a note per split task."""
    per_task: dict[str, set] = defaultdict(set)
    for c in items:
        per_task[c.task].add(c.horizon)
    split = {t for t, hs in per_task.items() if len(hs) > 1}
    notes = [f"{t}: runs at horizons {', '.join(map(str, sorted(per_task[t], key=by_number)))} are "
             "reported as separate tasks" for t in sorted(split)]  # fmt: skip
    out = [
        dataclasses.replace(c, task=f"{c.task} (horizon {c.horizon})") if c.task in split else c
        for c in items
    ]
    return out, notes


def variant_label(algo: str, key: str, value) -> str:
    """The label of a run that differs by one config value, e.g. ``mbpge-alpha0.8`` (the labels
    ``reproduce figure2`` trains under and ``find_runs(label_by=...)`` gives)."""
    shown = f"{value:g}" if isinstance(value, float) else str(value)
    return f"{algo}-{key.rsplit('.', 1)[-1]}{shown}"


def config_value(config: dict, dotted: str, missing=None):
    """``config['a']['b']`` for ``'a.b'``; ``missing`` where the run's config has no such key."""
    value = config
    for key in dotted.split("."):
        if not isinstance(value, dict) or key not in value:
            return missing
        value = value[key]
    return value


def group(runs: list[Run]) -> dict[tuple[str, str], list[Run]]:
    out: dict[tuple[str, str], list[Run]] = defaultdict(list)
    for r in runs:
        out[(r.task, r.algo)].append(r)
    return dict(sorted(out.items()))
