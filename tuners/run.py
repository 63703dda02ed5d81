"""The run loop: ask, evaluate through an executor, tell; budget, checkpoints, progress and the result.

``tune(tuner, objective, budget)`` is a convenience over the ask/tell protocol (the protocol stays the
entry point for services). It owns:

* **the budget**, in evaluations (flights): never exceeded. When a batch would pass it, only its first
  ``budget - evaluations`` rows are evaluated and told (a prefix, which every tuner accepts). The loop also
  stops when the tuner is :attr:`~tuners.base.Tuner.finished` (its own generation limit).
* **checkpoints**: after every told batch (so after every generation, and for COOP-PSO after each swarm's
  half of it), or at most every ``checkpoint_every`` seconds and whenever the run ends or stops, the tuner state,
  the run state (evaluations, wall time, recorded failures, metrics of the best) and the history are written as
  JSON, atomically (temporary file + ``os.replace``). ``resume=True`` continues
  from the file; since the tuner state holds its RNG state, a resumed run ends with exactly the result of an
  uninterrupted one (everything but the wall time).
* **callbacks**: each gets a :class:`Progress` after every told batch (``new_generation`` marks the ones
  that completed a generation). An exception raised by a callback stops the run after the checkpoint of that
  batch was written.
"""

from __future__ import annotations

import contextlib
import copy
import math
import os
import signal
import threading
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from quadmpc_env._types import FloatArray
from quadmpc_env.config import FlightConfig
from tuners._checks import check_float, check_int, json_float
from tuners._io import EvaluationLog, RunLock, read_json, validate, write_json_atomic
from tuners.base import Tuner
from tuners.errors import CheckpointMismatch, InvalidOption, InvalidState, ProtocolError
from tuners.executors import Executor, SerialExecutor
from tuners.objective import Evaluation, Objective

CHECKPOINT_FORMAT = "quadmpc.tune-checkpoint"
CHECKPOINT_VERSION = 1
#: Failed evaluations whose messages are kept (all are counted).
MAX_FAILURES_KEPT = 100

_COUNT = {"type": "integer", "minimum": 0}
#: The envelope of a checkpoint (the tuner state inside is checked by ``Tuner.load_state_dict``).
CHECKPOINT_SCHEMA: dict[str, Any] = {
    "type": "object",
    "required": ["format", "version", "budget", "run", "tuner"],
    "properties": {
        "format": {"const": CHECKPOINT_FORMAT},
        "version": {"const": CHECKPOINT_VERSION},
        "budget": {"type": "integer", "minimum": 1},
        "objective": {"type": ["object", "null"]},
        "run": {
            "type": "object",
            "required": ["evaluations", "wall_time", "failure_count", "failures", "best_metrics"],
            "properties": {
                "evaluations": _COUNT,
                "wall_time": {"type": "number", "minimum": 0},
                "failure_count": _COUNT,
                "failures": {"type": "array", "items": {"type": "object"}},
                "best_metrics": {"type": ["object", "null"]},
                "batches": _COUNT,
            },
        },
        "tuner": {"type": "object"},
    },
}


@dataclass(frozen=True)
class Progress:
    """What a callback learns after each told batch.

    Attributes:
        tuner: tuner name. evaluations: flights told so far (all sessions). budget: the run's budget.
        generation: completed generations. best_fitness: best so far (inf before any).
        wall_time: seconds over all sessions. session_evaluations, session_time: this session only
        (for rates). new_generation: this batch completed a generation. done: the run is over.
    """

    tuner: str
    evaluations: int
    budget: int
    generation: int
    best_fitness: float
    wall_time: float
    session_evaluations: int
    session_time: float
    new_generation: bool
    done: bool

    @property
    def rate(self) -> float:
        """Evaluations per second in this session (0 before the first batch)."""
        return self.session_evaluations / self.session_time if self.session_time > 0 else 0.0

    @property
    def eta(self) -> float:
        """Estimated seconds to the budget at this session's rate (inf when unknown)."""
        remaining = self.budget - self.evaluations
        return remaining / self.rate if self.rate > 0 else (0.0 if remaining <= 0 else math.inf)


Callback = Callable[[Progress], object]


