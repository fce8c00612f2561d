"""The studies to reproduce (paper Fig. 1 and Fig. 2, the standard benchmark) and the launchers
that run them.

* ``local`` (default): runs one after another, or in a process pool (``workers > 1``), one torch
  thread per run;
* ``ray``: Ray Tune (optional extra ``mbpge[ray]``): ``tune.Tuner`` over a grid of run specs,
  ``tune.with_resources`` (1 CPU per run by default), ``tune.report`` after every iteration;
  ``address="auto"`` joins an existing cluster.

Both launchers call :func:`~mbpge.running.training.train_run` with the same arguments, so they
write identical run folders; a finished run is skipped when a study is launched again.
"""

from __future__ import annotations

import concurrent.futures as cf
import dataclasses
import multiprocessing as mp
import os
import shutil
import tempfile
from contextlib import contextmanager
from dataclasses import asdict
from pathlib import Path
from typing import Any

from mbpge.config import (
    ConfigError,
    deep_update,
    flat,
    nested,
    positive_int,
    require,
    step_count,
)
from mbpge.running import studies
from mbpge.running.peers import is_peer
from mbpge.running.run_folder import RunFolder
from mbpge.running.spec import RunSpec, run_config
from mbpge.running.training import train_run

EXPERIMENTS = studies.launchable()
"""The studies ``mbpge reproduce`` runs: every data file ``studies/<name>.yaml`` that lists
``forms`` (its tasks, default seeds and steps, horizon, evaluation, forms and peers); adding a
study is adding its file."""


def study(experiment: str) -> dict[str, Any]:
    """The study ``experiment`` from its data file (a ConfigError naming the known ones)."""
    if experiment not in EXPERIMENTS:
        raise ConfigError(f"unknown experiment {experiment!r}; allowed: {', '.join(EXPERIMENTS)}")
    return studies.load(experiment)


MAX_SEEDS = 100
"""The most seeds a study runs (0..99): a count past it is a typo, not a study (10 million
specs took minutes to list before any output)."""


def study_runs(
    experiment: str,
    seeds: int | None = None,
    steps: int | None = None,
    out: str | Path = "runs/reproduce",
    tasks: tuple[str, ...] | None = None,
    overrides: dict[str, Any] | None = None,
    profile: str = "default",
    horizon: int | None = None,
) -> tuple[list[RunSpec], list[str]]:
    """The runs of a study (:data:`EXPERIMENTS`) in ``profile``: its forms on its tasks (or
    ``tasks``), seeds ``0..seeds-1`` and ``steps`` real steps (None: the study's own), episodes
    of ``horizon`` steps (None: the study's); ``overrides`` apply to our algorithms (the peers
    run the zoo's values). Returns (specs, notes about what was left out)."""
    data = study(experiment)
    seeds = data["seeds"] if seeds is None else seeds
    steps = data["steps"] if steps is None else steps
    require(seeds, lambda n: positive_int(n) and n <= MAX_SEEDS, "seeds",
            f"an integer from 1 to {MAX_SEEDS} (seeds 0..seeds-1)")  # fmt: skip
    require(steps, step_count, "steps")
    out = str(Path(out).resolve())
    horizon = data.get("horizon") if horizon is None else horizon
    tasks = tuple(tasks or data["tasks"])
    twice = sorted({t for t in tasks if tasks.count(t) > 1})
    if twice:
        raise ConfigError(f"--tasks names {twice[0]} twice; allowed: each task once")
    common = dict(out=out, profile=profile, horizon=horizon, eval_every=data.get("eval_every"))
    specs: list[RunSpec] = []
    per_form, notes = overrides_by_form(data["forms"], overrides or {})
    for form, mine in zip(data["forms"], per_form, strict=True):
        values = form_values(form, mine, data.get("varies", ()))
        for task in form.get("tasks") or tasks:
            if task not in tasks:
                continue
            run_config(form["algo"], values, task, profile=profile, horizon=horizon)
            label = form.get("label", form["algo"])
            specs += [RunSpec(form["algo"], task, seed=s, steps=steps, label=label,
                              overrides=values, **common) for s in range(seeds)]  # fmt: skip
    peers, peer_notes = peer_specs(data.get("peers", ()), tasks, seeds, steps, common)
    return specs + peers, notes + peer_notes


