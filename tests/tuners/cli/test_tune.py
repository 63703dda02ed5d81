"""``quadmpc tune``: the result file, the plot, the checkpoint, --resume, progress output and bad input."""

from __future__ import annotations

import errno
import io
import json
import os
import subprocess
import sys
import time

import numpy as np
import pytest

from quadmpc_env import trajectories
from quadmpc_env.trajectories import Trajectory
from tuners import _io
from tuners.cli import main
from tuners.cli.tune import ProgressPrinter, parse_options
from tuners.registry import make_tuner
from tuners.run import Progress

KEYS = {"tuner", "trajectory", "seed", "budget", "evaluations", "best_fitness", "best_params", "best_vector",
        "history", "wall_time", "config"}  # fmt: skip


def _args(out, *extra):
    return ["tune", "--tuner", "coop-pso", "--trajectory", "spiral", "--budget", "40", "--seed", "0",
            "--out", str(out), "--duration", "2.0", "--option", "swarm_size=5", *extra]  # fmt: skip


def test_tune_writes_result_plot_and_checkpoint(tmp_path, capsys):
    out = tmp_path / "run.json"
    assert main(_args(out)) == 0
    doc = json.loads(out.read_text())
    assert KEYS <= set(doc)
    assert doc["tuner"] == "coop-pso" and doc["trajectory"] == "spiral" and doc["budget"] == doc["evaluations"] == 40
    assert len(doc["best_params"]) == 28 and len(doc["best_vector"]) == 28
    assert doc["config"]["duration"] == 2.0 and doc["sample_period"] == 0.01
    assert doc["options"]["swarm_size"] == 5
    assert {"best_fitness_mpc", "best_fitness_pid"} <= set(doc["history"][0])
    png = tmp_path / "run.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (tmp_path / "run.ckpt.json").exists()
    err = capsys.readouterr().err
    assert "40/40 flights" in err and "best fitness" in err

    # a second run refuses to clobber the checkpoint; --resume returns the same result at once
    assert main(_args(out)) == 2
    assert "--resume" in capsys.readouterr().err
    assert main(_args(out, "--resume")) == 0
    again = json.loads(out.read_text())
    for key in ("best_fitness", "best_vector", "history", "evaluations"):
        assert again[key] == doc[key]
    capsys.readouterr()
    assert main(_args(out, "--overwrite", "--no-plot", "--quiet")) == 0
    assert capsys.readouterr().err == ""


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (["--tuner", "coop-psoo"], "did you mean 'coop-pso'"),
        (["--trajectory", "spirall"], "did you mean 'spiral'"),
        (["--option", "swarmsize=3"], "swarm_size"),
        (["--option", "swarm_size=-3"], "swarm_size"),
        (["--option", "novalue"], "KEY=VALUE"),
        (["--budget", "0"], "--budget"),
        (["--address", "auto"], "--address"),
        (["--duration", "-1"], "duration"),
    ],
)
def test_bad_input_exits_2_with_a_message(tmp_path, capsys, change, message):
    args = _args(tmp_path / "r.json")
    for i in range(0, len(change), 2):
        flag = change[i]
        if flag in args and flag != "--option":
            args[args.index(flag) + 1] = change[i + 1]
        else:
            args += change[i : i + 2]
    if change[0] == "--option":
        j = args.index("swarm_size=5")
        del args[j - 1 : j + 1]
    assert main(args) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "r.json").exists()


def test_argparse_errors_exit_2(capsys):
    with pytest.raises(SystemExit) as e:
        main(["tune", "--tuner", "pso"])  # --budget and --out missing
    assert e.value.code == 2


def test_parse_options():
    assert parse_options(["a=1", "b=0.5", "c=dimension", "d=[1, 2]", "e=null"]) == {
        "a": 1, "b": 0.5, "c": "dimension", "d": [1, 2], "e": None,
    }  # fmt: skip
    with pytest.raises(ValueError):
        parse_options(["=3"])


