"""One job's run: rebuild the tuner (fresh or from the store's checkpoint), then ask, evaluate, tell, checkpoint.

Each batch goes through :func:`tuners.run.run_batch`, the step :func:`tuners.run.tune` takes, so that a job
gives exactly the result ``tune`` gives for the same tuner, seed, objective and budget:

* the budget counts flights; a batch that would pass it is cut to its first ``budget - evaluations`` rows,
  which are evaluated and told (a prefix), and the run ends there, or when the tuner is ``finished``;
* the metrics of the best flight and the flights that raised are kept in the run state, as ``tune`` does;
  the job shows how many raised and the first error (``failure_count``, ``first_failure``). A job in which
  every evaluation raised ends ``failed`` with that error: at its end, or once :data:`ALL_FAILED_AFTER`
  evaluations have all raised (its flights cannot fly; the rest of the budget would be wasted).

Every evaluation becomes a flight record with the columns of ``quadmpc tune``'s per-flight log
(:class:`tuners._io.EvaluationRows`: evaluation, generation, wall time, fitness, error, metrics, normalized
vector, physical parameters), written with the checkpoint of its batch.

Differences: the checkpoint goes to the store (:meth:`JobStore.checkpoint`, fenced by the lease and in one
transaction with the history rows of the generations it completed and the batch's flight records) instead of
a file, and the loop stops
between batches when the worker is asked to stop (it then gives the job back) or has lost its lease. The
checkpoint has the layout of ``tune``'s checkpoint files (``format``, ``version``, ``budget``,
``objective``, ``run``, ``tuner``), so a job's checkpoint saved as a file resumes with ``quadmpc tune --resume``.

Resuming loads the tuner with ``state_dict`` / ``from_state``; its RNG state is part of it, so the batches
after a restart are the ones an uninterrupted run would have asked for, and the result is bit-identical.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from quadmpc_env._types import FloatArray
from quadmpc_env.trajectories import Trajectory
from tuners._io import EvaluationRows
from tuners.base import Tuner
from tuners.errors import InvalidState, ProtocolError
from tuners.executors import Executor
from tuners.objective import Evaluation, FlightObjective
from tuners.registry import get_tuner_class, make_tuner
from tuners.run import CHECKPOINT_FORMAT, CHECKPOINT_VERSION, RunState, checkpoint_payload, run_batch, tune_result
from tuners.service.store import JobStore, Lease

#: The ``trajectory`` column of a job flown along user waypoints.
WAYPOINTS = "waypoints"
#: A job whose first this many evaluations all raised an error is failed without flying the rest of its budget.
ALL_FAILED_AFTER = 20


@dataclass(frozen=True)
class JobSpec:
    """What a job runs (the columns of its row that define the result)."""

    tuner: str
    options: Mapping[str, Any]
    seed: int
    budget: int
    trajectory: str
    waypoints: Mapping[str, Any] | None = None
    duration: float | None = None
    scenario: Mapping[str, Any] | None = None

    @classmethod
    def from_row(cls, row: Mapping[str, Any]) -> JobSpec:
        return cls(
            tuner=str(row["tuner"]),
            options=dict(row["options"] or {}),
            seed=int(row["seed"]),
            budget=int(row["budget"]),
            trajectory=str(row["trajectory"]),
            waypoints=None if row.get("waypoints") is None else dict(row["waypoints"]),
            duration=None if row.get("duration") is None else float(row["duration"]),
            scenario=None if row.get("scenario") is None else dict(row["scenario"]),
        )

    def objective(self) -> JobObjective:
        return JobObjective(self.trajectory, self.waypoints, self.duration, scenario=self.scenario)

    def new_tuner(self) -> Tuner:
        """The job's tuner, fresh: its options over the method's budget-sized ones (``make_tuner(budget=)``).

        A job's recorded options are the full options of the tuner it was created with, so the budget-sized
        ones only fill what a row does not record (a job queued by an earlier version keeps its algorithm).
        """
        return make_tuner(self.tuner, seed=self.seed, budget=self.budget, **dict(self.options))


def waypoint_trajectory(waypoints: Mapping[str, Any]) -> Trajectory:
    """The clamped cubic spline through a job's ``{"times": [...], "points": [[x, y, z], ...]}``."""
    return Trajectory.from_waypoints(waypoints["times"], waypoints["points"], name=WAYPOINTS)


