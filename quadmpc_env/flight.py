"""One closed-loop flight (``fly``) and many (``fly_batch``), with their results.

``fly(params, trajectory, config=None, **overrides)`` flies the MPC-PID stack along a trajectory and returns
a :class:`Flight` with the time series and every metric. ``fly_batch(actions, trajectory, config)`` flies
many normalized parameter vectors at once (compiled, parallel over flights) and returns a
:class:`BatchResult` with one row of metrics per flight. Both default to the compiled engine;
``engine="osqp"`` selects the OSQP reference path. ``scenario=`` (both) flies under real-world conditions
(:mod:`quadmpc_env.scenarios`, :mod:`quadmpc_env.realism`); without it, or with ``nominal``, the flight is the
paper's ideal one, bit for bit.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol, TypeAlias, cast, overload

import numpy as np

from quadmpc_env._types import FloatArray
from quadmpc_env.closed_loop import (
    N_RESULT,
    R_CRASH_TIME,
    R_FITNESS,
    R_STATUS,
    RESULT_NAMES,
    S_OK,
    STATUS_REASONS,
    control_horizon,
)  # fmt: skip
from quadmpc_env.config import FlightConfig
from quadmpc_env.errors import InvalidConfig, InvalidParameters
from quadmpc_env.mpc import REF_A, REF_P, REF_V
from quadmpc_env.params import MPC_PID_SPACE, ControllerParams
from quadmpc_env.realism import X_ROTORS, X_SENSE, FlightScenario, flight_scenario
from quadmpc_env.scenario import Scenario
from quadmpc_env.space import ParameterSpace, as_real_array
from quadmpc_env.trajectories import Trajectory, get
from quadmpc_env.work import N_MEASURED, N_PLANT, FlightWork

#: What ``scenario=`` takes: a name of :mod:`quadmpc_env.scenarios`, a :class:`Scenario`, a mapping of its fields,
#: or None (the paper's ideal flight).
ScenarioLike: TypeAlias = "Scenario | str | dict[str, Any] | None"


class ParameterSet(Protocol):
    """What a flight records of the parameters it flew (``ControllerParams``, ``CascadeParams``, ...)."""

    def to_dict(self) -> dict[str, float | int]: ...

    def as_array(self) -> FloatArray: ...


@dataclass(frozen=True, eq=False)
class Flight:
    """The record of one flight.

    Attributes:
        t: (n,) times [s]. position, reference: (n, 3) actual and reference position [m].
        velocity: (n, 3) [m/s]. attitude: (n, 3) roll, pitch, yaw [rad]. attitude_ref: (n, 3) their references.
        inputs: (n, 4) U1..U4 the controllers commanded from t[k] to t[k+1] (saturated, section 3.2; the last
            row repeats the last one).
        state: (n, 12) full true state in the order of docs/design.md.
        fitness: eq. (35) (or the divergence penalty). crashed: whether the flight diverged.
        crash_reason: why ('' if it did not). metrics: every metric by name.
        params: the physical parameters flown. trajectory: its name. config: the FlightConfig.
        scenario: the conditions flown (``Scenario``; None: the ideal flight).
        applied_inputs: (n, 4) the inputs the plant got at t[k+1] (eq. (7) of its rotor speeds; equal to
            ``inputs`` for the ideal plant). rotor_speeds: (n, 4) [rad/s] the rotor speeds at t[k].
        measured: (n, 12) what the controllers saw in period k (the state itself for ideal sensing).
    """

    t: FloatArray
    state: FloatArray
    reference: FloatArray
    attitude_ref: FloatArray
    inputs: FloatArray
    metrics: dict[str, Any]
    params: ParameterSet
    trajectory: str
    config: FlightConfig = field(repr=False)
    scenario: Scenario | None = None
    applied_inputs: FloatArray | None = field(default=None, repr=False)
    rotor_speeds: FloatArray | None = field(default=None, repr=False)
    measured: FloatArray | None = field(default=None, repr=False)

    @property
    def position(self) -> FloatArray:
        return self.state[:, 0:3]

    @property
    def attitude(self) -> FloatArray:
        return self.state[:, 3:6]

    @property
    def velocity(self) -> FloatArray:
        return self.state[:, 6:9]

    @property
    def fitness(self) -> float:
        return float(self.metrics["fitness"])

    @property
    def crashed(self) -> bool:
        return bool(self.metrics["crashed"])

    @property
    def crash_reason(self) -> str:
        return str(self.metrics["crash_reason"])


@dataclass(frozen=True, eq=False)
class BatchResult:
    """Metrics of a batch of flights: ``rows`` is (n, len(RESULT_NAMES)) in :data:`RESULT_NAMES` order;
    ``scenarios`` the scenario of each row (None: every row the ideal flight)."""

    rows: FloatArray
    trajectory: str
    config: FlightConfig = field(repr=False)
    scenarios: tuple[Scenario, ...] | None = field(default=None, repr=False)

    @property
    def fitness(self) -> FloatArray:
        return self.rows[:, R_FITNESS].copy()

    @property
    def crashed(self) -> np.ndarray[Any, np.dtype[np.bool_]]:
        return np.asarray(self.rows[:, R_STATUS] != S_OK, dtype=np.bool_)

    def __len__(self) -> int:
        return int(self.rows.shape[0])

    def metrics(self, i: int) -> dict[str, Any]:
        """Every metric of flight ``i`` by name (see :func:`metrics_from_row`)."""
        return metrics_from_row(self.rows[i], self.config, None if self.scenarios is None else self.scenarios[i])

    def all_metrics(self) -> BatchMetrics:
        """:meth:`metrics` of every flight, as a sequence that builds a flight's dict when it is first read."""
        return BatchMetrics(self.rows, self.config, self.scenarios)


