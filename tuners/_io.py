"""Files the run loop and the experiments write: strict JSON, atomic writes, run locks, output-path checks.

* :func:`write_json_atomic` writes a temporary file in the target's folder and ``os.replace``-s it: a reader
  sees the old file or the new one, never half of one. On any write error (a full disk among them) the
  temporary file is removed and the old file is left as it was; the error is raised as :class:`WriteFailed`.
* :func:`read_json` reads what :func:`write_json_atomic` wrote and nothing else: binary garbage, ``NaN`` /
  ``Infinity`` (not JSON), nesting deeper than :data:`MAX_DEPTH` and files larger than :data:`MAX_BYTES` are
  refused with :class:`~tuners.errors.InvalidState` and one line that says why.
* :class:`RunLock` is an exclusive, non-blocking lock (``flock``) on ``<checkpoint>.lock`` held for the life of
  a run, so a second run on the same files fails at once instead of interleaving one checkpoint.
"""

from __future__ import annotations

import contextlib
import errno
import json
import math
import os
import sys
import time
import warnings
from collections.abc import Sequence
from pathlib import Path
from types import TracebackType
from typing import Any, NamedTuple

import orjson

from tuners.errors import InvalidState, RunLocked, WriteFailed

#: Largest JSON document :func:`read_json` accepts (a 20,050-flight checkpoint is ~0.3 MB).
MAX_BYTES = 256 * 1024 * 1024
#: Deepest nesting :func:`read_json` accepts (the deepest document we write nests 6 levels).
MAX_DEPTH = 64


def write_json_atomic(path: str | os.PathLike[str], data: Any, *, indent: int | None = None) -> None:
    """Write ``data`` as JSON to ``path`` atomically: a temporary file in the same folder, then ``os.replace``.

    Non-finite floats are refused (``ValueError``): JSON has none, and the states encode +inf as ``null``.

    Raises:
        WriteFailed: the file could not be written (full disk, permissions, ...); no temporary file is left
            behind and an existing ``path`` is unchanged.
    """
    p = Path(path)
    text = json.dumps(data, allow_nan=False, indent=indent, separators=(",", ":") if indent is None else None)
    tmp = p.with_name(f".{p.name}.{os.getpid()}.tmp")
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, p)
    except OSError as exc:
        with contextlib.suppress(OSError):
            tmp.unlink()
        why = "no space left on device" if exc.errno == errno.ENOSPC else (exc.strerror or str(exc))
        kept = "; the previous version is intact" if p.exists() else ""
        err = WriteFailed(f"cannot write {os.fspath(p)!r}: {why}{kept}")
        err.errno = exc.errno
        raise err from None


def _refuse_constant(name: str) -> float:
    raise ValueError(f"{name} is not JSON")


def _depth(obj: Any, limit: int) -> int:
    """Nesting depth of a parsed document, iteratively (never recursing deeper than the document)."""
    deepest = 0
    stack: list[tuple[Any, int]] = [(obj, 1)]
    while stack:
        node, d = stack.pop()
        if d > deepest:
            deepest = d
            if deepest > limit:
                return deepest
        if isinstance(node, dict):
            stack.extend((v, d + 1) for v in node.values())
        elif isinstance(node, list):
            stack.extend((v, d + 1) for v in node)
    return deepest


