"""``quadmpc study SPEC.toml --out DIR``: does a conclusion survive the settings a paper leaves open?

A study runs every variant x tuner x trajectory x seed with the machinery of the leaderboard and the paper
protocol (a process pool, per-run checkpoints, one cache key per run that holds every setting, so it resumes
after any interruption and a variant that changes reruns only its own runs; runs identical in two variants are
flown once), then writes ``study.md`` (command and spec at the top), ``study.json``, ``runs.csv``,
``rankings.csv``, ``claims.csv`` and one dot plot per variant (:mod:`tuners.experiments.study_report`).

The spec (TOML)::

    [base]                       # what every variant starts from
    tuners = ["coop-pso", "ga", "pso"]
    trajectories = ["spiral"]    # the trajectories tuned on
    seeds = 8                    # 8 seeds 0..7, or an explicit list [0, 3, 7]
    budget = 5000                # flights per run
    transfer = ["complex_helical"]   # fly each best vector there too (the paper's robustness table)
    scenario = { scenarios = ["realistic"], scenario_seeds = 4, aggregate = "mean" }   # tune under these
    evaluate = { scenarios = ["windy", "realistic"], seeds = 20 }   # fly each best vector at held-out seeds
    paper_tables = false         # true: also Tables 3-5 as the paper prints them (its figures beside), the manual
                                 #     PID and the hand-tuned default flown at the variant's settings
    sample_period = 0.01         # ... and any FlightConfig field: duration, dt, substeps, start, feedforward,
                                 #     tilt_limit, max_position_error, engine, ...
    [base.options]               # tuner options, per tuner name
    coop-pso = { swarm_size = 25 }
    [base.bounds]                # parameter ranges replacing the table's (ParameterSpace.with_bounds)
    U2B = [0.05, 2.0]

    [variants.sampling_0_1]      # a variant: any base key, overriding it
    sample_period = 0.1

    [[claims]]                   # what is checked in every variant
    claim = "coop-pso < ga on mean"      # A < B on mean | median | best
    tables = ["spiral"]          # optional: tuned-on trajectories, or "spiral->complex_helical" for a transfer table
    alpha = 0.05                 # optional: the significance level

The base is a variant too (named ``base``). Keys merge one level deep: a variant's ``options`` or ``bounds`` table
replaces the base's entries it names and keeps the others. Unknown keys are refused with the closest known one.
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import copy
import os
import re
import sys
import time
import tomllib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from quadmpc_env.config import FlightConfig
from quadmpc_env.errors import InvalidConfig, QuadMPCError, unknown_name
from tuners.errors import AllFlightsFailed
from tuners.experiments.protocol import (
    RunSpec,
    code_revision,
    evaluated_scenarios,
    init_worker,
    is_finished,
    portable_command,
    report_failures,
    run_one,
)
from tuners.run import write_json_atomic

#: Keys of ``[base]`` and ``[variants.NAME]`` besides the FlightConfig fields.
STUDY_KEYS: tuple[str, ...] = (
    "tuners", "trajectories", "seeds", "budget", "options", "bounds", "transfer", "label", "paper_tables",
    "scenario", "evaluate",
)  # fmt: skip
#: FlightConfig fields a spec may set (``model`` is set through a scenario's plant, not here).
FLIGHT_KEYS: tuple[str, ...] = tuple(f for f in FlightConfig.field_names() if f != "model")
CLAIM_KEYS: tuple[str, ...] = ("claim", "tables", "alpha", "label")
STATISTICS: tuple[str, ...] = ("mean", "median", "best")
CLAIM = re.compile(r"^\s*(\S+)\s*<\s*(\S+)\s+on\s+(\w+)\s*$")
TRANSFER_SEP = "->"
#: ``traj@scenario``: the table of a held-out evaluation (the best vectors flown under ``scenario``).
EVAL_SEP = "@"


class InvalidSpec(InvalidConfig):
    """A study spec is malformed (the message names the table, the key and what is expected)."""


@dataclass(frozen=True)
class Claim:
    """``left < right on statistic``, checked on ``tables`` (tuned-on trajectories or ``traj->transfer`` tables)."""

    left: str
    right: str
    statistic: str
    tables: tuple[str, ...] = ()
    alpha: float = 0.05
    label: str = ""

    @property
    def text(self) -> str:
        return self.label or f"{self.left} < {self.right} on {self.statistic}"


@dataclass(frozen=True)
class Variant:
    """One variant's merged settings."""

    name: str
    tuners: tuple[str, ...]
    trajectories: tuple[str, ...]
    seeds: tuple[int, ...]
    budget: int
    flight: dict[str, Any] = field(default_factory=dict)
    options: dict[str, dict[str, Any]] = field(default_factory=dict)
    bounds: dict[str, Any] = field(default_factory=dict)
    transfer: tuple[str, ...] = ()
    label: str = ""
    overrides: dict[str, Any] = field(default_factory=dict)
    paper_tables: bool = False
    scenario: dict[str, Any] = field(default_factory=dict)
    evaluate: dict[str, Any] = field(default_factory=dict)

    def specs(self) -> list[RunSpec]:
        """Every run of the variant, seed first (a stopped study holds complete sets of its first seeds)."""
        return [
            RunSpec(t, tr, s, self.budget, options=dict(self.options.get(t, {})), flight=dict(self.flight),
                    transfer=self.transfer, bounds=dict(self.bounds), scenario=dict(self.scenario),
                    evaluate=dict(self.evaluate))
            for s in self.seeds for tr in self.trajectories for t in self.tuners
        ]  # fmt: skip

    def tables(self) -> list[str]:
        """The tables the variant reports: each tuned-on trajectory, then each ``trajectory->transfer``, then each
        ``trajectory@scenario`` (the mean fitness of the best vector at the held-out scenario seeds)."""
        evaluated = evaluated_scenarios(self.evaluate)
        return [
            *self.trajectories,
            *(f"{tr}{TRANSFER_SEP}{x}" for tr in self.trajectories for x in self.transfer),
            *(f"{tr}{EVAL_SEP}{x}" for tr in self.trajectories for x in evaluated),
        ]


