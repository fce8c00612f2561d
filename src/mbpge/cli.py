"""The ``mbpge`` command line: train, config, evaluate, plot (reproduce: see experiments.launch)."""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path
from typing import Any

import torch
import yaml

from mbpge.algorithms import ALGO_VARIANTS
from mbpge.checkpoint import CheckpointError
from mbpge.config import (
    MAX_STEPS,
    ConfigError,
    deep_update,
    positive_int,
    require,
    step_count,
)
from mbpge.errors import EnvError, NonFiniteError, Parser, RenderError
from mbpge.running.peers import is_peer
from mbpge.running.run_folder import RunFolder, check_writable, is_utf8
from mbpge.running.spec import RunSpec, run_config
from mbpge.running.training import RunInterrupted, train_run


def path_text(text: str) -> str:
    """A path option's value: an empty one (``--out ''``) is a mistake, not "here" or "not
    given"."""
    if not text.strip():
        raise argparse.ArgumentTypeError("an empty path; give a file or folder name")
    return text


def parse_set(items: list[str]) -> dict[str, Any]:
    """``key=value`` pairs (dotted keys for nested configs, YAML values) -> nested dict, parsed
    by OmegaConf's dot-list grammar (``1e-4`` is a float, ``null`` is None, ``[16, 16]`` a
    list), the one value parser ``--config`` files share; anything else is a ConfigError."""
    from omegaconf import OmegaConf

    seen = set()
    for item in items:
        key = item.split("=", 1)[0]
        if "=" not in item or not key or any(not part for part in key.split(".")):
            raise ConfigError(
                f"--set expects key=value (dotted keys for nested ones), got {item!r}"
            )
        clash = [k for k in seen if k == key or key.startswith(k + ".") or k.startswith(key + ".")]
        if clash:  # as --config refuses a key twice: which one was meant?
            raise ConfigError(f"--set gives {key} and {clash[0]}, the same key twice; allowed: "
                              "each key once")  # fmt: skip
        seen.add(key)
    try:
        return OmegaConf.to_container(OmegaConf.from_dotlist(list(items)))
    except Exception as e:  # YAML and OmegaConf grammar errors of a value
        first = (str(e).splitlines() or [type(e).__name__])[0]
        raise ConfigError(f"--set {' '.join(items)}: a value does not parse ({first})") from None


def train_epilog() -> str:
    """Every config key ``--set`` accepts, per algorithm, with the value a run resolves it to
    (``--profile default``, a task with known reward and termination) and its docstring."""
    from mbpge.algorithms import ALGORITHMS
    from mbpge.configdoc import config_help

    parts = [
        "config keys for --set KEY=VALUE, shown with the value a run of --profile default "
        "resolves them to\n(per-task values such as Walker2d's alpha 0.8, --profile paper and "
        "your own env's learned heads:\n`mbpge config --algo A --task T --profile P` prints "
        "the whole resolved config;\nat episodes of 1000 steps or more, e.g. a Gymnasium id at "
        "its own horizon, ppo's default profile\nlays its long-episode base over these: "
        "`mbpge config --algo ppo --task Hopper-v5` shows it):"
    ]
    for name, cls in ALGORITHMS.items():
        resolved = cls.resolve_config(cls.default_config(None, "default"), None, None)
        parts.append(f"\n{name} ({cls.config_cls.__name__}):")
        parts += config_help(cls.config_cls, default=resolved)
    return "\n".join(parts)


PROFILE_HELP = (
    "settings profile: 'default' (this project's measured choices) or 'paper' (every setting "
    "the paper states; see docs/profiles.md)"
)


class HelpFormatter(argparse.RawDescriptionHelpFormatter, argparse.ArgumentDefaultsHelpFormatter):
    """Keeps the epilog's line breaks and shows every option's default."""


def add_run_options(p: argparse.ArgumentParser, peers: bool = False) -> None:
    """The options ``train`` and ``config`` share: what run, on what, with which settings
    (``train`` also runs the SB3 peers)."""
    from mbpge.running.peers import PEERS
    from mbpge.tasks.base import PROFILES

    algos = list(ALGO_VARIANTS) + (list(PEERS) if peers else [])
    p.add_argument("--algo", choices=algos, default="mbpge")
    p.add_argument(
        "--task",
        default="Hopper",
        help="a paper task, a Gymnasium id, or module:id (imports module, which registers id)",
    )
    add_horizon(p)
    p.add_argument("--profile", choices=list(PROFILES), default="default", help=PROFILE_HELP)
    p.add_argument("--device", default="cpu", choices=["cpu", "cuda"])
    p.add_argument("--config", type=path_text, help="YAML file of config overrides (a mapping)")
    add_set(p, "config overrides on top of --config, e.g. alpha=0.8 ppo.lr=1e-4 model.preset=paper")


def add_horizon(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--horizon",
        type=int,
        help="episode length in steps (default: 200 for the paper's tasks, a Gymnasium id's own "
        "max_episode_steps, e.g. Hopper-v5 1000, Reacher-v5 50)",
    )


def add_set(p: argparse.ArgumentParser, help: str) -> None:
    p.add_argument("--set", nargs="+", action="extend", default=[], metavar="KEY=VALUE", help=help)


