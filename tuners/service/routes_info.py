"""``/v1``: evaluate one parameter set now, the tuners, trajectories and parameters, the leaderboard, health."""

from __future__ import annotations

import functools
import math
from typing import Annotated, Any

from fastapi import APIRouter, Query
from sqlalchemy.exc import SQLAlchemyError

from quadmpc_env import DEFAULT_PARAMS, decode, fly, trajectories
from quadmpc_env.params import bounds_table
from tuners.registry import available, get_tuner_class, tuner_options
from tuners.service.jobrun import waypoint_trajectory
from tuners.service.paramsets import physical_params
from tuners.service.routes_jobs import _evaluation_slot, flight_path
from tuners.service.schemas import (
    EvaluateOut,
    EvaluateRequest,
    Health,
    LeaderboardEntry,
    ParameterInfo,
    ScenarioInfo,
    TrajectoryInfo,
    TunerInfo,
)
from tuners.service.state import AUTH_RESPONSES, BODY_RESPONSES, Owner, Service, invalid
from tuners.service.views import leaderboard_view

router = APIRouter(prefix="/v1")
_AUTH = AUTH_RESPONSES
_BOUNDS = {b["name"]: b for b in bounds_table()}


def _json_safe(v: Any) -> Any:
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, list | tuple):
        return [_json_safe(x) for x in v]
    if isinstance(v, dict):
        return {str(k): _json_safe(x) for k, x in v.items()}
    return v if v is None or isinstance(v, bool | int | float | str) else repr(v)


@router.post(
    "/evaluate",
    response_model=EvaluateOut,
    tags=["evaluate"],
    responses={**_AUTH, **BODY_RESPONSES, 503: {"description": "all evaluation slots are busy; see Retry-After"}},
    summary="Fly one parameter set now (bounded: one flight of at most the duration cap)",
)
def evaluate(body: EvaluateRequest, owner: Owner, svc: Service) -> EvaluateOut:
    """One closed-loop flight of ``params`` (physical, by name) or ``vector`` (normalized); default parameters
    are ``DEFAULT_PARAMS``, the default trajectory ``spiral``."""
    params = decode(body.vector) if body.vector is not None else physical_params(dict(body.params or {}))
    if body.waypoints is not None:
        try:
            traj = waypoint_trajectory(body.waypoints.model_dump())
        except ValueError as exc:
            raise invalid(("body", "waypoints"), str(exc)) from None
    else:
        name = body.trajectory or "spiral"
        if name not in trajectories.names():
            raise invalid(("body", "trajectory"), f"unknown trajectory {name!r} (GET /v1/trajectories)")
        traj = trajectories.get(name)
    overrides: dict[str, Any] = {} if body.duration is None else {"duration": body.duration}
    if body.duration is None and traj.duration > 300.0:
        raise invalid(("body", "duration"), "the trajectory is longer than the 300 s cap; give a duration")
    with _evaluation_slot(svc):
        flight = fly(params, traj, **overrides)
    path = flight_path(flight, traj.name, body.path_points) if body.path_points >= 2 else None
    return EvaluateOut(
        trajectory=traj.name,
        duration=float(flight.config.flight_duration(traj.duration)),
        fitness=float(flight.fitness),
        crashed=bool(flight.crashed),
        crash_reason=str(flight.crash_reason),
        sample_period=float(flight.config.sample_period),
        params=params.to_dict(),
        metrics=_json_safe(dict(flight.metrics)),
        path=path,
    )


@functools.cache
def _tuners() -> tuple[TunerInfo, ...]:
    out = []
    for name in available():
        try:
            cls = get_tuner_class(name)
        except Exception:  # an outside entry point that fails to load is left out, not fatal
            continue
        doc = (cls.__doc__ or "").strip().splitlines()
        out.append(TunerInfo(name=name, summary=doc[0] if doc else "", options=_json_safe(tuner_options(cls))))
    return tuple(out)


@router.get("/tuners", response_model=list[TunerInfo], tags=["catalogue"], summary="Tuners and their options")
def list_tuners() -> list[TunerInfo]:
    return list(_tuners())


@router.get("/trajectories", response_model=list[TrajectoryInfo], tags=["catalogue"], summary="Named trajectories")
def list_trajectories() -> list[TrajectoryInfo]:
    out = []
    for name in trajectories.names():
        t = trajectories.get(name)
        out.append(TrajectoryInfo(name=name, duration=float(t.duration), description=t.description))
    return out


@router.get("/scenarios", response_model=list[ScenarioInfo], tags=["catalogue"], summary="Named flight conditions")
def list_scenarios() -> list[ScenarioInfo]:
    from quadmpc_env import scenarios

    return [ScenarioInfo(name=n, settings=scenarios.get(n).to_dict()) for n in scenarios.NAMES]


@router.get("/parameters", response_model=list[ParameterInfo], tags=["catalogue"], summary="The 28 parameters")
def list_parameters() -> list[ParameterInfo]:
    defaults = DEFAULT_PARAMS.to_dict()
    return [
        ParameterInfo(
            name=b["name"], low=b["low"], high=b["high"], scale=b["scale"], unit=b["unit"], default=defaults[b["name"]]
        )
        for b in bounds_table()
    ]


@router.get(
    "/leaderboard",
    response_model=list[LeaderboardEntry],
    tags=["catalogue"],
    summary="Succeeded jobs of every owner, best fitness first",
)
def leaderboard(
    svc: Service,
    trajectory: Annotated[str | None, Query(pattern=r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")] = None,
    tuner: Annotated[str | None, Query(pattern=r"^[a-z0-9][a-z0-9_.-]{0,63}$")] = None,
    limit: Annotated[int, Query(ge=1, le=200)] = 50,
) -> list[LeaderboardEntry]:
    return leaderboard_view(svc.store.leaderboard(trajectory=trajectory, tuner=tuner, limit=limit))


@router.get("/health", response_model=Health, tags=["health"], summary="Liveness, database and workers")
def health(svc: Service) -> Health:
    from quadmpc_env import __version__

    embedded = svc.pool.alive() if svc.pool is not None else 0
    try:
        svc.store.ping()
        counts = svc.store.counts()
        live = len(svc.store.live_workers(within=max(3 * svc.config.lease_seconds, 10.0)))
        database = "ok"
    except SQLAlchemyError as exc:
        counts, live, database = {}, 0, f"error: {type(exc).__name__}"
    expected = svc.config.workers if svc.pool is not None else 0
    ok = database == "ok" and embedded == expected
    return Health(
        status="ok" if ok else "degraded",
        version=__version__,
        database=database,
        workers=live,
        embedded_workers=embedded,
        jobs=counts,
    )


__all__ = ["physical_params", "router"]
