"""The ``mbpge`` command line: train, config, evaluate, plot (reproduce: see experiments.launch)."""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path
from typing import Any

import torch
import yaml

from mbpge.checkpoint import CheckpointError
from mbpge.config import ConfigError
from mbpge.experiments.runs import ALGO_VARIANTS, RunInterrupted, train_run


def parse_set(items: list[str]) -> dict[str, Any]:
    """``key=value`` pairs (dotted keys for nested configs, YAML values) -> nested dict, parsed
    by OmegaConf's dot-list grammar (``1e-4`` is a float, ``null`` is None, ``[16, 16]`` a
    list)."""
    from omegaconf import OmegaConf

    for item in items:
        key = item.split("=", 1)[0]
        if "=" not in item or not key or any(not part for part in key.split(".")):
            raise ConfigError(
                f"--set expects key=value (dotted keys for nested ones), got {item!r}"
            )
    return OmegaConf.to_container(OmegaConf.from_dotlist(list(items)))


def train_epilog() -> str:
    """Every config key ``--set`` accepts, per algorithm, with its default and docstring."""
    from mbpge.algorithms import ALGORITHMS
    from mbpge.experiments.configdoc import config_help

    parts = ["config keys for --set KEY=VALUE (defaults: the paper's Appendix A.2):"]
    for name, cls in ALGORITHMS.items():
        parts.append(f"\n{name} ({cls.config_cls.__name__}):")
        parts += config_help(cls.config_cls)
    return "\n".join(parts)


PROFILE_HELP = (
    "settings profile: 'default' (this project's measured choices) or 'paper' (every setting "
    "the paper states; see the README's deviations table)"
)


def add_profile(p: argparse.ArgumentParser) -> None:
    from mbpge.tasks.base import PROFILES

    p.add_argument("--profile", choices=list(PROFILES), default="default", help=PROFILE_HELP)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="mbpge", description="Model-Based Policy Gradient Enrichment")
    sub = p.add_subparsers(dest="command", required=True)
    t = sub.add_parser(
        "train",
        help="train one run into OUT/<task>/<algo>/seed<seed>",
        epilog=train_epilog(),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    t.add_argument("--algo", choices=list(ALGO_VARIANTS), default="mbpge")
    t.add_argument("--task", default="Hopper")
    add_profile(t)
    t.add_argument("--steps", type=int, default=100_000, help="real environment steps")
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--out", default="runs")
    t.add_argument(
        "--label",
        help="name of the run's folder and curve (OUT/TASK/LABEL/seedN; default: the algo), "
        "e.g. to tell settings of one algo apart",
    )
    t.add_argument("--config", help="YAML file of config overrides")
    t.add_argument(
        "--set",
        nargs="*",
        default=[],
        metavar="KEY=VALUE",
        help="config overrides, e.g. alpha=0.8 ppo.lr=1e-4 model.preset=paper",
    )
    t.add_argument("--device", default="cpu", choices=["cpu", "cuda"])
    t.add_argument(
        "--resume",
        action="store_true",
        help="continue the run in its folder from checkpoints/latest.pt",
    )
    t.add_argument("--checkpoint-every", type=int, default=10, help="iterations per checkpoint")
    t.add_argument("--no-progress", action="store_true")
    t.add_argument(
        "--threads",
        type=int,
        default=1,
        help="torch intra-op threads (1: runs side by side do not oversubscribe)",
    )
    c = sub.add_parser(
        "config", help="print the fully resolved config a run would get (YAML), without training"
    )
    c.add_argument("--algo", choices=list(ALGO_VARIANTS), default="mbpge")
    c.add_argument("--task", default="Hopper")
    add_profile(c)
    c.add_argument("--device", default="cpu", choices=["cpu", "cuda"])
    c.add_argument("--config", help="YAML file of config overrides")
    c.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE", help="config overrides")
    e = sub.add_parser("evaluate", help="evaluate the latest checkpoint of a run folder")
    e.add_argument("run", help="a run folder")
    e.add_argument("--episodes", type=int, default=10)
    e.add_argument("--stochastic", action="store_true", help="sample actions (default: mean)")
    pl = sub.add_parser("plot", help="learning curves (mean, 95%% bootstrap band) of run folders")
    pl.add_argument("runs", nargs="+", help="run folders or folders that contain them")
    pl.add_argument("--out", default="curves.png", help="PNG to write")
    pl.add_argument("--table", help="also write a markdown summary table here")
    pl.add_argument("--window", type=int, default=10, help="episodes averaged per curve point")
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
        default=[25_000, 50_000, 100_000],
        help="real steps at which the table gives the return",
    )
    r = sub.add_parser("reproduce", help="the paper's experiments, multi-seed, then plots")
    r.add_argument("experiment", choices=["figure1", "figure2"])
    r.add_argument("--seeds", type=int, default=5)
    r.add_argument("--steps", type=int, default=400_000, help="real steps per run (paper: 4e5)")
    r.add_argument(
        "--tasks",
        nargs="*",
        help="default: Hopper Walker2d HalfCheetah Swimmer (figure1) or Hopper (figure2)",
    )
    r.add_argument("--out", default="runs/reproduce")
    add_profile(r)
    r.add_argument("--launcher", choices=["local", "ray"], default="local")
    r.add_argument("--workers", type=int, default=1, help="local launcher: parallel processes")
    r.add_argument("--address", help="ray launcher: cluster address, e.g. auto")
    r.add_argument(
        "--set",
        nargs="*",
        default=[],
        metavar="KEY=VALUE",
        help="config overrides applied to every run",
    )
    return p


