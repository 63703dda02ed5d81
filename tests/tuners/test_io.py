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
    log.close()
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


def test_flight_log_of_lazy_flight_metrics_matches_their_dicts(tmp_path: Path) -> None:
    """FlightObjective's metrics are a BatchMetrics (a row's dict is built when read); the log formats them from
    the result rows: the same text as from the dicts and as csv.writer of csv_row, on crashed and completed
    flights, per-row scenarios with seeds, and a scenario name that needs quoting."""
    import csv
    import io

    import numpy as np

    from quadmpc_env import FlightConfig, Scenario, fly_batch
    from tuners.objective import Evaluation, FlightObjective
    from tuners.run import evaluation_log

    cfg = FlightConfig(duration=1.0, max_position_error=1.5)
    obj = FlightObjective("spiral", cfg)
    X = np.random.default_rng(5).uniform(0, 1, (6, 28))
    X[0] = 1.0  # every gain at its top: this one diverges
    odd = Scenario(name='gust, "strong"', wind=(3.0, 0.0, 0.0), seed=7)
    res = fly_batch(X, "spiral", cfg, scenario=["realistic", "nominal", odd, "noisy", "nominal", odd])
    crashed = res.crashed
    assert crashed.any() and not crashed.all()  # both kinds of row are formatted
    lazy = Evaluation(fitness=res.fitness, metrics=res.all_metrics(), errors=((2, "E: x, y"),))
    dicts = Evaluation(fitness=res.fitness, metrics=tuple(res.all_metrics()), errors=lazy.errors)
    log = evaluation_log(tmp_path / "r.flights.csv", 28, obj)
    assert log._flight_metrics_text(lazy.metrics) is not None and log._flight_metrics_text(dicts.metrics) is None
    buf = io.StringIO(newline="")
    csv.writer(buf).writerows(log.csv_row(r) for r in log.rows(3, X, dicts, 2, 4.5))
    assert log.csv_text(3, X, lazy, 2, 4.5) == log.csv_text(3, X, dicts, 2, 4.5) == buf.getvalue()
    assert lazy.metrics[2]["scenario"] == odd.name and lazy.metrics[2]["scenario_seed"] == 7
    assert lazy.metrics == dicts.metrics and list(lazy.metrics)[-1] is lazy.metrics[-1]  # built once, then kept


def test_flight_log_parquet_from_kept_batches_equals_the_csv_read_back(tmp_path: Path) -> None:
    """The Parquet copy is built from the batches in memory, not by parsing the CSV: the same table as the CSV
    read back with the log's schema, with crashed and completed flights and per-row scenarios; a column's type does
    not depend on the values (no crash: crash_time still float64; no error: error still a string)."""
    import numpy as np
    import pyarrow as pa
    import pyarrow.parquet as pq

    from quadmpc_env import FlightConfig, fly_batch
    from tuners.objective import Evaluation, FlightObjective
    from tuners.run import evaluation_log

    cfg = FlightConfig(duration=1.0, max_position_error=1.5)
    obj = FlightObjective("spiral", cfg)
    log = evaluation_log(tmp_path / "r.flights.csv", 28, obj)
    log.open(0)
    X = np.random.default_rng(2).uniform(0, 1, (5, 28))
    X[1] = 1.0  # diverges
    for k, scen in enumerate((None, ["windy", "nominal", "realistic", "noisy", "windy"])):
        res = fly_batch(X, "spiral", cfg, scenario=scen)
        log.append(5 * k, X, Evaluation(fitness=res.fitness, metrics=res.all_metrics()), k, 0.123456789 * (k + 1))
        X = X[::-1].copy()
    log.flush()  # both batches waited, and are written as one block
    assert log._kept is not None and log._kept_rows == 10
    out = log.finish()
    assert out is not None and log._fh is None
    table = pq.read_table(out)
    assert table.equals(log.csv_table()) and table.num_rows == 10
    assert table.column("crashed").to_pylist().count(True) == 2
    assert table.column("scenario").to_pylist()[5:] == ["windy", "nominal", "realistic", "noisy", "windy"]
    # one completed flight only: same column types as above
    log2 = evaluation_log(tmp_path / "s.flights.csv", 28, obj)
    log2.open(0)
    res = fly_batch(X[2:3], "spiral", cfg)
    log2.append(0, X[2:3], Evaluation(fitness=res.fitness, metrics=res.all_metrics()), 0, 1.0)
    t2 = pq.read_table(log2.finish())
    assert t2.schema.equals(table.schema)
    assert t2.schema.field("crash_time").type == pa.float64() and t2.schema.field("error").type == pa.string()
    # a batch with an error is not typed in memory: the copy is read from the CSV, with the same schema
    log3 = evaluation_log(tmp_path / "e.flights.csv", 28, obj)
    log3.open(0)
    bad = Evaluation(fitness=res.fitness, metrics=res.all_metrics(), errors=((0, "E: boom"),))
    log3.append(0, X[2:3], bad, 0, 1.0)
    assert log3._kept is None
    t3 = pq.read_table(log3.finish())
    assert t3.schema.equals(table.schema) and t3.column("error").to_pylist() == ["E: boom"]