@dataclass(frozen=True)
class Study:
    """A parsed spec: its variants (``base`` first) and claims."""

    variants: tuple[Variant, ...]
    claims: tuple[Claim, ...]
    raw: dict[str, Any]

    def variant(self, name: str) -> Variant:
        for v in self.variants:
            if v.name == name:
                return v
        raise InvalidSpec(str(unknown_name("variant", name, [v.name for v in self.variants])))

    def specs(self) -> list[RunSpec]:
        """Every distinct run of the study (a run shared by two variants is listed once), seed rank first: every
        variant's first seed, then every variant's second, ... so a stopped study holds the first seeds of all its
        variants rather than all seeds of its first variants."""
        ranked: list[tuple[int, int, int, RunSpec]] = []
        for vi, v in enumerate(self.variants):
            rank = {seed: k for k, seed in enumerate(v.seeds)}
            ranked += [(rank[s.seed], vi, i, s) for i, s in enumerate(v.specs())]
        seen: dict[str, RunSpec] = {}
        for *_, s in sorted(ranked, key=lambda r: r[:3]):
            seen.setdefault(s.key, s)
        return list(seen.values())


def _refuse_unknown(table: Mapping[str, Any], known: Sequence[str], where: str) -> None:
    for key in table:
        if key not in known:
            raise InvalidSpec(f"{where}: {unknown_name('key', str(key), list(known))}")


def _as_list(value: Any, where: str, kind: type) -> tuple[Any, ...]:
    items = [value] if isinstance(value, kind) else value
    if not isinstance(items, list) or not items or not all(isinstance(v, kind) for v in items):
        raise InvalidSpec(f"{where}: expected a non-empty list of {kind.__name__}s, got {value!r}")
    return tuple(items)