class BatchMetrics(Sequence[dict[str, Any]]):
    """The metrics dicts of a batch's flights (:func:`metrics_from_row` of each result row), each built when first
    read and then kept (so a change to one persists, as in a tuple of dicts, through pickling, copies and
    :meth:`concat` too).

    A tuning loop reads the best flight's metrics only; a per-flight log formats the columns straight from
    :attr:`rows`. ``rows`` is ``(n, len(RESULT_NAMES))``, ``scenarios`` the scenario of each row (None: all ideal).
    """

    __slots__ = ("_built", "config", "rows", "scenarios")

    def __init__(self, rows: FloatArray, config: FlightConfig, scenarios: Sequence[Scenario | None] | None = None):
        if scenarios is not None and len(scenarios) != len(rows):
            raise ValueError(f"BatchMetrics: {len(scenarios)} scenarios for {len(rows)} rows (expected one per row)")
        self.rows = rows
        self.config = config
        self.scenarios = None if scenarios is None else tuple(scenarios)
        self._built: list[dict[str, Any] | None] = [None] * len(rows)

    def __len__(self) -> int:
        return len(self._built)

    def _get(self, i: int) -> dict[str, Any]:
        d = self._built[i]
        if d is None:
            sc = None if self.scenarios is None else self.scenarios[i]
            d = self._built[i] = metrics_from_row(self.rows[i], self.config, sc)
        return d

    @overload
    def __getitem__(self, i: int) -> dict[str, Any]: ...
    @overload
    def __getitem__(self, i: slice) -> tuple[dict[str, Any], ...]: ...
    def __getitem__(self, i: int | slice) -> dict[str, Any] | tuple[dict[str, Any], ...]:
        if isinstance(i, slice):
            return tuple(self._get(k) for k in range(*i.indices(len(self))))
        n = len(self)
        if not -n <= i < n:
            raise IndexError(f"flight {i} of a batch of {n}")
        return self._get(i % n)

    def __iter__(self) -> Iterator[dict[str, Any]]:
        return (self._get(k) for k in range(len(self)))

    def __eq__(self, other: object) -> bool:
        if isinstance(other, BatchMetrics | tuple | list):
            return len(self) == len(other) and all(a == b for a, b in zip(self, other, strict=True))
        return NotImplemented

    __hash__ = None  # type: ignore[assignment]

    def __repr__(self) -> str:
        return f"BatchMetrics({len(self)} flights)"

    def labels(self) -> dict[str, list[Any]]:
        """Per flight, the metrics that are not result columns, as :func:`metrics_from_row` gives them, without
        building the dicts: ``status``, ``crashed``, ``crash_reason``, ``scenario``, ``scenario_seed``."""
        status = self.rows[:, R_STATUS].astype(np.int64).tolist()
        pairs = (
            [scenario_label(None)] * len(status) if self.scenarios is None else [*map(scenario_label, self.scenarios)]
        )
        names, seeds = [p[0] for p in pairs], [p[1] for p in pairs]
        return {
            "status": status, "crashed": [s != S_OK for s in status], "crash_reason": list(map(crash_reason, status)),
            "scenario": names, "scenario_seed": seeds,
        }  # fmt: skip

    def untouched(self) -> bool:
        """Whether no flight's dict has been handed out yet (so none can have been changed)."""
        return all(d is None for d in self._built)

    def __reduce__(self) -> tuple[Any, ...]:  # the rows, and the dicts handed out so far (they may have been changed)
        return (_rebuild_batch_metrics, (self.rows, self.config, self.scenarios, self._built))

    @staticmethod
    def concat(parts: Sequence[BatchMetrics]) -> BatchMetrics:
        """The flights of consecutive batches flown with one configuration, as one sequence (dicts not built)."""
        if not parts:
            raise ValueError("BatchMetrics.concat: no parts")
        rows = np.concatenate([p.rows for p in parts]) if len(parts) > 1 else parts[0].rows
        named = any(p.scenarios is not None for p in parts)
        scenarios = [s for p in parts for s in (p.scenarios or (None,) * len(p))] if named else None
        return _rebuild_batch_metrics(rows, parts[0].config, scenarios, [d for p in parts for d in p._built])


