"""Job rows -> API bodies (times as ISO 8601, the best candidate by name in physical units, rate and ETA)."""

from __future__ import annotations

import datetime as dt
import math
from collections.abc import Mapping, Sequence
from typing import Any

from quadmpc_env.params import N_PARAMS, decode
from tuners.service.schemas import FailureOut, JobOut, LeaderboardEntry, ScenarioBody, Waypoints, finite_or_none


def iso(t: float | None) -> str | None:
    """Epoch seconds -> ``2026-01-02T03:04:05.678Z`` (None stays None)."""
    if t is None:
        return None
    return dt.datetime.fromtimestamp(float(t), tz=dt.UTC).isoformat(timespec="milliseconds").replace("+00:00", "Z")


def best_params(vector: Any) -> dict[str, float | int] | None:
    if not isinstance(vector, list) or len(vector) != N_PARAMS:
        return None
    return decode(vector).to_dict()


def job_view(row: Mapping[str, Any]) -> JobOut:
    """The API view of a job row."""
    evaluations = int(row["evaluations"])
    budget = int(row["budget"])
    wall = float(row["wall_time"] or 0.0)
    rate = evaluations / wall if wall > 0 and evaluations > 0 else None
    status = str(row["status"])
    eta: float | None
    if status in ("succeeded", "failed", "cancelled"):
        eta = 0.0
    elif rate:
        eta = max(0.0, (budget - evaluations) / rate)
    else:
        eta = None
    vector = row.get("best_vector")
    failure_count, first_failure = failures_of(row)
    return JobOut(
        id=str(row["id"]),
        name=row.get("name"),
        status=status,  # type: ignore[arg-type]
        tuner=str(row["tuner"]),
        trajectory=str(row["trajectory"]),
        waypoints=None if row.get("waypoints") is None else Waypoints.model_validate(row["waypoints"]),
        duration=row.get("duration"),
        scenario=None if row.get("scenario") is None else ScenarioBody.model_validate(row["scenario"]),
        budget=budget,
        seed=int(row["seed"]),
        options=dict(row.get("options") or {}),
        evaluations=evaluations,
        generations=int(row["generations"]),
        progress=min(1.0, evaluations / budget) if budget else 0.0,
        best_fitness=finite_or_none(row.get("best_fitness")),
        best_params=best_params(vector),
        best_vector=[float(v) for v in vector] if isinstance(vector, list) else None,
        created_at=iso(row["created_at"]) or "",
        started_at=iso(row.get("started_at")),
        finished_at=iso(row.get("finished_at")),
        updated_at=iso(row["updated_at"]) or "",
        wall_time=wall,
        rate=rate,
        eta_seconds=eta if eta is None or math.isfinite(eta) else None,
        attempts=int(row["attempts"]),
        error=row.get("error"),
        failure_count=failure_count,
        first_failure=first_failure,
    )


def failures_of(row: Mapping[str, Any]) -> tuple[int, FailureOut | None]:
    """``(evaluations that raised, the first of them)`` from the job's checkpoint (its run state)."""
    checkpoint = row.get("checkpoint")
    run = checkpoint.get("run") if isinstance(checkpoint, Mapping) else None
    if not isinstance(run, Mapping):
        return 0, None
    failures = run.get("failures") or []
    first = failures[0] if failures and isinstance(failures[0], Mapping) else None
    out = None if first is None else FailureOut(evaluation=int(first["evaluation"]), error=str(first["error"]))
    return int(run.get("failure_count") or 0), out


def leaderboard_view(rows: Sequence[Mapping[str, Any]]) -> list[LeaderboardEntry]:
    return [
        LeaderboardEntry(
            rank=i + 1,
            job_id=str(r["id"]),
            owner=str(r["owner"]),
            tuner=str(r["tuner"]),
            trajectory=str(r["trajectory"]),
            duration=r.get("duration"),
            budget=int(r["budget"]),
            seed=int(r["seed"]),
            evaluations=int(r["evaluations"]),
            best_fitness=float(r["best_fitness"]),
            finished_at=iso(r.get("finished_at")),
        )
        for i, r in enumerate(rows)
    ]


__all__ = ["best_params", "failures_of", "iso", "job_view", "leaderboard_view"]
