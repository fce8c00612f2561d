"""Reproduction plans (paper Fig. 1 and Fig. 2) and the launchers that run them.

* ``local`` (default): runs one after another, or in a process pool (``workers > 1``), one torch
  thread per run;
* ``ray``: Ray Tune (optional extra ``mbpge[ray]``): ``tune.Tuner`` over a grid of run specs,
  ``tune.with_resources`` (1 CPU per run by default), ``tune.report`` after every iteration;
  ``address="auto"`` joins an existing cluster.

Both launchers call :func:`~mbpge.experiments.runs.train_run` with the same arguments, so they
write identical run folders; a finished run is skipped when a plan is launched again.
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing as mp
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from mbpge.algorithms.base import deep_update
from mbpge.config import ConfigError, positive_int, require
from mbpge.experiments.loading import variant_label
from mbpge.experiments.runs import resolve_config, run_dir, train_run

FIGURE1_TASKS = ("Hopper", "Walker2d", "HalfCheetah", "Swimmer")
FIGURE1_ALGOS = ("ppo", "trpo", "mbmpo", "mbpge", "mbpge-det")
FIGURE2_ALPHAS = (1.0, 0.8, 0.6)
PAPER_STEPS = 400_000
STANDARD_TASKS = ("Hopper", "Walker2d", "HalfCheetah")
STANDARD_ALGOS = ("ppo", "mbpge", "mbpge-plus", "mbpge-plus-nr5")
MIDSTD: dict[str, Any] = {"ppo": {"obs_norm": True, "init_std": 0.6, "target_kl": 0.05}}
"""mbpge-plus-nr5's exploration settings for every task (``mbpge-plus-nr5-midstd``), from the
third round of the screen on seed 10 (``results/beyond/standard_exploration``): observation
normalisation, an initial policy std of 0.6 (between the paper's 1.0 and the zoo's 0.135) and
PPO's KL stop, where the std 0.135 of HalfCheetah's settings made Hopper and Walker2d worse."""
STANDARD_TUNED: dict[str, tuple[tuple[str, str, dict[str, Any]], ...]] = {
    "Hopper": (("mbpge-plus-nr5", "mbpge-plus-nr5-midstd", MIDSTD),),
    "Walker2d": (("mbpge-plus-nr5", "mbpge-plus-nr5-midstd", MIDSTD),),
    "HalfCheetah": (
        ("ppo", "ppo-lowstd", {"obs_norm": True, "init_std": 0.135}),
        (
            "mbpge-plus-nr5",
            "mbpge-plus-nr5-lowstd",
            {"ppo": {"obs_norm": True, "init_std": 0.135, "target_kl": 0.05}},
        ),
        ("mbpge-plus-nr5", "mbpge-plus-nr5-midstd", MIDSTD),
    ),
}
"""Per task, ``(algo, label, overrides)`` of ours with exploration settings chosen on the
screen seed 10 (``results/beyond/standard_exploration``). The ``-lowstd`` pair is HalfCheetah's
alone, as the zoo's entries carry theirs per task (its ``log_std_init: -2``, std 0.135, and
VecNormalize on HalfCheetah): the initial policy std 0.135 with observation normalisation (and
for MBPGE's many updates at that std, PPO's KL stop); the same settings made Hopper and Walker2d
worse in that screen. ``mbpge-plus-nr5-midstd`` (:data:`MIDSTD`) is one setting for all three."""
STANDARD_PEERS = ("sb3-ppo", "sb3-sac")
STANDARD_HORIZON = 1000
STANDARD_EVAL_EVERY = 5000
"""The field's benchmark (issue 31): Gymnasium v5's own 1000-step episodes, every run scored by
a periodic evaluation (10 episodes of the mean action every 5k real steps)."""
EXPERIMENTS = ("figure1", "figure2", "standard")


@dataclass(frozen=True)
class RunSpec:
    """One run of a plan: ``label`` names its folder (``OUT/task/label/seed<seed>``)."""

    algo: str
    task: str
    seed: int
    steps: int
    out: str
    label: str
    overrides: dict[str, Any] = field(default_factory=dict)
    profile: str = "default"
    horizon: int | None = None
    """Episode length (None: the task's own, 200 for the paper's tasks)."""
    eval_every: int | None = None
    """Real steps between periodic evaluations (None: none)."""

    def __hash__(self) -> int:
        return hash((self.algo, self.task, self.seed, self.label))


def plan(
    experiment: str,
    seeds: int,
    steps: int,
    out: str | Path,
    tasks: tuple[str, ...] | None = None,
    overrides: dict[str, Any] | None = None,
    profile: str = "default",
    horizon: int | None = None,
) -> tuple[list[RunSpec], list[str]]:
    """The runs of ``figure1``, ``figure2`` or ``standard`` in ``profile`` (episodes of
    ``horizon`` steps; None: the experiment's own); returns (specs, notes about what was left
    out). (8 parameters: the reproduce command's options.)"""
    if experiment not in EXPERIMENTS:
        raise ConfigError(f"unknown experiment {experiment!r}; allowed: {', '.join(EXPERIMENTS)}")
    require(seeds, positive_int, "seeds", "an integer >= 1")
    require(steps, positive_int, "steps", "an integer >= 1")
    out = str(Path(out).resolve())
    notes: list[str] = []
    specs: list[RunSpec] = []
    if experiment == "standard":
        return standard_plan(seeds, steps, out, tasks, overrides, profile, horizon)
    if experiment == "figure1":
        tasks = tasks or FIGURE1_TASKS
        for algo in FIGURE1_ALGOS:
            for task in tasks:
                resolve_config(algo, overrides, task, profile=profile, horizon=horizon)
                specs += [
                    RunSpec(
                        algo, task, s, steps, out, algo, dict(overrides or {}), profile, horizon
                    )
                    for s in range(seeds)
                ]
    else:
        tasks = tasks or ("Hopper",)
        for alpha in FIGURE2_ALPHAS:
            o = {**(overrides or {}), "alpha": alpha}
            for task in tasks:
                resolve_config("mbpge", o, task, profile=profile, horizon=horizon)
                specs += [
                    RunSpec(
                        "mbpge",
                        task,
                        s,
                        steps,
                        out,
                        variant_label("mbpge", "alpha", alpha),
                        o,
                        profile,
                        horizon,
                    )
                    for s in range(seeds)
                ]
    return specs, notes


def standard_plan(
    seeds: int,
    steps: int,
    out: str,
    tasks: tuple[str, ...] | None,
    overrides: dict[str, Any] | None,
    profile: str,
    horizon: int | None,
) -> tuple[list[RunSpec], list[str]]:
    """``standard``: :data:`STANDARD_ALGOS` and, where the ``bench`` extra is installed,
    :data:`STANDARD_PEERS` on :data:`STANDARD_TASKS` with 1000-step episodes and the periodic
    evaluation; ``overrides`` apply to our algorithms only (the peers run the zoo's values).
    (7 parameters: :func:`plan`'s, less the experiment.)"""
    from mbpge.experiments.peers import ZOO

    horizon = STANDARD_HORIZON if horizon is None else horizon
    tasks = tasks or STANDARD_TASKS
    notes: list[str] = []
    specs: list[RunSpec] = []

    def ours(algo: str, task: str, label: str, values: dict[str, Any]) -> list[RunSpec]:
        resolve_config(algo, values, task, profile=profile, horizon=horizon)  # checked first
        return [
            RunSpec(algo, task, s, steps, out, label, values, profile, horizon, STANDARD_EVAL_EVERY)
            for s in range(seeds)
        ]

    for algo in STANDARD_ALGOS:
        for task in tasks:
            specs += ours(algo, task, algo, dict(overrides or {}))
    for task in tasks:
        for algo, label, tuned in STANDARD_TUNED.get(task, ()):
            specs += ours(algo, task, label, deep_update(tuned, overrides or {}))
    try:
        import stable_baselines3  # noqa: F401
    except ImportError:
        notes.append("peers left out: pip install 'mbpge[bench]' runs SB3 PPO and SAC beside ours")
        return specs, notes
    for peer in STANDARD_PEERS:
        for task in tasks:
            if task not in ZOO[peer]:
                notes.append(f"{peer} left out on {task}: the zoo has no tuned values for it")
                continue
            specs += [
                RunSpec(peer, task, s, steps, out, peer, {}, profile, horizon, STANDARD_EVAL_EVERY)
                for s in range(seeds)
            ]
    return specs, notes


def run_spec(spec: RunSpec, on_iteration=None) -> str:
    import torch

    torch.set_num_threads(1)  # one thread per run: runs side by side do not oversubscribe cores
    if spec.algo.startswith("sb3-"):
        from mbpge.experiments.peers import train_peer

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
    folder = train_run(
        spec.algo,
        spec.task,
        spec.steps,
        spec.seed,
        spec.out,
        spec.overrides,
        progress=False,
        label=spec.label,
        resume=_resumable(spec),
        on_iteration=on_iteration,
        profile=spec.profile,
        horizon=spec.horizon,
        eval_every=spec.eval_every,
    )
    return str(folder)


def _resumable(spec: RunSpec) -> bool:
    """A plan relaunched after a crash continues unfinished runs from their checkpoints."""
    folder = run_dir(spec.out, spec.task, spec.label, spec.seed)
    return (folder / "checkpoints" / "latest.pt").exists() and not (
        folder / "summary.json"
    ).exists()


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
    return [str(run_dir(s.out, s.task, s.label, s.seed)) for s in specs]


@contextmanager
def ray_session(address: str | None, num_cpus: int | None):
    """Ray, started here (locally with ``num_cpus``, or joined at ``address``) unless it runs
    already, and shut down afterwards if started here."""
    try:
        import ray
    except ImportError as e:
        raise ConfigError("Ray is an optional extra: pip install 'mbpge[ray]'") from e
    started = not ray.is_initialized()
    if started:
        ray.init(address=address, num_cpus=None if address else num_cpus,
                 include_dashboard=False, log_to_driver=False)  # fmt: skip
    try:
        yield
    finally:
        if started:
            ray.shutdown()