def _variant(name: str, settings: dict[str, Any], overrides: dict[str, Any]) -> Variant:
    where = f"[{'base' if name == 'base' else 'variants.' + name}]"
    for key in ("tuners", "trajectories", "seeds", "budget"):
        if key not in settings:
            raise InvalidSpec(f"{where}: missing {key!r} (set it in [base] or in the variant)")
    tuners = _as_list(settings["tuners"], f"{where} tuners", str)
    trajectories = _as_list(settings["trajectories"], f"{where} trajectories", str)
    seeds_value = settings["seeds"]
    if isinstance(seeds_value, int) and not isinstance(seeds_value, bool):
        if seeds_value < 1:
            raise InvalidSpec(f"{where} seeds={seeds_value}: expected a count >= 1 or a list of seeds")
        seeds = tuple(range(seeds_value))
    else:
        seeds = _as_list(seeds_value, f"{where} seeds", int)
        if any(s < 0 for s in seeds) or len(set(seeds)) != len(seeds):
            raise InvalidSpec(f"{where} seeds={seeds_value!r}: expected distinct seeds >= 0")
    budget = settings["budget"]
    if isinstance(budget, bool) or not isinstance(budget, int) or budget < 1:
        raise InvalidSpec(f"{where} budget={budget!r}: expected a number of flights >= 1")
    options = settings.get("options", {})
    if not isinstance(options, dict) or not all(isinstance(v, dict) for v in options.values()):
        raise InvalidSpec(f"{where} options: expected a table of tables, tuner name -> {{option = value}}")
    bounds = settings.get("bounds", {})
    if not isinstance(bounds, dict):
        raise InvalidSpec(f"{where} bounds: expected a table, parameter name -> [low, high]")
    transfer = tuple(_as_list(settings["transfer"], f"{where} transfer", str)) if settings.get("transfer") else ()
    flight = {k: (tuple(v) if isinstance(v, list) else v) for k, v in settings.items() if k in FLIGHT_KEYS}
    paper_tables = settings.get("paper_tables", False)
    if not isinstance(paper_tables, bool):
        raise InvalidSpec(f"{where} paper_tables={paper_tables!r}: expected true or false")
    scenario, evaluate = settings.get("scenario", {}), settings.get("evaluate", {})
    for key, value in (("scenario", scenario), ("evaluate", evaluate)):
        if not isinstance(value, dict):  # its keys are checked by RunSpec, through _check_variant
            raise InvalidSpec(f'{where} {key}={value!r}: expected a table (e.g. {{ scenarios = ["realistic"] }})')
    return Variant(
        name=name, tuners=tuners, trajectories=trajectories, seeds=seeds, budget=int(budget), flight=flight,
        options={k: dict(v) for k, v in options.items()}, bounds=dict(bounds), transfer=transfer,
        label=str(settings.get("label", "")), overrides=overrides, paper_tables=paper_tables,
        scenario=dict(scenario), evaluate=dict(evaluate),
    )  # fmt: skip


def _check_variant(v: Variant) -> None:
    """Everything a run would refuse, refused now (names, options, bounds, flight settings)."""
    from quadmpc_env.params import MPC_PID_SPACE
    from quadmpc_env.scenarios import get as get_scenario
    from quadmpc_env.trajectories import get as get_trajectory
    from tuners.registry import make_tuner

    where = f"variant {v.name!r}"
    try:
        for tr in (*v.trajectories, *v.transfer):
            get_trajectory(tr)
        config = FlightConfig.from_kwargs(None, **v.flight)
        for tr in v.trajectories:
            config.n_steps(get_trajectory(tr).duration)
        MPC_PID_SPACE.with_bounds(v.bounds)
        for spec in v.specs()[:1]:  # scenario names, seeds and aggregate; the held-out seeds
            spec.objective()
            spec.held_out_seeds()
            for name in spec.evaluated:
                get_scenario(name)
        for t in v.tuners:
            make_tuner(t, seed=0, budget=v.budget, **v.options.get(t, {}))
        extra = sorted(set(v.options) - set(v.tuners))
        if extra:
            raise InvalidSpec(f"options for {extra}, which the variant does not run (tuners {list(v.tuners)})")
    except (QuadMPCError, ValueError, TypeError, KeyError) as exc:
        raise InvalidSpec(f"{where}: {exc}") from None


