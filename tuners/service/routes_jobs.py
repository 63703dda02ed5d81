"""``/v1/jobs``: submit, list, get, history, live events (SSE), cancel, the best flight and parameter file."""

from __future__ import annotations

import hashlib
import json
from typing import Annotated, Any

import numpy as np
from fastapi import APIRouter, Header, HTTPException, Path, Query, Response, status
from fastapi.responses import StreamingResponse
from starlette.background import BackgroundTask
from starlette.concurrency import run_in_threadpool

from quadmpc_env import trajectories
from tuners.errors import UnknownOption, unknown_name
from tuners.registry import available, get_tuner_class, tuner_options
from tuners.service.errors import IdempotencyMismatch, JobConflict, QuotaExceeded
from tuners.service.events import StreamLimit
from tuners.service.jobrun import WAYPOINTS, JobSpec
from tuners.service.paramsets import init_vector
from tuners.service.schemas import (
    MAX_PATH_POINTS,
    FlightPath,
    HistoryOut,
    Init,
    JobCreate,
    JobList,
    JobOut,
    Status,
)
from tuners.service.state import AUTH_RESPONSES, BODY_RESPONSES, NOT_FOUND, Owner, Service, ServiceState, invalid
from tuners.service.views import job_view

router = APIRouter(prefix="/v1", tags=["jobs"])

JobId = Annotated[str, Path(pattern=r"^[0-9a-f]{32}$", description="the job's id (32 hex digits)")]
_NOT_FOUND = NOT_FOUND
_AUTH = AUTH_RESPONSES


def _not_found(job_id: str) -> HTTPException:
    return HTTPException(status.HTTP_404_NOT_FOUND, detail=f"no job {job_id}")


def _job_spec(body: JobCreate, svc: ServiceState) -> dict[str, Any]:
    """Check the request against the registries and the server's caps; the job's spec for the store."""
    if body.tuner not in available():
        msg = str(unknown_name("tuner", body.tuner, available(), known="GET /v1/tuners lists them"))
        raise invalid(("body", "tuner"), msg)
    if body.trajectory is not None and body.trajectory not in trajectories.names():
        raise invalid(("body", "trajectory"), f"unknown trajectory {body.trajectory!r} (GET /v1/trajectories)")
    if body.budget > svc.config.max_budget:
        raise invalid(
            ("body", "budget"), f"budget {body.budget} exceeds this server's cap of {svc.config.max_budget} flights"
        )
    options = dict(body.options)
    if body.init is not None:
        options["x0"] = _warm_start(body.tuner, body.init, options)
    spec = {
        "tuner": body.tuner,
        "options": options,
        "seed": body.seed,
        "budget": body.budget,
        "trajectory": body.trajectory if body.waypoints is None else WAYPOINTS,
        "waypoints": None if body.waypoints is None else body.waypoints.model_dump(),
        "duration": body.duration,
        "scenario": None if body.scenario is None else body.scenario.model_dump(),
    }
    if body.scenario is not None:
        from quadmpc_env.scenarios import NAMES as SCENARIOS

        if body.scenario.name not in SCENARIOS:
            raise invalid(
                ("body", "scenario", "name"),
                f"unknown scenario {body.scenario.name!r} (expected one of {', '.join(SCENARIOS)}; GET /v1/scenarios)",
            )
    job = JobSpec.from_row(spec)
    try:
        tuner = job.new_tuner()
    except UnknownOption as exc:
        raise invalid(("body", "options"), str(exc)) from None
    except Exception as exc:  # the tuner's constructor validates its options: its message says what is wrong
        raise invalid(("body", "options"), f"{type(exc).__name__}: {exc}") from None
    spec["options"] = tuner.options  # normalized (what a resume compares with)
    try:
        if body.waypoints is not None:
            job.objective().flight_objective  # noqa: B018 - builds the spline: checks the waypoints
    except ValueError as exc:
        raise invalid(("body", "waypoints"), str(exc)) from None
    return spec


def _warm_start(tuner: str, init: Init, options: dict[str, Any]) -> list[float]:
    """A job's ``init`` as the tuner option ``x0`` (422 at ``init`` for a tuner without warm starts)."""
    if not _takes_x0(tuner):
        takes = [n for n in available() if _takes_x0(n)]
        raise invalid(("body", "init"), f"tuner {tuner!r} takes no warm start (init); these do: {', '.join(takes)}")
    if options.get("x0") is not None:
        raise invalid(("body", "init"), "give the warm start once: 'init' or the option 'x0', not both")
    return init_vector(init)