def add_train(sub) -> None:
    t = sub.add_parser(
        "train",
        help="train one run into OUT/<task>/<algo>/seed<seed>",
        epilog=train_epilog(),
        formatter_class=HelpFormatter,
    )
    add_run_options(t, peers=True)
    t.add_argument("--steps", type=int, default=100_000, help="real environment steps")
    t.add_argument("--seed", type=int, default=0, help="the run's seed")
    t.add_argument("--out", default="runs", type=path_text, help="folder of run folders")
    t.add_argument(
        "--label",
        help="name of the run's folder and curve (OUT/TASK/LABEL/seedN; default: the algo), "
        "e.g. to tell settings of one algo apart",
    )
    t.add_argument(
        "--resume",
        action="store_true",
        help="continue the run in its folder from its newest readable checkpoint; with more "
        "--steps than a finished run had, extend it (its summary is kept as summary_<steps>.json)",
    )
    t.add_argument("--checkpoint-every", type=int, default=10, help="iterations per checkpoint")
    t.add_argument(
        "--eval-every",
        type=int,
        metavar="STEPS",
        help="evaluate every STEPS real steps into evaluations.csv: --eval-episodes episodes of "
        "the mean action on a separate env whose steps are not counted (default: no periodic "
        "evaluation)",
    )
    t.add_argument(
        "--eval-episodes", type=int, default=10, help="episodes of each evaluation (and the final)"
    )
    t.add_argument("--no-progress", action="store_true", help="no progress bar")
    t.add_argument(
        "--threads",
        type=int,
        default=1,
        help="torch intra-op threads (1: runs side by side do not oversubscribe)",
    )