def _claim(entry: Any, i: int) -> Claim:
    where = f"[[claims]] #{i + 1}"
    if not isinstance(entry, dict):
        raise InvalidSpec(f'{where}: expected a table with claim = "A < B on mean"')
    _refuse_unknown(entry, CLAIM_KEYS, where)
    m = CLAIM.match(str(entry.get("claim", "")))
    if not m:
        raise InvalidSpec(f'{where}: claim={entry.get("claim")!r}: expected "A < B on mean|median|best"')
    left, right, stat = m.groups()
    if stat not in STATISTICS:
        raise InvalidSpec(f"{where}: {unknown_name('statistic', stat, STATISTICS)}")
    alpha = entry.get("alpha", 0.05)
    if isinstance(alpha, bool) or not isinstance(alpha, (int, float)) or not 0 < alpha < 1:
        raise InvalidSpec(f"{where}: alpha={alpha!r}: expected a significance level in (0, 1)")
    tables = _as_list(entry["tables"], f"{where} tables", str) if "tables" in entry else ()
    return Claim(left, right, stat, tuple(tables), float(alpha), str(entry.get("label", "")))


def parse_spec(data: Mapping[str, Any]) -> Study:
    """A :class:`Study` from a parsed TOML document.

    Raises:
        InvalidSpec: a malformed spec (unknown keys with the closest known one, missing keys, bad values, names
            that are not tuners or trajectories, options a tuner refuses, ...).
    """
    _refuse_unknown(data, ("base", "variants", "claims"), "spec")
    base = data.get("base")
    if not isinstance(base, dict):
        raise InvalidSpec("spec: missing the [base] table")
    keys = (*STUDY_KEYS, *FLIGHT_KEYS)
    _refuse_unknown(base, keys, "[base]")
    variants = [_variant("base", copy.deepcopy(dict(base)), {})]
    raw_variants = data.get("variants", {})
    if not isinstance(raw_variants, dict):
        raise InvalidSpec("spec: [variants] must hold tables [variants.NAME]")
    for name, table in raw_variants.items():
        if not isinstance(table, dict):
            raise InvalidSpec(f"[variants.{name}]: expected a table of settings")
        if name == "base" or not re.fullmatch(r"[A-Za-z0-9_.-]+", name):
            raise InvalidSpec(f"[variants.{name}]: names are letters, digits, '_', '-' and '.', and not 'base'")
        _refuse_unknown(table, keys, f"[variants.{name}]")
        merged = copy.deepcopy(dict(base))
        for key, value in table.items():
            if key in ("options", "bounds") and isinstance(value, dict) and isinstance(merged.get(key), dict):
                merged[key] = {**merged[key], **copy.deepcopy(value)}
            else:
                merged[key] = copy.deepcopy(value)
        variants.append(_variant(name, merged, dict(table)))
    for v in variants:
        _check_variant(v)
    claims = data.get("claims", [])
    if not isinstance(claims, list):
        raise InvalidSpec("spec: claims must be an array of tables [[claims]]")
    parsed = tuple(_claim(c, i) for i, c in enumerate(claims))
    for c in parsed:
        for v in variants:
            missing = sorted({c.left, c.right} - set(v.tuners))
            if missing:
                raise InvalidSpec(f"claim {c.text!r}: variant {v.name!r} does not run {missing}")
        known = sorted({t for v in variants for t in v.tables()})
        bad = [t for t in c.tables if t not in known]
        if bad:  # a variant without one of the tables is skipped for it; a table no variant has is a mistake
            raise InvalidSpec(f"claim {c.text!r}: no variant has the table {bad} (tables: {known})")
    return Study(tuple(variants), parsed, copy.deepcopy(dict(data)))


def load_spec(path: str | os.PathLike[str]) -> Study:
    """Read and parse a TOML spec.

    Raises:
        InvalidSpec: unreadable, not TOML, or malformed (see :func:`parse_spec`).
    """
    try:
        data = tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except OSError as exc:
        raise InvalidSpec(f"cannot read spec {os.fspath(path)!r}: {exc.strerror}") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise InvalidSpec(f"spec {os.fspath(path)!r} is not valid TOML: {exc}") from None
    return parse_spec(data)


