"""tuners._io: strict JSON reading, atomic writes on a full disk, the run lock, output-path checks, the schema."""

from __future__ import annotations

import errno
import json
import math
import multiprocessing as mp
import os
import time
from pathlib import Path

import pytest

from tuners import _io
from tuners._io import RunLock, check_output_file, distinct_files, read_json, validate, write_json_atomic
from tuners.errors import InvalidState, RunLocked, WriteFailed


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (b"\x89PNG\r\n\x1a\n\x00\xff\xfe garbage", "not UTF-8"),
        (b'{"a": NaN}', "not valid JSON"),
        (b'{"a": Infinity}', "not valid JSON"),
        (b"[" * 100_000 + b"]" * 100_000, "nested"),
        (b"[" * 70 + b"]" * 70, "nested more than 64"),
        (b'{"a": 1', "not valid JSON"),
    ],
)
def test_read_json_refuses_what_we_never_write(tmp_path: Path, content: bytes, message: str) -> None:
    p = tmp_path / "x.json"
    p.write_bytes(content)
    with pytest.raises(InvalidState, match=message) as info:
        read_json(p, what="checkpoint")
    assert "\n" not in str(info.value) and "x.json" in str(info.value)


def test_write_json_atomic_on_a_full_disk_leaves_the_old_file_and_no_temporary(tmp_path: Path, monkeypatch) -> None:
    p = tmp_path / "ckpt.json"
    write_json_atomic(p, {"good": 1})

    def full(fd: int) -> None:
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(_io.os, "fsync", full)
    with pytest.raises(WriteFailed, match="no space left on device; the previous version is intact") as info:
        write_json_atomic(p, {"good": 2})
    assert info.value.errno == errno.ENOSPC and isinstance(info.value, OSError)
    assert json.loads(p.read_text()) == {"good": 1}
    assert sorted(q.name for q in tmp_path.iterdir()) == ["ckpt.json"]


def _hold(path: str, ready, release) -> None:  # pragma: no cover - runs in a child process
    with RunLock(path):
        ready.set()
        release.wait(30)


def test_run_lock_refuses_a_second_holder_and_is_released(tmp_path: Path) -> None:
    path = str(tmp_path / "run.ckpt.json")
    ctx = mp.get_context("spawn")
    ready, release = ctx.Event(), ctx.Event()
    child = ctx.Process(target=_hold, args=(path, ready, release))
    child.start()
    try:
        assert ready.wait(60)
        with pytest.raises(RunLocked, match=r"another run is using .*run\.ckpt\.json.* \(process \d+\)"), RunLock(path):
            pass
    finally:
        release.set()
        child.join(30)
    with RunLock(path):  # free again once the holder is gone
        assert Path(path + ".lock").exists()
    assert not Path(path + ".lock").exists()


def test_run_lock_of_a_killed_process_is_released(tmp_path: Path) -> None:
    path = str(tmp_path / "run.ckpt.json")
    ctx = mp.get_context("spawn")
    ready, release = ctx.Event(), ctx.Event()
    child = ctx.Process(target=_hold, args=(path, ready, release))
    child.start()
    assert ready.wait(60)
    child.kill()
    child.join(30)
    time.sleep(0.1)
    with RunLock(path):
        pass


def test_output_checks(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match=r"--out .*r\.png.*ending in \.json"):
        check_output_file(tmp_path / "r.png", flag="--out", suffix=".json")
    (tmp_path / "d.json").mkdir()
    with pytest.raises(ValueError, match="is a directory"):
        check_output_file(tmp_path / "d.json", flag="--out", suffix=".json")
    made = check_output_file(tmp_path / "new" / "sub" / "r.json", flag="--out", suffix=".json")
    assert made.parent.is_dir()
    (tmp_path / "file").write_text("x")
    with pytest.raises(ValueError, match="cannot create folder"):
        check_output_file(tmp_path / "file" / "r.json", flag="--out")
    if os.geteuid() != 0:  # root may write anywhere
        ro = tmp_path / "ro"
        ro.mkdir(mode=0o555)
        with pytest.raises(ValueError, match="not writable"):
            check_output_file(ro / "r.json", flag="--out")
    with pytest.raises(ValueError, match="--out and --checkpoint are the same file"):
        distinct_files({"--out": tmp_path / "a.json", "--checkpoint": tmp_path / "." / "a.json"})