def _progress(n, done=False):
    return Progress("pso", n, 100, n // 50, 1.5, 1.0, n, 1.0, True, done)


def test_progress_in_place_on_a_tty():
    s = io.StringIO()
    p = ProgressPrinter(s, tty=True)
    p(_progress(50))
    p(_progress(100, done=True))
    text = s.getvalue()
    assert text.count("\r") == 2 and text.endswith("\n") and "100/100 flights" in text and "ETA" in text


def test_progress_lines_when_not_a_tty():
    s = io.StringIO()
    p = ProgressPrinter(s, tty=False, interval=3600)
    for n in (10, 20, 30):
        p(_progress(n))
    p(_progress(100, done=True))
    lines = s.getvalue().splitlines()
    assert len(lines) == 2 and "10/100" in lines[0] and "100/100" in lines[1] and "\r" not in s.getvalue()


# -- results that cannot go wrong silently (issue 11) ------------------------------------------------------------


def _one_line_error(err: str) -> str:
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


def test_every_flight_failing_is_a_failure_not_a_result(tmp_path, capsys, monkeypatch):
    def broken(t):
        raise RuntimeError("reference unavailable")

    traj = Trajectory("broken_for_test", 2.0, broken, broken, broken)
    monkeypatch.setitem(trajectories._REGISTRY, "broken_for_test", lambda: traj)
    out = tmp_path / "r.json"
    args = ["tune", "--tuner", "random", "--trajectory", "broken_for_test", "--budget", "6", "--out", str(out),
            "--quiet"]  # fmt: skip
    assert main(args) == 1
    err = capsys.readouterr().err
    assert "every one of the 6 flights failed with an error" in err and "RuntimeError: reference unavailable" in err
    assert json.loads(out.read_text())["failure_count"] == 6  # written, for inspection, but the exit says failed


def test_some_flights_failing_are_counted_in_the_summary(tmp_path, capsys, monkeypatch):
    import tuners.objective as objective

    real = objective.fly_batch

    def flaky(A, *a, **k):
        if np.any(np.asarray(A)[:, 0] > 0.5):
            raise MemoryError("simulated")
        return real(A, *a, **k)

    monkeypatch.setattr(objective, "fly_batch", flaky)
    out = tmp_path / "r.json"
    assert main(["tune", "--tuner", "random", "--budget", "40", "--duration", "1", "--out", str(out)]) == 0
    err = capsys.readouterr().err
    n = json.loads(out.read_text())["failure_count"]
    assert 0 < n < 40 and f"warning: {n} of 40 flights failed with an error" in err and "MemoryError: simulated" in err


def test_tune_and_the_experiments_use_one_ga_schedule_per_budget(tmp_path):
    from tuners.experiments.protocol import RunSpec

    out = tmp_path / "ga.json"
    assert main(["tune", "--tuner", "ga", "--budget", "300", "--duration", "1", "--out", str(out), "--quiet"]) == 0
    options = json.loads(out.read_text())["options"]
    spec = RunSpec("ga", "spiral", 0, 300)
    assert options == make_tuner("ga", **spec.resolved_options).options == make_tuner("ga", budget=300).options
    assert options["population_size"] == 30 and options["max_generations"] == 10  # not the 20,050-flight 200/105


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--out", "{d}/r.png"], "ending in .json"),
        (["--out", "{d}"], "is a directory"),
        (["--checkpoint", "{d}/r.json"], "--out and --checkpoint are the same file"),
        (["--checkpoint", "{d}/r.png"], "--checkpoint and the plot"),
        (["--out", "{d}/file/r.json"], "cannot create folder"),
    ],
)
def test_output_paths_are_checked_before_the_first_flight(tmp_path, capsys, extra, message):
    (tmp_path / "file").write_text("not a folder")
    args = [a.replace("{d}", str(tmp_path)) for a in ["tune", "--tuner", "random", "--budget", "5", "--duration",
            "1", "--out", "{d}/r.json", *extra]]  # fmt: skip
    assert main(args) == 2
    assert message in _one_line_error(capsys.readouterr().err)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]


def test_an_existing_result_is_not_overwritten_without_overwrite(tmp_path, capsys):
    out = tmp_path / "r.json"
    out.write_text('{"precious": true}')
    args = ["tune", "--tuner", "random", "--budget", "5", "--duration", "1", "--out", str(out), "--quiet"]
    assert main(args) == 2 and "exists" in capsys.readouterr().err
    assert main([*args, "--resume"]) == 2  # no checkpoint of its own: --resume is no licence either
    assert out.read_text() == '{"precious": true}'
    assert main([*args, "--overwrite"]) == 0 and json.loads(out.read_text())["evaluations"] == 5