def run_study(
    study: Study,
    out: str | os.PathLike[str],
    *,
    workers: int | None = None,
    command: str = "",
    spec_text: str = "",
    log: Callable[[str], None] = print,
    report: bool = True,
) -> dict[str, Any]:
    """Run (or resume) every run of ``study`` into ``out`` and write the report; returns a summary.

    Raises:
        AllFlightsFailed: a run lost every flight to an error (after the report is written).
    """
    root = Path(out)
    root.mkdir(parents=True, exist_ok=True)
    specs = study.specs()
    todo = [s for s in specs if not is_finished(s, root)]
    total = sum(len(v.specs()) for v in study.variants)
    log(
        f"study: {len(study.variants)} variants, {total} runs ({len(specs)} distinct), "
        f"{len(specs) - len(todo)} already finished, {len(todo)} to go"
    )
    meta_file = root / "study-meta.json"
    commands: list[dict[str, str]] = []
    if meta_file.exists():
        from tuners._io import read_json

        old = read_json(meta_file, what="study metadata")
        commands = list(old.get("commands", [])) if isinstance(old, dict) else []
    if command:
        commands.append({"command": command, "started": time.strftime("%Y-%m-%dT%H:%M:%S%z")})
    write_json_atomic(meta_file, {"commands": commands, "spec": study.raw, "spec_text": spec_text}, indent=1)
    t0 = time.perf_counter()
    if todo:
        n = max(1, min(workers or os.cpu_count() or 1, len(todo)))
        with cf.ProcessPoolExecutor(max_workers=n, initializer=init_worker) as pool:
            futures = {pool.submit(run_one, s, root): s for s in todo}
            try:
                for done, fut in enumerate(cf.as_completed(futures), 1):
                    s = futures[fut]
                    r = fut.result()
                    el = time.perf_counter() - t0
                    log(
                        f"  [{done}/{len(todo)}] {s.tuner} on {s.trajectory} seed {s.seed}: {r['best_fitness']:.4g} "
                        f"({el / 60:.1f} min, ETA {el / done * (len(todo) - done) / 60:.1f} min)"
                    )
            except KeyboardInterrupt:
                for f in futures:
                    f.cancel()
                log("study: interrupted; finished runs are kept, unfinished ones resume from their checkpoints")
                raise
    summary: dict[str, Any] = {"runs": len(specs), "out": os.fspath(root)}
    if report:
        from tuners.experiments.study_report import write_study_report

        summary["report"] = os.fspath(write_study_report(study, root, commands=commands, spec_text=spec_text))
        log(f"study: report written to {summary['report']}")
    report_failures([run_one(s, root) for s in specs if is_finished(s, root)], log)
    return summary


def add_parser(sub: Any) -> None:
    p = sub.add_parser(
        "study",
        help="run a study: variants of the settings x tuners x trajectories x seeds, with claims checked",
        description=(__doc__ or "").split("\n\n")[0],
        epilog=(__doc__ or "").split("\n\n", 2)[-1],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("spec", type=Path, help="the study spec (TOML; the schema is below)")
    p.add_argument("--out", type=Path, required=True, help="output directory (resumable)")
    p.add_argument("--workers", type=int, help="processes (default: all cores)")
    p.add_argument("--check", action="store_true", help="only check the spec and print the plan")
    p.add_argument("--report-only", action="store_true", help="write the report from the finished runs only")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    try:
        study = load_spec(args.spec)
    except InvalidSpec as exc:
        print(f"quadmpc study: error: {exc}", file=sys.stderr)
        return 2
    if args.check:
        for v in study.variants:
            n = len(v.specs())
            print(f"{v.name}: {n} runs ({len(v.tuners)} tuners x {len(v.trajectories)} trajectories x "
                  f"{len(v.seeds)} seeds, {v.budget} flights each) {v.overrides or ''}")  # fmt: skip
        print(f"{len(study.specs())} distinct runs; claims: {[c.text for c in study.claims]}")
        return 0
    command = portable_command(sys.argv[1:] if "study" in sys.argv else ["study"]) + f"    # code {code_revision()}"
    try:
        if args.report_only:
            from tuners.experiments.study_report import write_study_report

            print(write_study_report(study, args.out, spec_text=args.spec.read_text()))
        else:
            run_study(study, args.out, workers=args.workers, command=command, spec_text=args.spec.read_text())
    except AllFlightsFailed as exc:
        print(f"quadmpc study: failed: {exc}", file=sys.stderr)
        return 1
    except (QuadMPCError, ValueError) as exc:
        print(f"quadmpc study: error: {exc}", file=sys.stderr)
        return 2
    return 0


__all__ = ["Claim", "InvalidSpec", "Study", "Variant", "load_spec", "parse_spec", "run_study"]