def has_key(algo: str, key: str) -> bool:
    """``algo``'s config has the dotted ``key`` (a field, or a field of a nested config)."""
    from mbpge.algorithms import ALGO_VARIANTS, ALGORITHMS

    config = ALGORITHMS[ALGO_VARIANTS.get(algo, (algo, {}))[0]].config_cls()
    for part in key.split("."):
        if not dataclasses.is_dataclass(config) or part not in {
            f.name for f in dataclasses.fields(config)
        }:
            return False
        config = getattr(config, part)
    return True


def overrides_by_form(forms: list[dict], overrides: dict[str, Any]):
    """``--set`` for a study of several methods: each key goes to the forms whose config has
    it (``n_r`` to MBPGE's, ``lr`` to PPO's, ``ppo.lr`` to the model-based ones'); a key no
    form has is refused. Returns (the overrides per form, notes of the keys some forms skip)."""
    dotted = flat(overrides)
    has = {k: [has_key(f["algo"], k) for f in forms] for k in dotted}
    for k, where in has.items():
        if not any(where):
            algos = sorted({f["algo"] for f in forms})
            raise ConfigError(f"--set {k}: no method of this study has it ({', '.join(algos)})")
    per_form = [nested({k: v for k, v in dotted.items() if has[k][i]}) for i in range(len(forms))]
    notes = []
    for k, where in has.items():
        if not all(where):
            algos = [f.get("label", f["algo"]) for f, h in zip(forms, where, strict=True) if h]
            notes.append(f"--set {k} applies to {', '.join(algos)} only")
    return per_form, notes


def form_values(form: dict, overrides: dict[str, Any], varies) -> dict[str, Any]:
    """A form's config values: its own, the user's overrides over them, and the keys the study
    ``varies`` kept at the form's."""
    own = form.get("set") or {}
    return deep_update(deep_update(own, overrides), {k: own[k] for k in varies if k in own})


def peer_specs(peers, tasks, seeds: int, steps: int, common: dict) -> tuple[list[RunSpec], list]:
    """The SB3 peers' runs where the ``bench`` extra is installed and the zoo has values."""
    if not peers:
        return [], []
    try:
        import stable_baselines3  # noqa: F401
    except ImportError:
        return [], ["peers left out: pip install 'mbpge[bench]' runs SB3 PPO and SAC beside ours"]
    from mbpge.running.peers import ZOO

    specs, notes = [], []
    for peer in peers:
        for task in tasks:
            if task not in ZOO[peer]:
                notes.append(f"{peer} left out on {task}: the zoo has no tuned values for it")
                continue
            specs += [
                RunSpec(peer, task, seed=s, steps=steps, label=peer, **common) for s in range(seeds)
            ]
    return specs, notes


def run_spec(spec: RunSpec, on_iteration=None) -> str:
    import torch

    torch.set_num_threads(1)  # one thread per run: runs side by side do not oversubscribe cores
    if is_peer(spec.algo):
        from mbpge.running.peers import train_peer

        return str(
            train_peer(
                spec.algo,
                spec.task,
                spec.steps,
                spec.seed,
                spec.out,
                spec.eval_every,
                horizon=spec.horizon,
            )
        )
    folder = train_run(spec, progress=False, resume=_resumable(spec), on_iteration=on_iteration)
    return str(folder)


def _resumable(spec: RunSpec) -> bool:
    """A study relaunched after a crash continues unfinished runs from their checkpoints."""
    folder = RunFolder(spec.folder)
    return folder.latest.exists() and not folder.finished