class JobObjective:
    """A job's flight objective: a :class:`FlightObjective` that pickles as its definition.

    ``FlightObjective`` over a waypoint spline cannot go to a process worker (the spline's functions are
    closures); this wrapper pickles the trajectory name or the waypoints and the duration, and builds the
    ``FlightObjective`` where it runs. Results are those of the ``FlightObjective``.
    """

    def __init__(
        self,
        trajectory: str,
        waypoints: Mapping[str, Any] | None = None,
        duration: float | None = None,
        *,
        parallel: bool = True,
        scenario: Mapping[str, Any] | None = None,
    ) -> None:
        self.trajectory = trajectory
        self.waypoints = None if waypoints is None else dict(waypoints)
        self.duration = duration
        self.scenario = None if scenario is None else dict(scenario)
        self.parallel = parallel
        self._built: FlightObjective | None = None

    @property
    def flight_objective(self) -> FlightObjective:
        if self._built is None:
            traj: str | Trajectory = self.trajectory if self.waypoints is None else waypoint_trajectory(self.waypoints)
            overrides: dict[str, Any] = {} if self.duration is None else {"duration": self.duration}
            if self.scenario is not None:  # the job body's {name, seeds, aggregate}
                overrides |= {
                    "scenarios": [self.scenario["name"]],
                    "scenario_seeds": int(self.scenario.get("seeds", 1)),
                    "aggregate": self.scenario.get("aggregate", "mean"),
                }
            self._built = FlightObjective(traj, parallel=self.parallel, **overrides)
        return self._built

    def evaluate(self, X: FloatArray) -> Evaluation:
        return self.flight_objective.evaluate(X)

    def __call__(self, X: FloatArray) -> FloatArray:
        return self.evaluate(X).fitness

    def for_worker(self) -> JobObjective:
        return JobObjective(self.trajectory, self.waypoints, self.duration, parallel=False, scenario=self.scenario)

    def describe(self) -> dict[str, Any]:
        return self.flight_objective.describe()

    def __getstate__(self) -> dict[str, Any]:
        return {
            "trajectory": self.trajectory,
            "waypoints": self.waypoints,
            "duration": self.duration,
            "parallel": self.parallel,
            "scenario": self.scenario,
        }

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__init__(  # type: ignore[misc]
            state["trajectory"], state["waypoints"], state["duration"], parallel=state["parallel"],
            scenario=state.get("scenario"),
        )  # fmt: skip

    def __repr__(self) -> str:
        return f"JobObjective(trajectory={self.trajectory!r}, duration={self.duration!r})"


def flight_rows(objective: JobObjective) -> EvaluationRows:
    """The per-flight columns of a job on ``objective`` (its parameter names, metrics and physical values)."""
    fo = objective.flight_objective
    names = tuple(fo.space.names)
    return EvaluationRows(
        len(names),
        names=names,
        metric_names=tuple(fo.metric_names),
        physical=fo.physical,
        physical_array=fo.physical_array,
    )


def _json_value(v: Any) -> Any:
    if hasattr(v, "item") and not isinstance(v, str):  # a NumPy scalar
        v = v.item()
    if isinstance(v, float) and not math.isfinite(v):  # not JSON (PostgreSQL refuses it): stored as null
        return None
    return v if v is None or isinstance(v, bool | int | float | str) else str(v)


def flight_records(
    rows: EvaluationRows, first: int, X: FloatArray, evaluation: Evaluation, generation: int, wall_time: float
) -> list[dict[str, Any]]:
    """The flight records (column -> JSON value) of one evaluated batch, numbered from ``first``."""
    return [
        {c: _json_value(v) for c, v in zip(rows.columns, row, strict=True)}
        for row in rows.rows(first, X, evaluation, generation, wall_time)
    ]


