"""``quadmpc tune``: tune the 28 parameters on a trajectory, with progress, checkpoints and a convergence plot.

Example (the README's main job, about a minute on two cores)::

    quadmpc tune --tuner coop-pso --trajectory spiral --budget 2000 --seed 0 --out run.json

writes ``run.json`` (the result), ``run.png`` (the convergence plot) and ``run.ckpt.json`` (the checkpoint,
rewritten at most every ``--checkpoint-every`` seconds and when the run ends or is stopped by Ctrl-C or
SIGTERM; ``--resume`` continues from it and ends with exactly the uninterrupted result).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from quadmpc_env.config import ENGINES
from quadmpc_env.errors import QuadMPCError
from quadmpc_env.params import DEFAULT_PARAMS, encode
from tuners._io import check_output_file, distinct_files, read_json, write_json_atomic
from tuners.errors import InvalidState, RunLocked, WriteFailed
from tuners.executors import executor_names, make_executor
from tuners.objective import FlightObjective
from tuners.registry import available, get_tuner_class, make_tuner
from tuners.run import Progress, TuneResult, read_checkpoint, tune

EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130
#: Default checkpoint cadence [s]: short flights are not slowed by checkpoint writes, and a stop writes one anyway.
CHECKPOINT_EVERY_S = 30.0


class _TunerNames:
    """The registered tuners' names, listed when ``--help`` is printed (reading the installed packages' entry
    points costs as much as ~100 short flights, paid by every run if done when the parser is built)."""

    def __str__(self) -> str:
        return ", ".join(available())


class _TunerOption(argparse.Action):
    """``--tuner``: stores its value; carries the lazy tuner list for ``%(tuners)s`` from construction on (Python
    3.14's ``add_argument`` expands the help string at once and refuses one naming a missing attribute)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.tuners = _TunerNames()

    def __call__(self, parser: Any, namespace: Any, values: Any, option_string: str | None = None) -> None:
        setattr(namespace, self.dest, values)


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``tune`` on the ``quadmpc`` subparsers (see ``tuners/cli.py``)."""
    p: argparse.ArgumentParser = subparsers.add_parser(
        "tune",
        help="tune the 28 parameters on a trajectory",
        description="Tune the MPC-PID parameters on a trajectory with one of the tuners; writes the result as "
        "JSON, a convergence plot beside it, and a checkpoint (every --checkpoint-every seconds and when stopped).",
        epilog="example: quadmpc tune --tuner coop-pso --trajectory spiral --budget 2000 --seed 0 --out run.json",
    )
    p.add_argument(
        "--tuner", action=_TunerOption, required=True, metavar="NAME",
        help="tuner name (%(tuners)s) or package.module:Class",
    )  # fmt: skip
    p.add_argument("--trajectory", default="spiral", metavar="NAME", help="trajectory name (default: spiral)")
    p.add_argument("--budget", required=True, type=int, metavar="FLIGHTS", help="maximum number of flights")
    p.add_argument("--seed", type=int, default=0, metavar="S", help="tuner seed (default: 0)")
    p.add_argument("--out", required=True, metavar="FILE.json", help="result file (the plot goes beside it)")
    p.add_argument("--checkpoint", metavar="FILE", help="checkpoint file (default: OUT with suffix .ckpt.json)")
    p.add_argument(
        "--checkpoint-every",
        type=float,
        default=CHECKPOINT_EVERY_S,
        metavar="S",
        help=f"write the checkpoint at most every S seconds, and when the run ends or is stopped (Ctrl-C, SIGTERM); "
        f"0: after every batch (default: {CHECKPOINT_EVERY_S:g})",
    )
    p.add_argument("--resume", action="store_true", help="continue from the checkpoint if it exists")
    p.add_argument("--overwrite", action="store_true", help="start afresh even if a checkpoint or a result file exists")
    p.add_argument(
        "--executor",
        default="serial",
        choices=list(executor_names()),
        help="where flights run (default: serial, which already uses every core through numba threads)",
    )
    p.add_argument("--address", metavar="ADDR", help="Ray cluster address (with --executor ray)")
    p.add_argument("--workers", type=int, metavar="N", help="worker processes / Ray chunks (default: all cores)")
    p.add_argument("--engine", choices=list(ENGINES), default="numba", help="flight engine (default: numba)")
    p.add_argument("--duration", type=float, metavar="S", help="flight duration in s (default: the trajectory's)")
    p.add_argument(
        "--objective",
        default="sed",
        metavar="SCORE[,SCORE...]",
        help="what to minimize: sed (eq. (35), default), sed+effort (eq. (35) plus attitude and torque variation), "
        "or a metric name such as roll_tv; several, comma-separated, make it multi-objective (--tuner optuna-nsga2; "
        "the Pareto front goes into the result and OUT.pareto.png)",
    )
    p.add_argument(
        "--scenario",
        action="append",
        default=[],
        metavar="NAME",
        help="fly every candidate under this scenario (quadmpc_env.scenarios: nominal, windy, gusty, noisy, "
        "mismatch, actuated, realistic); repeatable",
    )
    p.add_argument(
        "--scenario-seeds",
        type=int,
        metavar="K",
        help="realize each scenario with seeds 0..K-1 (K flights per candidate and scenario; default: seed 0)",
    )
    p.add_argument(
        "--aggregate",
        default="mean",
        metavar="mean|worst|cvar:ALPHA",
        help="how a candidate's scenario flights combine into its score (default: mean)",
    )
    p.add_argument(
        "--option",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="tuner option, repeatable (VALUE is read as JSON, else as a string), e.g. swarm_size=30",
    )
    p.add_argument(
        "--init",
        metavar="default|FILE.json",
        help="warm start: put known parameters in the first generation: 'default' (the hand-tuned DEFAULT_PARAMS), "
        "a parameter file (name -> value) or an earlier result (its best vector)",
    )
    p.add_argument("--no-plot", action="store_true", help="do not write the convergence plot")
    p.add_argument(
        "--no-flight-log",
        action="store_true",
        help="do not write OUT.flights.csv (a row per flight: vector, parameters, fitness, metrics, generation, time)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress output")
    p.set_defaults(func=run)
    return p


def parse_options(items: list[str]) -> dict[str, Any]:
    """``["k=v", ...]`` -> ``{k: json(v) or v}``.

    Raises:
        ValueError: an item without ``=`` or with an empty key.
    """
    out: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise ValueError(f"--option {item!r}: expected KEY=VALUE")
        try:
            out[key.strip()] = json.loads(value)
        except json.JSONDecodeError:
            out[key.strip()] = value
    return out


def _fmt_time(s: float) -> str:
    if not math.isfinite(s):
        return "--:--"
    s = int(round(s))
    h, rem = divmod(s, 3600)
    m, sec = divmod(rem, 60)
    return f"{h}:{m:02d}:{sec:02d}" if h else f"{m:02d}:{sec:02d}"


class ProgressPrinter:
    """Progress on a stream: one line updated in place on a TTY, else a line every ``interval`` seconds."""

    def __init__(self, stream: TextIO, *, interval: float = 5.0, tty: bool | None = None) -> None:
        self.stream = stream
        self.interval = interval
        self.tty = stream.isatty() if tty is None else tty
        self._last = -math.inf
        self._width = 0

    def line(self, p: Progress) -> str:
        frac = min(1.0, p.evaluations / p.budget) if p.budget else 1.0
        bar = "#" * int(round(20 * frac))
        best = f"{p.best_fitness:.6g}" if math.isfinite(p.best_fitness) else "-"
        return (
            f"{p.tuner} [{bar:<20}] {p.evaluations}/{p.budget} flights  gen {p.generation}  best {best}  "
            f"{p.rate:.1f} flights/s  ETA {_fmt_time(0.0 if p.done else p.eta)}"
        )

    def __call__(self, p: Progress) -> None:
        text = self.line(p)
        now = time.monotonic()
        if self.tty:
            self.stream.write("\r" + text.ljust(self._width))
            self._width = len(text)
            if p.done:
                self.stream.write("\n")
        elif p.done or now - self._last >= self.interval:
            self.stream.write(text + "\n")
            self._last = now
        self.stream.flush()


def plot_convergence(result: TuneResult, path: Path, title: str, reference: float | None = None) -> None:
    """Best fitness against flights (per swarm for COOP-PSO) as a PNG (matplotlib, Agg backend); ``reference`` (the
    hand-tuned default's fitness) is drawn as a dashed line."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    hist = result.history
    fig, ax = plt.subplots(figsize=(7.0, 4.2), dpi=110)
    x = [h["evaluations"] for h in hist]
    series = [("best_fitness", "best", "k", "-")]
    if hist and "best_fitness_mpc" in hist[0]:
        series += [
            ("best_fitness_mpc", "MPC swarm P1", "tab:blue", "--"),
            ("best_fitness_pid", "PID swarm P2", "tab:red", ":"),
        ]
    positive = True
    for key, label, color, style in series:
        y = [h.get(key) for h in hist]
        xs = [a for a, b in zip(x, y, strict=True) if b is not None]
        ys = [float(b) for b in y if b is not None]
        if key == "best_fitness" and (not xs or xs[-1] != result.evaluations):
            xs.append(result.evaluations)
            ys.append(result.best_fitness)
        positive = positive and all(v > 0 for v in ys)
        ax.step(xs, ys, where="post", color=color, linestyle=style, label=label)
    if reference is not None:
        ax.axhline(reference, color="tab:green", ls="--", lw=1, label=f"hand-tuned default ({reference:.4g})")
        positive = positive and reference > 0
    if positive:
        ax.set_yscale("log")
    ax.set_xlabel("flights")
    ax.set_ylabel("fitness, eq. (35) (lower is better)")
    ax.set_title(title)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)


def plot_pareto(front: list[dict[str, Any]], names: list[str], path: Path, title: str) -> None:
    """The non-dominated evaluations of a multi-objective run: the first two objectives against each other (a
    PNG; log axes where every value is positive)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pts = np.array([p["values"][:2] for p in front], dtype=np.float64)
    fig, ax = plt.subplots(figsize=(6.0, 4.5), dpi=110)
    order = np.argsort(pts[:, 0])
    ax.step(pts[order, 0], pts[order, 1], where="post", color="0.6", lw=1)
    ax.scatter(pts[:, 0], pts[:, 1], color="tab:blue", zorder=3, label=f"non-dominated ({len(pts)})")
    for axis, col in (("x", 0), ("y", 1)):
        if np.all(pts[:, col] > 0):
            getattr(ax, f"set_{axis}scale")("log")
    ax.set_xlabel(f"{names[0]} (lower is better)")
    ax.set_ylabel(f"{names[1]} (lower is better)")
    ax.set_title(title)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)


def _error(msg: str) -> int:
    print(f"quadmpc tune: error: {msg}", file=sys.stderr)
    return EXIT_USAGE


def _paths(args: argparse.Namespace) -> tuple[Path, Path, Path | None, Path | None]:
    """The result, checkpoint, plot and per-flight log files, checked before the first flight.

    Raises:
        ValueError: a path that cannot be written, or two roles on one file.
    """
    out = check_output_file(args.out, flag="--out", suffix=".json")
    ckpt = check_output_file(args.checkpoint or out.with_suffix(".ckpt.json"), flag="--checkpoint")
    plot = None if args.no_plot else check_output_file(out.with_suffix(".png"), flag="the plot")
    log = None if args.no_flight_log else check_output_file(out.with_suffix(".flights.csv"), flag="the flight log")
    roles = {"--out": out, "--checkpoint": ckpt}
    roles |= {"the plot (beside --out)": plot} if plot else {}
    roles |= {"the flight log (beside --out)": log} if log else {}
    distinct_files(roles)
    return out, ckpt, plot, log


def _same_run(out: Path, ckpt: Path) -> bool:
    """Whether the existing result file ``out`` was written by the run whose checkpoint is ``ckpt``."""
    try:
        doc = read_json(out, what="result")
    except InvalidState:
        return False
    return isinstance(doc, dict) and doc.get("checkpoint") in (os.fspath(ckpt), str(ckpt.resolve()))


def initial_vector(source: str) -> list[float]:
    """The normalized vector of ``--init``: ``default``, a parameter file, or a result file (its best vector).

    Raises:
        ValueError: an unreadable file, or one that is neither a parameter set nor a result (naming the file).
    """
    from quadmpc_env.params import DEFAULT_PARAMS, ControllerParams, encode

    if source == "default":
        return [float(v) for v in encode(DEFAULT_PARAMS)]
    doc = read_json(source, what="--init file")
    if isinstance(doc, dict) and isinstance(doc.get("best_vector"), list):
        return [float(v) for v in doc["best_vector"]]
    if isinstance(doc, dict) and isinstance(doc.get("best_params"), dict):
        doc = doc["best_params"]
    try:
        return [float(v) for v in encode(ControllerParams.from_dict(doc))]
    except QuadMPCError as exc:
        raise ValueError(f"--init {source!r}: not a parameter file or a result ({exc})") from None


def _checkpoint_options(ckpt: Path) -> dict[str, Any] | None:
    """The tuner options a resumable checkpoint was written with (``None`` without a readable one)."""
    if not ckpt.exists():
        return None
    state = read_checkpoint(ckpt).get("tuner", {})
    options = state.get("options")
    return dict(options) if isinstance(options, dict) else None


def run(args: argparse.Namespace) -> int:
    """Run ``quadmpc tune`` from parsed arguments; returns the exit code."""
    if args.budget < 1:
        return _error(f"--budget {args.budget}: expected a positive number of flights")
    if args.resume and args.overwrite:
        return _error("--resume and --overwrite exclude each other")
    if args.address and args.executor != "ray":
        return _error("--address is only used with --executor ray")
    try:
        out, ckpt, plot, flight_log = _paths(args)
    except ValueError as exc:
        return _error(str(exc))
    if ckpt.exists() and not (args.resume or args.overwrite):
        return _error(
            f"checkpoint {str(ckpt)!r} exists (an earlier run): --resume to continue it, --overwrite to start afresh"
        )
    if out.exists() and not args.overwrite and not (args.resume and _same_run(out, ckpt)):
        return _error(
            f"--out {os.fspath(out)!r} exists (the result of an earlier run): --overwrite to replace it, or choose "
            "another file" + (" (--resume continues only the run that wrote it)" if args.resume else "")
        )
    try:
        options = parse_options(args.option)
        if args.init is not None:
            options["x0"] = [initial_vector(args.init)]
        saved = _checkpoint_options(ckpt) if args.resume else None
        extend = False
        if saved is not None:  # a resumed run keeps the options it was started with
            clash = {k: v for k, v in options.items() if saved.get(k) != v}
            if clash:
                return _error(
                    f"--option/--init {sorted(clash)} differ from the checkpoint's options; resume with the same "
                    "settings"
                )
            old_budget = read_checkpoint(ckpt).get("budget")
            extend = isinstance(old_budget, int) and old_budget < args.budget
            cls = get_tuner_class(args.tuner)
            kept = {k: v for k, v in saved.items() if not (extend and k in cls.STOP_OPTIONS)}
            tuner = make_tuner(args.tuner, seed=args.seed, budget=args.budget if extend else None, **kept)
            if extend and not args.quiet:
                print(f"quadmpc tune: extending the run from {old_budget} to {args.budget} flights", file=sys.stderr)
        else:
            tuner = make_tuner(args.tuner, seed=args.seed, budget=args.budget, **options)
        overrides: dict[str, Any] = {} if args.duration is None else {"duration": args.duration}
        if args.scenario_seeds is not None and not args.scenario:
            return _error("--scenario-seeds needs --scenario")
        scores = [x.strip() for x in args.objective.split(",")]
        objective = FlightObjective(
            args.trajectory, engine=args.engine, objective=scores if len(scores) > 1 else scores[0],
            scenarios=args.scenario or None, scenario_seeds=args.scenario_seeds, aggregate=args.aggregate,
            **overrides,
        )  # fmt: skip
        if objective.n_objectives != tuner.n_objectives:
            return _error(
                f"--objective {args.objective!r} has {objective.n_objectives} score(s) but --tuner {args.tuner} tunes "
                f"{tuner.n_objectives}: " + ("use --tuner optuna-nsga2 for several" if objective.n_objectives > 1
                                             else "give it as many comma-separated scores")
            )  # fmt: skip
        ex_opts: dict[str, Any] = {"workers": args.workers}
        if args.executor == "ray":
            ex_opts["address"] = args.address
        executor = make_executor(args.executor, **ex_opts)
    except (QuadMPCError, ValueError, TypeError, KeyError, ImportError) as exc:
        return _error(str(exc))
    if args.resume and not ckpt.exists() and not args.quiet:
        print(f"quadmpc tune: no checkpoint at {str(ckpt)!r}; starting a new run", file=sys.stderr)
    callbacks = [] if args.quiet else [ProgressPrinter(sys.stderr)]
    try:
        with executor:
            result = tune(
                tuner,
                objective,
                args.budget,
                executor,
                checkpoint=ckpt,
                callbacks=callbacks,
                resume=args.resume,
                extend=extend,
                flight_log=flight_log,
                checkpoint_every=args.checkpoint_every,
            )
    except KeyboardInterrupt:
        print(f"\nquadmpc tune: interrupted; continue with --resume (checkpoint {str(ckpt)!r})", file=sys.stderr)
        return EXIT_INTERRUPTED
    except RunLocked as exc:
        return _error(str(exc))
    except WriteFailed as exc:
        print(f"quadmpc tune: failed: {exc}", file=sys.stderr)
        return EXIT_FAILED
    except QuadMPCError as exc:
        if isinstance(exc, ValueError):  # a checkpoint that does not match, or cannot be read
            return _error(str(exc))
        print(f"quadmpc tune: failed: {exc}", file=sys.stderr)
        return EXIT_FAILED
    doc = result.to_dict()
    doc.update(
        trajectory=objective.trajectory_name,
        config=objective.config.to_dict(),
        sample_period=objective.config.sample_period,
        checkpoint=os.fspath(ckpt),
    )
    doc["plot"] = None if plot is None else os.fspath(plot)
    doc["flight_log"] = None if flight_log is None else os.fspath(flight_log)
    pareto_plot = None if plot is None or result.pareto is None else out.with_suffix(".pareto.png")
    doc["pareto_plot"] = None if pareto_plot is None else os.fspath(pareto_plot)
    try:
        write_json_atomic(out, doc, indent=1)
        if pareto_plot is not None and result.pareto is not None:
            plot_pareto(result.pareto, [x.strip() for x in args.objective.split(",")], pareto_plot,
                        f"{result.tuner} on {objective.trajectory_name}, seed {result.seed}: Pareto front")  # fmt: skip
        if plot is not None:
            default = objective(np.asarray([encode(DEFAULT_PARAMS)]))[0]  # one flight: the reference line
            title = f"{result.tuner} on {objective.trajectory_name}, seed {result.seed}"
            plot_convergence(result, plot, title, reference=float(default))
    except (WriteFailed, OSError) as exc:
        print(f"quadmpc tune: failed: {exc}", file=sys.stderr)
        return EXIT_FAILED
    return _summary(result, out, plot, quiet=args.quiet)


def _summary(result: TuneResult, out: Path, plot: Path | None, *, quiet: bool) -> int:
    """The closing lines on stderr; non-zero when every flight failed with an error."""
    n, total = result.failure_count, result.evaluations
    first = result.failures[0] if result.failures else {}
    if n >= total > 0:
        print(
            f"quadmpc tune: failed: every one of the {total} flights failed with an error, so the result means "
            f"nothing (wrote {out}); first error (flight {first.get('evaluation')}): {first.get('error')}",
            file=sys.stderr,
        )
        return EXIT_FAILED
    if n:
        print(
            f"quadmpc tune: warning: {n} of {total} flights failed with an error (scored with the penalty "
            "of a flight diverging at t = 0); first (flight "
            f"{first.get('evaluation')}): {first.get('error')}",
            file=sys.stderr,
        )
    if not quiet and result.pareto is not None:
        print(f"Pareto front: {len(result.pareto)} non-dominated parameter sets (in {out}, 'pareto')", file=sys.stderr)
    if not quiet:
        print(
            f"best fitness {result.best_fitness:.6g} after {result.evaluations} flights "
            f"({result.wall_time:.1f} s); wrote {out}" + (f" and {plot}" if plot else ""),
            file=sys.stderr,
        )
    return EXIT_OK


__all__ = ["ProgressPrinter", "add_parser", "parse_options", "plot_convergence", "plot_pareto", "run"]