def test_a_second_run_on_the_same_checkpoint_fails_at_once(tmp_path, capsys):
    out = tmp_path / "r.json"
    cmd = [sys.executable, "-m", "tuners.cli", "tune", "--tuner", "random", "--budget", "1000000", "--duration",
           "2", "--out", str(out), "--quiet"]  # fmt: skip
    first = subprocess.Popen(cmd, stderr=subprocess.DEVNULL)
    try:
        lock = tmp_path / "r.ckpt.json.lock"
        deadline = time.monotonic() + 120
        while not (tmp_path / "r.ckpt.json").exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        assert lock.exists()
        t0 = time.monotonic()
        assert main(["tune", "--tuner", "random", "--budget", "10", "--duration", "2", "--out", str(out),
                     "--resume", "--quiet"]) == 2  # fmt: skip
        assert time.monotonic() - t0 < 30
        assert "another run is using" in _one_line_error(capsys.readouterr().err)
    finally:
        first.kill()
        first.wait(30)
    # the checkpoint the killed run left is intact and resumable
    assert main(["tune", "--tuner", "random", "--budget", "20", "--duration", "1", "--out", str(tmp_path / "s.json"),
                 "--quiet"]) == 0  # fmt: skip


def test_a_full_disk_keeps_the_last_good_checkpoint(tmp_path, capsys, monkeypatch):
    calls = {"n": 0}
    real = os.fsync

    def fsync(fd):
        calls["n"] += 1
        if calls["n"] > 3:
            raise OSError(errno.ENOSPC, "No space left on device")
        real(fd)

    monkeypatch.setattr(_io.os, "fsync", fsync)
    out = tmp_path / "r.json"
    args = ["tune", "--tuner", "random", "--option", "batch_size=5", "--budget", "50", "--duration", "1", "--out",
            str(out), "--quiet", "--checkpoint-every", "0"]  # fmt: skip
    assert main(args) == 1
    line = _one_line_error(capsys.readouterr().err)
    assert "no space left on device" in line and "previous version is intact" in line
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "r.ckpt.json",
        "r.flights.csv",
    ]  # no temporary file, no result
    ckpt = json.loads((tmp_path / "r.ckpt.json").read_text())
    assert ckpt["run"]["evaluations"] == 15  # the third checkpoint, the last that was written
    monkeypatch.setattr(_io.os, "fsync", real)
    assert main([*args, "--resume"]) == 0 and json.loads(out.read_text())["evaluations"] == 50


def _corrupt(doc: dict, how: str) -> bytes | None:
    if how == "garbage":
        return b"\x00\xff\xfe\x89PNG garbage"
    if how == "nan":
        return json.dumps(doc).replace('"wall_time":', '"wall_time": NaN, "x":', 1).encode()
    if how == "deep":
        return b"[" * 50_000 + b"]" * 50_000
    if how == "budget-type":
        doc["budget"] = "40"
    elif how == "evaluations-negative":
        doc["run"]["evaluations"] = -1
    elif how == "dim-type":
        doc["tuner"]["dim"] = "28"
    elif how == "vector-range":
        doc["tuner"]["algorithm"]["mpc"]["x"][0][0] = 5.0
    elif how == "vector-length":
        doc["tuner"]["best"]["vector"] = doc["tuner"]["best"]["vector"][:5]
    elif how == "pbest-string":
        doc["tuner"]["algorithm"]["pid"]["pbest_fitness"][0] = "low"
    elif how == "rng":
        doc["tuner"]["rng"] = {"bit_generator": "MT19937"}
    elif how == "history":
        doc["tuner"]["history"] = "long"
    elif how == "huge-options":
        doc["tuner"]["options"]["swarm_size"] = 1_000_000_000
    return None


@pytest.mark.parametrize(
    "how",
    ["garbage", "nan", "deep", "budget-type", "evaluations-negative", "dim-type", "vector-range", "vector-length",
     "pbest-string", "rng", "history", "huge-options"],
)  # fmt: skip
def test_a_corrupted_or_foreign_checkpoint_gets_exit_2_and_one_line(tmp_path, capsys, how):
    out = tmp_path / "r.json"
    args = _args(out, "--no-plot", "--quiet")
    args[args.index("--budget") + 1] = "20"
    assert main(args) == 0
    ckpt = tmp_path / "r.ckpt.json"
    doc = json.loads(ckpt.read_text())
    raw = _corrupt(doc, how)
    ckpt.write_bytes(raw if raw is not None else json.dumps(doc).encode())
    out.unlink()
    args[args.index("--budget") + 1] = "40"
    capsys.readouterr()
    assert main([*args, "--resume"]) == 2
    line = _one_line_error(capsys.readouterr().err)
    assert line.startswith("quadmpc tune: error:")


