"""The ``mbpge`` command line."""

from __future__ import annotations

import argparse
import sys
from typing import Any

import yaml

from mbpge.algorithms.base import ConfigError
from mbpge.experiments.runs import ALGO_VARIANTS, train_run


def parse_set(items: list[str]) -> dict[str, Any]:
    """``key=value`` pairs (dotted keys for nested configs, YAML values) -> nested dict."""
    out: dict[str, Any] = {}
    for item in items:
        if "=" not in item:
            raise ConfigError(f"--set expects key=value, got {item!r}")
        key, value = item.split("=", 1)
        node = out
        parts = key.split(".")
        for p in parts[:-1]:
            node = node.setdefault(p, {})
        node[parts[-1]] = yaml.safe_load(value)
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="mbpge", description="Model-Based Policy Gradient Enrichment")
    sub = p.add_subparsers(dest="command", required=True)
    t = sub.add_parser("train", help="train one run into OUT/<task>/<algo>/seed<seed>")
    t.add_argument("--algo", choices=list(ALGO_VARIANTS), default="mbpge")
    t.add_argument("--task", default="Hopper")
    t.add_argument("--steps", type=int, default=100_000, help="real environment steps")
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--out", default="runs")
    t.add_argument("--config", help="YAML file of config overrides")
    t.add_argument(
        "--set",
        nargs="*",
        default=[],
        metavar="KEY=VALUE",
        help="config overrides, e.g. alpha=0.8 ppo.lr=1e-4 model.preset=paper",
    )
    t.add_argument("--device", default="cpu", choices=["cpu", "cuda"])
    t.add_argument("--no-progress", action="store_true")
    args = p.parse_args(argv)
    try:
        if args.command == "train":
            overrides: dict[str, Any] = {}
            if args.config:
                with open(args.config) as f:
                    overrides = yaml.safe_load(f) or {}
            overrides.update(parse_set(args.set))
            folder = train_run(
                args.algo,
                args.task,
                args.steps,
                args.seed,
                args.out,
                overrides,
                args.device,
                progress=not args.no_progress,
            )
            print(f"run folder: {folder}")
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