def best_of(tuner: Tuner) -> tuple[list[float] | None, float]:
    """``(best vector as a list, best fitness)``; ``(None, inf)`` before anything was told."""
    try:
        x, f = tuner.best
    except ProtocolError:
        return None, math.inf
    return [float(v) for v in x], float(f)


def restore(spec: JobSpec, checkpoint: Mapping[str, Any] | None) -> tuple[Tuner, RunState]:
    """The tuner and run state to continue from (fresh ones without a checkpoint).

    A checkpoint's tuner must have the job's seed and agree with every option the job records; options the
    job does not record (added to the method later, or sized to the budget) are the checkpoint's.

    Raises:
        InvalidState: the checkpoint is malformed or belongs to another tuner configuration.
    """
    if not checkpoint:
        return spec.new_tuner(), RunState()
    if checkpoint.get("format") != CHECKPOINT_FORMAT or checkpoint.get("version") != CHECKPOINT_VERSION:
        raise InvalidState("the job's checkpoint is not a quadmpc tuning checkpoint")
    tuner = get_tuner_class(spec.tuner).from_state(checkpoint["tuner"])
    if tuner.seed != spec.seed:
        raise InvalidState(f"the job's checkpoint was written with seed {tuner.seed}, the job has seed {spec.seed}")
    # Only the job's recorded options are compared: a checkpoint written before budget-sized options (or before
    # an option existed) resumes with the options it was started with, not with ones computed afresh.
    explicit = dict(spec.options)
    if not tuner.same_options(explicit, ignore=frozenset(tuner.options) - frozenset(explicit)):
        saved = tuner.options
        differ = "; ".join(
            f"{k}: job {explicit[k]!r}, checkpoint {saved.get(k)!r}"
            for k in sorted(explicit)
            if saved.get(k) != explicit[k]
        )
        raise InvalidState(f"the job's checkpoint was written with other tuner options ({differ[:300]})")
    run = RunState.from_json(checkpoint.get("run"))
    if run.evaluations != tuner.evaluations:
        raise InvalidState(f"job checkpoint: run has {run.evaluations} evaluations, tuner {tuner.evaluations}")
    return tuner, run


def result_of(
    tuner: Tuner, run: RunState, spec: JobSpec, objective: JobObjective, executor: Executor
) -> dict[str, Any]:
    """The job's result: the fields of :class:`tuners.run.TuneResult` except ``history`` (its own table)."""
    out = tune_result(
        tuner,
        run,
        spec.budget,
        objective.describe(),
        executor.describe(),
        history=False,
        objective=objective.flight_objective,
    ).to_dict()
    del out["history"]
    return out


def progress_of(tuner: Tuner, run: RunState, spec: JobSpec) -> dict[str, Any]:
    """The job's progress row after a told batch (``best_fitness`` ``None`` before any)."""
    vector, fitness = best_of(tuner)
    return {
        "evaluations": run.evaluations,
        "budget": spec.budget,
        "generations": tuner.generation,
        "batches": run.batches,
        "best_fitness": fitness if math.isfinite(fitness) else None,
        "best_vector": vector,
        "wall_time": run.wall_time,
        "failure_count": run.failure_count,
    }


def all_failed(run: RunState, done: bool) -> str | None:
    """The job's error when every evaluation so far raised one: at the end of the run, or as soon as
    :data:`ALL_FAILED_AFTER` evaluations have (a job whose flights cannot fly stops early); else ``None``."""
    if run.evaluations == 0 or run.failure_count < run.evaluations:
        return None
    if not done and run.evaluations < ALL_FAILED_AFTER:
        return None
    first = run.failures[0] if run.failures else {"evaluation": 0, "error": "unknown error"}
    return (
        f"all {run.evaluations} evaluations raised an error (none flew); "
        f"the first (evaluation {first['evaluation']}): {first['error']}"
    )