def read_json(path: str | os.PathLike[str], *, what: str = "file") -> Any:
    """Parse the JSON document at ``path`` strictly (see the module docstring).

    Raises:
        InvalidState: unreadable, too large, not UTF-8, not JSON, NaN/Infinity, or too deeply nested; the
            message is one line naming the file and the reason.
    """
    name = os.fspath(path)
    try:
        size = os.path.getsize(path)
        if size > MAX_BYTES:
            raise InvalidState(f"{what} {name!r} is {size} bytes, more than the {MAX_BYTES} accepted")
        with open(path, "rb") as fh:
            raw = fh.read()
        text = raw.decode("utf-8")
    except OSError as exc:
        raise InvalidState(f"cannot read {what} {name!r}: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise InvalidState(f"{what} {name!r} is not a JSON text file (it is not UTF-8)") from None
    try:
        data = json.loads(text, parse_constant=_refuse_constant)
    except RecursionError:
        raise InvalidState(f"{what} {name!r} is nested too deeply to be one of ours") from None
    except ValueError as exc:  # JSONDecodeError is a ValueError
        raise InvalidState(f"{what} {name!r} is not valid JSON: {exc}") from None
    if _depth(data, MAX_DEPTH) > MAX_DEPTH:
        raise InvalidState(f"{what} {name!r} is nested more than {MAX_DEPTH} levels deep")
    return data


def finite_number(value: Any) -> bool:
    """True for an int or float that is finite (bools are not numbers here)."""
    return not isinstance(value, bool) and isinstance(value, (int, float)) and math.isfinite(value)


_TYPES: dict[str, Any] = {
    "object": dict,
    "array": list,
    "string": str,
    "boolean": bool,
    "null": type(None),
}


def _is(value: Any, kind: str) -> bool:
    if kind == "integer":
        return isinstance(value, int) and not isinstance(value, bool)
    if kind == "number":
        return finite_number(value)
    return isinstance(value, _TYPES[kind])


def validate(value: Any, schema: dict[str, Any], where: str = "$") -> None:
    """Check ``value`` against a small JSON-Schema subset, raising on the first problem.

    Supported keywords: ``type`` (a name or a list of names: object, array, string, integer, number (finite),
    boolean, null), ``required``, ``properties``, ``items``, ``minimum``, ``maximum``, ``enum``, ``const``.

    Raises:
        InvalidState: ``"<where>: expected ..., got ..."`` (one line).
    """
    kinds = schema.get("type")
    if kinds is not None:
        kinds = [kinds] if isinstance(kinds, str) else list(kinds)
        if not any(_is(value, k) for k in kinds):
            shown = repr(value) if not isinstance(value, (dict, list)) else type(value).__name__
            raise InvalidState(f"{where}: expected {' or '.join(kinds)}, got {shown[:80]}")
    if "const" in schema and value != schema["const"]:
        raise InvalidState(f"{where}: expected {schema['const']!r}, got {value!r}"[:200])
    if "enum" in schema and value not in schema["enum"]:
        raise InvalidState(f"{where}: expected one of {schema['enum']!r}, got {value!r}"[:200])
    if finite_number(value):
        if "minimum" in schema and value < schema["minimum"]:
            raise InvalidState(f"{where}: expected a value >= {schema['minimum']}, got {value!r}")
        if "maximum" in schema and value > schema["maximum"]:
            raise InvalidState(f"{where}: expected a value <= {schema['maximum']}, got {value!r}")
    if isinstance(value, dict):
        for key in schema.get("required", ()):
            if key not in value:
                raise InvalidState(f"{where}: missing {key!r}")
        for key, sub in schema.get("properties", {}).items():
            if key in value:
                validate(value[key], sub, f"{where}.{key}")
    if isinstance(value, list) and "items" in schema:
        for i, item in enumerate(value):
            validate(item, schema["items"], f"{where}[{i}]")


class RunLock:
    """An exclusive lock on ``<path>.lock`` (``fcntl.flock``), taken without waiting.

    Use as a context manager around a run. The lock file is removed when the lock is released; a lock of a
    process that died is released by the operating system.

    Raises:
        RunLocked: (on enter) another process holds the lock.
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(f"{os.fspath(path)}.lock")
        self._fd: int | None = None

    def __enter__(self) -> RunLock:
        import fcntl

        self.path.parent.mkdir(parents=True, exist_ok=True)
        while True:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as exc:
                os.close(fd)
                if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                    holder = self._holder()
                    raise RunLocked(
                        f"another run is using {os.fspath(self.path)[:-5]!r}{holder}; wait for it to finish "
                        "or stop it (two runs on one checkpoint would overwrite each other)"
                    ) from None
                raise
            try:  # the file we locked may have been removed by a run that just ended: lock the current one
                same = os.fstat(fd).st_ino == os.stat(self.path).st_ino
            except FileNotFoundError:
                same = False
            if same:
                break
            os.close(fd)
        if os.fstat(fd).st_size:  # only a left-over file: on ext4, closing a truncated file waits for the disk
            os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        self._fd = fd
        return self

    def _holder(self) -> str:
        try:
            pid = self.path.read_text().strip()
        except OSError:
            return ""
        return f" (process {pid})" if pid.isdigit() else ""

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        if self._fd is None:
            return
        with contextlib.suppress(OSError):
            self.path.unlink()
        os.close(self._fd)  # closing releases the flock
        self._fd = None


#: The log's columns before the metrics (a metric of one of these names is not repeated).
_OWN_COLUMNS = ("evaluation", "generation", "wall_time", "fitness", "error")


class EvaluationRows:
    """The columns and rows of a per-flight log: one row per evaluation, as typed values (the tuning service
    stores them; :class:`EvaluationLog` writes them as CSV).

    Columns: ``evaluation`` (0-based, in the order told), ``generation`` (the tuner's completed generations when
    the batch was asked), ``wall_time`` [s since the run started, all sessions], ``fitness``, ``error`` (the
    message of an evaluation that raised, else empty), the objective's metrics (``metric_names``), the
    normalized vector (``n_<name>``) and, when the objective has physical values, the physical parameters
    (``<name>``).
    """

    def __init__(
        self,
        dim: int,
        *,
        names: tuple[str, ...] | None = None,
        metric_names: tuple[str, ...] = (),
        physical: Any = None,
        physical_array: Any = None,
    ) -> None:
        self.names = names if names is not None and len(names) == dim else tuple(f"x{i}" for i in range(dim))
        # a batch's physical values in one decode (``ParameterSpace.physical_array``), else ``physical`` per row
        self.physical_array = physical_array if physical is not None else None
        self.metric_names = tuple(m for m in metric_names if m not in _OWN_COLUMNS)
        self.physical = physical
        self.columns = [
            "evaluation", "generation", "wall_time", "fitness", "error", *self.metric_names,
            *(f"n_{n}" for n in self.names), *(self.names if physical is not None else ()),
        ]  # fmt: skip

    def rows(self, first: int, X: Any, evaluation: Any, generation: int, wall_time: float) -> list[list[Any]]:
        """One row per told row of ``X`` (``evaluation`` is their Evaluation), numbered from ``first``; a metric
        the evaluation does not have is ``None``."""
        import numpy as np

        errors = dict(evaluation.errors)
        metrics = evaluation.metrics if len(evaluation.metrics) == len(X) else [{}] * len(X)
        out = []
        A = np.asarray(X, dtype=np.float64)
        batch = None
        if self.physical_array is not None and len(A):
            from quadmpc_env.space import physical_values

            batch = physical_values(*self.physical_array(A))
        for i, x in enumerate(A):
            m = metrics[i]
            row: list[Any] = [first + i, generation, float(wall_time), float(evaluation.fitness[i]), errors.get(i, "")]
            row += [m.get(k) for k in self.metric_names]
            row += x.tolist()
            if batch is not None:
                row += batch[i]
            elif self.physical is not None:
                p = self.physical(x)
                row += [p[n] for n in self.names]
            out.append(row)
        return out

    def csv_row(self, row: Sequence[Any]) -> list[Any]:
        """A row of :meth:`rows` as the CSV file has it: the wall time to 6 digits, every float exact (the shortest
        text that reads back as the same double, :func:`float_text`), a missing value empty."""
        n, d = 5 + len(self.metric_names), len(self.names)
        exact = ["" if v is None else float_text(float(v)) for v in (row[3], *row[n : n + d])]
        wall = "" if row[2] is None else f"{row[2]:.6g}"
        return [row[0], row[1], wall, exact[0], row[4], *map(_text, row[5:n]), *exact[1:],
                *map(_text, row[n + d :])]  # fmt: skip

    def csv_text(self, first: int, X: Any, evaluation: Any, generation: int, wall_time: float) -> str:
        """The CSV lines of :meth:`rows`: what ``csv.writer`` writes of their :meth:`csv_row` s, byte for byte (a
        test checks), built column by column. Formatting ~75 floats per flight one by one (``repr``, ~0.4 us
        each) and letting ``csv.writer`` inspect every field cost as much as a 2 s flight; a column of finite
        floats is formatted in one call instead (:func:`float_texts`, ~0.02 us per float)."""
        import numpy as np

        A = np.ascontiguousarray(X, dtype=np.float64)
        return self._csv_text(first, A, evaluation, generation, wall_time, self._physical(A))

    def _physical(self, A: Any) -> Any:
        """:attr:`physical_array` of the rows ``A`` (one decode of the batch), or None without it."""
        return self.physical_array(A) if self.names and self.physical_array is not None and len(A) else None

    def _csv_text(self, first: int, A: Any, evaluation: Any, generation: int, wall_time: float, phys: Any) -> str:
        """:meth:`csv_text` of the contiguous float rows ``A``, ``phys`` their :attr:`physical_array` (or None)."""
        n = len(A)
        if n == 0:
            return ""
        numbers = [str(first + i) for i in range(n)]
        return self._block_text(numbers, [str(generation)] * n, [_wall_text(wall_time)] * n, A, evaluation, phys)

    def _block_text(
        self, numbers: list[str], generations: list[str], walls: list[str], A: Any, evaluation: Any, phys: Any
    ) -> str:
        """The CSV lines of the rows ``A`` (at least one), their first three fields given as texts (a block of
        several told batches has one number, generation and wall time per row)."""
        import numpy as np

        n = len(A)
        errors = dict(evaluation.errors)
        metrics = evaluation.metrics if len(evaluation.metrics) == n else [{}] * n
        columns: list[list[str]] = [
            numbers, generations, walls,
            _column_text(np.asarray(evaluation.fitness, dtype=np.float64).tolist()),
            [_csv_field(errors.get(i, "")) for i in range(n)] if errors else [""] * n,
        ]  # fmt: skip
        block = self._flight_metrics_text(metrics)
        if block is not None:
            columns.append(block)
        else:
            columns += map(_column_text, zip(*(list(map(m.get, self.metric_names)) for m in metrics), strict=True))
        lines = [",".join(r) for r in zip(*columns, strict=True)]
        blocks = [float_texts(A)] if A.shape[1] else []  # a vector without entries adds no field
        if phys is not None:
            blocks.append(_typed_texts(*phys))
        elif self.names and self.physical is not None:
            blocks.append(_rows_text([[p[k] for k in self.names] for p in map(self.physical, A)]))
        return "".join(",".join(r) + "\r\n" for r in zip(lines, *blocks, strict=True))

    def _flight_columns(self) -> bool:
        """Whether this log's metric columns are exactly one flight's metrics (``Flight.metrics``' names): an
        objective of one flight per evaluation scored by eq. (35). A multi-scenario objective's columns are means
        (``steps`` 50.0) and a user objective's are its own, so neither gets the flight metrics' types."""
        flight = sys.modules.get("quadmpc_env.flight")
        return flight is not None and self.metric_names == tuple(
            m for m in flight.METRIC_NAMES if m not in _OWN_COLUMNS
        )

    def _flight_metrics(self, metrics: Any) -> bool:
        """Whether ``metrics`` is a ``quadmpc_env.flight.BatchMetrics`` none of whose dicts was handed out yet (so
        none can have been changed: its result rows are all there is) and this log's metric columns are exactly the
        flight metrics, so the columns can be read from the rows."""
        flight = sys.modules.get("quadmpc_env.flight")  # not imported: these metrics cannot be a BatchMetrics
        return (
            flight is not None
            and isinstance(metrics, flight.BatchMetrics)
            and metrics.untouched()
            and self._flight_columns()
        )

    def _flight_metrics_text(self, metrics: Any) -> list[str] | None:
        """The metric fields of each row, comma-joined, straight from the result rows of a
        ``quadmpc_env.flight.BatchMetrics`` (the same text as from its dicts, without building them); ``None``
        for other metrics, or when this log's metric columns are not exactly the flight metrics."""
        if not self._flight_metrics(metrics):
            return None

        flight = sys.modules["quadmpc_env.flight"]
        from quadmpc_env.closed_loop import R_CRASH_TIME, RESULT_NAMES

        R = metrics.rows
        labels = metrics.labels()
        before = [j for j in range(R_CRASH_TIME) if RESULT_NAMES[j] not in _OWN_COLUMNS]  # fitness has its column
        after = list(range(R_CRASH_TIME + 1, len(RESULT_NAMES)))
        crash_time = R[:, R_CRASH_TIME].tolist()
        columns = [
            _typed_texts(R[:, before], [RESULT_NAMES[j] in flight.INTEGER_RESULTS for j in before]),
            [float_text(t) if c else "" for t, c in zip(crash_time, labels["crashed"], strict=True)],
            _typed_texts(R[:, after], [RESULT_NAMES[j] in flight.INTEGER_RESULTS for j in after]),
            ["True" if c else "False" for c in labels["crashed"]],
            _label_texts(labels["crash_reason"]), [_csv_field(metrics.config.sample_period)] * len(R),
            _label_texts(labels["scenario"]), _label_texts(labels["scenario_seed"]),
        ]  # fmt: skip
        return [",".join(r) for r in zip(*columns, strict=True)]


def _wall_text(wall_time: float | None) -> str:
    """A run's wall time as the log writes it: 6 significant digits (empty when unknown)."""
    return "" if wall_time is None else format(float(wall_time), ".6g")


def float_text(v: float) -> str:
    """A float as the logs write it: the shortest decimal text that reads back as the same double (orjson's
    formatting, e.g. ``0.1``, ``5.0``, ``-0.0``, ``1e+16``, ``0.00001``); ``inf``, ``-inf``, ``nan`` as Python
    writes them."""
    v = float(v)  # a numpy float too
    return orjson.dumps(v).decode() if math.isfinite(v) else repr(v)


def float_texts(M: Any) -> list[str]:
    """Each row of the float array ``M (n, d)`` as comma-joined :func:`float_text` s, in one call for finite
    arrays."""
    import numpy as np

    M = np.ascontiguousarray(M, dtype=np.float64)
    if M.shape[1] == 0:
        return [""] * len(M)
    if not np.isfinite(M).all():
        return [",".join(map(float_text, r)) for r in M.tolist()]
    return _json_rows(M)


def _json_rows(M: Any) -> list[str]:
    """The rows of a C-contiguous numeric array ``(n, d >= 1)`` as orjson writes them, comma-joined, in one call."""
    return orjson.dumps(M, option=orjson.OPT_SERIALIZE_NUMPY).decode()[2:-2].split("],[")


def _typed_texts(V: Any, as_int: Sequence[bool]) -> list[str]:
    """Each row of ``V (n, d)`` as comma-joined text, the columns flagged ``as_int`` as integers, each run of
    columns of one kind in one call."""
    import numpy as np

    pieces = []
    j = 0
    while j < len(as_int):
        k = j
        while k < len(as_int) and as_int[k] == as_int[j]:
            k += 1
        block = V[:, j:k]
        if as_int[j] and not np.isfinite(block).all():  # a row that was not flown (e.g. NaN): its integer empty
            pieces.append([",".join(str(int(v)) if math.isfinite(v) else "" for v in r) for r in block.tolist()])
        elif as_int[j]:
            pieces.append(_json_rows(np.ascontiguousarray(block, dtype=np.int64)))
        else:
            pieces.append(float_texts(block))
        j = k
    if not pieces:
        return [""] * len(V)
    return [",".join(r) for r in zip(*pieces, strict=True)]


def _label_texts(values: Sequence[Any]) -> list[str]:
    """:func:`_csv_field` of every value of a column of few distinct labels (a reason, a scenario, a seed), each
    distinct value formatted once."""
    texts = {v: _csv_field(v) for v in set(values)}
    return [texts[v] for v in values]


def _column_text(values: Sequence[Any]) -> list[str]:
    """:func:`_csv_field` of every value; a column of finite floats in one call."""
    kinds = set(map(type, values))
    if kinds == {float} and all(map(math.isfinite, values)):
        return orjson.dumps(values).decode()[1:-1].split(",")
    if kinds and kinds <= {int, bool}:
        return list(map(str, values))
    return list(map(_csv_field, values))


def _rows_text(rows: Sequence[Sequence[Any]]) -> list[str]:
    """Each row of a table of values (a column's values of one type) as comma-joined :func:`_csv_field` s."""
    columns = [_column_text(c) for c in zip(*rows, strict=True)]
    return [",".join(r) for r in zip(*columns, strict=True)]


def _text(v: Any) -> Any:
    """A value as :meth:`EvaluationRows.csv_row` hands it to ``csv.writer``: None empty, a float as
    :func:`float_text`, anything else as is."""
    if v is None:
        return ""
    return float_text(v) if isinstance(v, float) else v


_CSV_SPECIAL = frozenset(',"\r\n')


def _csv_field(v: Any) -> str:
    """One value as ``csv.writer`` (the excel dialect) writes it: None empty, a float exactly, a text quoted (its
    quotes doubled) when it holds a comma, a quote or a line break."""
    if v is None:
        return ""
    if isinstance(v, float):
        return float_text(v)
    text = v if isinstance(v, str) else str(v)  # e.g. a list of a multi-scenario objective's per-scenario values
    if _CSV_SPECIAL.isdisjoint(text):
        return text
    return '"' + text.replace('"', '""') + '"'


class EvaluationLog(EvaluationRows):
    """Every evaluation of a run as one row of a CSV file beside its result (Parquet too, when pyarrow is there).

    The columns of :class:`EvaluationRows`. ``pandas.read_csv(path)`` loads it. A resumed run first drops the rows
    the checkpoint does not cover (flown after the last checkpoint, so flown again), so every evaluation appears
    exactly once. The file stays open during the run.

    A told batch of flight metrics may wait, to be written with the batches told after it as one block
    (formatting 25 rows at a time cost half again as much per row as a block of hundreds). What waits is written
    when a batch is told :data:`WRITE_EVERY_S` or more after the last write, or :data:`WRITE_ROWS` rows wait;
    before every checkpoint (the run loop calls :meth:`flush`), so the file always holds at least the evaluations
    the checkpoint covers; and by :meth:`close` (a stopped run, an error) and :meth:`finish`, so a stopped run's
    file holds every told evaluation. So rows are on disk within about a second while batches come quickly, and
    right away when each takes longer; only a batch told less than a second after a write waits out the next
    evaluation. Any other batch (an error, metrics that are not a flight's) is written at once, after what waits.
    After a failed write the log refuses every later write (:class:`WriteFailed` again), so no checkpoint can
    cover rows that did not reach the file.

    The Parquet copy has one schema for every run (:meth:`arrow_schema`: a column's type does not depend on
    whether, say, a flight crashed). It is built from the batches kept in memory (up to :data:`MAX_KEPT_ROWS`
    rows of a run that was not resumed) rather than by parsing the CSV again, which cost as much as short flights.
    """

    #: Rows of typed batches kept for the Parquet copy; a longer (or resumed) run's copy is read from the CSV.
    MAX_KEPT_ROWS = 100_000
    #: Longest a told batch of flight metrics waits to be written [s] (0: each batch at once) ...
    WRITE_EVERY_S = 1.0
    #: ... or until this many rows wait.
    WRITE_ROWS = 4096

    def __init__(
        self,
        path: str | os.PathLike[str],
        dim: int,
        *,
        names: tuple[str, ...] | None = None,
        metric_names: tuple[str, ...] = (),
        physical: Any = None,
        physical_array: Any = None,
    ) -> None:
        super().__init__(dim, names=names, metric_names=metric_names, physical=physical, physical_array=physical_array)
        self.path = Path(path)
        self._fh: Any = None
        self._kept: list[_Batch] | None = None
        self._kept_rows = 0
        self._waiting: list[_Batch] = []  # told, not written yet (their phys not decoded yet)
        self._waiting_rows = 0
        self._last_write = time.monotonic()  # [s], time.monotonic()
        self._write_error: WriteFailed | None = None  # the first failed write: every later one fails too

    def _failed(self, exc: OSError) -> WriteFailed:
        err = WriteFailed(f"cannot write {os.fspath(self.path)!r}: {exc.strerror or exc}")
        err.errno = exc.errno
        return err

    def open(self, keep: int) -> None:
        """Start the file (``keep = 0``) or keep its first ``keep`` rows (a resumed run)."""
        import csv

        self.close()
        rows: list[list[str]] = []
        if keep and self.path.exists():
            with self.path.open(newline="", encoding="utf-8") as fh:
                reader = csv.reader(fh)
                header = next(reader, None)
                if header == self.columns:
                    rows = [r for _, r in zip(range(keep), reader, strict=False)]
        tmp = self.path.with_name(f".{self.path.name}.{os.getpid()}.tmp")
        try:
            with tmp.open("w", newline="", encoding="utf-8") as fh:
                w = csv.writer(fh)
                w.writerow(self.columns)
                w.writerows(rows)
            os.replace(tmp, self.path)
            self._fh = self.path.open("a", newline="", encoding="utf-8")
        except OSError as exc:
            with contextlib.suppress(OSError):
                tmp.unlink()
            raise self._failed(exc) from None
        self._kept = None if rows else []
        self._kept_rows = 0
        self._last_write = time.monotonic()
        self._write_error = None  # a new file: what failed before is not in it

    def append(self, first: int, X: Any, evaluation: Any, generation: int, wall_time: float) -> None:
        """Rows for the told rows ``X`` (``evaluation`` is their Evaluation), evaluations numbered from ``first``."""
        import numpy as np

        A = np.ascontiguousarray(X, dtype=np.float64)
        if self._can_wait(A, evaluation, wall_time):
            m = evaluation.metrics  # copies: nothing done to the batch after it was told reaches the log
            metrics = type(m)(m.rows.copy(), m.config, m.scenarios)
            fitness = np.array(evaluation.fitness, dtype=np.float64)
            self._waiting.append(_Batch(first, generation, wall_time, fitness, metrics, A.copy(), None))
            self._waiting_rows += len(A)
            if self._waiting_rows >= self.WRITE_ROWS or time.monotonic() - self._last_write >= self.WRITE_EVERY_S:
                self.flush()
            return
        self.flush()  # the file keeps the told order
        phys = self._physical(A)
        self._write(self._csv_text(first, A, evaluation, generation, wall_time, phys))
        self._keep(first, A, evaluation, generation, wall_time, phys)

    def _can_wait(self, A: Any, evaluation: Any, wall_time: float | None) -> bool:
        """Whether a told batch may wait to be written in a block: a flight's metrics, one per row, none of their
        dicts handed out (its text then comes from the result rows alone), no error, a wall time, an open file."""
        return bool(
            self._fh is not None
            and len(A)
            and not evaluation.errors
            and wall_time is not None
            and self._flight_metrics(evaluation.metrics)
            and len(evaluation.metrics) == len(A)
        )

    def flush(self) -> None:
        """Write the told batches that wait (consecutive ones flown with one configuration as one block)."""
        self._last_write = time.monotonic()
        while self._waiting:
            config = self._waiting[0].metrics.config
            k = 1
            while k < len(self._waiting) and self._waiting[k].metrics.config in (config,):  # `is`, else ==
                k += 1
            self._write_block(self._waiting[:k])
            del self._waiting[:k]  # only once written: a failed write leaves them waiting (and the log refusing)
            self._waiting_rows = sum(len(b.X) for b in self._waiting)

    def _write_block(self, block: list[_Batch]) -> None:
        """Write told batches of one flight configuration as one block of lines; keep each for the Parquet copy."""
        import numpy as np

        from tuners.objective import Evaluation  # loaded already: a waiting batch's metrics are a flight's

        told = [Evaluation(fitness=b.fitness, metrics=b.metrics) for b in block]
        A = np.concatenate([b.X for b in block]) if len(block) > 1 else block[0].X
        phys = self._physical(A)
        numbers = [str(i) for b in block for i in range(b.first, b.first + len(b.X))]
        generations = [t for b in block for t in [str(b.generation)] * len(b.X)]
        walls = [t for b in block for t in [_wall_text(b.wall_time)] * len(b.X)]
        self._write(self._block_text(numbers, generations, walls, A, Evaluation.concat(told), phys))
        start = 0
        for b, ev in zip(block, told, strict=True):
            end = start + len(b.X)
            own = None if phys is None else (phys[0][start:end], phys[1])
            self._keep(b.first, b.X, ev, b.generation, b.wall_time, own)
            start = end

    def _write(self, text: str) -> None:
        if self._write_error is not None:  # the file may end in part of a block: nothing more goes after it
            raise self._failed_again()
        try:
            if self._fh is None:  # appended without open() (or after close()): to the end of the file
                with self.path.open("a", newline="", encoding="utf-8") as fh:
                    fh.write(text)
            else:
                self._fh.write(text)
                self._fh.flush()
        except OSError as exc:
            self._write_error = self._failed(exc)
            raise self._write_error from None

    def _failed_again(self) -> WriteFailed:
        first = self._write_error
        err = WriteFailed(f"{first}; nothing more was written after that failure")
        err.errno = getattr(first, "errno", None)
        return err

    def _keep(self, first: int, A: Any, evaluation: Any, generation: int, wall_time: float, phys: Any) -> None:
        """Keep a batch for the Parquet copy while every batch can be typed without the CSV (else drop them all)."""
        if self._kept is None or not len(A):
            return
        import numpy as np

        typed = (
            self._kept_rows + len(A) <= self.MAX_KEPT_ROWS
            and self._fh is not None  # opened by open(): the CSV holds exactly the kept batches
            and not evaluation.errors
            and wall_time is not None
            and self._flight_metrics(evaluation.metrics)
            and bool(np.isfinite(evaluation.metrics.rows).all())  # integers as the CSV has them (no empty field)
            and (phys is not None or self.physical is None)
            and (phys is None or bool(np.isfinite(phys[0]).all()))
        )
        if not typed:
            self._kept = None
            return
        fitness = np.array(evaluation.fitness, dtype=np.float64)  # copies: a tuner may reuse its arrays
        self._kept.append(_Batch(first, generation, wall_time, fitness, evaluation.metrics, A.copy(), phys))
        self._kept_rows += len(A)

    def close(self) -> None:
        """Write what waits and close the file (idempotent); what was appended is in it."""
        try:
            self.flush()
        finally:
            fh, self._fh = self._fh, None
            if fh is not None:
                try:
                    fh.close()
                except OSError as exc:
                    raise self._failed(exc) from None

    def finish(self) -> Path | None:
        """Close the file and write ``<log>.parquet`` beside it when pyarrow is installed; returns its path (or
        ``None``)."""
        self.close()
        try:
            import pyarrow as pa
            import pyarrow.parquet as pq
        except ImportError:
            return None
        import pyarrow.csv as pacsv

        out = self.path.with_suffix(".parquet")
        try:
            table = self._kept_table() if self._kept else self.csv_table()
        except (pa.ArrowException, OverflowError, ValueError) as exc:  # e.g. a seed beyond int64: let pyarrow type it
            warnings.warn(f"{os.fspath(out)}: columns typed by pyarrow ({exc})", RuntimeWarning, stacklevel=2)
            table = pacsv.read_csv(self.path)
        # dictionary-encode the labels only: trying it on every column of unique floats tripled the write time
        strings = [f.name for f in table.schema if pa.types.is_string(f.type)]
        pq.write_table(table, out, use_dictionary=strings)
        return out

    def arrow_schema(self) -> Any:
        """The Parquet copy's column types: integers, floats, booleans and texts by column. The metrics are typed
        when they are exactly one flight's (``Flight.metrics``); any other objective's (a mean over scenario flights,
        a user's) are left to pyarrow to infer from the CSV (``None`` in the map)."""
        import pyarrow as pa

        known = {"evaluation": pa.int64(), "generation": pa.int64(), "wall_time": pa.float64(),
                 "fitness": pa.float64(), "error": pa.string()}  # fmt: skip
        flight = sys.modules.get("quadmpc_env.flight")
        if flight is not None and self._flight_columns():
            for m in flight.METRIC_NAMES:
                kind = {"crashed": pa.bool_(), "crash_reason": pa.string(), "scenario": pa.string(),
                        "scenario_seed": pa.int64()}.get(m)  # fmt: skip
                known.setdefault(m, kind or (pa.int64() if m in flight.INTEGER_RESULTS else pa.float64()))
        for n in self.names:
            known[f"n_{n}"] = pa.float64()
        if self.physical_array is not None and len(self.names):
            import numpy as np

            _, as_int = self.physical_array(np.zeros((1, len(self.names))))
            for n, is_int in zip(self.names, as_int, strict=True):
                known[n] = pa.int64() if is_int else pa.float64()
        return {c: known.get(c) for c in self.columns}

    def csv_table(self) -> Any:
        """The CSV file as a pyarrow Table, typed by :meth:`arrow_schema` (only an empty field is a missing value:
        ``nan`` and ``inf`` are floats, texts stay texts)."""
        import pyarrow.csv as pacsv

        types = {c: t for c, t in self.arrow_schema().items() if t is not None}
        opts = pacsv.ConvertOptions(column_types=types, null_values=[""], true_values=["True"],
                                    false_values=["False"], strings_can_be_null=False)  # fmt: skip
        return pacsv.read_csv(self.path, convert_options=opts)

    def _kept_table(self) -> Any:
        """The kept batches as a pyarrow Table with exactly :meth:`csv_table`'s values (a test checks)."""
        import numpy as np
        import pyarrow as pa

        from quadmpc_env.closed_loop import RESULT_NAMES

        flight = sys.modules["quadmpc_env.flight"]
        kept = self._kept or []
        n = [len(b.X) for b in kept]

        def each(values: list[Any], dtype: Any) -> Any:  # one value per batch -> one per row
            return np.repeat(np.array(values, dtype=dtype), n)

        R = np.concatenate([b.metrics.rows for b in kept])
        labels: dict[str, list[Any]] = {}
        for b in kept:
            for k, v in b.metrics.labels().items():
                labels.setdefault(k, []).extend(v)
        crashed = np.array(labels["crashed"], dtype=np.bool_)
        cols: dict[str, Any] = {
            "evaluation": np.concatenate([np.arange(b.first, b.first + len(b.X), dtype=np.int64) for b in kept]),
            "generation": each([b.generation for b in kept], np.int64),
            "wall_time": each([float(_wall_text(b.wall_time)) for b in kept], np.float64),  # as written
            "fitness": np.concatenate([b.fitness for b in kept]),
            "error": [""] * len(R),
            "crash_time": pa.array(R[:, RESULT_NAMES.index("crash_time")], mask=~crashed),
            "crashed": crashed,
            "crash_reason": labels["crash_reason"],
            "sample_period": each([b.metrics.config.sample_period for b in kept], np.float64),
            "scenario": labels["scenario"],
            "scenario_seed": labels["scenario_seed"],
        }
        for j, name in enumerate(RESULT_NAMES):
            cols.setdefault(name, R[:, j].astype(np.int64) if name in flight.INTEGER_RESULTS else R[:, j])
        A = np.concatenate([b.X for b in kept])
        cols.update({f"n_{name}": A[:, i] for i, name in enumerate(self.names)})
        if kept[0].phys is not None:
            V = np.concatenate([b.phys[0] for b in kept])
            for i, (name, is_int) in enumerate(zip(self.names, kept[0].phys[1], strict=True)):
                cols[name] = V[:, i].astype(np.int64) if is_int else V[:, i]
        schema = self.arrow_schema()
        return pa.table({c: pa.array(cols[c], type=schema[c]) for c in self.columns})


class _Batch(NamedTuple):
    """A told batch as :class:`EvaluationLog` keeps it for its Parquet copy (or until it is written)."""

    first: int
    generation: int
    wall_time: float
    fitness: Any
    metrics: Any  # a quadmpc_env.flight.BatchMetrics
    X: Any
    phys: Any  # (V, as_int) of physical_array, or None


def check_output_file(path: str | os.PathLike[str], *, flag: str, suffix: str | None = None) -> Path:
    """``path`` as a file we may write: not a directory, the right suffix, in a folder that exists or can be
    made and is writable. Creates missing parent folders.

    Raises:
        ValueError: naming ``flag``, the path and what is wrong with it.
    """
    p = Path(path)
    if p.is_dir():
        raise ValueError(f"{flag} {os.fspath(p)!r} is a directory; give a file name")
    if suffix is not None and p.suffix != suffix:
        raise ValueError(f"{flag} {os.fspath(p)!r}: expected a file name ending in {suffix}")
    parent = p.parent if os.fspath(p.parent) else Path(".")
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ValueError(
            f"{flag} {os.fspath(p)!r}: cannot create folder {os.fspath(parent)!r} ({exc.strerror})"
        ) from None
    if not parent.is_dir():
        raise ValueError(f"{flag} {os.fspath(p)!r}: {os.fspath(parent)!r} is not a folder")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise ValueError(f"{flag} {os.fspath(p)!r}: folder {os.fspath(parent)!r} is not writable")
    if p.exists() and not os.access(p, os.W_OK):
        raise ValueError(f"{flag} {os.fspath(p)!r} exists and is not writable")
    return p


def distinct_files(named: dict[str, Path]) -> None:
    """Refuse two roles on one file (``--out r.json --checkpoint r.json``), comparing resolved paths.

    Raises:
        ValueError: naming both flags and the shared path.
    """
    seen: dict[Path, str] = {}
    for flag, p in named.items():
        key = p.resolve()
        if key in seen:
            raise ValueError(f"{seen[key]} and {flag} are the same file ({os.fspath(p)!r}); give them different names")
        seen[key] = flag


__all__ = [
    "MAX_BYTES",
    "MAX_DEPTH",
    "EvaluationLog",
    "EvaluationRows",
    "RunLock",
    "RunLocked",
    "WriteFailed",
    "check_output_file",
    "distinct_files",
    "finite_number",
    "read_json",
    "validate",
    "write_json_atomic",
]