def test_flight_log_parquet_of_other_objectives_is_typed_by_pyarrow(tmp_path: Path) -> None:
    """Only one flight's metrics get the flight metric types: a multi-scenario objective's columns are means
    (steps 50.0) and a user objective's are its own (a 'steps' of 2.5); their Parquet copies used to fail the run
    at its end (ArrowInvalid: CSV conversion error to int64), losing the result. Batches the table cannot hold
    exactly (a non-finite integer result, no wall time) are read back from the CSV instead."""
    import numpy as np
    import pyarrow as pa
    import pyarrow.parquet as pq

    from quadmpc_env import FlightConfig, fly_batch
    from quadmpc_env.closed_loop import RESULT_NAMES
    from tuners import make_tuner, tune
    from tuners._io import EvaluationLog
    from tuners.objective import Evaluation, FlightObjective
    from tuners.run import evaluation_log

    obj = FlightObjective("spiral", duration=0.3, scenarios="windy", scenario_seeds=[1, 2])
    res = tune(make_tuner("random", batch_size=4, seed=1), obj, 8, flight_log=tmp_path / "m.flights.csv")
    table = pq.read_table(tmp_path / "m.flights.parquet")
    assert res.evaluations == 8 and table.num_rows == 8 and table.schema.field("steps").type == pa.float64()
    assert set(table.column("scenario").to_pylist()) == {"windy"}

    user = EvaluationLog(tmp_path / "u.csv", 2, metric_names=("steps", "status"))
    user.open(0)
    user.append(0, np.zeros((1, 2)), Evaluation(fitness=np.ones(1), metrics=({"steps": 2.5, "status": "ok"},)), 0, 1.0)
    t = pq.read_table(user.finish())
    assert t.column("steps").to_pylist() == [2.5] and t.column("status").to_pylist() == ["ok"]

    cfg = FlightConfig(duration=0.3)
    log = evaluation_log(tmp_path / "n.flights.csv", 28, FlightObjective("spiral", cfg))
    X = np.random.default_rng(0).uniform(0, 1, (3, 28))
    rows = fly_batch(X, "spiral", cfg).rows.copy()
    rows[1, RESULT_NAMES.index("qp_fallbacks")] = np.nan
    from quadmpc_env.flight import BatchMetrics

    log.open(0)
    log.append(0, X, Evaluation(fitness=rows[:, 0].copy(), metrics=BatchMetrics(rows, cfg)), 0, 1.0)
    log.flush()
    assert log._kept is None  # NaN in an integer column: the copy is read from the CSV
    assert pq.read_table(log.finish()).column("qp_fallbacks").to_pylist()[1] is None
    log2 = evaluation_log(tmp_path / "w.flights.csv", 28, FlightObjective("spiral", cfg))
    log2.open(0)
    good = BatchMetrics(fly_batch(X, "spiral", cfg).rows, cfg)
    log2.append(0, X, Evaluation(fitness=good.rows[:, 0].copy(), metrics=good), 0, None)  # type: ignore[arg-type]
    assert log2._kept is None and pq.read_table(log2.finish()).column("wall_time").to_pylist() == [None] * 3


def test_flight_log_appended_without_open_leaves_no_file_open(tmp_path: Path) -> None:
    import gc
    import warnings

    import numpy as np

    from tuners._io import EvaluationLog
    from tuners.objective import Evaluation

    log = EvaluationLog(tmp_path / "a.csv", 1)
    ev = Evaluation(fitness=np.ones(1))
    with warnings.catch_warnings():
        warnings.simplefilter("error", ResourceWarning)
        log.append(0, np.zeros((1, 1)), ev, 0, 1.0)
        log.append(1, np.zeros((1, 1)), ev, 0, 1.0)
        assert log._fh is None
        del log
        gc.collect()
    assert (tmp_path / "a.csv").read_bytes().count(b"\r\n") == 2