def _rebuild_batch_metrics(
    rows: FloatArray, config: FlightConfig, scenarios: Sequence[Scenario | None] | None, built: list[Any]
) -> BatchMetrics:
    """A :class:`BatchMetrics` with the dicts already handed out (unpickling, copies, :meth:`BatchMetrics.concat`)."""
    out = BatchMetrics(rows, config, scenarios)
    out._built = list(built)
    return out


#: The metrics of a flight, as :func:`metrics_from_row` names them (the per-flight logs' columns).
METRIC_NAMES: tuple[str, ...] = (
    *RESULT_NAMES, "crashed", "crash_reason", "sample_period", "scenario", "scenario_seed",
)  # fmt: skip
#: The results :func:`metrics_from_row` gives as integers.
INTEGER_RESULTS = frozenset(("qp_fallbacks", "status", "steps", "samples"))


def metrics_from_row(row: FloatArray, config: FlightConfig, scenario: Scenario | None = None) -> dict[str, Any]:
    """Name -> value for one result row, plus ``crashed``, ``crash_reason``, the sampling period used, and the
    scenario flown: ``scenario`` (its name, ``nominal`` for None) and ``scenario_seed``."""
    values = row.tolist()  # Python floats, one conversion for the row
    d: dict[str, Any] = dict(zip(RESULT_NAMES, values, strict=False))
    for name in INTEGER_RESULTS:
        if name in d:
            d[name] = int(d[name])
    status = d["status"]
    d["crashed"] = status != S_OK
    d["crash_reason"] = crash_reason(status)
    d["crash_time"] = values[R_CRASH_TIME] if status != S_OK else None
    d["sample_period"] = config.sample_period
    d["scenario"], d["scenario_seed"] = scenario_label(scenario)
    return d


def crash_reason(status: int) -> str:
    """The ``crash_reason`` metric of a flight that ended with ``status`` (``''`` for a completed flight)."""
    return STATUS_REASONS.get(status, f"status {status}")


def scenario_label(scenario: Scenario | None) -> tuple[str, int]:
    """The ``scenario`` and ``scenario_seed`` metrics of a flight flown under ``scenario`` (None: ``nominal``, 0)."""
    return ("nominal", 0) if scenario is None else (scenario.name, scenario.seed)


def resolve_scenario(scenario: ScenarioLike) -> Scenario | None:
    """A ``scenario=`` argument as a :class:`Scenario` (None stays None: the ideal flight).

    Raises:
        UnknownName: an unknown name. InvalidConfig: a bad mapping or type.
    """
    if scenario is None or isinstance(scenario, Scenario):
        return scenario
    if isinstance(scenario, (str, dict)):
        from quadmpc_env.scenarios import get as get_scenario

        return get_scenario(scenario)
    raise InvalidConfig(
        f"scenario={scenario!r} (expected a scenario name, a Scenario, a mapping of its fields or None)"
    )


