"""Request and response bodies of the API (pydantic, strict: unknown fields, non-finite numbers, wrong types
and out-of-range values are refused with 422 naming the field).

Caps (the constants below) keep every request bounded: a job's flight budget, a flight's duration, the
number of waypoints and their span, the size of a tuner's options. Names that reach the registry (tuner,
trajectory, option and parameter names) must match a pattern and then be known; nothing in a request is used
as a path or an import path.
"""

from __future__ import annotations

import math
from typing import Annotated, Any, Literal

from pydantic import (
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Discriminator,
    Field,
    StringConstraints,
    Tag,
    model_validator,
)

#: Largest flight budget the schema accepts (the server's ``max_budget`` may be lower).
MAX_BUDGET = 10_000_000
#: Longest flight [s] a job or an evaluation may ask for (the paper's trajectories last 50-80 s).
MAX_DURATION = 300.0
MAX_WAYPOINTS = 256
#: Largest |coordinate| of a waypoint [m].
MAX_COORDINATE = 1000.0
MAX_OPTIONS = 32
MAX_OPTION_ITEMS = 64
#: Largest |number| in a tuner option (population sizes and generation counts stay far below).
MAX_OPTION_NUMBER = 100_000
MAX_SEED = 2**63 - 1
MAX_PATH_POINTS = 2000


def _whole(v: Any) -> Any:
    # JSON does not tell 95 from 95.0, and JSON Schema's "integer" accepts both: so does the API (95.5 and
    # "95" are still refused: strict validation).
    if isinstance(v, float) and v.is_integer():
        return int(v)
    return v