def run_job(
    store: JobStore,
    lease: Lease,
    row: Mapping[str, Any],
    executor: Executor,
    *,
    lease_seconds: float,
    should_stop: Callable[[], bool] = lambda: False,
    lease_ok: Callable[[], bool] = lambda: True,
    after_batch: Callable[[int], None] | None = None,
) -> str:
    """Run (or resume) the claimed job ``row`` to its end, checkpointing every told batch.

    Args:
        store: the job store. lease: the claim. row: the job's row at claim time.
        executor: evaluates the batches. lease_seconds: renewed with every checkpoint.
        should_stop: polled between batches; True gives the job back to the queue.
        lease_ok: polled between batches; False (the heartbeat lost the lease) abandons the job.
        after_batch: called with the evaluations done after each checkpoint (tests use it to pace runs).

    Returns:
        ``"succeeded"``, ``"failed"`` (every evaluation raised an error: see :func:`all_failed`), ``"released"``
        (stopped on request) or ``"lost"`` (lease lost: cancelled or reclaimed).

    Raises:
        Exception: whatever the tuner or the executor raised (the caller marks the job failed).
    """
    from tuners.service.errors import LeaseLost

    spec = JobSpec.from_row(row)
    objective = spec.objective()
    tuner, run = restore(spec, row.get("checkpoint"))
    objective_desc = objective.describe()
    columns = flight_rows(objective)
    flown: list[tuple[FloatArray, Evaluation]] = []

    def evaluate(X: FloatArray) -> Evaluation:
        ev = executor.evaluate(objective, X)
        flown.append((X, ev))
        return ev

    t0 = time.perf_counter()
    prior_wall = run.wall_time
    finalized = False
    try:
        while run.evaluations < spec.budget and not tuner.finished:
            if not lease_ok():
                return "lost"
            if should_stop():
                return "released" if store.release(lease) else "lost"
            first, started = run.evaluations, prior_wall + (time.perf_counter() - t0)
            gen_before = run_batch(tuner, run, spec.budget, evaluate)
            run.wall_time = prior_wall + (time.perf_counter() - t0)
            X, ev = flown.pop()
            flights = flight_records(columns, first, X, ev, gen_before, started)
            error = all_failed(run, done=run.evaluations >= spec.budget or tuner.finished)
            done = run.evaluations >= spec.budget or tuner.finished or error is not None
            history = tuner.history
            checkpoint = checkpoint_payload(tuner, run, spec.budget, objective_desc)
            result = result_of(tuner, run, spec, objective, executor) if done else None
            store.checkpoint(
                lease,
                lease_seconds,
                checkpoint=checkpoint,
                progress=progress_of(tuner, run, spec),
                new_history=history[gen_before:],
                new_flights=flights,
                result=result,
                error=error,
            )
            if error is not None:
                return "failed"
            finalized = result is not None
            if after_batch is not None:
                after_batch(run.evaluations)
        if not finalized:  # resumed with nothing left to do: write the result now
            if best_of(tuner)[0] is None:
                raise ProtocolError(f"tuner {spec.tuner!r} finished without asking for a single candidate")
            error = all_failed(run, done=True)
            store.checkpoint(
                lease,
                lease_seconds,
                checkpoint=dict(row.get("checkpoint") or {}),
                progress=progress_of(tuner, run, spec),
                new_history=[],
                result=result_of(tuner, run, spec, objective, executor),
                error=error,
            )
            if error is not None:
                return "failed"
        return "succeeded"
    except LeaseLost:
        return "lost"


__all__ = [
    "ALL_FAILED_AFTER",
    "WAYPOINTS",
    "JobObjective",
    "JobSpec",
    "all_failed",
    "best_of",
    "flight_records",
    "flight_rows",
    "progress_of",
    "restore",
    "result_of",
    "run_job",
    "waypoint_trajectory",
]