def cmd_reproduce(args: argparse.Namespace) -> None:
    from mbpge.experiments.analysis import find_runs, plot_curves, report
    from mbpge.experiments.launch import launch_local, launch_ray, plan

    specs, notes = plan(
        args.experiment,
        args.seeds,
        args.steps,
        args.out,
        tuple(args.tasks) if args.tasks else None,
        parse_set(args.set),
        args.profile,
    )
    for n in notes:
        print(f"note: {n}")
    print(f"{len(specs)} runs with the {args.launcher} launcher into {args.out}")
    if args.launcher == "ray":
        folders = launch_ray(specs, address=args.address)
    else:
        folders = launch_local(specs, workers=args.workers)
    runs = find_runs(folders)
    out = Path(args.out)
    png = plot_curves(runs, out / f"{args.experiment}.png")
    table = report(
        runs, at=tuple(a for a in (25_000, 50_000, 100_000) if a < args.steps) + (args.steps,)
    )
    (out / f"{args.experiment}.md").write_text(table)
    print(table)
    print(f"figure: {png}\ntables: {out / (args.experiment + '.md')}")


def cmd_train(args: argparse.Namespace) -> None:
    torch.set_num_threads(args.threads)
    overrides = overrides_of(args)
    folder = train_run(
        args.algo,
        args.task,
        args.steps,
        args.seed,
        args.out,
        overrides,
        args.device,
        progress=not args.no_progress,
        resume=args.resume,
        checkpoint_every=args.checkpoint_every,
        label=args.label,
        profile=args.profile,
    )
    print(f"run folder: {folder}")


def overrides_of(args: argparse.Namespace) -> dict[str, Any]:
    """``--config`` file values, then ``--set`` pairs on top."""
    overrides: dict[str, Any] = {}
    if args.config:
        with open(args.config) as f:
            overrides = yaml.safe_load(f) or {}
    overrides.update(parse_set(args.set))
    return overrides


def cmd_config(args: argparse.Namespace) -> None:
    from mbpge.experiments.runs import resolve_config
    from mbpge.tasks import make_task

    _, config = resolve_config(args.algo, overrides_of(args), args.task, args.device, args.profile)
    task = make_task(args.task, profile=args.profile)
    values = json.loads(json.dumps(dataclasses.asdict(config)))  # plain YAML types
    record = {
        "algo": args.algo,
        "task": args.task,
        "profile": args.profile,
        "obs_dim": task.obs_dim,
        "horizon": task.horizon,
        "config": values,
    }
    print(yaml.safe_dump(record, sort_keys=False))


def cmd_evaluate(args: argparse.Namespace) -> None:
    from mbpge.algorithms import Algorithm

    ckpt = Path(args.run) / "checkpoints" / "latest.pt"
    agent = Algorithm.load(ckpt)
    result = agent.evaluate(args.episodes, deterministic=not args.stochastic)
    print(json.dumps({"run": args.run, "real_steps": agent.real_steps, **result}, indent=2))


def cmd_plot(args: argparse.Namespace) -> None:
    from mbpge.experiments.analysis import find_runs, plot_curves, report

    runs = find_runs(args.runs, label_by=args.label_by)
    if not runs:
        raise ConfigError(f"no run folders (with progress.csv) under {args.runs}")
    print(f"learning curves: {plot_curves(runs, args.out, args.window)}")
    at = tuple(args.at)
    if not at or any(a <= 0 for a in at):
        raise ConfigError(f"--at takes positive real-step counts, got {args.at}")
    table = report(runs, at, args.window)
    print(table)
    if args.table:
        Path(args.table).write_text(table)


COMMANDS = {
    "train": cmd_train,
    "config": cmd_config,
    "evaluate": cmd_evaluate,
    "plot": cmd_plot,
    "reproduce": cmd_reproduce,
}


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        COMMANDS[args.command](args)
    except (ConfigError, CheckpointError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except RunInterrupted as e:
        print(str(e), file=sys.stderr)
        return 128 + e.signum
    return 0


if __name__ == "__main__":
    sys.exit(main())