#: Integer fields that also take a whole float (``95.0``), as JSON Schema's ``integer`` does (the validator
#: comes after the bounds, so that they stay ``minimum`` / ``maximum`` in the schema).
Budget = Annotated[int, Field(ge=1, le=MAX_BUDGET), BeforeValidator(_whole)]
Seed = Annotated[int, Field(ge=0, le=MAX_SEED), BeforeValidator(_whole)]
PathPoints = Annotated[int, Field(ge=0, le=MAX_PATH_POINTS), BeforeValidator(_whole)]
Name = Annotated[str, StringConstraints(pattern=r"^[a-z0-9][a-z0-9_.-]{0,63}$")]
TrajectoryName = Annotated[str, StringConstraints(pattern=r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")]
OptionName = Annotated[str, StringConstraints(pattern=r"^[a-z_][a-z0-9_]{0,63}$")]
ParamName = Annotated[str, StringConstraints(pattern=r"^[A-Za-z][A-Za-z0-9_]{0,31}$")]
Label = Annotated[str, StringConstraints(pattern=r"^[A-Za-z0-9 ._:-]{1,80}$")]
IdempotencyKey = Annotated[str, StringConstraints(pattern=r"^[A-Za-z0-9._:-]{1,128}$")]
FiniteFloat = Annotated[float, Field(allow_inf_nan=False)]
OptionNumber = Annotated[float, Field(ge=-MAX_OPTION_NUMBER, le=MAX_OPTION_NUMBER, allow_inf_nan=False)]
OptionInt = Annotated[int, Field(ge=-MAX_OPTION_NUMBER, le=MAX_OPTION_NUMBER)]
OptionStr = Annotated[str, StringConstraints(pattern=r"^[A-Za-z0-9_.:-]{0,64}$")]
Coordinate = Annotated[float, Field(ge=-MAX_COORDINATE, le=MAX_COORDINATE, allow_inf_nan=False)]
#: One tuner option value: a flag, a number, a short word, a list of numbers, or a name -> number map
#: (``fixed``'s ``vector`` and ``params``).
OptionValue = (
    bool
    | OptionInt
    | OptionNumber
    | OptionStr
    | Annotated[list[OptionNumber], Field(max_length=MAX_OPTION_ITEMS)]
    | Annotated[dict[ParamName, OptionNumber], Field(max_length=MAX_OPTION_ITEMS)]
    | None
)
Status = Literal["queued", "running", "succeeded", "failed", "cancelled"]
#: A normalized parameter vector: 28 numbers in [-1, 1].
NormalizedVector = Annotated[
    list[Annotated[float, Field(ge=-1, le=1, allow_inf_nan=False)]], Field(min_length=28, max_length=28)
]
#: Physical parameter values by name.
ParamValues = Annotated[dict[ParamName, FiniteFloat], Field(max_length=28)]


def _init_kind(v: Any) -> str | None:
    # The branch of ``init`` by JSON type, so that an error names one branch (``init.vector.3``), not three.
    if isinstance(v, str):
        return "name"
    if isinstance(v, dict):
        return "params"
    if isinstance(v, list):
        return "vector"
    return None


#: A job's warm start: ``"default"``, the 28 parameters by name (physical values), or a normalized vector.
Init = Annotated[
    Annotated[Literal["default"], Tag("name")]
    | Annotated[ParamValues, Tag("params")]
    | Annotated[NormalizedVector, Tag("vector")],
    Discriminator(
        _init_kind,
        custom_error_type="init_type",
        custom_error_message='expected "default", a mapping of the 28 parameters, or a vector of 28 numbers in [-1, 1]',
    ),
]


class Strict(BaseModel):
    model_config = ConfigDict(strict=True, extra="forbid", allow_inf_nan=False)


#: Most scenario seeds a job's evaluation flies (each evaluation is that many flights).
MAX_SCENARIO_SEEDS = 16


class ScenarioBody(Strict):
    """The conditions a job tunes under (``quadmpc_env.scenarios``; docs/scenarios.md).

    Attributes:
        name: a named scenario (``GET /v1/scenarios``): ``nominal``, ``windy``, ``gusty``, ``noisy``, ``mismatch``,
            ``actuated`` or ``realistic``.
        seeds: each evaluation flies the scenario at seeds ``0 .. seeds - 1`` (each a flight of the budget's count:
            the budget counts evaluations).
        aggregate: how one evaluation's flights combine: ``mean``, ``worst`` or ``cvar:ALPHA`` (0 < ALPHA <= 1).
    """

    name: Annotated[str, StringConstraints(pattern=r"^[a-z][a-z0-9_]{0,31}$")]
    seeds: Annotated[int, Field(ge=1, le=MAX_SCENARIO_SEEDS), BeforeValidator(_whole)] = 1
    aggregate: Annotated[
        str, StringConstraints(pattern=r"^(mean|worst|cvar:(0(\.[0-9]{1,6})?|1(\.0{1,6})?|0?\.[0-9]{1,6}))$")
    ] = "mean"


class Waypoints(Strict):
    """A trajectory through points: a clamped cubic spline from rest to rest (``Trajectory.from_waypoints``).

    Attributes:
        times: strictly increasing [s]; the flight starts at ``times[0]`` and lasts ``times[-1] - times[0]``.
        points: ``[x, y, z]`` [m] per time.
    """

    times: Annotated[
        list[Annotated[float, Field(ge=0, le=MAX_DURATION * 10, allow_inf_nan=False)]],
        Field(min_length=2, max_length=MAX_WAYPOINTS),
    ]
    points: Annotated[
        list[Annotated[list[Coordinate], Field(min_length=3, max_length=3)]],
        Field(min_length=2, max_length=MAX_WAYPOINTS),
    ]

    @model_validator(mode="after")
    def _consistent(self) -> Waypoints:
        if len(self.times) != len(self.points):
            raise ValueError(f"times has {len(self.times)} entries but points has {len(self.points)}")
        for i in range(1, len(self.times)):
            if not self.times[i] > self.times[i - 1]:
                raise ValueError(f"times must be strictly increasing; times[{i}] <= times[{i - 1}]")
        span = self.times[-1] - self.times[0]
        if span > MAX_DURATION:
            raise ValueError(f"the waypoints span {span:g} s; at most {MAX_DURATION:g} s")
        return self


class JobCreate(Strict):
    """A tuning job.

    Attributes:
        tuner: a registered tuner name (``GET /v1/tuners``).
        trajectory: a registered trajectory name (``GET /v1/trajectories``); omit it when giving ``waypoints``.
        waypoints: a trajectory of your own instead of a name.
        budget: flights; the run ends at the budget (the last batch cut to fit) or at the tuner's own limit.
        seed: the tuner's seed (same seed, same result).
        options: the tuner's keyword options (``GET /v1/tuners`` lists them with their defaults); the ones a
            method sizes to the budget are filled in under them, and the job shows all of them.
        init: a warm start put in the first generation: ``"default"`` (the hand-tuned parameters), a mapping of
            all 28 parameters to physical values (a parameter file), or a normalized vector (28 numbers in
            [-1, 1]); recorded as the tuner option ``x0``. Only for tuners with that option (``GET /v1/tuners``).
        duration: flight length [s]; default the trajectory's.
        scenario: the conditions to tune under (wind, turbulence, motors, sensors, mismatch); default the paper's
            ideal flight. Each evaluation then flies ``scenario.seeds`` flights.
        name: a label for you.
        idempotency_key: a retry with the same key (and the same body) returns the job created first;
            also accepted as the ``Idempotency-Key`` header.
    """

    tuner: Name
    trajectory: TrajectoryName | None = None
    waypoints: Waypoints | None = None
    budget: Budget
    seed: Seed = 0
    options: Annotated[dict[OptionName, OptionValue], Field(max_length=MAX_OPTIONS)] = Field(default_factory=dict)
    init: Init | None = None
    duration: Annotated[float, Field(gt=0, le=MAX_DURATION, allow_inf_nan=False)] | None = None
    scenario: ScenarioBody | None = None
    name: Label | None = None
    idempotency_key: IdempotencyKey | None = None

    @model_validator(mode="after")
    def _one_trajectory(self) -> JobCreate:
        if (self.trajectory is None) == (self.waypoints is None):
            raise ValueError("give exactly one of 'trajectory' (a name) and 'waypoints'")
        return self


class FailureOut(BaseModel):
    """An evaluation that raised an error instead of flying."""

    evaluation: int = Field(description="its number in the job (0 is the first flight)")
    error: str = Field(description="the exception, as ``Type: message``")


class JobOut(BaseModel):
    """A job as the API shows it."""

    id: str
    name: str | None
    status: Status
    tuner: str
    trajectory: str
    waypoints: Waypoints | None
    duration: float | None
    scenario: ScenarioBody | None = None
    budget: int
    seed: int
    options: dict[str, Any]
    evaluations: int
    generations: int
    progress: float = Field(description="evaluations / budget, in [0, 1]")
    best_fitness: float | None
    best_params: dict[str, float | int] | None = Field(description="name -> physical value of the best candidate")
    best_vector: list[float] | None = Field(description="the best candidate, normalized to [-1, 1]^28")
    created_at: str
    started_at: str | None
    finished_at: str | None
    updated_at: str
    wall_time: float = Field(description="seconds of computing over all sessions")
    rate: float | None = Field(description="flights per second of computing")
    eta_seconds: float | None = Field(description="estimated seconds to the end, at the job's rate")
    attempts: int = Field(description="claims by workers (> 1 after a resume)")
    error: str | None = Field(description="why the job failed (``status`` ``failed``)")
    failure_count: int = Field(
        0, description="evaluations that raised an error (not a divergence); their fitness is the error penalty"
    )
    first_failure: FailureOut | None = Field(None, description="the first of them")


class JobList(BaseModel):
    jobs: list[JobOut]
    next_before: float | None = Field(description="pass as ?before= for the next (older) page")


class HistoryOut(BaseModel):
    job_id: str
    generations: list[dict[str, Any]] = Field(description="the tuner's per-generation records, in order")


class FlightsOut(BaseModel):
    """Every evaluation of a job (``?format=json``), in evaluation order: the per-flight log of ``quadmpc tune``."""

    job_id: str
    columns: list[str] = Field(
        description="evaluation, generation, wall_time, fitness, error, the metrics, n_<name> (the normalized "
        "vector), <name> (the physical parameters)"
    )
    flights: list[dict[str, Any]] = Field(description="one object per evaluation: column -> value")
    next_after: int | None = Field(description="with ?limit=: pass as ?after= for the next page (null: no more)")


class FlightPath(BaseModel):
    """The flight of one parameter set, down-sampled for plotting."""

    trajectory: str
    duration: float
    fitness: float
    crashed: bool
    crash_reason: str
    sample_period: float
    t: list[float]
    position: list[list[float]]
    reference: list[list[float]]


class EvaluateRequest(Strict):
    """One closed-loop flight, flown now.

    Attributes:
        params: physical values by name; names you leave out take ``DEFAULT_PARAMS``' values. Every value
            must lie in the bounds of ``quadmpc_env.params`` (``GET /v1/parameters``).
        vector: instead, a normalized vector of 28 values in [-1, 1].
        trajectory / waypoints: the reference (default ``spiral``).
        duration: flight length [s], at most the cap; default the trajectory's.
        path_points: also return the path, down-sampled to this many points (0: no path).
    """

    params: ParamValues | None = None
    vector: NormalizedVector | None = None
    trajectory: TrajectoryName | None = None
    waypoints: Waypoints | None = None
    duration: Annotated[float, Field(gt=0, le=MAX_DURATION, allow_inf_nan=False)] | None = None
    path_points: PathPoints = 0

    @model_validator(mode="after")
    def _exclusive(self) -> EvaluateRequest:
        if self.params is not None and self.vector is not None:
            raise ValueError("give at most one of 'params' and 'vector'")
        if self.trajectory is not None and self.waypoints is not None:
            raise ValueError("give at most one of 'trajectory' and 'waypoints'")
        return self


class EvaluateOut(BaseModel):
    trajectory: str
    duration: float
    fitness: float
    crashed: bool
    crash_reason: str
    sample_period: float
    params: dict[str, float | int]
    metrics: dict[str, Any]
    path: FlightPath | None


class TunerInfo(BaseModel):
    name: str
    summary: str
    options: dict[str, Any] = Field(description="option -> default")


class TrajectoryInfo(BaseModel):
    name: str
    duration: float
    description: str


class ScenarioInfo(BaseModel):
    name: str
    settings: dict[str, Any] = Field(description="the Scenario's fields (quadmpc_env.Scenario.to_dict())")


class ParameterInfo(BaseModel):
    name: str
    low: float
    high: float
    scale: str
    unit: str
    default: float


class LeaderboardEntry(BaseModel):
    rank: int
    job_id: str
    owner: str
    tuner: str
    trajectory: str
    duration: float | None
    budget: int
    seed: int
    evaluations: int
    best_fitness: float
    finished_at: str | None


class Health(BaseModel):
    status: Literal["ok", "degraded"]
    version: str
    database: str
    workers: int = Field(description="live workers on the store (this server's and quadmpc worker processes)")
    embedded_workers: int
    jobs: dict[str, int]


def finite_or_none(v: float | None) -> float | None:
    return None if v is None or not math.isfinite(v) else float(v)


__all__ = [
    "MAX_BUDGET",
    "MAX_DURATION",
    "MAX_WAYPOINTS",
    "EvaluateOut",
    "EvaluateRequest",
    "FailureOut",
    "FlightPath",
    "FlightsOut",
    "Health",
    "HistoryOut",
    "JobCreate",
    "JobList",
    "JobOut",
    "LeaderboardEntry",
    "ParameterInfo",
    "TrajectoryInfo",
    "TunerInfo",
    "Waypoints",
    "finite_or_none",
]