@dataclass(frozen=True, eq=False)
class TuneResult:
    """The outcome of :func:`tune`.

    Attributes:
        tuner, seed, dim, options: which tuner ran. budget: the flight budget. evaluations: flights used.
        best_vector: normalized ``(dim,)``. best_fitness: its fitness. best_params: physical values by name
        (``quadmpc_env.decode(best_vector).to_dict()``; ``None`` unless ``dim == 28``). best_metrics: every
        metric of the best flight, when the objective reports metrics. history: the tuner's per-generation
        records. wall_time: seconds over all sessions. finished: the tuner reached its own generation limit.
        failure_count / failures: evaluations that raised (first ``MAX_FAILURES_KEPT`` messages).
        objective, executor: their descriptions, when they offer one.
        pareto: a multi-objective tuner's non-dominated evaluations, first objective ascending: each
            ``{"vector", "values", "params"}`` (``params`` as ``best_params``); ``None`` for a single objective.
    """

    tuner: str
    seed: int
    dim: int
    options: dict[str, Any]
    budget: int
    evaluations: int
    best_vector: FloatArray
    best_fitness: float
    best_params: dict[str, float | int] | None
    best_metrics: dict[str, Any] | None
    history: list[dict[str, Any]]
    wall_time: float
    finished: bool
    failure_count: int = 0
    failures: list[dict[str, Any]] = field(default_factory=list)
    objective: dict[str, Any] | None = None
    executor: dict[str, Any] | None = None
    pareto: list[dict[str, Any]] | None = None

    def to_dict(self) -> dict[str, Any]:
        """JSON-safe dict of every field."""
        return {
            "tuner": self.tuner,
            "seed": self.seed,
            "dim": self.dim,
            "options": copy.deepcopy(self.options),
            "budget": self.budget,
            "evaluations": self.evaluations,
            "best_fitness": json_float(self.best_fitness),
            "best_params": None if self.best_params is None else dict(self.best_params),
            "best_vector": [float(v) for v in self.best_vector],
            "best_metrics": copy.deepcopy(self.best_metrics),
            "history": copy.deepcopy(self.history),
            "wall_time": self.wall_time,
            "finished": self.finished,
            "failure_count": self.failure_count,
            "failures": copy.deepcopy(self.failures),
            "objective": copy.deepcopy(self.objective),
            "executor": copy.deepcopy(self.executor),
            **({} if self.pareto is None else {"pareto": copy.deepcopy(self.pareto)}),
        }


