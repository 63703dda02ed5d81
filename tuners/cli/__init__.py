"""The ``quadmpc`` command line: one entry point, one module per subcommand.

Each subcommand module exposes ``add_parser(subparsers)``, which registers its parser and sets
``func`` (a callable taking the parsed namespace and returning an exit code). Modules are imported only
when their subcommand runs, so ``quadmpc --help`` stays fast and optional extras stay optional.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

#: subcommand -> (module, one-line help)
SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "fly": ("quadmpc_env.cli_fly", "fly one closed-loop flight and plot it"),
    "bench": ("tuners.cli.bench", "benchmark the flight engine beside a hand-written reference; start-up, tuning"),
    "tune": ("tuners.cli.tune", "tune the 28 parameters on a trajectory"),
    "reproduce": ("tuners.experiments.reproduce", "run the paper's experiments (Tables 3-5, Figs. 5-11)"),
    "leaderboard": ("tuners.experiments.leaderboard", "rank tuners on the benchmark suite at equal budgets"),
    "study": ("tuners.experiments.study", "run variants of the open settings and check claims in each"),
    "serve": ("tuners.service.cli", "run the tuning service (HTTP API, dashboard, job workers)"),
    "worker": ("tuners.service.cli", "run job workers against a service's store"),
    "amortize": ("tuners.rl.cli", "train a policy across random trajectories; tune unseen ones in one pass"),
}


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The ``quadmpc`` parser with every subcommand, or with ``only`` that one (what :func:`main` builds for a
    named command: the others' parsers cost as much as a few hundred short flights to construct)."""
    from quadmpc_env import __version__

    parser = argparse.ArgumentParser(prog="quadmpc", description="MPC-PID quadrotor benchmark and tuner.")
    parser.add_argument("--version", action="version", version=f"quadmpc {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    done: set[str] = set()
    for name, (module, help_text) in SUBCOMMANDS.items():
        if only is not None and name != only:
            continue
        if name in sub.choices:  # registered with another command of the same module (serve and worker)
            continue
        try:
            if module not in done:
                done.add(module)
                importlib.import_module(module).add_parser(sub)
        except ImportError as exc:  # an optional extra is missing: keep the command, explain on use
            if name not in sub.choices:
                p = sub.add_parser(name, help=f"{help_text} (unavailable: {exc})")
                p.set_defaults(func=lambda _a, e=exc, n=name: _unavailable(n, e))
    return parser


def _unavailable(name: str, exc: Exception) -> int:
    print(f"quadmpc {name}: unavailable because an import failed: {exc}", file=sys.stderr)
    return 2


def main(argv: Sequence[str] | None = None) -> int:
    args_list = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(args_list[0] if args_list and args_list[0] in SUBCOMMANDS else None)
    args = parser.parse_args(args_list)
    if getattr(args, "func", None) is None:
        parser.print_help()
        return 2
    return int(args.func(args))