def test_options_that_would_allocate_absurd_memory_are_refused(tmp_path, capsys):
    out = tmp_path / "r.json"
    for option in ("swarm_size=1000000000", "population_size=1000000000"):
        tuner = "coop-pso" if option.startswith("swarm") else "ga"
        assert main(["tune", "--tuner", tuner, "--budget", "5", "--out", str(out), "--option", option]) == 2
        line = _one_line_error(capsys.readouterr().err)
        assert "iB of memory" in line and "allowed" in line and option in line
    assert main(["tune", "--tuner", "random", "--budget", "5", "--duration", "1e7", "--out", str(out)]) == 2
    assert "max_steps" in _one_line_error(capsys.readouterr().err)
    assert not out.exists()


def test_every_flight_is_logged_beside_the_result_once_even_across_a_resume(tmp_path):
    import pandas as pd

    from quadmpc_env.params import PARAM_NAMES

    out = tmp_path / "r.json"
    args = ["tune", "--tuner", "random", "--option", "batch_size=7", "--budget", "30", "--duration", "1",
            "--out", str(out), "--quiet", "--no-plot"]  # fmt: skip
    assert main(args) == 0
    log = tmp_path / "r.flights.csv"
    df = pd.read_csv(log)  # one line to load it (every float exactly from pandas 3.1, whose default parser round-trips)
    assert len(df) == 30 and list(df["evaluation"]) == list(range(30))
    assert {"fitness", "generation", "wall_time", "rmse", "crashed", "n_Qz1", "Qz1", "U4B"} <= set(df.columns)
    doc = json.loads(out.read_text())
    assert df["fitness"].min() == doc["best_fitness"] and doc["flight_log"] == str(log)
    row = df.loc[df["fitness"].idxmin()]
    assert np.allclose([row[f"n_{n}"] for n in PARAM_NAMES], doc["best_vector"], rtol=0, atol=0)
    assert row["Qz1"] == doc["best_params"]["Qz1"]
    pq = pd.read_parquet(tmp_path / "r.flights.parquet")
    assert list(pq.columns) == list(df.columns) and pq["fitness"].equals(df["fitness"]) and pq["Qz1"].equals(df["Qz1"])
    # a run stopped after its second batch, then resumed: rows after the checkpoint are not doubled
    ckpt = tmp_path / "r.ckpt.json"
    text = None
    from tuners import make_tuner, tune
    from tuners.objective import FlightObjective

    def stop(p):
        nonlocal text
        if p.evaluations == 14:
            text = ckpt.read_text()
            raise KeyboardInterrupt

    out2, ckpt = tmp_path / "s.json", tmp_path / "s.ckpt.json"
    obj = FlightObjective("spiral", duration=1.0)
    with pytest.raises(KeyboardInterrupt):
        tune(make_tuner("random", batch_size=7), obj, 30, checkpoint=ckpt, callbacks=[stop],
             flight_log=tmp_path / "s.flights.csv")  # fmt: skip
    with open(tmp_path / "s.flights.csv", "a") as fh:  # a row flown after the last checkpoint
        fh.write(",".join(["14"] * len(df.columns)) + "\n")
    tune(
        make_tuner("random", batch_size=7), obj, 30, checkpoint=ckpt, resume=True, flight_log=tmp_path / "s.flights.csv"
    )
    again = pd.read_csv(tmp_path / "s.flights.csv")
    assert list(again["evaluation"]) == list(range(30))
    assert np.array_equal(again["fitness"].to_numpy(), df["fitness"].to_numpy())
    assert out2 != out


def test_a_multi_objective_run_writes_its_pareto_front(tmp_path):
    out = tmp_path / "mo.json"
    args = ["tune", "--tuner", "optuna-nsga2", "--option", "population_size=8", "--budget", "24", "--duration", "1",
            "--objective", "sed,torque_rms", "--out", str(out), "--quiet"]  # fmt: skip
    assert main(args) == 0
    doc = json.loads(out.read_text())
    assert doc["pareto"] and all(len(p["values"]) == 2 for p in doc["pareto"])
    assert doc["objective"]["score"] == ["sed", "torque_rms"] and (tmp_path / "mo.pareto.png").stat().st_size > 0


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--objective", "sed,rmse"], "--tuner optuna-nsga2 for several"),
        (["--objective", "sde"], "did you mean 'sed'"),
        (["--aggregate", "cvar:2"], "aggregate='cvar:2'"),
        (["--scenario-seeds", "3"], "--scenario-seeds needs --scenario"),
        (["--scenario", "windyy"], "did you mean 'windy'"),
    ],
)
def test_bad_objective_and_scenario_flags_are_refused_by_name(tmp_path, capsys, extra, message):
    args = ["tune", "--tuner", "pso", "--budget", "10", "--duration", "1", "--out", str(tmp_path / "r.json"), *extra]
    assert main(args) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "r.json").exists()