def add_analysis(sub) -> None:
    c = sub.add_parser(
        "config", help="print the fully resolved config a run would record (YAML), without training"
    )
    add_run_options(c)
    e = sub.add_parser("evaluate", help="evaluate the latest checkpoint of a run folder")
    e.add_argument("run", type=path_text, help="a run folder")
    e.add_argument("--episodes", type=int, help="episodes (default: 10; 1 with --video)")
    e.add_argument("--stochastic", action="store_true", help="sample actions (default: mean)")
    e.add_argument(
        "--video",
        metavar="FILE",
        type=path_text,
        help="instead, record --episodes deterministic episodes (default 1) into FILE (.mp4 or "
        ".gif), rendered headless (MUJOCO_GL, else EGL, then OSMesa)",
    )
    e.add_argument("--size", type=int, help="video frames are SIZE x SIZE pixels (default: 480)")
    e.add_argument("--video-steps", type=int, help="at most this many steps per video episode")
    pl = sub.add_parser(
        "plot",
        help="learning curves (each seed thin, the mean bold) and tables of run folders",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    pl.add_argument(
        "runs", nargs="+", type=path_text, help="run folders or folders that contain them"
    )
    pl.add_argument(
        "--out", default="curves.png", type=path_text, help="PNG to write (--evaluations: a folder)"
    )
    pl.add_argument(
        "--evaluations",
        action="store_true",
        help="the standard benchmark's report from the runs' evaluations.csv (ours and the "
        "peers'): OUT/<task>.md and OUT/<task>.png",
    )
    pl.add_argument("--table", type=path_text, help="also write a markdown summary table here")
    pl.add_argument("--window", type=int, help="episodes averaged per curve point (10)")
    pl.add_argument(
        "--label-by",
        metavar="KEY",
        help="label runs by a resolved config value instead of their run label, e.g. alpha "
        "(mbpge runs become mbpge-alpha1, mbpge-alpha0.8, ...; runs without KEY keep theirs)",
    )
    pl.add_argument(
        "--at",
        type=int,
        nargs="+",
        help="real steps at which the table gives the return (25000 50000 100000)",
    )


def add_reproduce(sub) -> None:
    from mbpge.tasks.base import PROFILES

    r = sub.add_parser(
        "reproduce",
        help="the paper's experiments, multi-seed, then plots",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    from mbpge.running import studies

    r.add_argument(
        "experiment",
        choices=list(studies.launchable()),
        help="a study file of mbpge/running/studies/ (standard: Hopper, Walker2d, "
        "HalfCheetah with 1000-step episodes, ours and the "
        "SB3 peers (extra 'bench'), scored by an evaluation every 5k real steps",
    )
    r.add_argument("--seeds", type=int, help="seeds 0..N-1 (default: the study's; standard 3)")
    r.add_argument(
        "--steps", type=int, help="real steps per run (default: the study's; standard 1e5)"
    )
    r.add_argument(
        "--tasks",
        nargs="+",
        help="default: Hopper Walker2d HalfCheetah Swimmer (figure1) or Hopper (figure2)",
    )
    r.add_argument("--out", default="runs/reproduce", type=path_text)
    add_horizon(r)
    r.add_argument("--profile", choices=list(PROFILES), default="default", help=PROFILE_HELP)
    r.add_argument("--launcher", choices=["local", "ray"], default="local")
    r.add_argument("--workers", type=int, default=1, help="local launcher: parallel processes")
    r.add_argument("--address", help="ray launcher: cluster address, e.g. auto")
    add_set(r, "config overrides, each applied to the methods whose config has the key")


def add_diagnose(sub) -> None:
    d = sub.add_parser(
        "diagnose",
        help="compounding error of trained model-based runs: real vs imagined prefix returns "
        "(closed loop) and the open-loop state error per step",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    d.add_argument("runs", nargs="+", type=path_text, help="run folders of mbpge or mbpge-det runs")
    d.add_argument("--episodes", type=int, help="fresh real episodes (default: 10)")
    d.add_argument("--copies", type=int, help="imagined copies per episode (default: 10)")
    d.add_argument("--seed", type=int, help="the episodes' seed (default: 12345)")
    d.add_argument("--out", default="compounding", type=path_text, help="writes OUT.md and OUT.png")
    d.add_argument(
        "--logs",
        action="store_true",
        help="from the runs' progress.csv alone (no checkpoint; folders or folders of them): "
        "the fictitious share of the update, imagined vs real return gains, and the size of "
        "the PPO updates as the policy narrows",
    )


def build_parser() -> argparse.ArgumentParser:
    p = Parser(prog="mbpge", description="Model-Based Policy Gradient Enrichment")
    sub = p.add_subparsers(dest="command", required=True)
    add_train(sub)
    add_analysis(sub)
    add_reproduce(sub)
    add_diagnose(sub)
    add_tune(sub)
    add_confirm(sub)
    return p


def add_confirm(sub) -> None:
    c = sub.add_parser(
        "confirm",
        help="run a committed plan.yaml's confirmation (docs/plans.md): every planned run, or "
        "the labels, tasks and seeds named; finished runs are skipped, unfinished ones resumed",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    c.add_argument(
        "plan",
        type=path_text,
        help="a committed plan.yaml; its runs go to the plan's 'runs' folder",
    )
    c.add_argument("--labels", nargs="+", help="default: every method the plan compares")
    c.add_argument("--tasks", nargs="+", help="default: every planned task")
    c.add_argument("--seeds", nargs="+", type=int, help="default: every planned seed")
    c.add_argument("--workers", type=int, default=1, help="parallel processes")
    c.add_argument("--dry-run", action="store_true", help="list the runs, run nothing")


def add_tune(sub) -> None:
    t = sub.add_parser(
        "tune",
        help="search config keys with Optuna's sampler in Ray Tune, ASHA stopping trials early "
        "on the periodic evaluation (extra 'tune'); every trial a run folder",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    t.add_argument("--algo", choices=list(ALGO_VARIANTS), required=True)
    t.add_argument("--task", required=True, help="a paper task or a Gymnasium id")
    t.add_argument(
        "--space", required=True, type=path_text, help="YAML: key -> distribution (docs/tuning.md)"
    )
    t.add_argument("--trials", type=int, required=True, help="trials Optuna proposes")
    t.add_argument("--steps", type=int, required=True, help="real steps of an unstopped trial")
    add_horizon(t)
    t.add_argument("--seed", type=int, default=10, help="every trial's seed (screens: 10-19)")
    t.add_argument("--eval-every", type=int, help="real steps between evaluations (steps/10)")
    t.add_argument("--grace", type=int, help="real steps before ASHA may stop (one evaluation)")
    t.add_argument(
        "--out",
        default="runs/tune",
        type=path_text,
        help="run folders, trials.md/csv and best.yaml",
    )
    t.add_argument("--workers", type=int, default=1, help="trials at once (CPUs locally)")
    t.add_argument("--address", help="a Ray cluster's address, e.g. auto (default: local)")
    t.add_argument("--config", type=path_text, help="YAML file of config overrides for every trial")
    add_set(t, "config overrides applied to every trial")


def dotted_keys(values: dict[str, Any], prefix: str = "") -> list[str]:
    """The leaf keys of nested overrides, dotted (``{"ppo": {"lr": 1}}`` -> ``["ppo.lr"]``)."""
    out = []
    for k, v in values.items():
        out += dotted_keys(v, f"{prefix}{k}.") if isinstance(v, dict) else [f"{prefix}{k}"]
    return out


def cmd_tune(args: argparse.Namespace) -> None:
    from mbpge.workflows.tune import TuneSpec, check_search, read_space, run_search

    for name in ("trials", "steps", "workers", "eval_every", "grace"):
        value = getattr(args, name)
        if value is not None:  # real-step values take a run's bound, counts 2^31-1
            rule = positive_int if name in ("trials", "workers") else step_count
            require(value, rule, "--" + name.replace("_", "-"))
    check_seed(args.seed)
    overrides = overrides_of(args)
    run_config(args.algo, overrides, args.task, horizon=args.horizon)  # fails before Ray
    space = read_space(args.space, args.algo, args.task, args.horizon, overrides)
    both = sorted(set(space) & set(dotted_keys(overrides)))
    if both:
        raise ConfigError(
            f"{', '.join(both)} is both in --space {args.space} and set by --set/--config; a "
            "key is searched or fixed, not both (leave it out of one)"
        )
    ts = TuneSpec(
        args.algo, args.task, space=space, trials=args.trials, steps=args.steps, out=args.out,
        seed=args.seed, horizon=args.horizon, eval_every=args.eval_every, grace=args.grace,
        overrides=overrides, workers=args.workers, address=args.address,
    )  # fmt: skip
    check_search(Path(args.out), ts.steps, ts.every, ts.grace)
    if args.address is not None:
        from mbpge.running.launch import check_address

        check_address(args.address)
    rows = run_search(ts)
    stopped = sum(r["stopped_early"] for r in rows)
    print(f"{len(rows)} trials ({stopped} stopped early by ASHA): {Path(args.out) / 'trials.md'}")


def cmd_reproduce(args: argparse.Namespace) -> None:
    from mbpge.reporting.loading import comparable, find_runs
    from mbpge.reporting.plots import plot_curves
    from mbpge.reporting.tables import report
    from mbpge.running import studies
    from mbpge.running.launch import check_address, launch_local, launch_ray, study_runs

    evaluated = studies.load(args.experiment).get("eval_every") is not None
    require(args.workers, positive_int, "--workers")  # study_runs() checks --seeds and --steps
    if args.address is not None and args.launcher != "ray":
        raise ConfigError("--address is the Ray cluster's; give it with --launcher ray")
    if args.launcher == "ray" and args.address is not None:
        check_address(args.address)
    check_writable(Path(args.out))  # before a line says where the runs go
    specs, notes = study_runs(
        args.experiment,
        args.seeds,  # None: the study's own (studies/<experiment>.yaml)
        args.steps,
        args.out,
        tuple(args.tasks) if args.tasks else None,
        parse_set(args.set),
        args.profile,
        args.horizon,
    )
    for n in notes:
        print(f"note: {n}")
    print(f"{len(specs)} runs with the {args.launcher} launcher into {args.out}")
    if args.launcher == "ray":
        folders = launch_ray(specs, address=args.address)
    else:
        folders = launch_local(specs, workers=args.workers)
    out = Path(args.out)
    if evaluated:  # scored by the periodic evaluation, ours and the peers' alike
        from mbpge.reporting.standard import report_standard

        written = report_standard(folders, out)
        for path in written:
            print(f"written: {path}")
        if not written:
            every = studies.load(args.experiment)["eval_every"]
            print(f"no evaluation yet: the runs evaluate every {every:,} real steps")
        return
    runs, notes = comparable(find_runs(folders))
    steps = specs[0].steps
    png = plot_curves(runs, out / f"{args.experiment}.png")
    at = tuple(a for a in (25_000, 50_000, 100_000) if a < steps) + (steps,)
    table = noted(notes) + report(runs, at=at)
    (out / f"{args.experiment}.md").write_text(table)
    print(table)
    print(f"figure: {png}\ntables: {out / (args.experiment + '.md')}")


def cmd_confirm(args: argparse.Namespace) -> None:
    from mbpge.running.launch import launch_local
    from mbpge.workflows.confirm import (
        PlanError,
        git,
        off_plan,
        plan_commit,
        plan_specs,
        read_plan,
    )

    require(args.workers, positive_int, "--workers")
    path = Path(args.plan).resolve()
    try:
        specs = plan_specs(path, args.labels, args.tasks, args.seeds)
        plan_commit(path)
    except (PlanError, OSError) as e:
        raise ConfigError(str(e)) from None
    if git(path.parent, "status", "--porcelain", "--", path.name).stdout.strip():
        raise ConfigError(f"{path}: changed since its commit; commit the plan before its runs")
    check_specs(specs, str(path))  # every planned run checked before the first one starts
    plan = read_plan(path)
    todo = []
    for s in specs:
        run = RunFolder(s.folder)
        if not run.finished:
            todo.append(s)
            continue
        try:  # a finished folder counts only where its record is this plan's run, whole
            record = yaml.safe_load(run.record_path.read_text())
            why = off_plan(record, plan) if isinstance(record, dict) else ["no record"]
            why = why or run_differs(s, record)
            json.loads(run.summary_path.read_text())
        except (OSError, yaml.YAMLError, UnicodeDecodeError) as e:
            why = [f"its config.yaml does not read ({type(e).__name__})"]
        except json.JSONDecodeError:
            why = ["its summary.json does not read: resume the run with mbpge train ... --resume"]
        if why:
            raise ConfigError(
                f"{s.folder} holds a finished run that is not this plan's ({'; '.join(why)}); "
                "move it away (nothing was run)"
            )
    for s in todo:  # an unfinished run there is resumed: it must be the planned one
        started = RunFolder(s.folder).record_path
        try:
            record = yaml.safe_load(started.read_text()) if started.is_file() else None
        except (OSError, yaml.YAMLError, UnicodeDecodeError):
            record = "unreadable"
        why = ["its config.yaml does not read"] if record == "unreadable" else (
            run_differs(s, record) if isinstance(record, dict) else [])  # fmt: skip
        if why:
            raise ConfigError(f"{s.folder} holds an unfinished run that is not this plan's "
                              f"({'; '.join(why)}); move it away (nothing was run)")  # fmt: skip
    print(f"{len(specs)} planned runs, {len(specs) - len(todo)} finished, {len(todo)} to run")
    for s in todo:
        print(f"  {s.task} {s.name} seed {s.seed} -> {s.folder}")
    if not args.dry_run:
        launch_local(todo, workers=args.workers)


def run_differs(spec, record: dict) -> list[str]:
    """How a finished run's record differs from the run ``spec`` would make (empty where it is
    that run): ours by the whole resolved config, profile, horizon and evaluation (not only the
    plan's ``set``), the peers by the zoo's hyperparameters and the evaluation."""
    from mbpge.running.peers import is_peer, peer_record
    from mbpge.running.recovery import differences_note
    from mbpge.running.spec import resolve_run

    if is_peer(spec.algo):
        want = peer_record(spec.algo, spec.task, spec.seed, spec.steps, spec.horizon,
                           spec.eval_every, spec.eval_episodes)  # fmt: skip
        keys = ("hyperparameters", "horizon", "eval_every", "eval_episodes")
        return [f"{k} {record.get(k)!r}, planned {want[k]!r}" for k in keys
                if record.get(k) != want[k]]  # fmt: skip
    resolved = resolve_run(spec)
    if resolved.same_run(record):
        return []
    return [f"another config{differences_note(resolved, record) or ''}"]


def check_specs(specs, where: str) -> None:
    """Every run spec resolved and checked as its run would be, nothing written (ours by
    :func:`resolve_run`, the peers by their record): a mistake in the last method of a plan stops
    the first run from starting. A refusal names ``where`` (the plan), the method and the task."""
    from mbpge.config import seed_value
    from mbpge.running.peers import is_peer, peer_record
    from mbpge.running.spec import resolve_run

    for s in specs:
        try:
            if is_peer(s.algo):
                require(s.steps, step_count, "steps")  # as train_peer checks them
                require(s.horizon, positive_int, "horizon")
                require(s.seed, seed_value, "seed")
                peer_record(s.algo, s.task, s.seed, s.steps, s.horizon, s.eval_every,
                            s.eval_episodes)  # fmt: skip
            else:
                resolve_run(s)
        except (ConfigError, ValueError) as e:
            raise ConfigError(f"{where}: {s.name!r} on {s.task}: {e}") from None


MAX_THREADS = 1024
"""The most torch threads a run takes (100,000 crashed the process inside torch)."""


def cmd_train(args: argparse.Namespace) -> None:
    if not 1 <= args.threads <= MAX_THREADS:
        raise ConfigError(
            f"--threads must be an integer from 1 to {MAX_THREADS}, got {args.threads}"
        )
    if is_peer(args.algo):
        return train_peer_run(args)
    overrides = overrides_of(args)
    torch.set_num_threads(args.threads)
    spec = RunSpec(
        args.algo, args.task, seed=args.seed, steps=args.steps, out=args.out, label=args.label,
        overrides=overrides, profile=args.profile, horizon=args.horizon,
        eval_every=args.eval_every, eval_episodes=args.eval_episodes, device=args.device,
        checkpoint_every=args.checkpoint_every,
    )  # fmt: skip
    folder = train_run(spec, progress=not args.no_progress, resume=args.resume)
    print(f"run folder: {folder}")


def train_peer_run(args: argparse.Namespace) -> None:
    """``mbpge train --algo sb3-ppo|sb3-sac``: an SB3 peer with rl-baselines3-zoo's values,
    scored by its periodic evaluation, in ``OUT/<task>/<algo>/seed<seed>``; the options of our
    algorithms' settings and resumption do not apply to it (each refused, by name)."""
    from mbpge.running.peers import train_peer
    from mbpge.running.spec import build_task

    apart = {
        "--set": args.set,
        "--config": args.config,
        "--label": args.label,
        "--resume": args.resume,
        "--profile": args.profile != "default",
        "--device": args.device != "cpu",
        "--checkpoint-every": args.checkpoint_every != 10,
    }
    given = [flag for flag, on in apart.items() if on]  # fmt: skip
    if given:
        raise ConfigError(f"{', '.join(given)}: an SB3 peer runs the zoo's values from step 0 in "
                          f"a folder named {args.algo}; leave them out")  # fmt: skip
    if args.eval_every is None:
        raise ConfigError("an SB3 peer is scored by its periodic evaluation: give --eval-every "
                          "STEPS (the standard benchmark: 5000)")  # fmt: skip
    horizon = args.horizon if args.horizon is not None else build_task(args.task).horizon
    torch.set_num_threads(args.threads)
    folder = train_peer(args.algo, args.task, args.steps, args.seed, args.out, args.eval_every,
                        args.eval_episodes, horizon)  # fmt: skip
    print(f"run folder: {folder}")


def read_config_file(path: str) -> dict[str, Any]:
    """The overrides of a ``--config`` YAML file: a mapping (an empty file: none), its values
    parsed as ``--set`` parses them (OmegaConf's YAML: ``1e-4`` is a number)."""
    from omegaconf import DictConfig, OmegaConf

    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"--config {path}: {'a folder' if p.is_dir() else 'no such file'}")
    try:
        values = OmegaConf.load(p)
    except Exception as e:  # YAML errors, undecodable bytes, a top level that is no mapping
        first = " ".join(str(e).split())[:240] or type(e).__name__  # one line, the key named
        if "Invalid loaded object type" in first:
            values = None
        else:
            raise ConfigError(f"--config {path} is not valid YAML ({first})") from None
    if not isinstance(values, DictConfig):
        raise ConfigError(
            f"--config {path} must hold a mapping of config keys (e.g. 'ppo: {{lr: 1e-4}}')"
        )
    return OmegaConf.to_container(values)


def overrides_of(args: argparse.Namespace) -> dict[str, Any]:
    """``--config`` file values, then ``--set`` pairs merged on top key by key."""
    overrides = read_config_file(args.config) if args.config else {}
    return deep_update(overrides, parse_set(args.set))


def cmd_config(args: argparse.Namespace) -> None:
    from mbpge.running.spec import resolve_run

    spec = RunSpec(args.algo, args.task, seed=0, steps=1, overrides=overrides_of(args),
                   profile=args.profile, horizon=args.horizon, device=args.device)  # fmt: skip
    resolved = resolve_run(spec)
    record = {k: v for k, v in resolved.record.items() if k not in ("label", "seed")}
    base = resolved.cls.horizon_settings(resolved.task.horizon) if args.profile == "default" else {}
    if base:  # say where the values that are not the config class's defaults come from
        shown = ", ".join(f"{k}={v}" for k, v in base.items())
        task, name = resolved.task, resolved.cls.name
        print(f"# {task.horizon}-step episodes: the default profile lays {name}'s "
              f"long-episode base over its defaults ({shown}; docs/profiles.md)")  # fmt: skip
    print(yaml.safe_dump(record, sort_keys=False))


def configs_of(algo: str, *configs: dict) -> list[dict]:
    """``configs`` read through ``algo``'s config dataclass (a record from before a key existed
    gets its default), as comparable dicts; a config that does not read stays as it is."""
    import dataclasses

    from mbpge.algorithms import ALGORITHMS
    from mbpge.config import config_from_dict

    cls = ALGORITHMS.get(algo)
    out = []
    for c in configs:
        try:
            out.append(dataclasses.asdict(config_from_dict(cls.config_cls, c)))
        except (AttributeError, ConfigError, TypeError, ValueError):
            out.append(c)
    return out


def check_checkpoint_is_the_folders(folder, state: dict[str, Any]) -> None:
    """A ConfigError where the folder's checkpoint was made by another run than its
    ``config.yaml`` records (algo, task, horizon, seed): an agent copied in from elsewhere is
    never reported as this run's (``--resume`` refuses the same folder)."""
    from mbpge.running.recovery import differences

    if not folder.record_path.is_file():
        return  # a bare folder of checkpoints: nothing to check against
    record = folder.read_record()
    keys = [k for k in ("algo", "task", "horizon", "seed") if k in record]  # older records
    mine = {k: record.get(k) for k in keys}
    if mine.get("algo") in ALGO_VARIANTS:  # a named variant's run holds its algorithm's agent
        mine["algo"] = ALGO_VARIANTS[mine["algo"]][0]
    held = {k: state.get(k) for k in keys}
    if isinstance(held.get("horizon"), int | float):
        held["horizon"] = int(held["horizon"])
    diff = differences(held, mine)
    if not diff and "config" in state:  # and the config, read through one dataclass
        theirs = configs_of(state["algo"], record["config"], state["config"])
        mine["config"], held["config"] = theirs
        diff = differences(held, mine)
    if diff:
        raise ConfigError(
            f"{folder.checkpoints} holds an agent made by another run ({'; '.join(diff)}: the "
            "checkpoint's vs this folder's config.yaml); refused"
        )


def cmd_evaluate(args: argparse.Namespace) -> None:
    from mbpge.algorithms import Algorithm

    if args.episodes is not None:
        require(args.episodes, positive_int, "--episodes")
    if args.video is None and (args.size is not None or args.video_steps is not None):
        raise ConfigError("--size and --video-steps set the video: give --video FILE with them")
    if args.video is not None:
        from mbpge.reporting.video import SIZE_MAX, check_video_path

        check_video_path(args.video)  # before the checkpoint loads
        if args.size is not None and not 1 <= args.size <= SIZE_MAX:
            raise ConfigError(f"--size must be an integer from 1 to {SIZE_MAX}, got {args.size}")
        if args.video_steps is not None:
            require(args.video_steps, positive_int, "--video-steps")
        if args.stochastic:
            raise ConfigError("--video records the policy's mean action; leave out --stochastic")
    folder = RunFolder(args.run)
    if not Path(args.run).is_dir():
        raise ConfigError(f"{args.run}: no such run folder")
    meta = peer_record_of(folder)
    if meta is not None:
        raise ConfigError(
            f"{args.run} is a run of an SB3 peer ({meta.get('algo')}): it keeps "
            "no mbpge checkpoint; its periodic evaluations are in its evaluations.csv (mbpge "
            "plot --evaluations)"
        )
    state = folder.load_checkpoint()
    if state is None:
        raise ConfigError(f"{args.run} has no checkpoint (checkpoints/latest.pt or previous.pt)")
    check_checkpoint_is_the_folders(folder, state)
    agent = Algorithm.from_state(state, source=str(folder.checkpoints))
    if args.video is not None:
        from mbpge.reporting.video import record_video

        episodes = 1 if args.episodes is None else args.episodes
        size = 480 if args.size is None else args.size
        result = record_video(agent, args.video, episodes, size, args.video_steps)
        print(json.dumps({"run": args.run, "real_steps": agent.real_steps, **result}, indent=2))
        return
    episodes = 10 if args.episodes is None else args.episodes
    result = agent.evaluate(episodes, deterministic=not args.stochastic)
    print(json.dumps({"run": args.run, "real_steps": agent.real_steps, **result}, indent=2))


def peer_record_of(folder) -> dict | None:
    """The record of the SB3 peer run in ``folder`` (it has ``hyperparameters``, not a
    ``config``), or None where the folder holds none (or no readable record at all)."""
    import yaml

    try:
        meta = yaml.safe_load(folder.record_path.read_text())
    except (OSError, UnicodeDecodeError, yaml.YAMLError):
        return None
    return meta if isinstance(meta, dict) and "hyperparameters" in meta else None


def check_seed(seed) -> None:
    """``--seed`` as every run takes it (0..2**32-1), before any work (Ray, gymnasium)."""
    from mbpge.config import seed_value

    require(seed, seed_value, "--seed")


def check_writable_file(option: str, path: Path) -> None:
    """A file ``option`` will write: its folder exists and it is not itself a folder (checked
    before anything is written, so a mistake leaves no partial output)."""
    if path.is_dir():
        raise ConfigError(f"{option} {path} is a folder; give the path of a file to write")
    if not path.parent.is_dir():
        raise ConfigError(f"{option} {path}: no folder {path.parent} to write it in")
    if any((path.parent / marker).exists() for marker in RunFolder.MARKERS):
        raise ConfigError(
            f"{option} {path} is inside the run folder {path.parent}; a report is written "
            "outside run folders (nothing of a run is overwritten)"
        )


def plot_marks(given: list[int] | None) -> tuple[int, ...]:
    """``plot --at``'s real steps (25k, 50k, 100k when none are given), each within a run's
    bound and given once (one table column per step)."""
    at = tuple(given or (25_000, 50_000, 100_000))
    if not all(map(step_count, at)):
        raise ConfigError(f"--at takes real-step counts from 1 to {MAX_STEPS:.0e}, got {given}")
    twice = sorted({a for a in at if at.count(a) > 1})
    if twice:
        raise ConfigError(f"--at names {', '.join(map(str, twice))} twice; give each step once")
    return at


def cmd_plot(args: argparse.Namespace) -> None:
    from mbpge.reporting.loading import comparable, config_value, find_runs
    from mbpge.reporting.plots import plot_curves
    from mbpge.reporting.tables import report

    for run in args.runs:  # a file or a typo among them is a mistake, not a folder to skip
        if not Path(run).is_dir():
            raise ConfigError(f"{run} is not a folder; plot reads run folders or folders that "
                              "hold them")  # fmt: skip
    ignored = [f for f, v in (("--at", args.at), ("--window", args.window)) if v is not None]
    if args.evaluations and ignored:
        raise ConfigError(f"--evaluations reports at 25k / 50k / 75k / 100k from the evaluations; "
                          f"{', '.join(ignored)} are for the learning-curve report (leave them "
                          "out)")  # fmt: skip
    args.window = 10 if args.window is None else args.window
    at = plot_marks(args.at)
    require(args.window, positive_int, "--window")
    out = Path(args.out)
    if not args.evaluations and (out.is_dir() or out.suffix.lower() != ".png"):
        raise ConfigError(f"--out {args.out}: give the path of a .png file to write")
    if args.evaluations and out.exists() and not out.is_dir():
        raise ConfigError(f"--out {args.out} is a file; --evaluations writes a folder of reports")
    for option, path in (("--out", None if args.evaluations else out), ("--table", args.table)):
        if path is not None:
            check_writable_file(option, Path(path))
    if args.evaluations and (args.table is not None or args.label_by is not None):
        raise ConfigError(
            "--evaluations writes its own tables into --out; --table and --label-by are for "
            "the learning-curve report (leave them out)"
        )
    if args.table is not None and Path(args.table).resolve() == out.resolve():
        raise ConfigError(f"--table {args.table} is --out's file; give the table its own file")
    if args.evaluations and any((out / marker).exists() for marker in RunFolder.MARKERS):
        raise ConfigError(f"--out {out} is a run folder; a report is written outside run folders")
    if args.evaluations:
        from mbpge.reporting.standard import report_standard

        written = report_standard(args.runs, args.out)
        if not written:
            raise ConfigError(f"no run folder with evaluations.csv under {args.runs}")
        for path in written:
            print(f"written: {path}")
        return
    runs = find_runs(args.runs, label_by=args.label_by)
    if not runs:
        raise ConfigError(f"no readable run folders (with progress.csv) under {args.runs}")
    has = (config_value(r.config, args.label_by) is not None for r in runs)
    if args.label_by is not None and not any(has):
        raise ConfigError(f"--label-by {args.label_by!r}: no run's config has this key; give a "
                          "dotted config key (e.g. alpha, ppo.lr)")  # fmt: skip
    runs, notes = comparable(runs)
    print(f"learning curves: {plot_curves(runs, args.out, args.window)}")
    table = noted(notes) + report(runs, at, args.window)
    print(table)
    if args.table:
        Path(args.table).write_text(table)


def kept_checkpoint(filename: str | None) -> str:
    """What a run stopped by a refused write keeps: its last complete checkpoint, or none yet
    (the write that failed was its first), as far as the file's folder says."""
    if not filename:
        return "its last complete checkpoint, if it had one, is kept (--resume continues from it)"
    path = Path(filename)
    folder = RunFolder(path.parent.parent if path.parent.name == "checkpoints" else path.parent)
    if folder.checkpoint_files():
        return "its last complete checkpoint is kept (--resume continues from it)"
    return "it had no complete checkpoint yet: start it again once the write can succeed"


def noted(notes: list[str]) -> str:
    """The notes of :func:`~mbpge.reporting.loading.comparable`, printed to stderr too, as
    the lines that open a report (empty without any)."""
    text = "".join(f"Note: {n}.\n" for n in notes)
    print(text, end="", file=sys.stderr)
    return text + "\n" if text else ""


def cmd_diagnose(args: argparse.Namespace) -> None:
    from mbpge.algorithms import Algorithm
    from mbpge.reporting.diagnostics import compounding_error, compounding_table, plot_compounding

    given = [f"--{k}" for k in ("episodes", "copies", "seed") if getattr(args, k) is not None]
    if args.logs and given:
        raise ConfigError(f"--logs reads the runs' logs; {', '.join(given)} set the compounding "
                          "run (leave them out)")  # fmt: skip
    for name, default in (("episodes", 10), ("copies", 10), ("seed", 12345)):
        setattr(args, name, default if getattr(args, name) is None else getattr(args, name))
    check_seed(args.seed)
    for suffix in (".md",) if args.logs else (".md", ".png"):  # before any work
        check_writable_file("--out", Path(f"{args.out}{suffix}"))
    if args.logs:
        return diagnose_logs(args)
    require(args.episodes, positive_int, "--episodes")
    require(args.copies, positive_int, "--copies")
    agents = {}
    for run in args.runs:
        state = RunFolder(run).load_checkpoint()
        if state is None:
            raise ConfigError(f"{run} has no checkpoint to diagnose")
        agent = Algorithm.from_state(state, source=run)
        if not hasattr(agent, "model") or agent.name != "mbpge":
            raise ConfigError(f"{run} holds a {agent.name} agent; diagnose takes mbpge runs")
        agents[f"{agent.task.name} {Path(run).parent.name} s{agent.seed} @{agent.real_steps}"] = (
            agent
        )
    lines = [f"# Compounding error: `mbpge diagnose {' '.join(sys.argv[2:])}`", ""]
    results = {}
    for label, agent in agents.items():
        results[label] = compounding_error(agent, args.episodes, args.copies, args.seed)
        lines += [f"## {label}", "", *compounding_table(results[label]), ""]
    png = plot_compounding(results, f"{args.out}.png")
    Path(f"{args.out}.md").write_text("\n".join(lines))
    print("\n".join(lines))
    print(f"tables: {args.out}.md  plot: {png}")


def diagnose_logs(args: argparse.Namespace) -> None:
    from mbpge.reporting.diagnostics import (
        log_diagnosis_table,
        optimism_table,
        update_size_table,
    )
    from mbpge.reporting.loading import find_runs

    runs = find_runs(args.runs)
    if not runs:
        raise ConfigError(f"no readable run folders (with progress.csv) under {args.runs}")
    mb = [r for r in runs if "return_fict_mean" in r.columns]
    lines = [f"# Log diagnosis: `mbpge diagnose {' '.join(sys.argv[2:])}`", ""]
    if mb:
        lines += ["## Where the update comes from, predicted vs realised gains", ""]
        lines += [*log_diagnosis_table(mb), ""]
        lines += ["## Optimism and the policy update, imagined vs real return from the same "
                  "start states", ""]  # fmt: skip
        lines += [*optimism_table(mb), ""]
    lines += ["## Update size as the policy narrows", "", *update_size_table(runs), ""]
    Path(f"{args.out}.md").write_text("\n".join(lines))
    print("\n".join(lines))


COMMANDS = {
    "diagnose": cmd_diagnose,
    "train": cmd_train,
    "config": cmd_config,
    "evaluate": cmd_evaluate,
    "plot": cmd_plot,
    "reproduce": cmd_reproduce,
    "tune": cmd_tune,
    "confirm": cmd_confirm,
}


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    bad = next((a for a in argv if not is_utf8(a)), None)
    if bad is not None:  # its bytes reach Python as surrogates; no record or report takes them
        print(f"error: the argument {os.fsencode(bad)!r} is not UTF-8; mbpge's records, logs "
              "and reports are UTF-8 text", file=sys.stderr)  # fmt: skip
        return 2
    args = build_parser().parse_args(argv)
    try:
        code = COMMANDS[args.command](args)
    except (ConfigError, CheckpointError, RenderError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except RunInterrupted as e:
        print(str(e), file=sys.stderr)
        return 128 + e.signum
    except (NonFiniteError, EnvError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 3
    except OSError as e:  # a write the OS refused (disk full, file size limit, permissions)
        where = f" {e.filename}" if e.filename else ""
        if args.command not in ("train", "reproduce"):  # no run to stop: a file not read or written
            print(f"error: cannot read or write{where}: {e.strerror or e}", file=sys.stderr)
            return 2
        print(f"error: cannot write{where}: {e.strerror or e}; the run stopped, "
              f"{kept_checkpoint(e.filename)}", file=sys.stderr)  # fmt: skip
        return 3
    except KeyboardInterrupt:
        print(
            "interrupted: stopped without a checkpoint of the moment; --resume continues from "
            "the run's last checkpoint, if it wrote one",
            file=sys.stderr,
        )
        return 130
    return code if isinstance(code, int) else 0


if __name__ == "__main__":
    sys.exit(main())