def _takes_x0(name: str) -> bool:
    try:
        return "x0" in tuner_options(get_tuner_class(name))
    except Exception:  # an outside entry point that fails to load
        return False


def _request_hash(body: JobCreate) -> str:
    data = body.model_dump(exclude={"idempotency_key"})
    return hashlib.sha256(json.dumps(data, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


@router.post(
    "/jobs",
    status_code=status.HTTP_201_CREATED,
    response_model=JobOut,
    responses={**_AUTH, **BODY_RESPONSES},
    summary="Submit a tuning job",
)
def create_job(
    body: JobCreate,
    owner: Owner,
    svc: Service,
    response: Response,
    idempotency_key: Annotated[str | None, Header(alias="Idempotency-Key", pattern=r"^[A-Za-z0-9._:-]{1,128}$")] = None,
) -> JobOut:
    """Queue a job; a retry with the same idempotency key (and body) returns the job created first."""
    key = body.idempotency_key
    if idempotency_key is not None:
        if key is not None and key != idempotency_key:
            raise invalid(("header", "Idempotency-Key"), "differs from the body's idempotency_key")
        key = idempotency_key
    spec = _job_spec(body, svc)
    try:
        row, created = svc.store.create_job(
            owner=owner,
            spec=spec,
            request_hash=_request_hash(body),
            idempotency_key=key,
            name=body.name,
            max_active=svc.config.max_active_jobs,
        )
    except IdempotencyMismatch as exc:
        raise invalid(("body", "idempotency_key"), str(exc)) from None
    except QuotaExceeded as exc:
        raise HTTPException(status.HTTP_429_TOO_MANY_REQUESTS, detail=str(exc), headers={"Retry-After": "60"}) from None
    response.headers["Location"] = f"/v1/jobs/{row['id']}"
    if not created:
        response.headers["Idempotent-Replayed"] = "true"
    elif svc.pool is not None:
        svc.pool.notify()
    return job_view(row)


@router.get("/jobs", response_model=JobList, responses=_AUTH, summary="List your jobs, newest first")
def list_jobs(
    owner: Owner,
    svc: Service,
    status_: Annotated[Status | None, Query(alias="status")] = None,
    limit: Annotated[int, Query(ge=1, le=200)] = 50,
    before: Annotated[float | None, Query(ge=0, le=1e11, description="created_at cursor (from next_before)")] = None,
) -> JobList:
    rows = svc.store.list_jobs(owner, status=status_, limit=limit, before=before)
    nxt = rows[-1]["created_at"] if len(rows) == limit else None
    return JobList(jobs=[job_view(r) for r in rows], next_before=nxt)


@router.get("/jobs/{job_id}", response_model=JobOut, responses={**_AUTH, **_NOT_FOUND}, summary="One job")
def get_job(job_id: JobId, owner: Owner, svc: Service) -> JobOut:
    row = svc.store.get_job(job_id, owner)
    if row is None:
        raise _not_found(job_id)
    return job_view(row)


@router.get(
    "/jobs/{job_id}/history",
    response_model=HistoryOut,
    responses={**_AUTH, **_NOT_FOUND},
    summary="Per-generation records (best fitness; per swarm for COOP-PSO)",
)
def job_history(
    job_id: JobId,
    owner: Owner,
    svc: Service,
    after: Annotated[int, Query(ge=-1, le=10_000_000, description="only generations after this one")] = -1,
) -> HistoryOut:
    if svc.store.get_job(job_id, owner) is None:
        raise _not_found(job_id)
    return HistoryOut(job_id=job_id, generations=svc.store.history(job_id, after=after))


@router.post(
    "/jobs/{job_id}/cancel",
    response_model=JobOut,
    responses={**_AUTH, **_NOT_FOUND, 409: {"description": "the job has already finished"}},
    summary="Cancel a queued or running job",
)
def cancel_job(job_id: JobId, owner: Owner, svc: Service) -> JobOut:
    try:
        row = svc.store.cancel(job_id, owner)
    except JobConflict as exc:
        raise HTTPException(status.HTTP_409_CONFLICT, detail=str(exc)) from None
    if row is None:
        raise _not_found(job_id)
    return job_view(row)


@router.get(
    "/jobs/{job_id}/params",
    responses={**_AUTH, **_NOT_FOUND, 409: {"description": "no candidate has been flown yet"}},
    summary="The best parameters as a parameter file (name -> physical value)",
)
def job_params(job_id: JobId, owner: Owner, svc: Service) -> dict[str, float | int]:
    view = get_job(job_id, owner, svc)
    if view.best_params is None:
        raise HTTPException(status.HTTP_409_CONFLICT, detail="no candidate has been flown yet")
    return view.best_params


@router.get(
    "/jobs/{job_id}/flight",
    response_model=FlightPath,
    responses={**_AUTH, **_NOT_FOUND, 409: {"description": "no candidate has been flown yet"}},
    summary="The flight of the best parameters so far, against the reference (for the 3-D plot)",
)
def job_flight(
    job_id: JobId,
    owner: Owner,
    svc: Service,
    points: Annotated[int, Query(ge=2, le=MAX_PATH_POINTS)] = 500,
) -> FlightPath:
    row = svc.store.get_job(job_id, owner)
    if row is None:
        raise _not_found(job_id)
    vector = row.get("best_vector")
    if not isinstance(vector, list):
        raise HTTPException(status.HTTP_409_CONFLICT, detail="no candidate has been flown yet")
    key = (job_id, tuple(vector), points)
    cached = svc.cached_flight(key)
    if cached is not None:
        return FlightPath.model_validate(cached)
    objective = JobSpec.from_row(row).objective().flight_objective
    with _evaluation_slot(svc):
        flight = objective.flight(np.asarray(vector, dtype=np.float64))
    path = flight_path(flight, row["trajectory"], points)
    svc.cache_flight(key, path.model_dump())
    return path


class _evaluation_slot:  # noqa: N801 - used as a context manager, like a function
    """One of the server's ``max_concurrent_evaluations`` slots for a synchronous flight (503 if all busy)."""

    def __init__(self, svc: ServiceState, wait: float = 10.0) -> None:
        self.sem = svc.evaluations
        self.wait = wait

    def __enter__(self) -> None:
        if not self.sem.acquire(timeout=self.wait):
            raise HTTPException(
                status.HTTP_503_SERVICE_UNAVAILABLE,
                detail="all evaluation slots are busy",
                headers={"Retry-After": "5"},
            )

    def __exit__(self, *exc: object) -> None:
        self.sem.release()


def flight_path(flight: Any, trajectory: str, points: int) -> FlightPath:
    """A :class:`FlightPath` of ``flight`` with at most ``points`` samples (evenly spaced, the last kept)."""
    n = len(flight.t)
    idx = np.unique(np.linspace(0, n - 1, min(points, n)).round().astype(int))
    pos = np.nan_to_num(flight.position[idx], nan=0.0, posinf=0.0, neginf=0.0)
    return FlightPath(
        trajectory=trajectory,
        duration=float(flight.t[-1]),
        fitness=float(flight.fitness),
        crashed=bool(flight.crashed),
        crash_reason=str(flight.crash_reason),
        sample_period=float(flight.config.sample_period),
        t=[float(v) for v in flight.t[idx]],
        position=pos.round(5).tolist(),
        reference=np.asarray(flight.reference[idx]).round(5).tolist(),
    )


@router.get(
    "/jobs/{job_id}/events",
    responses={
        200: {"content": {"text/event-stream": {}}, "description": "server-sent events until the job ends"},
        **_AUTH,
        **_NOT_FOUND,
    },
    response_class=StreamingResponse,
    summary="Live events (server-sent events): claimed, progress, succeeded / failed / cancelled",
)
async def job_events(
    job_id: JobId,
    owner: Owner,
    svc: Service,
    after: Annotated[int | None, Query(ge=0, le=2**62, description="replay events after this id")] = None,
    last_event_id: Annotated[str | None, Header(alias="Last-Event-ID", pattern=r"^[0-9]{1,18}$")] = None,
) -> StreamingResponse:
    """Each event has ``id`` (for ``Last-Event-ID``), ``event`` (its kind) and JSON ``data``.

    ``progress`` carries evaluations, budget, generations, best fitness, failed evaluations and the new
    history records. The stream ends after the job's final event, or after the server's stream time limit
    (reconnect then). One token may have ``max_streams`` streams open at once (429 beyond).
    """
    row = await run_in_threadpool(svc.store.get_job, job_id, owner)
    if row is None:
        raise _not_found(job_id)
    try:
        ticket = svc.events.admit(owner)
    except StreamLimit as exc:
        raise HTTPException(status.HTTP_429_TOO_MANY_REQUESTS, detail=str(exc), headers={"Retry-After": "10"}) from None
    cursor = after if after is not None else int(last_event_id) if last_event_id else 0
    return StreamingResponse(
        svc.events.stream(job_id, cursor, ticket),
        media_type="text/event-stream",
        headers={"Cache-Control": "no-cache", "X-Accel-Buffering": "no"},
        background=BackgroundTask(ticket.release),  # also when the stream never started (client gone)
    )


__all__ = ["flight_path", "router"]