@dataclass
class RunState:
    """The run loop's own state beside the tuner's: what a checkpoint's ``run`` entry holds.

    Attributes:
        evaluations: flights told. wall_time: seconds over all sessions. failure_count / failures:
        evaluations that raised (the first ``MAX_FAILURES_KEPT`` messages). best_metrics: every metric of the
        best flight so far. batches: told batches.
    """

    evaluations: int = 0
    wall_time: float = 0.0
    failure_count: int = 0
    failures: list[dict[str, Any]] = field(default_factory=list)
    best_metrics: dict[str, Any] | None = None
    batches: int = 0

    def to_json(self) -> dict[str, Any]:
        return {
            "evaluations": self.evaluations,
            "wall_time": self.wall_time,
            "failure_count": self.failure_count,
            "failures": copy.deepcopy(self.failures),
            "best_metrics": copy.deepcopy(self.best_metrics),
            "batches": self.batches,
        }

    @classmethod
    def from_json(cls, d: Any) -> RunState:
        """Raises: InvalidState: ``d`` is not a run state."""
        if not isinstance(d, Mapping):
            raise InvalidState("malformed checkpoint: run must be a dict")
        try:
            return cls(
                evaluations=int(d["evaluations"]),
                wall_time=float(d["wall_time"]),
                failure_count=int(d["failure_count"]),
                failures=list(d["failures"]),
                best_metrics=None if d["best_metrics"] is None else dict(d["best_metrics"]),
                batches=int(d.get("batches", 0)),  # absent in checkpoints written before it was counted
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise InvalidState(f"malformed checkpoint run state: {type(exc).__name__}: {exc}") from None


def best_fitness(tuner: Tuner) -> float:
    """The tuner's best fitness so far; inf before anything was told."""
    try:
        return tuner.best[1]
    except ProtocolError:
        return math.inf


def run_batch(
    tuner: Tuner,
    run: RunState,
    budget: int,
    evaluate: Callable[[FloatArray], Evaluation],
    log: EvaluationLog | None = None,
    wall_time: float = 0.0,
) -> int:
    """One step of the run loop: ask (or re-ask the pending batch), evaluate, tell; update ``run``.

    A batch that would pass ``budget`` is cut to its first ``budget - run.evaluations`` rows (a prefix, which
    every tuner accepts). The metrics of a new best flight and the evaluations that raised go into ``run``; every
    evaluation goes into ``log`` when given (``wall_time``: the run's time so far). :func:`tune` and the service's
    job loop both advance through this function, so a job gives exactly the result ``tune`` gives. Returns the
    tuner's generation count before the batch.
    """
    batch = tuner.pending
    X = tuner.ask() if batch is None else batch
    k = min(len(X), budget - run.evaluations)
    Xe = np.ascontiguousarray(X[:k])
    gen_before = tuner.generation
    best_before = best_fitness(tuner)
    ev = evaluate(Xe)
    if tuner.n_objectives > 1:
        if ev.objectives is None or ev.objectives.shape[1] != tuner.n_objectives:
            got = "one" if ev.objectives is None else str(ev.objectives.shape[1])
            raise InvalidOption(
                f"{tuner.name} tunes {tuner.n_objectives} objectives but the objective gives {got}: pass a "
                f"multi-objective objective (e.g. FlightObjective(objective=['sed', 'roll_tv']))"
            )
        tuner.tell(Xe, ev.objectives)
    else:
        tuner.tell(Xe, ev.fitness)
    if log is not None:
        log.append(run.evaluations, Xe, ev, gen_before, wall_time)
    if best_fitness(tuner) < best_before and len(ev.metrics) == k:
        best = ev.metrics[int(np.argmin(ev.fitness))]  # mostly immutable scalars: copy deeply all but those
        run.best_metrics = {k: v if isinstance(v, (str, int, float, type(None))) else copy.deepcopy(v)
                            for k, v in best.items()}  # fmt: skip
    for row, msg in ev.errors:
        run.failure_count += 1
        if len(run.failures) < MAX_FAILURES_KEPT:
            run.failures.append({"evaluation": run.evaluations + row, "error": msg})
    run.evaluations += k
    run.batches += 1
    return gen_before


def checkpoint_payload(
    tuner: Tuner, run: RunState, budget: int, objective_desc: dict[str, Any] | None
) -> dict[str, Any]:
    """The checkpoint document (``format``, ``version``, ``budget``, ``objective``, ``run``, ``tuner``)."""
    return {
        "format": CHECKPOINT_FORMAT,
        "version": CHECKPOINT_VERSION,
        "budget": budget,
        "objective": objective_desc,
        "run": run.to_json(),
        "tuner": tuner.state_dict(),
    }


def _describe(obj: object) -> dict[str, Any] | None:
    method = getattr(obj, "describe", None)
    out = method() if callable(method) else None
    return dict(out) if isinstance(out, Mapping) else None


def read_checkpoint(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Load a checkpoint written by :func:`tune` and check it against :data:`CHECKPOINT_SCHEMA`.

    Raises:
        InvalidState: unreadable, not strict JSON, too large or deep, not a checkpoint, or malformed (one line
            naming the file and the first problem).
    """
    name = os.fspath(path)
    data = read_json(path, what="checkpoint")
    if not isinstance(data, dict) or data.get("format") != CHECKPOINT_FORMAT:
        raise InvalidState(f"{name!r} is not a quadmpc tuning checkpoint")
    if data.get("version") != CHECKPOINT_VERSION:
        raise InvalidState(
            f"checkpoint version {data.get('version')!r} is not supported (expected {CHECKPOINT_VERSION})"
        )
    try:
        validate(data, CHECKPOINT_SCHEMA, "checkpoint")
    except InvalidState as exc:
        raise InvalidState(f"malformed checkpoint {name!r}: {exc}") from None
    return data


def same_objective(saved: Any, now: dict[str, Any] | None) -> bool:
    """Whether a checkpoint's objective description is this run's.

    Flight objectives are compared as :class:`~quadmpc_env.FlightConfig` values, so a checkpoint written before a
    configuration field existed matches when this run leaves that field at its default.
    """
    if now is None or saved is None or saved == now:
        return True
    if not (isinstance(saved, dict) and saved.get("objective") == now.get("objective") == "flight"):
        return False
    if {k: v for k, v in saved.items() if k != "config"} != {k: v for k, v in now.items() if k != "config"}:
        return False
    try:
        return bool(
            FlightConfig.from_kwargs(None, **saved["config"]) == FlightConfig.from_kwargs(None, **now["config"])
        )
    except (TypeError, ValueError, KeyError):
        return False


def _restore(
    path: Path, tuner: Tuner, budget: int, objective_desc: dict[str, Any] | None, extend: bool = False
) -> RunState:
    data = read_checkpoint(path)
    problems = []
    old_budget = data.get("budget")
    extending = extend and isinstance(old_budget, int) and old_budget < budget
    if old_budget != budget and not extending:
        problems.append(f"budget: checkpoint {old_budget!r}, now {budget!r}")
    if not same_objective(data.get("objective"), objective_desc):
        problems.append("objective: the trajectory or flight settings differ")
    state = data.get("tuner")
    if not isinstance(state, dict):
        raise InvalidState(f"malformed checkpoint {os.fspath(path)!r}: no tuner state")
    for key, mine in (("tuner", tuner.name), ("dim", tuner.dim), ("seed", tuner.seed)):
        if state.get(key) != mine:
            problems.append(f"{key}: checkpoint {state.get(key)!r}, now {mine!r}")
    ignore = tuner.STOP_OPTIONS if extending else frozenset()
    if not tuner.same_options(state.get("options"), ignore=ignore):
        problems.append(f"options: checkpoint {state.get('options')!r}, now {tuner.options!r}")
    if problems:
        raise CheckpointMismatch(
            f"checkpoint {os.fspath(path)!r} belongs to another run (" + "; ".join(problems) + "); "
            "resume with the same settings, or start afresh without resume"
        )
    run = RunState.from_json(data.get("run"))
    try:
        tuner.load_state_dict(state, ignore_options=ignore)
    except InvalidState as exc:
        raise InvalidState(f"malformed checkpoint {os.fspath(path)!r}: {exc}") from None
    if run.evaluations != tuner.evaluations:
        raise InvalidState(f"malformed checkpoint: run has {run.evaluations} evaluations, tuner {tuner.evaluations}")
    return run


class _Stops:
    """SIGINT and SIGTERM during :func:`tune`, in the main thread: both become ``KeyboardInterrupt``, at once while a
    batch is being evaluated, deferred to the end of the batch while the tuner is asked or told (so a checkpoint
    never holds half an ``ask`` or ``tell``).

    ``consistent`` says whether the tuner and run state are those of a whole number of told batches (a pending,
    asked batch included): true between batches and during an evaluation, false inside ask and tell.
    """

    def __init__(self) -> None:
        self.evaluating = False
        self.consistent = True
        self.pending = False
        self.saved: dict[int, Any] = {}

    def __enter__(self) -> _Stops:
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self.saved[sig] = signal.signal(sig, self._handle)
        return self

    def __exit__(self, *exc: object) -> None:
        for sig, handler in self.saved.items():
            signal.signal(sig, handler)

    def _handle(self, signum: int, frame: object) -> None:
        if self.evaluating:
            raise KeyboardInterrupt
        self.pending = True

    def batch(
        self,
        tuner: Tuner,
        run: RunState,
        budget: int,
        evaluate: Callable[[FloatArray], Evaluation],
        log: EvaluationLog | None = None,
        wall_time: float = 0.0,
    ) -> int:
        """:func:`run_batch`, with the evaluation interruptible and the rest not."""

        def interruptible(X: FloatArray) -> Evaluation:
            self.evaluating = self.consistent = True  # asked, nothing told: a pending batch, resumable
            if self.pending:
                raise KeyboardInterrupt
            try:
                out = evaluate(X)
            finally:
                self.evaluating = False
            self.consistent = False  # the tell follows
            return out

        self.consistent = False
        gen_before = run_batch(tuner, run, budget, interruptible, log, wall_time)
        self.consistent = True
        return gen_before


def tune(
    tuner: Tuner,
    objective: Objective,
    budget: int,
    executor: Executor | None = None,
    checkpoint: str | os.PathLike[str] | None = None,
    callbacks: Iterable[Callback] = (),
    resume: bool = False,
    extend: bool = False,
    flight_log: str | os.PathLike[str] | None = None,
    *,
    checkpoint_every: float = 0.0,
) -> TuneResult:
    """Run ``tuner`` on ``objective`` for at most ``budget`` evaluations.

    Args:
        tuner: a fresh tuner, or (with ``resume``) one configured like the checkpoint's; it is advanced in place.
        objective: ``f(X (n, dim)) -> (n,)`` or an object with ``evaluate`` (e.g. :class:`FlightObjective`).
        budget: the maximum number of evaluations (>= 1).
        executor: where batches are evaluated; default a :class:`SerialExecutor` (closed at the end).
        checkpoint: JSON file written after every told batch (see ``checkpoint_every``).
        callbacks: functions called with a :class:`Progress` after every told batch.
        resume: continue from ``checkpoint`` if that file exists (start from scratch if it does not).
        extend: with ``resume``, a checkpoint of a smaller budget is continued up to ``budget`` (the tuner may then
            differ from the checkpoint's in its :attr:`~tuners.base.Tuner.STOP_OPTIONS`, e.g. a higher generation
            limit). For methods whose generation limit only stops them (COOP-PSO, PSO) the result equals one run of
            the larger budget; the GA's mutation scale follows the new limit from the resumed generation on.
        flight_log: a CSV file that gets one row per evaluation (:class:`~tuners._io.EvaluationLog`; a
            ``.parquet`` copy is written at the end when pyarrow is installed).
        checkpoint_every: write the checkpoint only when this many seconds passed since the last write (0, the
            default: after every batch). Whatever the cadence, the checkpoint is also written when the run ends
            or stops: on an exception from a callback or the evaluation, and on Ctrl-C or SIGTERM (in the main
            thread both raise ``KeyboardInterrupt``: at once during an evaluation, after the tell of the batch
            otherwise), so a stopped run loses no told batch and resumes bit-identically.

    Returns:
        A :class:`TuneResult`.

    Raises:
        InvalidOption: bad budget. CheckpointMismatch: ``resume`` with a checkpoint of other settings.
        InvalidState: unreadable checkpoint. EvaluationError: an evaluation task failed after its retries.
        RunLocked: another process is running on ``checkpoint``. WriteFailed: a checkpoint could not be written
            (the previous one is intact).
    """
    budget = check_int("budget", budget, 1)
    n_obj = int(getattr(objective, "n_objectives", 1))
    if tuner.n_objectives != n_obj:
        raise InvalidOption(
            f"{tuner.name} tunes {tuner.n_objectives} objective(s) but the objective gives {n_obj}: "
            + ("give it as many scores (e.g. objective=['sed', 'roll_tv'])" if tuner.n_objectives > 1 else
               "use a multi-objective tuner (optuna-nsga2) or a single score")
        )  # fmt: skip
    callbacks = tuple(callbacks)
    path = None if checkpoint is None else Path(checkpoint)
    objective_desc = _describe(objective)
    own_executor = executor is None
    ex: Executor = SerialExecutor() if executor is None else executor
    with contextlib.ExitStack() as stack:
        if path is not None:
            stack.enter_context(RunLock(path))  # a second run on the same checkpoint fails at once
        log = None if flight_log is None else evaluation_log(flight_log, tuner.dim, objective)
        return _tune(
            tuner, objective, budget, ex, own_executor, path, callbacks, resume, objective_desc, extend, log,
            checkpoint_every=check_float("checkpoint_every", checkpoint_every, 0.0),
        )  # fmt: skip


def _tune(
    tuner: Tuner,
    objective: Objective,
    budget: int,
    ex: Executor,
    own_executor: bool,
    path: Path | None,
    callbacks: tuple[Callback, ...],
    resume: bool,
    objective_desc: dict[str, Any] | None,
    extend: bool = False,
    log: EvaluationLog | None = None,
    checkpoint_every: float = 0.0,
) -> TuneResult:
    run = RunState()
    try:
        if resume and path is not None and path.exists():
            run = _restore(path, tuner, budget, objective_desc, extend)
        elif tuner.evaluations:
            raise ProtocolError(f"tune() needs a fresh tuner (this one has {tuner.evaluations} evaluations) or resume")
        if log is not None:
            log.open(keep=run.evaluations)
    except BaseException:  # nothing flown yet: the executor this run made is closed
        if own_executor:
            ex.close()
        raise
    t0 = time.perf_counter()
    prior_wall = run.wall_time
    start_evals = run.evaluations
    last_write = t0
    unsaved = False  # told batches not in the checkpoint yet (the state is consistent whenever this is set)

    def save() -> None:
        nonlocal unsaved, last_write
        if path is not None and unsaved:
            if log is not None:
                log.flush()  # the log holds at least what the checkpoint covers (a resumed run keeps that much)
            _write_checkpoint(path, tuner, run, budget, objective_desc)
            last_write = time.perf_counter()
        unsaved = False

    try:
        with _Stops() as stops:
            try:
                while run.evaluations < budget and not tuner.finished:
                    elapsed = prior_wall + (time.perf_counter() - t0)
                    gen_before = stops.batch(tuner, run, budget, lambda X: ex.evaluate(objective, X), log, elapsed)
                    run.wall_time = prior_wall + (time.perf_counter() - t0)
                    unsaved = True
                    done = run.evaluations >= budget or tuner.finished
                    if done or stops.pending or time.perf_counter() - last_write >= checkpoint_every:
                        save()
                    if stops.pending:
                        raise KeyboardInterrupt
                    progress = _progress(tuner, run, budget, start_evals, time.perf_counter() - t0, gen_before, done)
                    for cb in callbacks:
                        cb(progress)
            except BaseException:
                if stops.consistent:  # stopped between batches or in an evaluation, not inside an ask or tell
                    save()
                raise
    finally:
        if own_executor:
            ex.close()
        if log is not None:
            log.close()  # writes what waits: a stopped run's log holds every told batch
    if log is not None:
        log.finish()
    return tune_result(tuner, run, budget, objective_desc, ex.describe(), objective=objective)


def evaluation_log(path: str | os.PathLike[str], dim: int, objective: Objective) -> EvaluationLog:
    """The :class:`~tuners._io.EvaluationLog` of a run on ``objective``: its parameter names, metrics and physical
    values when it has them (a :class:`~tuners.objective.FlightObjective` does)."""
    space = getattr(objective, "space", None)
    physical = getattr(objective, "physical", None)
    array = getattr(objective, "physical_array", None)
    return EvaluationLog(
        path,
        dim,
        names=getattr(space, "names", None),
        metric_names=tuple(getattr(objective, "metric_names", ())),
        physical=physical if callable(physical) else None,
        physical_array=array if callable(physical) and callable(array) else None,
    )


def _progress(
    tuner: Tuner, run: RunState, budget: int, start: int, session: float, gen_before: int, done: bool
) -> Progress:
    return Progress(
        tuner=tuner.name,
        evaluations=run.evaluations,
        budget=budget,
        generation=tuner.generation,
        best_fitness=best_fitness(tuner),
        wall_time=run.wall_time,
        session_evaluations=run.evaluations - start,
        session_time=session,
        new_generation=tuner.generation > gen_before,
        done=done,
    )


def _write_checkpoint(
    path: Path, tuner: Tuner, run: RunState, budget: int, objective_desc: dict[str, Any] | None
) -> None:
    write_json_atomic(path, checkpoint_payload(tuner, run, budget, objective_desc))


def physical_params(objective: Objective | None, vector: FloatArray) -> dict[str, float | int] | None:
    """``objective.physical(vector)`` when the objective maps vectors to physical values, else ``None``."""
    method = getattr(objective, "physical", None)
    if not callable(method):
        return None
    out = method(vector)
    return None if out is None else dict(out)


def tune_result(
    tuner: Tuner,
    run: RunState,
    budget: int,
    objective_desc: dict[str, Any] | None,
    executor_desc: dict[str, Any] | None,
    *,
    history: bool = True,
    objective: Objective | None = None,
) -> TuneResult:
    """The :class:`TuneResult` of a run (``history=False`` leaves the history empty, for the job store).

    ``best_params`` are the ``objective``'s physical values of the best vector (its ``physical(vector)``, as a
    :class:`~tuners.objective.FlightObjective` has); ``None`` for an objective without physical values (an
    analytic function of any dimension).
    """
    vector, fitness = tuner.best
    params = physical_params(objective, vector)
    pareto = None
    front = getattr(tuner, "pareto_front", None)
    if tuner.n_objectives > 1 and callable(front):
        pareto = [
            {"vector": [float(v) for v in x], "values": [json_float(v) for v in vals],
             "params": physical_params(objective, x)}
            for x, vals in front()
        ]  # fmt: skip
    return TuneResult(
        tuner=tuner.name,
        seed=tuner.seed,
        dim=tuner.dim,
        options=tuner.options,
        budget=budget,
        evaluations=run.evaluations,
        best_vector=vector,
        best_fitness=float(fitness),
        best_params=params,
        best_metrics=copy.deepcopy(run.best_metrics),
        history=tuner.history if history else [],
        wall_time=run.wall_time,
        finished=tuner.finished,
        failure_count=run.failure_count,
        failures=copy.deepcopy(run.failures),
        objective=objective_desc,
        executor=executor_desc,
        pareto=pareto,
    )


__all__ = [
    "Callback",
    "Progress",
    "RunState",
    "TuneResult",
    "best_fitness",
    "checkpoint_payload",
    "evaluation_log",
    "read_checkpoint",
    "run_batch",
    "same_objective",
    "tune",
    "tune_result",
    "write_json_atomic",
]