def batch_scenarios(scenario: ScenarioLike | Sequence[ScenarioLike], n: int) -> tuple[Scenario, ...] | None:
    """``fly_batch``'s ``scenario=``: one for all ``n`` rows, or a sequence of one per row -> one per row (None when
    no row has one).

    Raises:
        InvalidConfig: a sequence whose length is not ``n`` (or bad entries, by :func:`resolve_scenario`).
    """
    if scenario is None or isinstance(scenario, (str, dict, Scenario)):
        one = resolve_scenario(scenario)
        return None if one is None else (one,) * n
    if not isinstance(scenario, Sequence):
        raise InvalidConfig(
            f"scenario={scenario!r} (expected a scenario name, a Scenario, a mapping, or a sequence of one per row)"
        )
    if len(scenario) != n:
        raise InvalidConfig(f"scenario: a sequence of {len(scenario)} scenarios for {n} rows (expected one per row)")
    resolved = [resolve_scenario(s) for s in scenario]
    if all(s is None for s in resolved):
        return None
    return tuple(Scenario(name="nominal") if s is None else s for s in resolved)


def scenario_arrays(scenarios: Sequence[Scenario], cfg: FlightConfig, n_steps: int) -> list[FlightScenario | None]:
    """The flight arrays of each scenario (``realism.flight_scenario``), built once per distinct scenario."""
    built: dict[Scenario, FlightScenario | None] = {}
    out: list[FlightScenario | None] = []
    for s in scenarios:
        if s not in built:
            built[s] = flight_scenario(s, cfg.model, cfg.dt, n_steps, cfg.substeps)
        out.append(built[s])
    return out


def _resolve(trajectory: str | Trajectory) -> Trajectory:
    return get(trajectory)


def _as_physical(params: ControllerParams | FloatArray | object, space: ParameterSpace) -> ControllerParams:
    if isinstance(params, ControllerParams):
        return params
    if isinstance(params, dict):
        return ControllerParams.from_dict(params)
    return cast(ControllerParams, space.decode(params))


@dataclass(frozen=True, eq=False)
class Prepared:
    """The arrays a flight kernel takes besides the parameters, for one trajectory and configuration.

    Attributes:
        ref: (n_steps + 1, N_REF) reference samples the controllers see (``mpc.REF_*`` columns; zero
            acceleration with ``feedforward="none"``), read-only.
        cfg: packed configuration. plant, ctrl: the plant's and the controllers' model arrays.
        n_steps: control periods.
    """

    ref: FloatArray
    cfg: FloatArray
    plant: FloatArray
    ctrl: FloatArray
    n_steps: int

    @property
    def position(self) -> FloatArray:
        """The reference positions (n_steps + 1, 3) (the same with and without feed-forward)."""
        return self.ref[:, REF_P : REF_P + 3]


def prepare(trajectory: Trajectory, config: FlightConfig) -> Prepared:
    """Sample ``trajectory`` and pack ``config`` for the flight kernels.

    Raises:
        InvalidParameters: the trajectory has non-finite samples.
    """
    n_steps = config.n_steps(trajectory.duration)
    ref = trajectory.sample_rows(config.dt, n_steps)
    if not np.all(np.isfinite(ref)):
        bad = np.flatnonzero(~np.all(np.isfinite(ref), axis=0))
        label = "position" if bad[0] < REF_V else "velocity" if bad[0] < REF_A else "acceleration"
        raise InvalidParameters(f"trajectory {trajectory.name!r} has non-finite reference {label}")
    if config.feedforward == "none":  # the controllers' reference inputs see no acceleration (FlightConfig)
        ref = ref.copy()
        ref[:, REF_A : REF_A + 3] = 0.0
        ref.setflags(write=False)
    mp = config.model.as_array()
    return Prepared(ref=ref, cfg=config.pack(n_steps), plant=mp, ctrl=mp, n_steps=n_steps)


def check_batch(actions: object, space: ParameterSpace, *, physical: bool) -> FloatArray:
    """Validate a batch ``(n, k)`` (or one ``(k,)`` row) of normalized or physical parameter vectors of ``space``.

    Returns the rows as float64 ``(n, k)``. Raises :class:`InvalidParameters` for a wrong shape or type, the
    first non-finite entry (row and parameter named), or a row outside [-1, 1] (normalized) or rejected by the
    space's parameter class (physical), prefixed with ``actions[i]``.
    """
    names = space.names
    params_cls = space.params_cls
    A = as_real_array(actions, "actions")
    if A.ndim == 1:
        A = A[None, :]
    if A.ndim != 2 or A.shape[1] != len(names):
        raise InvalidParameters(f"actions must have shape (n, {len(names)}), got {A.shape}")
    bad = ~np.isfinite(A)
    if bad.any():
        r, c = np.argwhere(bad)[0]
        raise InvalidParameters(f"actions[{r}] has a non-finite {names[c]}={A[r, c]} ({int(bad.sum())} bad entries)")
    # normalized rows need only the range check, done for the whole batch; a bad row is then reported as one
    rows = range(A.shape[0]) if physical else np.flatnonzero(np.any((A < -1.0) | (A > 1.0), axis=1))
    for i in rows:
        try:
            if physical and params_cls is not None:
                params_cls(**dict(zip(names, A[i].tolist(), strict=True)))
            elif not physical:
                space.validate(A[i])
        except InvalidParameters as exc:
            raise InvalidParameters(f"actions[{i}]: {exc}") from None
    return A