def test_changed_flight_metrics_survive_pickling_concat_and_reach_the_log(tmp_path: Path) -> None:
    """A BatchMetrics dict that was handed out (and maybe changed) is kept through pickling (process and Ray
    workers), copies and concatenation, and the log then formats from the dicts, not from the rows."""
    import copy
    import pickle

    import numpy as np

    from tuners.objective import Evaluation, FlightObjective
    from tuners.run import evaluation_log

    obj = FlightObjective("spiral", duration=0.3)
    X = np.random.default_rng(1).uniform(0, 1, (3, 28))
    ev = obj.evaluate(X)
    ev.metrics[1]["rmse"] = -1.0
    for other in (
        pickle.loads(pickle.dumps(ev)).metrics,
        copy.deepcopy(ev.metrics),
        Evaluation.concat([ev, ev]).metrics,
    ):
        assert other[1]["rmse"] == -1.0
    log = evaluation_log(tmp_path / "c.flights.csv", 28, obj)
    assert log._flight_metrics_text(ev.metrics) is None  # a dict was handed out: formatted from the dicts
    assert log.csv_text(0, X, ev, 0, 1.0).splitlines()[1].split(",")[log.columns.index("rmse")] == "-1.0"
    assert log._flight_metrics_text(obj.evaluate(X).metrics) is not None


