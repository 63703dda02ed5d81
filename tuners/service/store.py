"""The durable job store: submit, claim with a lease, checkpoint, finish; read jobs, history and events.

**Claims.** A worker claims a job with one conditional ``UPDATE ... WHERE id = :id AND (status = 'queued'
OR (status = 'running' AND lease_expires < :now))``; the update that matches one row wins. SQLite runs write
transactions one at a time (``BEGIN IMMEDIATE``) and PostgreSQL re-checks the condition on the row it
waited for, so two workers can never both claim a job. The claim writes a fresh random *lease id* and the
expiry ``now + lease_seconds``.

**Fencing.** Every later write of the worker (heartbeat, checkpoint, finish, release) carries the lease id in
its ``WHERE`` and changes nothing unless the lease id still matches and the job is still ``running``. A
worker that was paused past its lease, or whose job was cancelled, learns it from :class:`LeaseLost` and
stops; it cannot overwrite the work of the worker that claimed the job after it.

**Checkpoints.** :meth:`JobStore.checkpoint` writes the tuner and run state, the progress columns, the
history rows of the generations the batch completed, the batch's flight rows (one per evaluation) and a
``progress`` event in one transaction (the last one also sets the status ``succeeded`` and the result), so
the store never holds a generation or a flight without the state that follows it, or the reverse: a worker
killed mid-batch leaves neither, and the batch flown again on resume adds its rows once.
"""

from __future__ import annotations

import logging
import threading
import time
import uuid
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

from sqlalchemy import Connection, and_, func, or_, select, update
from sqlalchemy.exc import IntegrityError, ProgrammingError

from tuners.service import db
from tuners.service.errors import IdempotencyMismatch, JobConflict, LeaseLost, QuotaExceeded
from tuners.service.files import private_sqlite

log = logging.getLogger("quadmpc.service")

STATUSES: tuple[str, ...] = ("queued", "running", "succeeded", "failed", "cancelled")
TERMINAL: frozenset[str] = frozenset({"succeeded", "failed", "cancelled"})
ACTIVE: tuple[str, ...] = ("queued", "running")
#: Rows of the workers table older than this are removed when a worker registers.
STALE_WORKER_SECONDS = 3600.0


@dataclass(frozen=True)
class Lease:
    """A worker's hold on a job: ``lease_id`` fences every write made under it."""

    job_id: str
    lease_id: str
    worker_id: str
    attempt: int


def _now() -> float:
    return time.time()


def _row(r: Any) -> dict[str, Any]:
    return dict(r._mapping)


