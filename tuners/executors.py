"""Executors: where a batch of candidates is evaluated (this process, local processes, or a Ray cluster).

Every executor splits a batch into contiguous chunks, evaluates each chunk as one task with
:func:`tuners.objective.evaluate`, and concatenates the results in order, so the fitness values do not depend
on the executor (the flight engine is deterministic and bit-identical with or without threads). A task that
raises (or whose worker dies) is retried up to ``retries`` times; after that the batch fails with
:class:`~tuners.errors.EvaluationError`. Flights that raise inside a task are not task failures: the
:class:`~tuners.objective.FlightObjective` records them with a penalty.

* :class:`SerialExecutor`: in this process. With a ``FlightObjective`` the batch still uses every core
  through numba's threads (``fly_batch(parallel=True)``); usually the fastest choice on one machine.
* :class:`ProcessExecutor`: a pool of local worker processes (default: one per core), one chunk per process
  per batch. Workers run ``objective.for_worker()`` (flights one at a time, no numba threads) so that the
  cores are not oversubscribed. For objectives that are not internally parallel.
* :class:`RayExecutor`: Ray tasks, one per chunk, on a local Ray instance or a cluster (``address=``).
  Requires the ``ray`` extra (``pip install 'quadmpc[ray]'``); ``quadmpc`` must be importable on every node.
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing
import os
from abc import ABC, abstractmethod
from collections import Counter
from collections.abc import Callable, Sequence
from types import TracebackType
from typing import Any, ClassVar, Self

import numpy as np

from quadmpc_env._compile_helper import ENV as COMPILE_HELPER_ENV
from quadmpc_env._types import FloatArray
from tuners._checks import check_int
from tuners.errors import BackendUnavailable, EvaluationError, InvalidOption, unknown_name
from tuners.objective import Evaluation, Objective, evaluate, worker_view

_THREAD_VARS = ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")


def split_batch(n: int, parts: int) -> list[slice]:
    """``parts`` contiguous slices covering ``range(n)``, sizes differing by at most one (no empty slice)."""
    parts = max(1, min(parts, n))
    base, extra = divmod(n, parts)
    out, start = [], 0
    for i in range(parts):
        stop = start + base + (1 if i < extra else 0)
        out.append(slice(start, stop))
        start = stop
    return out


def run_chunk(objective: Objective, X: FloatArray) -> Evaluation:
    """One task: evaluate a chunk in a worker (with the objective's worker view)."""
    return evaluate(worker_view(objective), X)


def run_chunk_on_node(objective: Objective, X: FloatArray) -> tuple[str, Evaluation]:
    """One Ray task: :func:`run_chunk`, and the id of the Ray node it ran on."""
    import ray

    os.environ[COMPILE_HELPER_ENV] = "0"  # a Ray worker shares its node's cores with the others: compile on one
    return str(ray.get_runtime_context().get_node_id()), run_chunk(objective, X)


def _init_worker() -> None:
    """Worker initializer: one thread per process for numba and BLAS (the pool supplies the parallelism)."""
    for var in _THREAD_VARS:
        os.environ[var] = "1"
    import sys

    if "numba" in sys.modules:  # already imported by unpickling the initializer's package: limit it now
        import numba

        numba.set_num_threads(1)


class Executor(ABC):
    """Evaluates batches; use as a context manager (or call :meth:`close`) to release workers.

    Args:
        retries: how many times a failed task is retried (>= 0). Default 2.
    """

    name: ClassVar[str] = ""

    def __init__(self, *, retries: int = 2) -> None:
        self.retries = check_int("retries", retries, 0)

    @abstractmethod
    def evaluate(self, objective: Objective, X: FloatArray) -> Evaluation:
        """Evaluate the rows of ``X`` (``(n, dim)``) and return them in order."""

    def close(self) -> None:
        """Release workers (idempotent)."""
        return None

    def describe(self) -> dict[str, Any]:
        return {"executor": self.name, "retries": self.retries}

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    def _fail(self, attempts: int, exc: BaseException) -> EvaluationError:
        return EvaluationError(
            f"{self.name} executor: an evaluation task failed {attempts} time(s) "
            f"(retries={self.retries}); last error: {type(exc).__name__}: {exc}"
        )


class SerialExecutor(Executor):
    """Evaluate in this process, the whole batch as one task."""

    name = "serial"

    def evaluate(self, objective: Objective, X: FloatArray) -> Evaluation:
        for attempt in range(self.retries + 1):
            try:
                return evaluate(objective, X)
            except Exception as exc:
                if attempt == self.retries:
                    raise self._fail(attempt + 1, exc) from exc
        raise AssertionError("unreachable")  # pragma: no cover


class ProcessExecutor(Executor):
    """A pool of local worker processes; each batch is split into one chunk per worker.

    Args:
        workers: number of processes (>= 1); default ``os.cpu_count()``.
        chunk_size: flights per task instead of one chunk per worker (>= 1).
        retries: task retries (a dead worker's pool is rebuilt before retrying).
        start_method: multiprocessing start method; default ``"spawn"`` (``fork`` is unsafe after numba's
            threading layer has started in the parent).

    The pool starts on the first batch and lives until :meth:`close`.
    """

    name = "process"

    def __init__(
        self,
        workers: int | None = None,
        *,
        chunk_size: int | None = None,
        retries: int = 2,
        start_method: str = "spawn",
    ) -> None:
        super().__init__(retries=retries)
        self.workers = check_int("workers", (os.cpu_count() or 1) if workers is None else workers, 1)
        self.chunk_size = None if chunk_size is None else check_int("chunk_size", chunk_size, 1)
        if start_method not in multiprocessing.get_all_start_methods():
            raise InvalidOption(
                f"start_method={start_method!r}: expected one of {multiprocessing.get_all_start_methods()}"
            )
        self.start_method = start_method
        self._pool: cf.ProcessPoolExecutor | None = None

    def _get_pool(self) -> cf.ProcessPoolExecutor:
        if self._pool is None:
            self._pool = cf.ProcessPoolExecutor(
                max_workers=self.workers,
                mp_context=multiprocessing.get_context(self.start_method),
                initializer=_init_worker,
            )
        return self._pool

    def _chunks(self, n: int) -> list[slice]:
        if self.chunk_size is not None:
            return split_batch(n, -(-n // self.chunk_size))
        return split_batch(n, self.workers)

    def evaluate(self, objective: Objective, X: FloatArray) -> Evaluation:
        chunks = self._chunks(len(X))
        results: list[Evaluation | None] = [None] * len(chunks)
        todo = list(range(len(chunks)))
        attempts = 0
        while todo:
            attempts += 1
            pool = self._get_pool()
            futures = {i: pool.submit(run_chunk, objective, X[chunks[i]]) for i in todo}
            failed: list[int] = []
            last: BaseException | None = None
            for i, fut in futures.items():
                try:
                    results[i] = fut.result()
                except cf.process.BrokenProcessPool as exc:
                    failed.append(i)
                    last = exc
                except Exception as exc:
                    failed.append(i)
                    last = exc
            if failed and last is not None:
                if isinstance(last, cf.process.BrokenProcessPool):
                    self._shutdown()
                if attempts > self.retries:
                    raise self._fail(attempts, last) from last
            todo = failed
        return Evaluation.concat([r for r in results if r is not None])

    def _shutdown(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    def close(self) -> None:
        self._shutdown()

    def describe(self) -> dict[str, Any]:
        return {**super().describe(), "workers": self.workers, "chunk_size": self.chunk_size}


class RayExecutor(Executor):
    """Ray tasks, one per chunk of flights.

    Args:
        address: Ray cluster address (``"auto"``, ``"ray://host:10001"``, ...); ``None`` starts a local instance
            unless Ray is already initialized in this process.
        workers: number of chunks per batch (>= 1); default the cluster's CPU count. For a local instance this
            is also its ``num_cpus``.
        chunk_size: flights per task instead (>= 1).
        retries: task retries (Ray's own task retries are off, so this is the only count). A task whose node
            died (or whose worker crashed) is retried like one that raised, on the nodes still alive.
        scheduling_strategy: Ray's placement of the tasks; ``"SPREAD"`` (the default) puts the chunks of a batch
            on different nodes, ``"DEFAULT"`` fills the local node first.
        init_kwargs: further keywords for ``ray.init`` (e.g. ``runtime_env``).

    Attributes:
        nodes: tasks run per Ray node id, over this executor's life (where the flights went).
        retried: tasks that failed (raised, lost their worker or their node) and were submitted again.

    Raises:
        BackendUnavailable: Ray is not installed.
    """

    name = "ray"

    def __init__(
        self,
        address: str | None = None,
        *,
        workers: int | None = None,
        chunk_size: int | None = None,
        retries: int = 2,
        scheduling_strategy: str = "SPREAD",
        init_kwargs: dict[str, Any] | None = None,
    ) -> None:
        super().__init__(retries=retries)
        if scheduling_strategy not in ("SPREAD", "DEFAULT"):
            raise InvalidOption(f"scheduling_strategy={scheduling_strategy!r}: expected 'SPREAD' or 'DEFAULT'")
        try:
            import ray
        except ImportError as exc:
            raise BackendUnavailable(f"the ray executor needs Ray: pip install 'quadmpc[ray]' ({exc})") from None
        self._ray: Any = ray
        self.address = address
        self.workers = None if workers is None else check_int("workers", workers, 1)
        self.chunk_size = None if chunk_size is None else check_int("chunk_size", chunk_size, 1)
        self.scheduling_strategy = scheduling_strategy
        self._init_kwargs = dict(init_kwargs or {})
        self._started = False
        self._remote: Any = None
        self.nodes: Counter[str] = Counter()
        self.retried = 0

    def _ensure(self) -> None:
        ray = self._ray
        if not ray.is_initialized():
            kwargs: dict[str, Any] = {"log_to_driver": False, "include_dashboard": False}
            if self.address is None and self.workers is not None:
                kwargs["num_cpus"] = self.workers
            kwargs.update(self._init_kwargs)
            ray.init(address=self.address, **kwargs)
            self._started = True
        if self._remote is None:  # retries are ours
            options = {"num_cpus": 1, "max_retries": 0, "scheduling_strategy": self.scheduling_strategy}
            self._remote = ray.remote(**options)(run_chunk_on_node)

    def _n_chunks(self, n: int) -> list[slice]:
        if self.chunk_size is not None:
            return split_batch(n, -(-n // self.chunk_size))
        workers = self.workers or int(self._ray.cluster_resources().get("CPU", 1))
        return split_batch(n, workers)

    def evaluate(self, objective: Objective, X: FloatArray) -> Evaluation:
        self._ensure()
        ray = self._ray
        chunks = self._n_chunks(len(X))
        obj_ref = ray.put(objective)
        results: list[Evaluation | None] = [None] * len(chunks)
        todo = list(range(len(chunks)))
        attempts = 0
        while todo:
            attempts += 1
            refs = {i: self._remote.remote(obj_ref, np.ascontiguousarray(X[chunks[i]])) for i in todo}
            failed: list[int] = []
            last: BaseException | None = None
            for i, ref in refs.items():
                try:
                    node, results[i] = ray.get(ref)
                    self.nodes[node] += 1
                except Exception as exc:  # RayTaskError, WorkerCrashedError, NodeDiedError, ...
                    failed.append(i)
                    last = exc
            if failed and last is not None and attempts > self.retries:
                raise self._fail(attempts, last) from last
            self.retried += len(failed)
            todo = failed
        return Evaluation.concat([r for r in results if r is not None])

    def close(self) -> None:
        if self._started and self._ray.is_initialized():
            self._ray.shutdown()
        self._started = False
        self._remote = None

    def describe(self) -> dict[str, Any]:
        return {
            **super().describe(),
            "address": self.address,
            "workers": self.workers,
            "chunk_size": self.chunk_size,
            "scheduling_strategy": self.scheduling_strategy,
        }


EXECUTORS: dict[str, Callable[..., Executor]] = {
    "serial": SerialExecutor,
    "process": ProcessExecutor,
    "ray": RayExecutor,
}


def make_executor(name: str, **options: Any) -> Executor:
    """Build an executor by name (``serial``, ``process``, ``ray``) with its keyword options.

    Options that are ``None`` are dropped, so a CLI can pass ``workers=None`` for "the default".

    Raises:
        UnknownName: unknown executor name. UnknownOption: an option the executor does not take.
        InvalidOption: a bad option value. BackendUnavailable: ``ray`` without Ray installed.
    """
    import inspect

    from tuners.errors import UnknownOption

    if name not in EXECUTORS:
        raise unknown_name("executor", str(name), tuple(EXECUTORS))
    factory = EXECUTORS[name]
    opts = {k: v for k, v in options.items() if v is not None}
    accepted = [p for p in inspect.signature(factory).parameters if p not in ("self",)]
    unknown = sorted(set(opts) - set(accepted))
    if unknown:
        raise UnknownOption(f"executor {name!r} has no option(s) {unknown}; accepted: {', '.join(accepted)}")
    return factory(**opts)


def executor_names() -> Sequence[str]:
    return tuple(EXECUTORS)


__all__ = [
    "EXECUTORS",
    "Executor",
    "ProcessExecutor",
    "RayExecutor",
    "SerialExecutor",
    "executor_names",
    "make_executor",
    "run_chunk",
    "run_chunk_on_node",
    "split_batch",
]