def test_flight_log_written_in_blocks_is_byte_identical_to_batch_by_batch(tmp_path: Path) -> None:
    """Told batches of flight metrics wait and are written as one block (cheaper per row): the same bytes and the
    same Parquet copy as writing each batch at once, with other batches (an error, dicts handed out and changed
    before the append) written at once in the told order, and a dict changed after the append not reaching it."""
    import math

    import numpy as np
    import pyarrow.parquet as pq

    from tuners.objective import Evaluation, FlightObjective
    from tuners.run import evaluation_log

    obj = FlightObjective("spiral", duration=0.3)
    rng = np.random.default_rng(4)
    batches = [rng.uniform(0, 1, (3, 28)) for _ in range(6)]
    batches[1][0] = 1.0  # diverges: a crashed row in a block
    now = evaluation_log(tmp_path / "now.flights.csv", 28, obj)
    later = evaluation_log(tmp_path / "later.flights.csv", 28, obj)
    now.WRITE_EVERY_S = 0.0
    later.WRITE_EVERY_S = math.inf
    now.open(0)
    later.open(0)
    first = 0
    per_batch = [(tmp_path / "now.flights.csv").read_bytes().decode()]  # the header, then each batch's own text
    for k, X in enumerate(batches):
        ev = obj.evaluate(X)
        if k == 2:  # a flight that raised: not a block, written at once after what waits
            ev = Evaluation(fitness=ev.fitness, metrics=ev.metrics, errors=((1, "E: boom, twice"),))
        if k == 3:  # a dict handed out and changed before the append: formatted from the dicts, at once
            ev.metrics[0]["rmse"] = -1.0
        per_batch.append(now.csv_text(first, X, ev, k // 2, 0.25 * k + 1e-7))
        for log in (now, later):
            log.append(first, X, ev, k // 2, 0.25 * k + 1e-7)
        if k == 4:
            ev.metrics[1]["rmse"] = -2.0  # after the append: the log has the flown value
        if k == 1:
            assert (tmp_path / "later.flights.csv").read_bytes().count(b"\r\n") == 1  # the header: both wait
        if k == 2:
            assert (tmp_path / "later.flights.csv").read_bytes() == (tmp_path / "now.flights.csv").read_bytes()
        first += len(X)
    assert later._waiting_rows == 6  # batches 4 and 5 wait
    later.flush()
    text = (tmp_path / "later.flights.csv").read_bytes()
    assert text == (tmp_path / "now.flights.csv").read_bytes() == "".join(per_batch).encode()
    assert text.count(b"\r\n") == 19
    lines = text.decode().splitlines()
    assert lines[10].split(",")[later.columns.index("rmse")] == "-1.0"
    assert lines[14].split(",")[later.columns.index("rmse")] != "-2.0"
    a, b = now.finish(), later.finish()
    assert a is not None and b is not None and pq.read_table(a).equals(pq.read_table(b))


def test_flight_log_writes_a_block_when_enough_rows_wait(tmp_path: Path) -> None:
    import math

    import numpy as np

    from tuners.objective import FlightObjective
    from tuners.run import evaluation_log

    obj = FlightObjective("spiral", duration=0.3)
    log = evaluation_log(tmp_path / "r.flights.csv", 28, obj)
    log.WRITE_EVERY_S, log.WRITE_ROWS = math.inf, 5
    log.open(0)
    X = np.random.default_rng(6).uniform(0, 1, (3, 28))

    def lines() -> int:
        return (tmp_path / "r.flights.csv").read_bytes().count(b"\r\n")

    log.append(0, X, obj.evaluate(X), 0, 1.0)
    assert lines() == 1 and log._waiting_rows == 3
    log.append(3, X, obj.evaluate(X), 1, 2.0)  # 6 rows wait: at least WRITE_ROWS
    assert lines() == 7 and log._waiting_rows == 0
    log.append(6, X, obj.evaluate(X), 2, 3.0)
    log.close()  # writes what waits
    assert lines() == 10 and log._fh is None


def test_a_run_log_covers_every_checkpoint_and_a_stopped_run_keeps_every_told_row(tmp_path: Path, monkeypatch) -> None:
    """With rows waiting as long as they like, the run loop writes them before each checkpoint (a resumed run
    keeps the log's first rows the checkpoint covers, so they must be there) and when the run stops."""
    import math

    from tuners import make_tuner, tune
    from tuners._io import EvaluationLog
    from tuners.objective import FlightObjective
    from tuners.run import read_checkpoint

    monkeypatch.setattr(EvaluationLog, "WRITE_EVERY_S", math.inf)
    obj = FlightObjective("spiral", duration=0.3)
    ckpt, csv_path = tmp_path / "r.ckpt.json", tmp_path / "r.flights.csv"
    seen: list[tuple[int, int]] = []

    def check(progress) -> None:
        rows = csv_path.read_bytes().count(b"\r\n") - 1
        seen.append((read_checkpoint(ckpt)["run"]["evaluations"], rows))
        if progress.evaluations >= 12:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        tune(make_tuner("random", batch_size=4, seed=1), obj, 40, checkpoint=ckpt, callbacks=[check],
             flight_log=csv_path)  # fmt: skip
    assert seen == [(4, 4), (8, 8), (12, 12)]
    assert csv_path.read_bytes().count(b"\r\n") == 13
    # every 30 s: no checkpoint between, and the stop still writes the waiting rows
    seen.clear()
    with pytest.raises(KeyboardInterrupt):
        tune(make_tuner("random", batch_size=4, seed=1), obj, 40, checkpoint=tmp_path / "s.ckpt.json",
             callbacks=[lambda p: (_ for _ in ()).throw(KeyboardInterrupt) if p.evaluations >= 8 else None],
             flight_log=tmp_path / "s.flights.csv", checkpoint_every=30.0)  # fmt: skip
    assert (tmp_path / "s.flights.csv").read_bytes().count(b"\r\n") == 9
    assert read_checkpoint(tmp_path / "s.ckpt.json")["run"]["evaluations"] == 8


def test_after_a_failed_log_write_no_checkpoint_covers_rows_that_are_not_in_the_log(
    tmp_path: Path, monkeypatch
) -> None:
    """A write of waiting rows fails (a full disk) in the flush before a checkpoint: the run stops with WriteFailed,
    the log refuses every later write (its file may end in part of a block), so the checkpoint written on the way
    out covers only what the file holds, and the resumed run ends with every evaluation exactly once, in order."""
    import errno
    import math

    from tuners import make_tuner, tune
    from tuners._io import EvaluationLog
    from tuners.objective import FlightObjective
    from tuners.run import read_checkpoint

    monkeypatch.setattr(EvaluationLog, "WRITE_EVERY_S", math.inf)
    writes = {"n": 0, "fail": 2}

    class FullDisk:  # the log's open file; its second write fails once
        def __init__(self, fh) -> None:
            self.fh = fh

        def write(self, text: str) -> int:
            writes["n"] += 1
            if writes["n"] == writes["fail"]:
                self.fh.write(text[: len(text) // 2])  # part of the block reached the disk
                raise OSError(errno.ENOSPC, "No space left on device")
            return self.fh.write(text)

        def __getattr__(self, name: str):
            return getattr(self.fh, name)

    opened = EvaluationLog.open

    def open_full(self, keep: int) -> None:
        opened(self, keep)
        self._fh = FullDisk(self._fh)

    monkeypatch.setattr(EvaluationLog, "open", open_full)
    obj = FlightObjective("spiral", duration=0.3)
    ckpt, csv_path = tmp_path / "r.ckpt.json", tmp_path / "r.flights.csv"
    with pytest.raises(WriteFailed, match="No space left on device"):
        tune(make_tuner("random", batch_size=4, seed=1), obj, 12, checkpoint=ckpt, flight_log=csv_path)
    assert read_checkpoint(ckpt)["run"]["evaluations"] == 4  # the first write's rows, not the lost ones
    writes["fail"] = -1
    tune(make_tuner("random", batch_size=4, seed=1), obj, 12, checkpoint=ckpt, flight_log=csv_path, resume=True)
    lines = csv_path.read_text().splitlines()
    assert [int(r.split(",")[0]) for r in lines[1:]] == list(range(12))