def fly(
    params: ControllerParams | FloatArray | object,
    trajectory: str | Trajectory = "spiral",
    config: FlightConfig | None = None,
    *,
    space: ParameterSpace = MPC_PID_SPACE,
    scenario: ScenarioLike = None,
    **overrides: Any,
) -> Flight:
    """Fly one closed-loop flight.

    Args:
        params: a :class:`ControllerParams`, a name -> value dict, or a normalized vector (28,) in [-1, 1].
        trajectory: a registered name (``spiral``, ``composite``, ``complex_helical``, ...) or a
            :class:`Trajectory`.
        config: a :class:`FlightConfig`; ``overrides`` replace its fields (unknown names raise).
        space: the mapping a normalized vector is decoded with (default the stack's; see
            ``MPC_PID_SPACE.with_bounds``).
        scenario: the conditions (a name of :data:`quadmpc_env.scenarios.NAMES`, a :class:`Scenario` or a
            mapping of its fields); None or ``nominal``: the paper's ideal flight. The true plant is the
            scenario's ``plant``; the controllers keep ``config.model``.

    Returns:
        A :class:`Flight` with the time series and metrics. A divergent flight is returned, not raised:
        ``crashed`` is True, ``crash_reason`` says why, and the fitness is the finite penalty.

    Raises:
        InvalidParameters, InvalidConfig, UnknownName: for bad inputs (all ``ValueError``/``KeyError``).
    """
    cfg = FlightConfig.from_kwargs(config, **overrides)
    traj = _resolve(trajectory)
    p = _as_physical(params, space)
    scn = resolve_scenario(scenario)
    prep = prepare(traj, cfg)
    fs = None if scn is None else flight_scenario(scn, cfg.model, cfg.dt, prep.n_steps, cfg.substeps)
    rec = Recording.allocate(prep.n_steps)
    pv = p.as_array()
    w = FlightWork.allocate(control_horizon(pv))
    if fs is None:
        w = w.for_flight(pv, prep.cfg, prep.plant, prep.ctrl, prep.ref, rec.arrays)
    else:
        w = w.for_flight(pv, prep.cfg, fs.plant, prep.ctrl, prep.ref, rec.arrays, scenario=fs.arrays)
    if cfg.engine == "osqp":
        from quadmpc_env.osqp_engine import fly_flight_osqp

        fly_flight_osqp(w, True, rec.out)
    else:
        from quadmpc_env.numba_engine import flight_kernel

        flight_kernel(fs is not None and fs.realistic)(w, True, rec.out)
    return rec.flight(p, traj.name, prep.position, cfg, scn, None if fs is None else fs.scn)


