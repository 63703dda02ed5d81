from __future__ import annotations

import json
from pathlib import Path

import pytest

import quadmpc_env as q
from quadmpc_env.bench import find_reference
from tuners.cli import bench as cli_bench
from tuners.cli import main
from tuners.cli.bench import format_report, targets


def test_bench_quick_reports_every_figure(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "bench.json"
    png = tmp_path / "scaling.png"
    assert main(["bench", "--quick", "--osqp-flights", "1", "--json", str(out), "--plot", str(png)]) == 0
    text = capsys.readouterr().out
    for phrase in (
        "fresh processes",
        "first flight, empty cache",
        "filled cache",
        "the tuning loop",
        "OSQP",
        "Np \\ Nc",
    ):
        assert phrase in text
    assert "FAIL" not in text and "PASS" not in text  # targets only behind --check
    r = json.loads(out.read_text())
    e = r["engines"]
    assert e["osqp_s_per_flight"] > e["numba_s_per_flight"] > 0
    assert e["speedup_numba_vs_osqp"] == pytest.approx(e["osqp_s_per_flight"] / e["numba_s_per_flight"])
    s = r["startup"]
    assert s["cold"]["first_flight_s"] > s["cached"]["first_flight_s"]
    assert s["cold"]["announced"] and s["cached"]["silent"]
    assert {"then_fly_batch_s", "then_env_step_s", "then_vector_env_step_s"} <= set(s["cold"])
    assert s["cold_one_process"]["first_flight_s"] > s["cached"]["first_flight_s"]  # the compile without the helper
    assert "compiled in its own process alone (QUADMPC_COMPILE_HELPER=0)" in text
    t = r["tune"][0]
    assert t["flights"] == 300 and t["tune_flights_per_s"] > 0 and t["fly_batch_flights_per_s"] > 0
    assert t["overhead_without_flight_log"] > -1.0 and "without the per-flight log (--no-flight-log)" in text
    parts = t["parts"]  # one more run timed inside: its parts lie within it, and the run ends with a checkpoint
    assert 0 < parts["flights_s"] < parts["run_s"] and parts["ask_us_per_batch"] > 0 and parts["tell_us_per_batch"] > 0
    assert parts["checkpoint_writes"] >= 1 and parts["checkpoint_s"] > 0 and parts["flight_log_us_per_flight"] > 0
    assert parts["checkpoint_share"] == pytest.approx(parts["checkpoint_s"] / parts["run_s"])
    assert "one more run timed inside" in text and "checkpoint writes" in text
    if find_reference() is not None:  # the yardstick lives outside the project (shared/perfref)
        x = r["reference"][0]
        assert (
            x["nc"] == 5 and x["reference_us"] > 0 and x["fly_ratio"] == pytest.approx(x["fly_us"] / x["reference_us"])
        )
        assert "beside the hand-written reference" in text and s["cold_over_reference"] > 0
    assert len(r["scaling"]["horizon"]["us_per_step"]) == 4 and png.read_bytes()[:4] == b"\x89PNG"
    real = r["realism"]  # every named scenario beside the ideal flight, and the physics alone
    assert {*q.scenarios.NAMES, "vanishing"} == set(real["us_per_step"]) and real["over_nominal"]["nominal"] == 1.0
    assert real["over_nominal"]["realistic"] == pytest.approx(
        real["us_per_step"]["realistic"] / real["us_per_step"]["nominal"]
    )
    assert "under each scenario beside the ideal flight" in text and "realistic / nominal" in text
    # --check: the same figures, the targets as PASS/FAIL lines; unmeasured ones are said so, not failed
    checked = format_report(r, check=True)
    assert "targets (--check):" in checked and "not measured  protocol_20_runs_le_90min" in checked
    assert set(targets(r)) == set(r["targets"])
    # the machine says whether numpy runs the AVX-512 kernels the committed runs were written with; a projection's
    # comparison with them says why runs may differ where it does not
    from quadmpc_env.bench import numpy_avx512

    assert r["machine"]["numpy_avx512"] is numpy_avx512() and "AVX-512 kernels: " in text
    r["protocol"] = {
        "measured_runs": 6, "workers": 2, "wall_s": 600.0, "runs_wall_s": 1200.0, "worker_cpu_s": 1190.0,
        "projected_20_runs_min": 75.0, "projected_20_runs_min_from_cpu": 74.0, "identical_best_fitness": 3,
        "compared_with_committed": 6,
    }  # fmt: skip
    for avx512 in (True, False):
        r["machine"]["numpy_avx512"] = avx512
        report = format_report(r)
        assert "identical to the committed reproduction in 3 of 6" in report
        assert ("a run can take another path" in report) is not avx512


def test_the_protocol_projection_compares_with_the_committed_reproduction() -> None:
    # the projection's runs are checked against results/reproduction/runs.csv: that file must be found (it was
    # looked for under tuners/ once, and "identical in 0 of 0" went unnoticed)
    committed = cli_bench._committed_runs()
    assert len(committed) == 120
    assert all(v > 0 for v in committed.values())
    assert {k[0] for k in committed} == {"coop-pso", "ga", "pso"}


def test_the_tuning_targets_check_the_paper_flights_and_the_checkpoints_of_short_ones() -> None:
    # goal 3: tune within 10 % of fly_batch at the paper's flight length; on short flights the checkpoints must not
    # dominate (their overhead is reported, not checked)
    def entry(duration: float | None, overhead: float, share: float) -> dict[str, object]:
        return {"duration_s": duration, "overhead": overhead, "parts": {"checkpoint_share": share}}

    def check(*tune: dict[str, object]) -> tuple[bool | None, bool | None]:
        t = targets({"startup": {"cold": {}, "cached": {"import_and_first_flight_s": 0.5}}, "tune": list(tune),
                     "engines": {"speedup_numba_vs_osqp": 300.0}})  # fmt: skip
        return t["tune_within_10pct_of_fly_batch"], t["checkpoints_le_5pct_of_short_flight_runs"]

    assert check(entry(None, 0.03, 0.001), entry(2.0, 0.4, 0.01)) == (True, True)
    assert check(entry(None, 0.12, 0.001), entry(2.0, 0.05, 0.01)) == (False, True)
    assert check(entry(None, 0.03, 0.001), entry(2.0, 0.05, 0.2)) == (True, False)  # a checkpoint every batch
    assert check(entry(None, 0.03, 0.001)) == (True, None)  # --quick: no short flights measured


def test_the_inside_timers_are_taken_off_after_the_run() -> None:
    import tuners.base as base
    import tuners.run as run_mod

    before = (base.Tuner.ask, base.Tuner.tell, run_mod._write_checkpoint)
    with pytest.raises(RuntimeError, match="failed inside the benchmark"):
        cli_bench._timed_parts(lambda: 2)  # a failing run: the timers come off all the same
    parts = cli_bench._timed_parts(lambda: 0)
    assert (base.Tuner.ask, base.Tuner.tell, run_mod._write_checkpoint) == before
    assert parts["checkpoint_writes"] == 0 and parts["run"] >= 0
