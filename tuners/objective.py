"""Objectives: a batch of normalized vectors in, a batch of fitness values out (docs/design.md, data flow).

Any callable ``f(X (n, dim)) -> (n,)`` is an objective (the analytic test functions are plain functions).
An objective may also offer ``evaluate(X) -> Evaluation`` with per-row metrics and error records, and
``for_worker()`` returning the copy that a worker process should run (see :mod:`tuners.executors`).
:class:`FlightObjective` is the quadrotor one: eq. (35) of a closed-loop flight per row.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, cast

import numpy as np

from quadmpc_env import FlightConfig, fly, fly_batch
from quadmpc_env._types import FloatArray
from quadmpc_env.closed_loop import R_FITNESS
from quadmpc_env.errors import InvalidConfig, unknown_name
from quadmpc_env.flight import METRIC_NAMES, BatchMetrics, Flight
from quadmpc_env.params import MPC_PID_SPACE, N_PARAMS
from quadmpc_env.scenario import Scenario
from quadmpc_env.scenarios import get as get_scenario
from quadmpc_env.space import ParameterSpace
from quadmpc_env.trajectories import Trajectory, get
from tuners.errors import EvaluationError

Objective = Callable[[FloatArray], Any]
#: A user score of one flight: its metrics (``Flight.metrics``' names) -> a finite number, lower is better. It must
#: be a module-level function for process workers (they pickle it).
FlightScore = Callable[[dict[str, Any]], float]

#: The named flight scores: eq. (35) alone, and eq. (35) plus an effort term (:data:`EFFORT_WEIGHTS`).
SCORES: tuple[str, ...] = ("sed", "sed+effort")
#: ``sed+effort = sed + n_samples * sum(weight * metric)``: the effort term is per sampling instant, like eq. (35)'s
#: distances, so the weights read in metres of tracking error: a roll (or pitch) total variation of 0.2 rad/s
#: costs as much as 1 cm of tracking error at every sample, and so does a torque total variation of 20 N m/s.
#: For scale, the hand-tuned DEFAULT_PARAMS fly spiral with roll TV 0.048 rad/s; a 2,000-flight COOP-PSO run that
#: tunes eq. (35) alone raises it to 0.24 rad/s (issue 12).
EFFORT_WEIGHTS: dict[str, float] = {"roll_tv": 0.05, "pitch_tv": 0.05, "torque_tv": 0.0005}
#: A metric score of a diverged flight (any score but eq. (35), which has its own divergence penalty): the worst
#: value, so that no diverged flight can be on a Pareto front by having, e.g., the smallest roll variation.
DIVERGED_SCORE = 1e6
#: ``aggregate=`` values: ``mean``, ``worst`` or ``cvar:ALPHA`` (the mean of the worst ``ceil(ALPHA * S)`` of S
#: scenario flights, ``0 < ALPHA <= 1``; ``cvar:1`` is the mean).
AGGREGATES: tuple[str, ...] = ("mean", "worst", "cvar:ALPHA")
#: Metrics a score may name (the numeric ones; ``fitness`` is ``sed``).
_NUMERIC_METRICS: tuple[str, ...] = tuple(
    m for m in METRIC_NAMES if m not in ("fitness", "crashed", "crash_reason", "status", "sample_period")
)


@dataclass(frozen=True, eq=False)
class Evaluation:
    """The outcome of evaluating a batch.

    Attributes:
        fitness: ``(n,)`` float64, finite.
        metrics: per row, a dict of every metric (JSON-safe), or empty when the objective gives none; a sequence
            (a tuple, or a :class:`~quadmpc_env.flight.BatchMetrics` that builds a row's dict when it is read).
        errors: ``(row, message)`` for rows whose evaluation raised (their fitness is the objective's penalty).
        objectives: ``(n, m)`` every score of a multi-objective evaluation (``fitness`` is its first column);
            ``None`` for a single objective.
    """

    fitness: FloatArray
    metrics: Sequence[dict[str, Any]] = ()
    errors: tuple[tuple[int, str], ...] = ()
    objectives: FloatArray | None = None

    def __len__(self) -> int:
        return int(self.fitness.shape[0])

    @staticmethod
    def concat(parts: Sequence[Evaluation]) -> Evaluation:
        """Join evaluations of consecutive chunks (row numbers of errors are shifted accordingly)."""
        fitness = np.concatenate([p.fitness for p in parts]) if parts else np.zeros(0)
        has_metrics = all(len(p.metrics) == len(p) for p in parts)
        metrics: Sequence[dict[str, Any]] = ()
        lazy = [p.metrics for p in parts if isinstance(p.metrics, BatchMetrics)]
        if has_metrics and parts and len(lazy) == len(parts) and all(m.config == lazy[0].config for m in lazy):
            metrics = BatchMetrics.concat(lazy)
        elif has_metrics:
            metrics = tuple(m for p in parts for m in p.metrics)
        errors: list[tuple[int, str]] = []
        offset = 0
        for p in parts:
            errors.extend((offset + r, msg) for r, msg in p.errors)
            offset += len(p)
        multi = bool(parts) and all(p.objectives is not None for p in parts)
        objectives = np.concatenate([cast(FloatArray, p.objectives) for p in parts]) if multi else None
        return Evaluation(fitness=fitness, metrics=metrics, errors=tuple(errors), objectives=objectives)


def evaluate(objective: Objective, X: FloatArray) -> Evaluation:
    """Evaluate ``X`` with ``objective``: its ``evaluate`` method if it has one, else ``objective(X)``.

    Raises:
        EvaluationError: the objective returned something other than ``(n,)`` finite numbers.
    """
    method = getattr(objective, "evaluate", None)
    if callable(method):
        out = method(X)
        if not isinstance(out, Evaluation):
            raise EvaluationError(f"{objective!r}.evaluate returned {type(out).__name__}, expected an Evaluation")
        ev = out
    else:
        ev = Evaluation(fitness=np.asarray(objective(X), dtype=np.float64))
    f = ev.fitness
    if f.shape != (len(X),) or not np.all(np.isfinite(f)):
        raise EvaluationError(
            f"objective {objective!r} returned fitness of shape {f.shape} (expected ({len(X)},), all finite); "
            f"non-finite entries: {int(np.sum(~np.isfinite(f))) if f.ndim else '-'}"
        )
    if ev.objectives is not None:
        V = ev.objectives
        if V.ndim != 2 or V.shape[0] != len(X) or not np.all(np.isfinite(V)):
            raise EvaluationError(
                f"objective {objective!r} returned objectives of shape {V.shape} (expected ({len(X)}, m), all finite)"
            )
    return ev


def worker_view(objective: Objective) -> Objective:
    """The objective a worker process runs: ``objective.for_worker()`` if it exists, else itself."""
    method = getattr(objective, "for_worker", None)
    return method() if callable(method) else objective


def parse_aggregate(text: object) -> Callable[[FloatArray], FloatArray]:
    """The aggregate of ``aggregate=`` as a function ``(n, S) -> (n,)`` over the S scenario flights of each row.

    Raises:
        InvalidConfig: anything but ``mean``, ``worst`` or ``cvar:ALPHA`` with ``0 < ALPHA <= 1``.
    """
    if text == "mean":
        return lambda V: V.mean(axis=1)
    if text == "worst":
        return lambda V: V.max(axis=1)
    if isinstance(text, str) and text.startswith("cvar:"):
        try:
            alpha = float(text[5:])
        except ValueError:
            alpha = math.nan
        if 0.0 < alpha <= 1.0:

            def cvar(V: FloatArray) -> FloatArray:
                k = max(1, math.ceil(alpha * V.shape[1] - 1e-9))
                return np.asarray(np.sort(V, axis=1)[:, -k:].mean(axis=1), dtype=np.float64)

            return cvar
    raise InvalidConfig(
        f"aggregate={text!r}: expected 'mean', 'worst' or 'cvar:ALPHA' with 0 < ALPHA <= 1 (e.g. 'cvar:0.25')"
    )


def check_score(score: object, where: str = "objective") -> str | FlightScore:
    """A flight score as given (``sed``, ``sed+effort``, a numeric metric name, or a callable), checked.

    Raises:
        InvalidConfig: an unknown name (with the closest known one) or something that is neither.
    """
    if callable(score):
        return cast(FlightScore, score)
    names = (*SCORES, *_NUMERIC_METRICS)
    if not isinstance(score, str) or score not in names:
        raise InvalidConfig(str(unknown_name(where, str(score), names)))
    return score


def flight_score(score: str | FlightScore, metrics: dict[str, Any], n_samples: int) -> float:
    """One flight's value of ``score`` (lower is better; see :data:`SCORES`, :data:`EFFORT_WEIGHTS`).

    Raises:
        EvaluationError: a callable score returned something other than a finite number.
    """
    fitness = float(metrics["fitness"])
    if score == "sed":
        return fitness
    crashed = bool(metrics.get("crashed"))
    if score == "sed+effort":
        missing = [k for k in EFFORT_WEIGHTS if k not in metrics]
        if missing:
            raise EvaluationError(f"objective 'sed+effort' needs the flight metrics {missing}")
        effort = sum(w * float(metrics[k] or 0.0) for k, w in EFFORT_WEIGHTS.items())
        return fitness + (0.0 if crashed or not math.isfinite(effort) else n_samples * effort)
    if isinstance(score, str):
        v = metrics.get(score)
        return DIVERGED_SCORE if crashed or v is None or not math.isfinite(float(v)) else float(v)
    try:
        out = float(score(dict(metrics)))
    except Exception as exc:
        raise EvaluationError(
            f"objective {getattr(score, '__name__', score)!r} raised {type(exc).__name__}: {exc}"
        ) from exc
    if not math.isfinite(out):
        raise EvaluationError(f"objective {getattr(score, '__name__', score)!r} returned {out!r} (expected finite)")
    return out


def _score_name(score: str | FlightScore) -> str:
    return (
        score
        if isinstance(score, str)
        else f"callable:{getattr(score, '__module__', '?')}.{getattr(score, '__qualname__', repr(score))}"
    )


@dataclass(frozen=True, eq=False)
class FlightObjective:
    """A score of each normalized vector's closed-loop flight(s) via ``fly_batch``: eq. (35) by default.

    Picklable when the trajectory is given by name (the default): process and Ray workers rebuild the
    trajectory from its name. A custom :class:`~quadmpc_env.trajectories.Trajectory` works with the serial
    executor and with Ray (cloudpickle), not with the process executor (its functions are closures).

    A flight that diverges is not an error: the simulator returns its finite penalty (see
    ``quadmpc_env.closed_loop.finalize``). A flight whose simulation *raises* is recorded instead: its fitness
    is :attr:`error_penalty` ``= 2 * max_position_error * n_samples``, the penalty of a flight that diverged
    at t = 0 (so never better than any flight that ran), and the exception text is kept in
    :attr:`Evaluation.errors` and the row's metrics (``"error"``). When a batch raises, its rows are flown one
    by one so that only the failing flights get the penalty.

    **Scores** (``objective=``): ``"sed"`` (eq. (35), the paper's), ``"sed+effort"`` (eq. (35) plus the attitude
    and torque total variations, :data:`EFFORT_WEIGHTS`), the name of a numeric metric (``"roll_tv"``, ...), or a
    callable ``metrics -> float`` (a module-level function, for process workers). A sequence of scores makes the
    objective **multi-objective**: :meth:`evaluate` then also returns every score (``Evaluation.objectives``,
    ``(n, m)``), ``fitness`` is the first one, and a multi-objective tuner (``optuna-nsga2``) tunes all of them.
    A diverged flight scores :data:`DIVERGED_SCORE` on every metric score, so it cannot sit on a Pareto front.

    **Scenarios** (``scenarios=``): each vector is flown once per scenario (``quadmpc_env.Scenario`` objects or
    names of ``quadmpc_env.scenarios``; ``scenario_seeds`` expands each into that many seeded realizations, or
    the given seeds), and its score is the ``aggregate`` of the per-scenario scores: ``"mean"``, ``"worst"`` or
    ``"cvar:ALPHA"`` (the mean of the worst ALPHA fraction). One evaluation (one unit of a tuner's budget) is
    then S flights. The row's metrics are the means over the scenarios (``crashed`` if any diverged, the first
    ``crash_reason``), with ``scenarios`` = S. With no scenario, flights are the paper's ideal ones, bit for bit.

    Args:
        trajectory: a registered name (``spiral``, ``composite``, ``complex_helical``, ...) or a Trajectory.
        config: a :class:`~quadmpc_env.FlightConfig`; ``engine`` and ``config_overrides`` replace its fields
            (e.g. ``duration=3.0``, ``sample_period=0.05``).
        engine: ``"numba"`` (default) or ``"osqp"``.
        parallel: let ``fly_batch`` spread one batch over all cores with numba threads. Worker processes
            run the copy from :meth:`for_worker`, which sets it to False (results are bit-identical).
        space: the parameter space normalized vectors are decoded with (default the stack's; e.g.
            ``MPC_PID_SPACE.with_bounds(Np=(5, 20))`` for other ranges).
        objective: the score, or a sequence of scores (multi-objective); see above.
        scenarios: a scenario, a name, or a sequence of them (default: none, the ideal flight).
        scenario_seeds: a count k (seeds 0..k-1) or a list of seeds each scenario is realized with (default:
            each scenario's own seed).
        aggregate: how the scenario flights of one vector combine (``mean``, ``worst``, ``cvar:ALPHA``).

    Raises:
        UnknownName: unknown trajectory, scenario or score name. InvalidConfig: bad configuration field or value,
            a bad aggregate or seed list, or a flight longer than ``max_steps`` control steps.
    """

    trajectory: str | Trajectory = "spiral"
    config: FlightConfig = field(default_factory=FlightConfig)
    parallel: bool = True
    space: ParameterSpace = MPC_PID_SPACE
    scores: tuple[str | FlightScore, ...] = ("sed",)
    scenarios: tuple[Scenario, ...] = ()
    aggregate: str = "mean"

    def __init__(
        self,
        trajectory: str | Trajectory = "spiral",
        config: FlightConfig | None = None,
        *,
        engine: str | None = None,
        parallel: bool = True,
        space: ParameterSpace | None = None,
        objective: str | FlightScore | Sequence[str | FlightScore] = "sed",
        scenarios: object = None,
        scenario_seeds: int | Sequence[int] | None = None,
        aggregate: str = "mean",
        **config_overrides: Any,
    ) -> None:
        if engine is not None:
            config_overrides["engine"] = engine
        cfg = FlightConfig.from_kwargs(config, **config_overrides)
        traj = get(trajectory)  # validates the name now rather than in a worker
        cfg.n_steps(traj.duration)  # and refuses an over-long flight before the first batch
        raw = [objective] if isinstance(objective, str) or callable(objective) else list(objective)
        if not raw:
            raise InvalidConfig("objective=[]: expected a score or a non-empty sequence of scores")
        scores = tuple(check_score(x, f"objective[{i}]" if len(raw) > 1 else "objective") for i, x in enumerate(raw))
        parse_aggregate(aggregate)
        object.__setattr__(self, "trajectory", trajectory if isinstance(trajectory, str) else traj)
        object.__setattr__(self, "config", cfg)
        object.__setattr__(self, "parallel", bool(parallel))
        object.__setattr__(self, "space", MPC_PID_SPACE if space is None else space)
        object.__setattr__(self, "scores", scores)
        object.__setattr__(self, "scenarios", expand_scenarios(scenarios, scenario_seeds))
        object.__setattr__(self, "aggregate", aggregate)

    @property
    def trajectory_name(self) -> str:
        return self.trajectory if isinstance(self.trajectory, str) else self.trajectory.name

    @property
    def n_objectives(self) -> int:
        """How many scores :meth:`evaluate` returns per row (1: single-objective)."""
        return len(self.scores)

    @property
    def n_samples(self) -> int:
        """Sampling instants of eq. (35) in one flight."""
        traj = get(self.trajectory)
        return max(1, self.config.n_steps(traj.duration) // self.config.sample_every)

    @property
    def error_penalty(self) -> float:
        """Fitness given to a flight whose simulation raised."""
        return 2.0 * self.config.max_position_error * self.n_samples

    @property
    def flights_per_evaluation(self) -> int:
        """Flights behind one evaluation: one per scenario (one without scenarios)."""
        return max(1, len(self.scenarios))

    def for_worker(self) -> FlightObjective:
        """This objective with ``parallel=False``: one flight at a time per worker process."""
        return FlightObjective(
            self.trajectory, self.config, parallel=False, space=self.space, objective=list(self.scores),
            scenarios=list(self.scenarios) or None, aggregate=self.aggregate,
        )  # fmt: skip

    def describe(self) -> dict[str, Any]:
        """JSON-safe description (trajectory, every flight setting, and the score, scenarios and aggregate when
        not the defaults), for results and checkpoint checks."""
        out: dict[str, Any] = {
            "objective": "flight",
            "trajectory": self.trajectory_name,
            "config": self.config.to_dict(),
        }
        if self.space != MPC_PID_SPACE:  # recorded only when changed, so earlier descriptions still match
            out["bounds"] = self.space.ranges()
        if self.scores != ("sed",):
            names = [_score_name(x) for x in self.scores]
            out["score"] = names[0] if len(names) == 1 else names
        if self.scenarios:
            out["scenarios"] = [sc.to_dict() for sc in self.scenarios]
            out["aggregate"] = self.aggregate
        return out

    @property
    def metric_names(self) -> tuple[str, ...]:
        """The scalar metrics of an evaluation, in the order a per-flight log lists them."""
        extra = ("sed",) if self.scores[0] != "sed" or len(self.scenarios) > 1 else ()
        return (*METRIC_NAMES, *extra, *(("scenarios",) if len(self.scenarios) > 1 else ()))

    def physical(self, vector: object) -> dict[str, float | int]:
        """The physical parameters of a normalized vector (what results report as ``best_params``)."""
        return self.space.physical(np.asarray(vector, dtype=np.float64))

    def physical_array(self, X: object) -> tuple[FloatArray, list[bool]]:
        """:meth:`physical` of every row of ``X`` in one decode: the values ``(n, 28)`` float64 in the space's name
        order and, per name, whether :meth:`physical` gives it as an integer."""
        return self.space.physical_array(X)

    def __call__(self, X: FloatArray) -> FloatArray:
        return self.evaluate(X).fitness

    def _fly(self, A: FloatArray, parallel: bool) -> BatchMetrics:
        """Every flight of the rows of ``A``: ``len(A) * S`` metrics dicts, row-major (row, then scenario)."""
        if not self.scenarios:
            res = fly_batch(A, self.trajectory, self.config, parallel=parallel, space=self.space)
        else:
            S = len(self.scenarios)
            res = fly_batch(
                np.repeat(A, S, axis=0), self.trajectory, self.config, parallel=parallel, space=self.space,
                scenario=list(self.scenarios) * len(A),
            )  # fmt: skip
        return res.all_metrics()

    def flights(self, X: object) -> list[dict[str, Any]]:
        """Every flight's metrics, one dict per (row, scenario) pair, row-major, in the calling process: what a
        held-out evaluation reads flight by flight (:meth:`evaluate` aggregates them instead)."""
        A = np.atleast_2d(np.asarray(X, dtype=np.float64))
        if A.shape[1] != N_PARAMS:
            raise EvaluationError(f"FlightObjective expects candidates of shape (n, {N_PARAMS}), got {A.shape}")
        return list(self._fly(A, self.parallel))

    def _combine(
        self, flights: BatchMetrics, n: int
    ) -> tuple[FloatArray, FloatArray, BatchMetrics | tuple[dict[str, Any], ...]]:
        """Scores ``(n, m)`` (aggregated over scenarios), fitness ``(n,)`` and the rows' metrics."""
        S = self.flights_per_evaluation
        if S == 1 and tuple(self.scores) == ("sed",):  # the paper's objective: each row's one fitness, as it is
            fitness = np.array(flights.rows[:, R_FITNESS], dtype=np.float64)
            return fitness[:, None].copy(), fitness, flights
        ns = self.n_samples
        V = np.array([[flight_score(sc, f, ns) for sc in self.scores] for f in flights], dtype=np.float64)
        V = V.reshape(n, S, len(self.scores))
        agg = parse_aggregate(self.aggregate)
        values = np.stack([agg(V[:, :, k]) for k in range(len(self.scores))], axis=1)
        rows: list[dict[str, Any]] = []
        for i in range(n):
            group = flights[i * S : (i + 1) * S]
            m = dict(group[0]) if S == 1 else _mean_metrics(group)
            if self.scores[0] != "sed" or S > 1:
                m["sed"] = float(np.mean([f["fitness"] for f in group]))
                m["fitness"] = float(values[i, 0])
            rows.append(m)
        return values, values[:, 0].copy(), tuple(rows)

    def evaluate(self, X: FloatArray) -> Evaluation:
        """Fly every row of ``X (n, 28)`` (once per scenario); scores, every metric per row, the rows that raised."""
        A = np.asarray(X, dtype=np.float64)
        if A.ndim != 2 or A.shape[1] != N_PARAMS:
            raise EvaluationError(f"FlightObjective expects candidates of shape (n, {N_PARAMS}), got {A.shape}")
        multi = self.n_objectives > 1
        if len(A) == 0:
            return Evaluation(fitness=np.zeros(0), objectives=np.zeros((0, self.n_objectives)) if multi else None)
        try:
            flights: BatchMetrics | None = self._fly(A, self.parallel)
        except EvaluationError:
            raise
        except Exception:  # isolate the failing flights: fly the rows one by one
            flights = None
        if flights is not None:
            values, fitness, rows = self._combine(flights, len(A))
            return Evaluation(fitness=fitness, metrics=rows, objectives=values if multi else None)
        values = np.empty((len(A), self.n_objectives))
        metrics: list[dict[str, Any]] = []
        errors: list[tuple[int, str]] = []
        for i in range(len(A)):
            try:
                v, _, m = self._combine(self._fly(A[i : i + 1], False), 1)
                values[i] = v[0]
                metrics.append(m[0])
            except EvaluationError:
                raise
            except Exception as exc:
                msg = f"{type(exc).__name__}: {exc}"
                values[i] = [self.error_penalty if not isinstance(sc, str) or sc in SCORES else DIVERGED_SCORE
                             for sc in self.scores]  # fmt: skip
                metrics.append({"fitness": float(values[i, 0]), "crashed": True, "crash_reason": "error", "error": msg})
                errors.append((i, msg))
        return Evaluation(
            fitness=values[:, 0].copy(), metrics=tuple(metrics), errors=tuple(errors),
            objectives=values if multi else None,
        )  # fmt: skip

    def flight(self, vector: object, scenario: object = None) -> Flight:
        """The full :class:`~quadmpc_env.Flight` (time series and metrics) of one normalized vector, under
        ``scenario`` (default: ideal when the objective has no scenarios, else its first one)."""
        sc = scenario if scenario is not None else (self.scenarios[0] if self.scenarios else None)
        kwargs: dict[str, Any] = {} if sc is None else {"scenario": sc}
        return fly(np.asarray(vector, dtype=np.float64), self.trajectory, self.config, space=self.space, **kwargs)

    def __repr__(self) -> str:
        extra = "" if self.scores == ("sed",) else f", objective={[_score_name(x) for x in self.scores]}"
        if self.scenarios:
            extra += f", scenarios={len(self.scenarios)}, aggregate={self.aggregate!r}"
        return f"FlightObjective(trajectory={self.trajectory_name!r}, engine={self.config.engine!r}{extra})"


def expand_scenarios(scenarios: object, seeds: int | Sequence[int] | None = None) -> tuple[Scenario, ...]:
    """``scenarios=`` and ``scenario_seeds=`` of :class:`FlightObjective` as a tuple of Scenario objects.

    Raises:
        UnknownName: an unknown scenario name. InvalidConfig: a bad scenario mapping or seed list.
    """
    if scenarios is None:
        if seeds is not None:
            raise InvalidConfig(f"scenario_seeds={seeds!r} without scenarios (expected scenarios too)")
        return ()
    items = [scenarios] if isinstance(scenarios, (str, Scenario, dict)) else list(cast(Sequence[Any], scenarios))
    if not items:
        raise InvalidConfig("scenarios=[]: expected at least one scenario (or None for the ideal flight)")
    base = [get_scenario(x) for x in items]
    if seeds is None:
        return tuple(base)
    if isinstance(seeds, bool) or not isinstance(seeds, (int, list, tuple, range)):
        raise InvalidConfig(f"scenario_seeds={seeds!r}: expected a count >= 1 or a list of seeds >= 0")
    seed_list = list(range(seeds)) if isinstance(seeds, int) else list(seeds)
    if not seed_list or any(isinstance(k, bool) or not isinstance(k, int) or k < 0 for k in seed_list):
        raise InvalidConfig(f"scenario_seeds={seeds!r}: expected a count >= 1 or a list of seeds >= 0")
    return tuple(sc.with_seed(k) for sc in base for k in seed_list)


def _mean_metrics(group: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """One row's metrics over its scenario flights: numeric means, ``crashed`` if any, the first reason."""
    out: dict[str, Any] = {}
    for key in group[0]:
        vals = [f.get(key) for f in group]
        if key == "crashed":
            out[key] = any(bool(v) for v in vals)
        elif key == "crash_reason":
            out[key] = next((v for v, f in zip(vals, group, strict=True) if f.get("crashed")), vals[0])
        elif key == "crash_time":
            times = [v for v in vals if v is not None]
            out[key] = min(times) if times else None
        elif key in ("scenario", "scenario_seed"):  # labels, not quantities: kept when the flights share one
            out[key] = vals[0] if all(v == vals[0] for v in vals) else None
        elif all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in vals):
            out[key] = float(np.mean([float(cast(float, v)) for v in vals]))
        else:
            out[key] = vals[0]
    out["scenarios"] = len(group)
    return out


__all__ = [
    "AGGREGATES", "DIVERGED_SCORE", "EFFORT_WEIGHTS", "SCORES", "Evaluation", "FlightObjective", "FlightScore",
    "Objective", "check_score", "evaluate", "expand_scenarios", "flight_score", "parse_aggregate", "worker_view",
]  # fmt: skip