class JobStore:
    """Jobs, their history and events in a SQL database (see the module docstring).

    Args:
        url: SQLAlchemy URL (``sqlite:///path`` or ``postgresql+psycopg://...``).
        create: create missing tables.
    """

    def __init__(self, url: str, *, create: bool = True) -> None:
        self.url = url
        self._listeners: list[Callable[[str], None]] = []
        self._local = threading.local()  # the jobs whose events the current thread's transaction added
        private_sqlite(url)  # before the first connection creates the file with the process' umask
        self.engine = db.make_engine(url)
        if create:
            for attempt in range(3):  # concurrent first starts of several processes on PostgreSQL may race
                try:
                    db.create_schema(self.engine)
                    break
                except (IntegrityError, ProgrammingError):
                    if attempt == 2:
                        raise
                    time.sleep(0.2)

    def close(self) -> None:
        self.engine.dispose()

    # -- notifications -------------------------------------------------------------------------------------
    def add_listener(self, listener: Callable[[str], None]) -> None:
        """Call ``listener(job_id)`` after every commit of this store object that added events to the job.

        Listeners run on the committing thread (a worker's, or a request's); they must be quick and not raise
        (an exception is logged). Writes by other processes are not seen here: readers poll for those.
        """
        self._listeners.append(listener)

    @contextmanager
    def _write(self) -> Iterator[Connection]:
        """A write transaction; after its commit, the listeners hear of the jobs whose events it added."""
        touched: list[str] = []
        self._local.touched = touched
        try:
            with db.write_tx(self.engine) as conn:
                yield conn
        finally:
            self._local.touched = None
        for job_id in dict.fromkeys(touched):
            for listener in self._listeners:
                try:
                    listener(job_id)
                except Exception:
                    log.exception("job store listener failed")

    # -- submission and reads ------------------------------------------------------------------------------
    def create_job(
        self,
        *,
        owner: str,
        spec: Mapping[str, Any],
        request_hash: str,
        idempotency_key: str | None = None,
        name: str | None = None,
        max_active: int | None = None,
    ) -> tuple[dict[str, Any], bool]:
        """Insert a queued job, or return the one created earlier with the same idempotency key.

        Args:
            owner: the owner label of the submitting token.
            spec: ``tuner, options, seed, budget, trajectory, waypoints, duration`` (already validated).
            request_hash: digest of the request, to tell a retry from a reuse of the key for another job.
            idempotency_key: optional key; unique per owner.
            name: optional label.
            max_active: refuse when the owner already has this many queued or running jobs.

        Returns:
            ``(job row, created)``; ``created`` is False for a retry.

        Raises:
            IdempotencyMismatch: the key was used with another request. QuotaExceeded: too many active jobs.
        """
        for _attempt in range(2):
            try:
                return self._create(owner, spec, request_hash, idempotency_key, name, max_active)
            except IntegrityError:  # a concurrent request with the same key won the insert (PostgreSQL)
                continue
        existing = self._by_key(owner, idempotency_key) if idempotency_key else None
        if existing is None:
            raise RuntimeError("could not create the job")
        return self._replay(existing, request_hash), False

    def _by_key(self, owner: str, key: str) -> dict[str, Any] | None:
        with db.read_tx(self.engine) as conn:
            r = conn.execute(select(db.jobs).where(db.jobs.c.owner == owner, db.jobs.c.idempotency_key == key)).first()
        return None if r is None else _row(r)

    @staticmethod
    def _replay(existing: dict[str, Any], request_hash: str) -> dict[str, Any]:
        if existing["request_hash"] != request_hash:
            raise IdempotencyMismatch(
                "this idempotency_key was already used for a different job request; use a new key for a new job"
            )
        return existing

    def _create(
        self,
        owner: str,
        spec: Mapping[str, Any],
        request_hash: str,
        key: str | None,
        name: str | None,
        max_active: int | None,
    ) -> tuple[dict[str, Any], bool]:
        now = _now()
        with self._write() as conn:
            if key is not None:
                r = conn.execute(
                    select(db.jobs).where(db.jobs.c.owner == owner, db.jobs.c.idempotency_key == key)
                ).first()
                if r is not None:
                    return self._replay(_row(r), request_hash), False
            if max_active is not None:
                n = conn.execute(
                    select(func.count())
                    .select_from(db.jobs)
                    .where(db.jobs.c.owner == owner, db.jobs.c.status.in_(ACTIVE))
                ).scalar_one()
                if n >= max_active:
                    raise QuotaExceeded(f"you already have {n} queued or running jobs (the limit is {max_active})")
            job_id = uuid.uuid4().hex
            values = {
                "id": job_id,
                "owner": owner,
                "name": name,
                "idempotency_key": key,
                "request_hash": request_hash,
                "status": "queued",
                "tuner": spec["tuner"],
                "options": dict(spec["options"]),
                "seed": int(spec["seed"]),
                "budget": int(spec["budget"]),
                "trajectory": spec["trajectory"],
                "waypoints": spec.get("waypoints"),
                "duration": spec.get("duration"),
                "scenario": spec.get("scenario"),
                "evaluations": 0,
                "generations": 0,
                "batches": 0,
                "wall_time": 0.0,
                "attempts": 0,
                "created_at": now,
                "updated_at": now,
            }
            conn.execute(db.jobs.insert().values(**values))
            self._event(conn, job_id, "created", {"status": "queued"}, now)
            r = conn.execute(select(db.jobs).where(db.jobs.c.id == job_id)).one()
            return _row(r), True

    def get_job(self, job_id: str, owner: str | None = None) -> dict[str, Any] | None:
        """The job row, or None (also when it belongs to another owner)."""
        q = select(db.jobs).where(db.jobs.c.id == job_id)
        if owner is not None:
            q = q.where(db.jobs.c.owner == owner)
        with db.read_tx(self.engine) as conn:
            r = conn.execute(q).first()
        return None if r is None else _row(r)

    def list_jobs(
        self, owner: str, *, status: str | None = None, limit: int = 50, before: float | None = None
    ) -> list[dict[str, Any]]:
        """The owner's jobs, newest first (``before``: only jobs created earlier, for paging)."""
        q = select(db.jobs).where(db.jobs.c.owner == owner)
        if status is not None:
            q = q.where(db.jobs.c.status == status)
        if before is not None:
            q = q.where(db.jobs.c.created_at < before)
        q = q.order_by(db.jobs.c.created_at.desc(), db.jobs.c.id.desc()).limit(limit)
        with db.read_tx(self.engine) as conn:
            return [_row(r) for r in conn.execute(q)]

    def history(self, job_id: str, *, after: int = -1, limit: int = 10_000) -> list[dict[str, Any]]:
        """The job's per-generation records with ``generation > after``, in order."""
        q = (
            select(db.history.c.record)
            .where(db.history.c.job_id == job_id, db.history.c.generation > after)
            .order_by(db.history.c.generation)
            .limit(limit)
        )
        with db.read_tx(self.engine) as conn:
            return [dict(r.record) for r in conn.execute(q)]

    def flights(
        self, job_id: str, *, after: int = -1, before: int | None = None, limit: int = 500
    ) -> list[dict[str, Any]]:
        """The job's flight records (column -> value) with ``after < evaluation < before``, in evaluation order.

        One page of at most ``limit`` rows (keyset paging: pass the last row's ``evaluation`` as ``after``).
        """
        q = select(db.flights.c.record).where(db.flights.c.job_id == job_id, db.flights.c.evaluation > after)
        if before is not None:
            q = q.where(db.flights.c.evaluation < before)
        q = q.order_by(db.flights.c.evaluation).limit(limit)
        with db.read_tx(self.engine) as conn:
            return [dict(r.record) for r in conn.execute(q)]

    def flight_count(self, job_id: str) -> int:
        """How many flight rows the job has."""
        q = select(func.count()).select_from(db.flights).where(db.flights.c.job_id == job_id)
        with db.read_tx(self.engine) as conn:
            return int(conn.execute(q).scalar_one())

    def events(self, job_id: str, *, after: int = 0, limit: int = 500) -> list[dict[str, Any]]:
        """The job's events with ``id > after``, oldest first."""
        q = (
            select(db.events)
            .where(db.events.c.job_id == job_id, db.events.c.id > after)
            .order_by(db.events.c.id)
            .limit(limit)
        )
        with db.read_tx(self.engine) as conn:
            return [_row(r) for r in conn.execute(q)]

    def events_since(self, cursors: Mapping[str, int], *, limit: int = 500) -> list[dict[str, Any]]:
        """The events of several jobs at once, each after its own cursor (``{job_id: last id}``), by id.

        One query per 100 jobs (each at most ``limit`` events): what :class:`~tuners.service.events.EventHub`
        reads for all its streams. A job's events are in id order; fewer than ``limit`` in all means none is
        left out.
        """
        items = list(cursors.items())
        out: list[dict[str, Any]] = []
        with db.read_tx(self.engine) as conn:
            for start in range(0, len(items), 100):
                cond = or_(
                    *(and_(db.events.c.job_id == j, db.events.c.id > int(c)) for j, c in items[start : start + 100])
                )
                q = select(db.events).where(cond).order_by(db.events.c.id).limit(limit)
                out.extend(_row(r) for r in conn.execute(q))
        out.sort(key=lambda e: int(e["id"]))
        return out

    def leaderboard(
        self, *, trajectory: str | None = None, tuner: str | None = None, limit: int = 50
    ) -> list[dict[str, Any]]:
        """Succeeded jobs, best fitness first (ties: the earlier job)."""
        q = select(db.jobs).where(db.jobs.c.status == "succeeded", db.jobs.c.best_fitness.is_not(None))
        if trajectory is not None:
            q = q.where(db.jobs.c.trajectory == trajectory)
        if tuner is not None:
            q = q.where(db.jobs.c.tuner == tuner)
        q = q.order_by(db.jobs.c.best_fitness, db.jobs.c.finished_at, db.jobs.c.id).limit(limit)
        with db.read_tx(self.engine) as conn:
            return [_row(r) for r in conn.execute(q)]

    def counts(self) -> dict[str, int]:
        """Number of jobs per status (every status present)."""
        q = select(db.jobs.c.status, func.count()).group_by(db.jobs.c.status)
        with db.read_tx(self.engine) as conn:
            found = {str(s): int(n) for s, n in conn.execute(q)}
        return {s: found.get(s, 0) for s in STATUSES}

    def ping(self) -> None:
        """A trivial query (raises when the database is unreachable)."""
        with db.read_tx(self.engine) as conn:
            conn.execute(select(1)).scalar_one()

    # -- owner's changes ---------------------------------------------------------------------------------
    def cancel(self, job_id: str, owner: str) -> dict[str, Any] | None:
        """Cancel a queued or running job at once (a running job's worker is fenced out at its next write).

        Returns:
            The updated row, or None when there is no such job of this owner.

        Raises:
            JobConflict: the job has already finished.
        """
        now = _now()
        with self._write() as conn:
            r = conn.execute(select(db.jobs).where(db.jobs.c.id == job_id, db.jobs.c.owner == owner)).first()
            if r is None:
                return None
            if r.status in TERMINAL:
                raise JobConflict(f"job {job_id} has already finished ({r.status}); nothing to cancel")
            conn.execute(
                update(db.jobs)
                .where(db.jobs.c.id == job_id, db.jobs.c.status == r.status)
                .values(
                    status="cancelled",
                    finished_at=now,
                    updated_at=now,
                    lease_owner=None,
                    lease_id=None,
                    lease_expires=None,
                )
            )
            self._event(conn, job_id, "cancelled", {"status": "cancelled", "evaluations": r.evaluations}, now)
            return _row(conn.execute(select(db.jobs).where(db.jobs.c.id == job_id)).one())

    # -- worker side -------------------------------------------------------------------------------------
    def claim(
        self, worker_id: str, lease_seconds: float, *, max_attempts: int = 20
    ) -> tuple[Lease, dict[str, Any]] | None:
        """Claim the oldest queued job, or a running one whose lease has expired.

        Returns:
            ``(lease, job row)``, or None when nothing is claimable. A job claimed more than ``max_attempts``
            times is failed instead of returned.
        """
        claimable = or_(
            db.jobs.c.status == "queued", and_(db.jobs.c.status == "running", db.jobs.c.lease_expires < _now())
        )
        with db.read_tx(self.engine) as conn:
            ids = [
                r.id
                for r in conn.execute(
                    select(db.jobs.c.id).where(claimable).order_by(db.jobs.c.created_at, db.jobs.c.id).limit(8)
                )
            ]
        for job_id in ids:
            with self._write() as conn:
                now = _now()
                lease_id = uuid.uuid4().hex
                res = conn.execute(
                    update(db.jobs)
                    .where(
                        db.jobs.c.id == job_id,
                        or_(
                            db.jobs.c.status == "queued",
                            and_(db.jobs.c.status == "running", db.jobs.c.lease_expires < now),
                        ),
                    )
                    .values(
                        status="running",
                        lease_owner=worker_id,
                        lease_id=lease_id,
                        lease_expires=now + lease_seconds,
                        attempts=db.jobs.c.attempts + 1,
                        started_at=func.coalesce(db.jobs.c.started_at, now),
                        updated_at=now,
                    )
                )
                if res.rowcount != 1:
                    continue  # another worker was faster
                row = _row(conn.execute(select(db.jobs).where(db.jobs.c.id == job_id)).one())
                if row["attempts"] > max_attempts:
                    msg = f"given up after {max_attempts} claims: its workers kept dying or losing the lease"
                    conn.execute(
                        update(db.jobs)
                        .where(db.jobs.c.id == job_id)
                        .values(status="failed", error=msg, finished_at=now, lease_owner=None, lease_id=None)
                    )
                    self._event(conn, job_id, "failed", {"status": "failed", "error": msg}, now)
                    continue
                self._event(
                    conn,
                    job_id,
                    "claimed",
                    {
                        "status": "running",
                        "worker": worker_id,
                        "attempt": row["attempts"],
                        "evaluations": row["evaluations"],
                    },
                    now,
                )
                return Lease(job_id, lease_id, worker_id, int(row["attempts"])), row
        return None

    def _fenced(self, lease: Lease) -> Any:
        return and_(db.jobs.c.id == lease.job_id, db.jobs.c.lease_id == lease.lease_id, db.jobs.c.status == "running")

    def heartbeat(self, lease: Lease, lease_seconds: float) -> bool:
        """Extend the lease; False when it is lost (the caller must stop)."""
        now = _now()
        with self._write() as conn:
            res = conn.execute(update(db.jobs).where(self._fenced(lease)).values(lease_expires=now + lease_seconds))
            return bool(res.rowcount == 1)

    def checkpoint(
        self,
        lease: Lease,
        lease_seconds: float,
        *,
        checkpoint: Mapping[str, Any],
        progress: Mapping[str, Any],
        new_history: Sequence[Mapping[str, Any]],
        new_flights: Sequence[Mapping[str, Any]] = (),
        result: Mapping[str, Any] | None = None,
        error: str | None = None,
    ) -> None:
        """Write one told batch: state, progress columns, completed generations, its flights, an event (see the
        module docs).

        Args:
            lease: the worker's lease (fences the write).
            lease_seconds: the lease is renewed by the same write.
            checkpoint: the resumable state (tuner + run).
            progress: ``evaluations, generations, batches, best_fitness, best_vector, wall_time``.
            new_history: records of the generations this batch completed.
            new_flights: the batch's flight records (column -> value, with ``evaluation`` and ``generation``).
            result: the final result; given for the last batch, which also marks the job ``succeeded``.
            error: the job ends ``failed`` with this message, with this batch written all the same.

        Raises:
            LeaseLost: the lease is no longer this worker's (nothing was written).
        """
        now = _now()
        values: dict[str, Any] = {
            "checkpoint": dict(checkpoint),
            "evaluations": int(progress["evaluations"]),
            "generations": int(progress["generations"]),
            "batches": int(progress["batches"]),
            "best_fitness": progress["best_fitness"],
            "best_vector": progress["best_vector"],
            "wall_time": float(progress["wall_time"]),
            "updated_at": now,
            "lease_expires": now + lease_seconds,
        }
        final = "failed" if error is not None else "succeeded" if result is not None else None
        if final is not None:
            values.update(
                status=final,
                result=None if result is None else dict(result),
                error=None if error is None else error[:4000],
                finished_at=now,
                lease_owner=None,
                lease_id=None,
                lease_expires=None,
            )
        with self._write() as conn:
            res = conn.execute(update(db.jobs).where(self._fenced(lease)).values(**values))
            if res.rowcount != 1:
                raise LeaseLost(f"job {lease.job_id}: lease {lease.lease_id} is no longer held")
            for rec in new_history:
                conn.execute(
                    db.history.insert().values(
                        job_id=lease.job_id,
                        generation=int(rec["generation"]),
                        evaluations=int(rec["evaluations"]),
                        best_fitness=rec.get("best_fitness"),
                        record=dict(rec),
                        created_at=now,
                    )
                )
            if new_flights:
                conn.execute(
                    db.flights.insert(),
                    [
                        {
                            "job_id": lease.job_id,
                            "evaluation": int(f["evaluation"]),
                            "generation": int(f["generation"]),
                            "fitness": f.get("fitness"),
                            "record": dict(f),
                        }
                        for f in new_flights
                    ],
                )
            data = {
                k: progress[k] for k in ("evaluations", "budget", "generations", "batches", "best_fitness", "wall_time")
            }
            data["failure_count"] = int(progress.get("failure_count", 0))
            data["history"] = [dict(r) for r in new_history]
            self._event(conn, lease.job_id, "progress", data, now)
            if error is not None:
                self._event(conn, lease.job_id, "failed", {"status": "failed", **data, "error": error[:4000]}, now)
            elif result is not None:
                self._event(conn, lease.job_id, "succeeded", {"status": "succeeded", **data}, now)

    def fail(self, lease: Lease, error: str) -> bool:
        """Mark the job failed with ``error`` (fenced); False when the lease was already lost."""
        now = _now()
        with self._write() as conn:
            res = conn.execute(
                update(db.jobs)
                .where(self._fenced(lease))
                .values(
                    status="failed",
                    error=error[:4000],
                    finished_at=now,
                    updated_at=now,
                    lease_owner=None,
                    lease_id=None,
                    lease_expires=None,
                )
            )
            if res.rowcount != 1:
                return False
            self._event(conn, lease.job_id, "failed", {"status": "failed", "error": error[:4000]}, now)
            return True

    def release(self, lease: Lease) -> bool:
        """Give the job back (status ``queued``, checkpoint kept) so that any worker resumes it at once."""
        now = _now()
        with self._write() as conn:
            res = conn.execute(
                update(db.jobs)
                .where(self._fenced(lease))
                .values(status="queued", updated_at=now, lease_owner=None, lease_id=None, lease_expires=None)
            )
            if res.rowcount != 1:
                return False
            self._event(conn, lease.job_id, "requeued", {"status": "queued"}, now)
            return True

    # -- workers table -----------------------------------------------------------------------------------
    def register_worker(self, worker_id: str, *, host: str, pid: int, kind: str) -> None:
        """Add a worker to the workers table (and drop the rows of workers silent for over an hour)."""
        now = _now()
        with self._write() as conn:
            conn.execute(
                db.workers.delete().where(
                    or_(db.workers.c.id == worker_id, db.workers.c.heartbeat_at < now - STALE_WORKER_SECONDS)
                )
            )
            conn.execute(
                db.workers.insert().values(
                    id=worker_id, host=host, pid=pid, kind=kind, started_at=now, heartbeat_at=now
                )
            )

    def worker_heartbeat(self, worker_id: str, job_id: str | None) -> None:
        with self._write() as conn:
            conn.execute(
                update(db.workers).where(db.workers.c.id == worker_id).values(heartbeat_at=_now(), job_id=job_id)
            )

    def remove_worker(self, worker_id: str) -> None:
        with self._write() as conn:
            conn.execute(db.workers.delete().where(db.workers.c.id == worker_id))

    def live_workers(self, within: float) -> list[dict[str, Any]]:
        """Workers that sent a heartbeat in the last ``within`` seconds (a read: ``/v1/health`` takes no lock)."""
        cutoff = _now() - within
        with db.read_tx(self.engine) as conn:
            return [_row(r) for r in conn.execute(select(db.workers).where(db.workers.c.heartbeat_at >= cutoff))]

    # -- helpers -------------------------------------------------------------------------------------------
    def _event(self, conn: Connection, job_id: str, kind: str, data: Mapping[str, Any], now: float) -> None:
        conn.execute(db.events.insert().values(job_id=job_id, kind=kind, data=dict(data), created_at=now))
        touched = getattr(self._local, "touched", None)
        if touched is not None:
            touched.append(job_id)


__all__ = ["ACTIVE", "STATUSES", "TERMINAL", "JobStore", "Lease"]