def test_schema_validation_names_the_first_problem() -> None:
    schema = {"type": "object", "required": ["n"], "properties": {"n": {"type": "integer", "minimum": 1},
              "xs": {"type": "array", "items": {"type": "number"}}}}  # fmt: skip
    validate({"n": 3, "xs": [1.0, 2]}, schema)
    for bad, message in (
        ({}, r"\$: missing 'n'"),
        ({"n": True}, r"\$\.n: expected integer, got True"),
        ({"n": 0}, r"\$\.n: expected a value >= 1"),
        ({"n": 1, "xs": [1.0, "a"]}, r"\$\.xs\[1\]: expected number"),
        ([], "expected object"),
    ):
        with pytest.raises(InvalidState, match=message):
            validate(bad, schema)


def test_flight_log_text_is_what_csv_writer_writes(tmp_path: Path) -> None:
    """EvaluationLog joins its CSV lines itself (csv.writer cost as much as a short flight): byte for byte what
    csv.writer writes of csv_row(rows()), on real flights and on awkward values (quotes, commas, line breaks,
    None, bools, ints, negative zero, tiny and huge floats, an error message, columns constant over the batch)."""
    import csv
    import io

    import numpy as np

    from quadmpc_env import FlightConfig
    from tuners._io import EvaluationLog
    from tuners.objective import Evaluation, FlightObjective
    from tuners.run import evaluation_log

    obj = FlightObjective("spiral", FlightConfig(duration=1.0))
    X = np.random.default_rng(3).uniform(-1, 1, (4, 28))
    X[0, 0] = -0.0
    X[:, 5] = 0.25  # a column the same in every row (formatted once) ...
    X[:, 6] = 0.0
    X[1, 6] = -0.0  # ... and one equal in every row but not bit for bit
    ev = obj.evaluate(X)
    odd = dict(ev.metrics[1], crash_reason='said "no", then\r\nstopped', scenario=None, crashed=True, steps=7)
    odd["fitness"] = 1e-300
    odd["rmse"] = np.float64(0.1)  # a user objective's metrics may hold numpy scalars
    odd["max_error"] = math.inf
    odd["scenario_seed"] = [1, 2]  # a list, written with its commas (quoted)
    ev = Evaluation(fitness=np.array([ev.fitness[0], 1e300, -0.0, 5.0]), metrics=(ev.metrics[0], odd, {}, ev.metrics[3]),
                    errors=((2, "ValueError: bad, very bad"),))  # fmt: skip
    log = evaluation_log(tmp_path / "r.flights.csv", 28, obj)
    Xn = X.copy()
    Xn[3] = np.nan  # a row that could not be flown (its integer parameters empty, no cast warning)
    for X_, wall in ((X, 12.3456789), (X, 0.0), (Xn, 1234567.891)):
        buf = io.StringIO(newline="")
        csv.writer(buf).writerows(log.csv_row(r) for r in log.rows(40, X_, ev, 3, wall))  # type: ignore[arg-type]
        assert log.csv_text(40, X_, ev, 3, wall) == buf.getvalue()  # type: ignore[arg-type]
    # a log given only physical() (per row, no batch decode) writes the same text as the decoded batch
    per_row = EvaluationLog(
        tmp_path / "p.csv", 28, names=log.names, metric_names=log.metric_names, physical=obj.physical
    )
    assert per_row.csv_text(40, X, ev, 3, 1.0) == log.csv_text(40, X, ev, 3, 1.0)  # type: ignore[arg-type]
    assert per_row.rows(40, X, ev, 3, 1.0) == log.rows(40, X, ev, 3, 1.0)  # type: ignore[arg-type]
    assert ",nan," in buf.getvalue().splitlines()[-1] and ",-9223372036854775808," not in buf.getvalue()
    log.open(0)
    log.append(40, X, ev, 3, 1.0)
    import pandas as pd

    back = pd.read_csv(log.path, keep_default_na=False)
    assert list(back.columns) == log.columns and len(back) == 4
    assert back.loc[1, "crash_reason"] == 'said "no", then\r\nstopped'
    assert back.loc[2, "error"] == "ValueError: bad, very bad"


def test_flight_log_of_a_vector_without_entries_matches_csv_writer() -> None:
    import csv
    import io

    import numpy as np

    from tuners._io import EvaluationRows
    from tuners.objective import Evaluation

    rows = EvaluationRows(0, metric_names=("rmse",))
    ev = Evaluation(fitness=np.array([1.0, 2.5]), metrics=({"rmse": 0.5}, {"rmse": None}))
    X = np.zeros((2, 0))
    buf = io.StringIO(newline="")
    csv.writer(buf).writerows(rows.csv_row(r) for r in rows.rows(0, X, ev, 1, 0.5))
    from tuners._io import EvaluationLog

    log = EvaluationLog("unused.csv", 0, metric_names=("rmse",))
    assert log.csv_text(0, X, ev, 1, 0.5) == buf.getvalue() == "0,1,0.5,1.0,,0.5\r\n1,1,0.5,2.5,,\r\n"
