"""The store's tables and engine (SQLAlchemy Core; SQLite in WAL mode by default, PostgreSQL for sharing).

Tables:

* ``jobs``: one row per job: what was asked (tuner, options, seed, budget, trajectory or waypoints, flight
  duration), where it stands (status, evaluations, generations, best fitness and vector), the latest
  checkpoint (tuner state + run state, the layout of :mod:`tuners.run`'s checkpoint files), the final
  result, and the lease (owner, fencing id, expiry) of the worker that runs it.
* ``history``: one row per completed generation of a job (primary key ``(job_id, generation)``), written in
  the same transaction as the checkpoint that completed it.
* ``flights``: one row per evaluation of a job (primary key ``(job_id, evaluation)``): its generation, fitness
  and the row of the per-flight log (``tuners._io.EvaluationRows``' columns -> values: normalized vector,
  physical parameters, fitness, error, metrics, wall time), written in the same transaction as the checkpoint
  that covers it, so the store holds exactly one row per evaluation the checkpoint counts. Created in stores
  made by earlier versions at their next start (a missing table); their jobs have rows from then on.
* ``events``: an append-only log per job (created, claimed, progress, finished, ...) that the event stream
  replays; its autoincrement id is the SSE event id.
* ``workers``: the workers that are alive (heartbeats), for ``/v1/health``.
* ``meta``: the schema version.

Times are float seconds since the epoch (UTC), written by the process that makes the change; workers on
several machines need clocks in step to well within a lease (NTP does that).
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from sqlalchemy import (
    JSON,
    BigInteger,
    Column,
    Connection,
    Engine,
    Float,
    ForeignKey,
    Index,
    Integer,
    MetaData,
    String,
    Table,
    Text,
    UniqueConstraint,
    create_engine,
    event,
)
from sqlalchemy.engine import make_url
from sqlalchemy.exc import ArgumentError
from sqlalchemy.pool import ConnectionPoolEntry

from tuners.errors import BackendUnavailable, InvalidOption

SCHEMA_VERSION = 2
#: Columns added since a schema version: ``version -> [(table, column, SQL type)]``; a store of an earlier
#: version gets them on start (``create_schema``), its rows keeping NULL (the ideal conditions).
MIGRATIONS: dict[int, list[tuple[str, str, str]]] = {2: [("jobs", "scenario", "JSON")]}
#: What to install for a ``postgresql+psycopg://`` store (psycopg is in the ``postgres`` extra, not ``service``).
POSTGRES_HINT = "pip install 'quadmpc[postgres]'"

metadata = MetaData()

jobs = Table(
    "jobs",
    metadata,
    Column("id", String(32), primary_key=True),
    Column("owner", String(64), nullable=False),
    Column("name", String(80)),
    Column("idempotency_key", String(128)),
    Column("request_hash", String(64), nullable=False),
    Column("status", String(16), nullable=False),
    Column("tuner", String(64), nullable=False),
    Column("options", JSON, nullable=False),
    Column("seed", BigInteger, nullable=False),
    Column("budget", Integer, nullable=False),
    Column("trajectory", String(64), nullable=False),
    Column("waypoints", JSON),
    Column("duration", Float),
    Column("scenario", JSON),
    Column("evaluations", Integer, nullable=False, default=0),
    Column("generations", Integer, nullable=False, default=0),
    Column("batches", Integer, nullable=False, default=0),
    Column("best_fitness", Float),
    Column("best_vector", JSON),
    Column("wall_time", Float, nullable=False, default=0.0),
    Column("checkpoint", JSON),
    Column("result", JSON),
    Column("error", Text),
    Column("attempts", Integer, nullable=False, default=0),
    Column("lease_owner", String(128)),
    Column("lease_id", String(32)),
    Column("lease_expires", Float),
    Column("created_at", Float, nullable=False),
    Column("started_at", Float),
    Column("finished_at", Float),
    Column("updated_at", Float, nullable=False),
    UniqueConstraint("owner", "idempotency_key", name="uq_jobs_owner_idempotency_key"),
    Index("ix_jobs_status_created", "status", "created_at"),
    Index("ix_jobs_owner_created", "owner", "created_at"),
)

history = Table(
    "history",
    metadata,
    Column("job_id", String(32), ForeignKey("jobs.id", ondelete="CASCADE"), primary_key=True),
    Column("generation", Integer, primary_key=True),
    Column("evaluations", Integer, nullable=False),
    Column("best_fitness", Float),
    Column("record", JSON, nullable=False),
    Column("created_at", Float, nullable=False),
)

flights = Table(
    "flights",
    metadata,
    Column("job_id", String(32), ForeignKey("jobs.id", ondelete="CASCADE"), primary_key=True),
    Column("evaluation", Integer, primary_key=True),
    Column("generation", Integer, nullable=False),
    Column("fitness", Float),
    Column("record", JSON, nullable=False),
)

events = Table(
    "events",
    metadata,
    Column("id", BigInteger().with_variant(Integer, "sqlite"), primary_key=True, autoincrement=True),
    Column("job_id", String(32), ForeignKey("jobs.id", ondelete="CASCADE"), nullable=False),
    Column("kind", String(16), nullable=False),
    Column("data", JSON, nullable=False),
    Column("created_at", Float, nullable=False),
    Index("ix_events_job_id", "job_id", "id"),
)

workers = Table(
    "workers",
    metadata,
    Column("id", String(128), primary_key=True),
    Column("host", String(255), nullable=False),
    Column("pid", Integer, nullable=False),
    Column("kind", String(16), nullable=False),
    Column("started_at", Float, nullable=False),
    Column("heartbeat_at", Float, nullable=False),
    Column("job_id", String(32)),
)

meta = Table(
    "meta",
    metadata,
    Column("key", String(64), primary_key=True),
    Column("value", String(255), nullable=False),
)


def _dumps(obj: Any) -> str:
    # NaN and inf are not JSON (PostgreSQL refuses them); the service never stores them on purpose.
    return json.dumps(obj, allow_nan=False, separators=(",", ":"))


def is_sqlite(url: str) -> bool:
    return make_url(url).get_backend_name() == "sqlite"


def make_engine(url: str) -> Engine:
    """An engine for ``url``; SQLite gets WAL, ``synchronous=FULL``, foreign keys and a 30 s busy timeout.

    SQLite's transactions are begun by hand (``BEGIN``, or ``BEGIN IMMEDIATE`` for connections marked with
    the execution option ``write=True``), so that a write transaction takes the database's write lock at
    its start and never fails half-way on a lock upgrade; PostgreSQL needs nothing of the sort.

    Raises:
        InvalidOption: ``url`` is not a database URL SQLAlchemy knows.
        BackendUnavailable: the URL's driver is not installed (for PostgreSQL: the ``postgres`` extra).
    """
    try:
        parsed = make_url(url)
    except ArgumentError:
        raise InvalidOption(
            "the database URL could not be parsed (expected e.g. postgresql+psycopg://user:pass@host/db)"
        ) from None
    try:
        if parsed.get_backend_name() == "sqlite":
            return _sqlite_engine(url)
        return create_engine(url, json_serializer=_dumps, pool_pre_ping=True, pool_size=8, max_overflow=16)
    except ImportError as exc:  # the URL names a driver that is not installed
        backend, driver = parsed.get_backend_name(), parsed.get_driver_name()
        if backend == "postgresql":
            hint = POSTGRES_HINT if driver == "psycopg" else f"use a postgresql+psycopg:// URL and {POSTGRES_HINT}"
        else:
            hint = f"install the {driver!r} driver of {backend!r}"
        raise BackendUnavailable(f"the {backend} job store needs its driver ({exc}): {hint}") from None
    except ArgumentError as exc:  # e.g. an unknown dialect
        safe = parsed.render_as_string(hide_password=True)
        raise InvalidOption(f"database URL {safe!r}: {exc}") from None


def _sqlite_engine(url: str) -> Engine:
    engine = create_engine(
        url,
        connect_args={"check_same_thread": False, "timeout": 30.0},
        json_serializer=_dumps,
        pool_size=8,
        max_overflow=16,
    )

    @event.listens_for(engine, "connect")
    def _on_connect(dbapi_conn: Any, _record: ConnectionPoolEntry) -> None:
        dbapi_conn.isolation_level = None  # no implicit BEGIN from the driver: see "begin" below
        cur = dbapi_conn.cursor()
        try:
            cur.execute("PRAGMA journal_mode=WAL")
            cur.execute("PRAGMA synchronous=FULL")
            cur.execute("PRAGMA foreign_keys=ON")
            cur.execute("PRAGMA busy_timeout=30000")
        finally:
            cur.close()

    @event.listens_for(engine, "begin")
    def _on_begin(conn: Connection) -> None:
        conn.exec_driver_sql("BEGIN IMMEDIATE" if conn.get_execution_options().get("write") else "BEGIN")

    return engine


@contextmanager
def write_tx(engine: Engine) -> Iterator[Connection]:
    """A connection inside a write transaction (committed on success, rolled back on error)."""
    with engine.connect() as conn:
        conn.execution_options(write=True)
        with conn.begin():
            yield conn


@contextmanager
def read_tx(engine: Engine) -> Iterator[Connection]:
    """A connection inside a read transaction (one consistent snapshot)."""
    with engine.connect() as conn, conn.begin():
        yield conn


def create_schema(engine: Engine) -> None:
    """Create missing tables and record the schema version (safe to call from several processes)."""
    with write_tx(engine) as conn:
        metadata.create_all(conn, checkfirst=True)
        row = conn.execute(meta.select().where(meta.c.key == "schema_version")).first()
        if row is None:
            conn.execute(meta.insert().values(key="schema_version", value=str(SCHEMA_VERSION)))
        elif row.value != str(SCHEMA_VERSION):
            version = int(row.value) if row.value.isdigit() else -1
            if not 1 <= version < SCHEMA_VERSION:
                raise RuntimeError(f"the store has schema version {row.value}, this quadmpc expects {SCHEMA_VERSION}")
            for v in range(version + 1, SCHEMA_VERSION + 1):
                for table, column, sql_type in MIGRATIONS.get(v, []):
                    conn.exec_driver_sql(f"ALTER TABLE {table} ADD COLUMN {column} {sql_type}")
            conn.execute(meta.update().where(meta.c.key == "schema_version").values(value=str(SCHEMA_VERSION)))


__all__ = [
    "POSTGRES_HINT",
    "SCHEMA_VERSION",
    "create_schema",
    "events",
    "flights",
    "history",
    "is_sqlite",
    "jobs",
    "make_engine",
    "meta",
    "metadata",
    "read_tx",
    "workers",
    "write_tx",
]
