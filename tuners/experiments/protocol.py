"""Shared pieces of the paper protocol and the leaderboard: equal-budget tuner settings and one tuning run.

A *run* is one tuner, one trajectory, one seed, one flight budget. It is checkpointed every 30 s and when it
stops (``tuners.run.tune``) and its result is written as JSON when it ends, so a stopped study resumes where it
stopped and never loses a finished run.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from quadmpc_env._types import FloatArray
from quadmpc_env.config import FlightConfig
from quadmpc_env.params import MPC_PID_SPACE
from quadmpc_env.space import ParameterSpace
from tuners._io import read_json, write_json_atomic
from tuners.base import STATE_VERSION
from tuners.errors import AllFlightsFailed, InvalidOption, InvalidState
from tuners.objective import FlightObjective
from tuners.registry import make_tuner
from tuners.run import CHECKPOINT_VERSION, read_checkpoint, same_objective, tune

#: Seconds between checkpoint writes of a run (a stop by Ctrl-C or SIGTERM writes one too; ``tuners.run.tune``).
CHECKPOINT_EVERY_S = 30.0
#: COOP-PSO's flights at Table 2's settings: 2 s initial flights + Gen x 2 swarms x s = 50 + 400 x 50.
PAPER_BUDGET = 20_050


def budget_options(tuner: str, budget: int, options: dict[str, Any] | None = None) -> dict[str, Any]:
    """The options ``tuner`` sizes to ``budget`` flights (its :meth:`~tuners.base.Tuner.budget_options`).

    COOP-PSO and PSO evaluate 50 flights per generation after 50 initial ones, so ``G = (budget - 50) / 50``
    (400 at 20,050, Table 2). The GA's mutation scale shrinks over its generation limit, so it is sized from
    the budget too: ``200 + G (200 - 10) >= budget`` (105 at 20,050); below 2,000 flights the population is
    ``budget / 10`` (at least 10) so that a quick run still breeds several generations. Nevergrad optimizers
    (``ng:<Name>``) are told the budget, which they plan their search for. Other tuners get no options (the
    run loop's budget stops them). ``make_tuner(name, budget=...)`` applies the same options everywhere.
    """
    from tuners.registry import get_tuner_class

    return get_tuner_class(tuner).budget_options(budget, dict(options or {}))


#: Version of the cache key (bump it when the fields that define a run change).
KEY_VERSION = 1
#: The first scenario seed of a held-out evaluation (training scenario seeds count from 0).
HELD_OUT_SEED0 = 1000
#: The keys of :attr:`RunSpec.scenario` (``FlightObjective``'s keywords for the conditions of a run).
SCENARIO_KEYS = frozenset({"scenarios", "scenario_seeds", "aggregate", "objective"})


def evaluated_scenarios(evaluate: dict[str, Any]) -> list[str]:
    """The scenario names of a held-out evaluation table ``{"scenarios": ..., "seeds": ...}`` (a name alone or a
    list; none without the table)."""
    names = evaluate.get("scenarios", [])
    return [names] if isinstance(names, str) else list(names)


@dataclass(frozen=True)
class RunSpec:
    """One tuning run: which tuner, where, with which seed and budget, and extra flight settings."""

    tuner: str
    trajectory: str
    seed: int
    budget: int
    options: dict[str, Any] = field(default_factory=dict)
    flight: dict[str, Any] = field(default_factory=dict)
    transfer: tuple[str, ...] = ()
    bounds: dict[str, Any] = field(default_factory=dict)
    #: The conditions the run tunes under: ``FlightObjective`` keywords ``scenarios``, ``scenario_seeds``,
    #: ``aggregate`` and ``objective`` (empty: the paper's ideal flight and eq. (35)).
    scenario: dict[str, Any] = field(default_factory=dict)
    #: The held-out evaluation of the best vector: ``{"scenarios": [names], "seeds": count or list}`` (seeds
    #: counted from :data:`HELD_OUT_SEED0`, so never a seed the run trained on); it does not change the run.
    evaluate: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        unknown = sorted(set(self.scenario) - SCENARIO_KEYS)
        if unknown:
            raise InvalidOption(f"scenario keys {unknown} (expected some of {sorted(SCENARIO_KEYS)})")
        unknown = sorted(set(self.evaluate) - {"scenarios", "seeds"})
        if unknown or (self.evaluate and "scenarios" not in self.evaluate):
            raise InvalidOption(f"evaluate={self.evaluate!r}: expected {{'scenarios': [names], 'seeds': count}}")

    @property
    def space(self) -> ParameterSpace:
        """The parameter space the run tunes in: the stack's, with :attr:`bounds` overriding ranges."""
        return MPC_PID_SPACE.with_bounds(self.bounds) if self.bounds else MPC_PID_SPACE

    def objective(self, trajectory: str | None = None) -> FlightObjective:
        """The run's objective (on ``trajectory`` instead, for a transfer flight), one flight at a time."""
        if trajectory is not None:  # a transfer flight: the ideal conditions on another trajectory
            return FlightObjective(trajectory, parallel=False, space=self.space, **self.flight)
        return FlightObjective(self.trajectory, parallel=False, space=self.space, **self.flight, **self.scenario)

    @property
    def evaluated(self) -> list[str]:
        """The scenarios of the held-out evaluation (:attr:`evaluate`), as a list."""
        return evaluated_scenarios(self.evaluate)

    def held_out_seeds(self) -> list[int]:
        """The scenario seeds of :attr:`evaluate` (a count k: ``HELD_OUT_SEED0 .. HELD_OUT_SEED0 + k - 1``)."""
        seeds = self.evaluate.get("seeds", 20)
        if isinstance(seeds, int) and not isinstance(seeds, bool):
            if seeds < 1:
                raise InvalidOption(f"evaluate seeds={seeds!r} (expected a count >= 1 or a list of seeds)")
            return list(range(HELD_OUT_SEED0, HELD_OUT_SEED0 + seeds))
        return [int(s) for s in seeds]

    def evaluation_label(self, name: str) -> str:
        """The key of one held-out evaluation in a result: the scenario and its seeds."""
        seeds = self.held_out_seeds()
        return f"{name}@{seeds[0]}-{seeds[-1]}x{len(seeds)}"

    @property
    def resolved_options(self) -> dict[str, Any]:
        """The tuner's options as the run uses them: the budget-sized ones under the explicit ones."""
        return {**budget_options(self.tuner, self.budget, self.options), **self.options}

    @property
    def fingerprint(self) -> dict[str, Any]:
        """Everything that changes the run's result: tuner and resolved options, trajectory, seed, budget, every
        flight setting (engine and model included, defaults filled in), the parameter ranges when overridden, and
        the state and checkpoint formats."""
        extra: dict[str, Any] = {"bounds": self.space.ranges()} if self.bounds else {}
        if self.scenario:  # recorded only when set, so the keys of ideal runs are those of earlier versions
            described = self.objective().describe()
            extra["scenario"] = {k: described[k] for k in ("scenarios", "aggregate", "score") if k in described}
        return extra | {
            "key_version": KEY_VERSION,
            "tuner": self.tuner,
            "options": self.resolved_options,
            "trajectory": self.trajectory,
            "seed": self.seed,
            "budget": self.budget,
            "flight": FlightConfig.from_kwargs(None, **self.flight).to_dict(),
            "state_version": STATE_VERSION,
            "checkpoint_version": CHECKPOINT_VERSION,
        }

    @property
    def digest(self) -> str:
        """12 hex digits of the SHA-256 of the canonical JSON of :attr:`fingerprint`."""
        text = json.dumps(self.fingerprint, sort_keys=True, separators=(",", ":"), allow_nan=False)
        return hashlib.sha256(text.encode()).hexdigest()[:12]

    @property
    def legacy_key(self) -> str:
        """The file name used before runs were keyed by their settings (read, and adopted when they match)."""
        safe = "".join(c if c.isalnum() or c in "-_" else "_" for c in self.tuner)
        return f"{safe}__{self.trajectory}__s{self.seed}"

    @property
    def key(self) -> str:
        """A file-name-safe identifier: tuner, trajectory, seed and the :attr:`digest` of every setting."""
        return f"{self.legacy_key}__{self.digest}"


def result_path(spec: RunSpec, directory: str | os.PathLike[str]) -> Path:
    """Where the finished result of ``spec`` lives (an earlier, matching result is adopted first)."""
    root = Path(directory)
    out = root / "runs" / f"{spec.key}.json"
    legacy = root / "runs" / f"{spec.legacy_key}.json"
    if not out.exists() and legacy.exists():
        try:
            data = read_json(legacy, what="run result")
        except InvalidState:
            return out
        if isinstance(data, dict) and _matches(data.get("spec"), spec):
            os.replace(legacy, out)
    return out


def is_finished(spec: RunSpec, directory: str | os.PathLike[str]) -> bool:
    return result_path(spec, directory).exists()


def _matches(stored: Any, spec: RunSpec) -> bool:
    """Whether a result's recorded spec (written before results carried a fingerprint) is this run's."""
    if not isinstance(stored, dict):
        return False
    try:
        flight = FlightConfig.from_kwargs(None, **dict(stored.get("flight") or {}))
    except (TypeError, ValueError):
        return False
    return bool(
        stored.get("tuner") == spec.tuner
        and stored.get("trajectory") == spec.trajectory
        and stored.get("seed") == spec.seed
        and stored.get("budget") == spec.budget
        and stored.get("options") == spec.resolved_options
        and flight == FlightConfig.from_kwargs(None, **spec.flight)
        and (stored.get("bounds") or {}) == dict(spec.bounds)
        and not spec.scenario  # results of that layout were all made under the ideal conditions
    )


def _adopt_checkpoint(spec: RunSpec, root: Path, ckpt: Path) -> None:
    """An interrupted run of the earlier file layout continues under the new key when its settings match."""
    legacy = root / "checkpoints" / f"{spec.legacy_key}.json"
    if ckpt.exists() or not legacy.exists():
        return
    try:
        data = read_checkpoint(legacy)
    except InvalidState:
        return
    state = data.get("tuner", {})
    objective = spec.objective().describe()
    if (
        data.get("budget") == spec.budget
        and same_objective(data.get("objective"), objective)
        and state.get("tuner") == spec.tuner
        and state.get("seed") == spec.seed
        and make_tuner(spec.tuner, seed=spec.seed, **spec.resolved_options).same_options(state.get("options"))
    ):
        os.replace(legacy, ckpt)


def run_one(spec: RunSpec, directory: str | os.PathLike[str]) -> dict[str, Any]:
    """Run (or resume, or just read) one tuning run; returns its result dict (also written as JSON).

    Files: ``runs/<key>.json`` (the final result) and ``checkpoints/<key>.json`` (removed once the result is
    written); the key holds a digest of every setting that changes the result (:attr:`RunSpec.fingerprint`), so
    a run made with other settings is never reused. The result adds ``spec``, ``fingerprint`` and ``transfer``:
    the best parameters flown on each trajectory of ``spec.transfer`` (the paper's robustness study), name ->
    every metric of that flight (computed and added when a finished run lacks one).

    Raises:
        InvalidState: the result file under this run's key holds another run (it was edited or corrupted).
    """
    root = Path(directory)
    out = result_path(spec, root)
    if out.exists():
        loaded = read_json(out, what="run result")
        result: dict[str, Any] = loaded if isinstance(loaded, dict) else {}
        ok = bool(result) and (
            result.get("fingerprint") == spec.fingerprint
            if "fingerprint" in result
            else _matches(result.get("spec"), spec)
        )
        if not ok:
            raise InvalidState(f"{os.fspath(out)!r} does not hold the run {spec.key} (edited or corrupted?)")
        missing = [name for name in spec.transfer if name not in result.get("transfer", {})]
        unevaluated = [n for n in spec.evaluated if spec.evaluation_label(n) not in result.get("evaluation", {})]
        if missing or unevaluated:
            vector = np.asarray(result["best_vector"], dtype=np.float64)
            result.setdefault("transfer", {}).update(_transfer(spec, vector, missing))
            result.setdefault("evaluation", {}).update(held_out_evaluation(spec, vector, unevaluated))
            write_json_atomic(out, result)
        return result
    ckpt = root / "checkpoints" / f"{spec.key}.json"
    ckpt.parent.mkdir(parents=True, exist_ok=True)
    out.parent.mkdir(parents=True, exist_ok=True)
    _adopt_checkpoint(spec, root, ckpt)
    options = spec.resolved_options
    tuner = make_tuner(spec.tuner, seed=spec.seed, **options)
    res = tune(tuner, spec.objective(), spec.budget, checkpoint=ckpt, resume=True, checkpoint_every=CHECKPOINT_EVERY_S)
    result = res.to_dict()
    result["transfer"] = _transfer(spec, res.best_vector, spec.transfer)
    if spec.evaluate:
        result["evaluation"] = held_out_evaluation(spec, res.best_vector, spec.evaluated)
    result["spec"] = {
        "tuner": spec.tuner, "trajectory": spec.trajectory, "seed": spec.seed, "budget": spec.budget,
        "options": options, "flight": spec.flight, "transfer": list(spec.transfer), "bounds": dict(spec.bounds),
        **({"scenario": dict(spec.scenario)} if spec.scenario else {}),
        **({"evaluate": dict(spec.evaluate)} if spec.evaluate else {}),
    }  # fmt: skip
    result["fingerprint"] = spec.fingerprint
    result["key"] = spec.key
    write_json_atomic(out, result)
    ckpt.unlink(missing_ok=True)
    return result


def _transfer(spec: RunSpec, vector: FloatArray, names: Sequence[str]) -> dict[str, Any]:
    return {name: spec.objective(name).flight(vector).metrics for name in names}


#: The tail a held-out evaluation's CVaR averages (the worst 20 % of its scenario seeds).
CVAR_ALPHA = 0.2
#: The metrics a held-out evaluation averages over its scenario seeds (beside the fitness figures).
EVALUATION_METRICS = ("rmse", "roll_tv", "pitch_tv", "torque_tv", "rotor_rate_rms")


def held_out_evaluation(spec: RunSpec, vector: FloatArray, names: Sequence[str]) -> dict[str, Any]:
    """The best vector flown under each scenario of ``names`` at the held-out seeds (:meth:`RunSpec.held_out_seeds`).

    Per scenario: every seed's fitness (eq. (35) on the true state), their mean, worst and CVaR at
    :data:`CVAR_ALPHA`, the crashes, and the means of :data:`EVALUATION_METRICS`. Keyed by
    :meth:`RunSpec.evaluation_label`.
    """
    from tuners.objective import parse_aggregate

    seeds = spec.held_out_seeds()
    out: dict[str, Any] = {}
    for name in names:
        objective = FlightObjective(
            spec.trajectory, parallel=False, space=spec.space, **spec.flight, scenarios=[name], scenario_seeds=seeds
        )
        flights = objective.flights(np.asarray(vector, dtype=np.float64)[None, :])
        fitness = np.array([f["fitness"] for f in flights], dtype=np.float64)
        cvar = float(parse_aggregate(f"cvar:{CVAR_ALPHA:g}")(fitness[None, :])[0])
        entry: dict[str, Any] = {
            "scenario": name, "seeds": seeds, "fitness": fitness.tolist(), "mean": float(fitness.mean()),
            "worst": float(fitness.max()), f"cvar_{CVAR_ALPHA:g}": cvar,
            "crashes": int(sum(bool(f["crashed"]) for f in flights)),
        }  # fmt: skip
        for m in EVALUATION_METRICS:
            vals = [f[m] for f in flights if isinstance(f.get(m), (int, float))]
            entry[m] = float(np.mean(vals)) if vals else None
        out[spec.evaluation_label(name)] = entry
    return out


def report_failures(results: Sequence[dict[str, Any]], log: Callable[[str], None]) -> None:
    """Log the runs whose flights raised errors; raise when a run lost every flight.

    Raises:
        AllFlightsFailed: naming the runs in which every flight failed (after the lines are logged).
    """
    lines, all_failed = failure_summary(results)
    for line in lines:
        log(f"  warning: {line}")
    if all_failed:
        bad = [line for line in lines if ": every one of" in line]
        raise AllFlightsFailed(
            f"{len(bad)} run(s) lost every flight to an error, so their results mean nothing: " + " | ".join(bad)
        )


def failure_summary(results: Sequence[dict[str, Any]]) -> tuple[list[str], bool]:
    """Lines describing runs whose flights raised errors (not divergences), and whether a run lost every flight."""
    lines: list[str] = []
    any_all_failed = False
    for r in results:
        n, total = int(r.get("failure_count", 0)), int(r.get("evaluations", 0))
        if n == 0:
            continue
        spec = r.get("spec", {})
        first = (r.get("failures") or [{}])[0].get("error", "?")
        all_failed = n >= total > 0
        any_all_failed = any_all_failed or all_failed
        lines.append(
            f"{spec.get('tuner')} on {spec.get('trajectory')} seed {spec.get('seed')}: "
            f"{'every one' if all_failed else n} of {total} flights failed with an error; first: {first}"
        )
    return lines, any_all_failed


def portable_command(argv: Sequence[str], program: str = "quadmpc") -> str:
    """The command line as typed, for a report, without the absolute paths of the machine it ran on.

    An absolute path inside the working directory is shown relative to it; any other absolute path by its last
    component (``--out /work/runs/repro_full`` -> ``--out repro_full``), so committed results stay portable.
    """
    cwd = os.getcwd()

    def portable(arg: str) -> str:
        flag, eq, value = arg.partition("=") if arg.startswith("--") else ("", "", arg)
        if not os.path.isabs(value):
            return arg
        rel = os.path.relpath(value, cwd)
        shown = rel if not rel.startswith("..") else (os.path.basename(value.rstrip("/")) or ".")
        return f"{flag}{eq}{shown}"

    return " ".join([program, *(portable(a) for a in argv)])


def code_revision() -> str:
    """The short git revision of the code (``REVISION`` beside an exported tree, else ``unknown``)."""
    import subprocess

    here = Path(__file__).resolve()
    try:
        return subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, check=True, cwd=here.parent
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):  # not a git checkout: an exported tree may carry REVISION
        marker = here.parents[2] / "REVISION"
        return marker.read_text().strip() if marker.exists() else "unknown"


def init_worker() -> None:
    """Process-pool initializer: one numba thread per process, so N processes use N cores."""
    import numba

    numba.set_num_threads(1)


__all__ = [
    "CVAR_ALPHA",
    "HELD_OUT_SEED0",
    "KEY_VERSION",
    "PAPER_BUDGET",
    "RunSpec",
    "budget_options",
    "code_revision",
    "evaluated_scenarios",
    "failure_summary",
    "held_out_evaluation",
    "init_worker",
    "is_finished",
    "portable_command",
    "report_failures",
    "result_path",
    "run_one",
]