def launch_local(specs: list[RunSpec], workers: int = 1) -> list[str]:
    if workers <= 1:
        return [run_spec(s) for s in specs]
    with cf.ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn")) as pool:
        return list(pool.map(run_spec, specs))


def _ray_trainable(config: dict[str, Any]) -> None:
    from ray import tune

    spec = RunSpec(**config["spec"])

    def report(stats: dict[str, float]) -> None:
        tune.report(
            {
                "real_steps": stats["real_steps"],
                "return_real_mean": stats.get("return_real_mean", float("nan")),
            }
        )

    folder = run_spec(spec, on_iteration=report)
    tune.report({"done_folder": folder, "real_steps": spec.steps})


def launch_ray(
    specs: list[RunSpec],
    address: str | None = None,
    cpus_per_run: float = 1.0,
    num_cpus: int | None = None,
) -> list[str]:
    """Run every spec as a Ray Tune trial; run folders are written by the trials themselves at
    the spec's absolute ``out`` path (a shared file system on a multi-node cluster)."""
    with ray_session(address, num_cpus):
        from ray import tune

        storage = Path(specs[0].out) / "_ray"
        tuner = tune.Tuner(
            tune.with_resources(_ray_trainable, {"cpu": cpus_per_run}),
            param_space={"spec": tune.grid_search([asdict(s) for s in specs])},
            tune_config=tune.TuneConfig(reuse_actors=False),
            run_config=tune.RunConfig(name="reproduce", storage_path=str(storage), verbose=0),
        )
        results = tuner.fit()
        errors = [r.error for r in results if r.error is not None]
        if errors:
            raise RuntimeError(f"{len(errors)} Ray trials failed; first: {errors[0]}")
    return [str(s.folder) for s in specs]


def check_address(address: str, timeout_s: float = 5.0) -> None:
    """``--address`` checked before Ray tries it (Ray retries a dead address for minutes,
    logging every try): ``auto``, or ``HOST:PORT`` / ``ray://HOST:PORT`` where something
    accepts a TCP connection within ``timeout_s``; else a ConfigError saying which."""
    import socket

    if address == "auto":
        return
    host, sep, port = address.removeprefix("ray://").rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ConfigError(
            f"--address {address}: give the Ray head's HOST:PORT (e.g. 10.0.0.5:6379), "
            "ray://HOST:PORT for Ray Client, or auto"
        )
    try:
        socket.create_connection((host, int(port)), timeout=timeout_s).close()
    except OSError as e:
        raise ConfigError(
            f"--address {address}: nothing accepts connections there within {timeout_s:g} s "
            f"({e.strerror or type(e).__name__}); start the cluster (ray start --head) or give "
            "its head's address"
        ) from None


@contextmanager
def ray_session(address: str | None, num_cpus: int | None):
    """Ray, started here (locally with ``num_cpus``, or joined at ``address``) unless it runs
    already, and shut down afterwards if started here. A local Ray started here keeps its
    session files (logs, sockets) in a temporary folder of its own, removed afterwards, unless
    ``RAY_TMPDIR`` names one: a command leaves nothing outside its ``--out``."""
    try:
        import ray
    except ImportError as e:
        raise ConfigError("Ray is an optional extra: pip install 'mbpge[ray]'") from e
    started = not ray.is_initialized()
    if started and address is not None:
        check_address(address)
    session = None
    if started and address is None and not os.environ.get("RAY_TMPDIR"):
        session = tempfile.mkdtemp(prefix="mbpge-ray-")  # short: Ray's socket paths are limited
    if started:
        ray.init(address=address, num_cpus=None if address else num_cpus,
                 include_dashboard=False, log_to_driver=False,
                 **({"_temp_dir": session} if session else {}))  # fmt: skip
    try:
        yield
    finally:
        if started:
            ray.shutdown()
        if session:
            shutil.rmtree(session, ignore_errors=True)