@dataclass(frozen=True, eq=False)
class Recording:
    """The buffers a recording flight kernel writes (``n_steps + 1`` rows each) and its result row ``out``."""

    state: FloatArray
    inputs: FloatArray
    attitude_ref: FloatArray
    applied: FloatArray
    measured: FloatArray
    out: FloatArray

    @classmethod
    def allocate(cls, n_steps: int) -> Recording:
        # Not filled: the kernel writes every row a Flight exposes but the last inputs of a divergent flight.
        e = np.empty
        n = n_steps + 1
        return cls(e((n, N_PLANT)), e((n, 4)), e((n, 3)), e((n, 4)), e((n, N_MEASURED)), np.zeros(N_RESULT))

    @property
    def arrays(self) -> tuple[FloatArray, ...]:
        return self.state, self.inputs, self.attitude_ref, self.applied, self.measured

    def flight(
        self,
        params: ParameterSet,
        trajectory: str,
        ref_p: FloatArray,
        cfg: FlightConfig,
        scenario: Scenario | None = None,
        scn: FloatArray | None = None,
    ) -> Flight:
        """The :class:`Flight` of the flown part (``steps + 1`` rows; a divergent flight's last inputs are NaN).

        ``scn``: the flight's packed scenario settings (None: the ideal flight), which say whether the kernel
        recorded the applied inputs and the measurements (otherwise they are the inputs and the state).
        """
        metrics = metrics_from_row(self.out, cfg, scenario)
        steps = int(metrics["steps"])
        n = steps + 1
        state = self.state[:n, :12]
        # without a scenario's rotors (sensing), the applied inputs are the commanded ones (the measurement the
        # state): the same arrays, not recorded twice
        applied = self.applied[:n] if scn is not None and scn[X_ROTORS] else self.inputs[:n]
        sensed = scn is not None and bool(scn[X_SENSE])
        measured = self.measured[:n] if sensed else state
        if steps < self.inputs.shape[0] - 1:  # stopped early: no inputs were applied from t[steps] on
            for a in (self.inputs, self.attitude_ref, applied) + ((measured,) if sensed else ()):
                a[steps] = np.nan
        return Flight(
            t=np.arange(n, dtype=np.float64) * cfg.dt,
            state=state,
            reference=np.array(ref_p[:n]),
            attitude_ref=self.attitude_ref[:n],
            inputs=self.inputs[:n],
            metrics=metrics,
            params=params,
            trajectory=trajectory,
            config=cfg,
            scenario=scenario,
            applied_inputs=applied,
            rotor_speeds=self.state[:n, 12:],
            measured=measured,
        )


def fly_batch(
    actions: object,
    trajectory: str | Trajectory = "spiral",
    config: FlightConfig | None = None,
    *,
    parallel: bool = True,
    physical: bool = False,
    space: ParameterSpace = MPC_PID_SPACE,
    scenario: ScenarioLike | Sequence[ScenarioLike] = None,
    **overrides: Any,
) -> BatchResult:
    """Fly many parameter vectors on one trajectory.

    Args:
        actions: (n, 28) normalized vectors in [-1, 1] (or physical values with ``physical=True``).
        trajectory: name or :class:`Trajectory`.
        config: :class:`FlightConfig`; ``overrides`` replace fields.
        parallel: spread flights over all cores (numba threads). Results are bit-identical either way.
        physical: ``actions`` are physical values in PARAM_NAMES order rather than normalized.
        space: the mapping normalized rows are decoded with (default the stack's).
        scenario: one scenario for every row (as :func:`fly` takes it), or a sequence of one per row. A row's
            flight is bit-identical to the same flight flown alone (same scenario, same seed).

    Returns:
        :class:`BatchResult`, one metrics row per flight, in input order.

    Raises:
        InvalidParameters: wrong shape or non-finite entries (naming the row and parameter) or, for
            normalized input, entries outside [-1, 1].
        InvalidConfig: a scenario sequence whose length is not the number of rows, or a bad scenario.
    """
    cfg = FlightConfig.from_kwargs(config, **overrides)
    traj = _resolve(trajectory)
    A = check_batch(actions, space, physical=physical)
    scns = batch_scenarios(scenario, A.shape[0])
    P = A if physical else space.decode_array(A)
    prep = prepare(traj, cfg)
    arrays = None if scns is None else scenario_arrays(scns, cfg, prep.n_steps)
    if cfg.engine == "osqp":
        from quadmpc_env.osqp_engine import run_batch_osqp

        rows = run_batch_osqp(P, prep.plant, prep.ctrl, prep.ref, prep.cfg, arrays)
    else:
        from quadmpc_env.numba_engine import run_batch

        rows = run_batch(P, prep.plant, prep.ctrl, prep.ref, prep.cfg, parallel, arrays)
    return BatchResult(rows=rows, trajectory=traj.name, config=cfg, scenarios=scns)


__all__ = [
    "INTEGER_RESULTS",
    "METRIC_NAMES",
    "BatchMetrics",
    "BatchResult",
    "Flight",
    "ParameterSet",
    "Prepared",
    "Recording",
    "ScenarioLike",
    "batch_scenarios",
    "crash_reason",
    "fly",
    "fly_batch",
    "metrics_from_row",
    "prepare",
    "resolve_scenario",
    "scenario_arrays",
    "scenario_label",
]
