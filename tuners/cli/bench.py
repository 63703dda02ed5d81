"""``quadmpc bench``: the flight engine's speed, start-up and tuning overhead, each beside what it is compared to.

One run measures (``quadmpc_env.bench`` for the engine parts):

* per control step, the hand-written numba reference of ``shared/perfref`` beside ``fly`` and ``fly_batch``
  (the reference's ``compare.py`` flight: composite, Np = 20) at Nc = 5, 1 and 10, as ratios project / reference;
* start-up of fresh processes: the first flight with an empty cache beside the reference's cold compile, the
  other entry points after it (fly_batch, env.step, a vector-env step: none may compile again), and the first
  flight with a filled cache, imports included;
* the tuning loop: ``quadmpc tune``'s flights per second beside ``fly_batch`` flying the very same batches, and
  where the rest goes (ask, tell, the per-flight log, checkpoints), at the paper's flight length and on 2 s flights;
* with ``--protocol-runs K``: K complete runs of every method of ``quadmpc reproduce`` at the paper's budget on
  all cores, projected to the 20-run protocol, their best fitness compared with the committed reproduction;
* the OSQP reference path, batches on one and on all threads, a per-component profile and scaling tables;
* per control step under every named scenario beside the ideal flight (the same flights, alternately).

Every comparison is a ratio of two things measured in the same run, so a loaded machine slows both. The targets
(goals of the engine issue) are checks behind ``--check``, which prints PASS/FAIL and exits 1 on a failure; by
default the report only states the figures.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from quadmpc_env import bench as eb

#: Control horizons of the reference comparison (Nc = 5 is ``compare.py``'s).
RATIO_NCS = (5, 1, 10)


def add_parser(sub: Any) -> None:
    p = sub.add_parser(
        "bench",
        help="benchmark the flight engine beside a hand-written reference, start-up and tuning overhead",
        description=(__doc__ or "").split("\n\n")[0],
    )
    p.add_argument("--json", type=Path, help="write every measured number to this JSON file")
    p.add_argument("--plot", type=Path, help="save a figure of the Np x Nc scaling table (PNG)")
    p.add_argument("--quick", action="store_true", help="fewer repeats, Nc = 5 only, smaller tables (for tests)")
    p.add_argument("--check", action="store_true", help="check the targets: print PASS/FAIL, exit 1 on a failure")
    p.add_argument("--reference", metavar="DIR", help="the perfref directory (default: ../shared/perfref)")
    p.add_argument("--osqp-flights", type=int, default=2, help="composite flights timed on the OSQP path (default 2)")
    p.add_argument(
        "--protocol-runs",
        type=int,
        default=0,
        metavar="K",
        help="also run K complete runs of every method of the paper protocol and project the 20-run time "
        "(K=1 takes a few minutes on 2 cores; default 0: skip)",
    )
    p.set_defaults(func=run)


# --------------------------------------------------------------------------------------- tuning overhead


def tune_overhead(
    tuner: str = "coop-pso",
    trajectory: str = "spiral",
    budget: int = 2050,
    duration: float | None = None,
    reps: int = 2,
) -> dict[str, Any]:
    """``quadmpc tune``'s flights per second beside ``fly_batch`` flying the same batches, alternating.

    The run is deterministic (same tuner, seed and flights), so its batches are recorded once and replayed
    through ``fly_batch`` (the engine alone); ``quadmpc tune`` (in this process, quiet, no plot, the default
    checkpoint cadence) then flies exactly those batches plus everything around them: ask, tell, bookkeeping,
    checkpoints, the result file. One more run is timed from inside (:func:`_timed_parts`): ask and tell per
    batch, the per-flight log, its Parquet copy, the checkpoint writes and the result file, so the report says
    where the time beyond the flights goes.
    """
    from quadmpc_env import FlightConfig, fly_batch
    from tuners.cli import main
    from tuners.objective import FlightObjective
    from tuners.registry import make_tuner
    from tuners.run import tune

    cfg = FlightConfig() if duration is None else FlightConfig(duration=duration)
    objective = FlightObjective(trajectory, cfg)
    batches: list[np.ndarray] = []

    class Recorder:
        def evaluate(self, X: np.ndarray) -> Any:
            batches.append(np.array(X))
            return objective.evaluate(X)

        def __call__(self, X: np.ndarray) -> Any:
            return self.evaluate(X).fitness

    tune(make_tuner(tuner, seed=0), Recorder(), budget)
    argv = ["tune", "--tuner", tuner, "--trajectory", trajectory, "--budget", str(budget), "--seed", "0"]
    argv += ["--quiet", "--no-plot", "--overwrite"] + ([] if duration is None else ["--duration", str(duration)])
    t_engine: list[float] = []
    t_tune: list[float] = []
    t_nolog: list[float] = []
    for _ in range(reps):
        t = time.perf_counter()
        for X in batches:
            fly_batch(X, trajectory, cfg)
        t_engine.append(time.perf_counter() - t)
        for extra, times in (([], t_tune), (["--no-flight-log"], t_nolog)):
            with tempfile.TemporaryDirectory() as d:
                t = time.perf_counter()
                if main([*argv, *extra, "--out", str(Path(d) / "run.json")]) != 0:
                    raise RuntimeError("quadmpc tune failed inside the benchmark")
                times.append(time.perf_counter() - t)
    flights = sum(len(X) for X in batches)
    with tempfile.TemporaryDirectory() as d:
        parts = _timed_parts(lambda: main([*argv, "--out", str(Path(d) / "run.json")]))
    n = len(batches)
    return {
        "tuner": tuner,
        "trajectory": trajectory,
        "duration_s": duration,
        "flights": flights,
        "batches": len(batches),
        "batch_size": int(np.median([len(X) for X in batches])),
        "fly_batch_flights_per_s": flights / min(t_engine),
        "tune_flights_per_s": flights / min(t_tune),
        "overhead": min(t_tune) / min(t_engine) - 1.0,
        # the same run without its per-flight log (--no-flight-log): the loop's own cost; the difference is the
        # log's (~80 values per flight as exact text, then the Parquet copy)
        "overhead_without_flight_log": min(t_nolog) / min(t_engine) - 1.0,
        "flight_log_us_per_flight": (min(t_tune) - min(t_nolog)) / flights * 1e6,
        # one more quadmpc tune run, timed inside: where its time beyond the flights went
        "parts": {
            "run_s": parts["run"],
            "flights_s": parts["evaluate"],
            "ask_us_per_batch": parts["ask"] / n * 1e6,
            "tell_us_per_batch": parts["tell"] / n * 1e6,
            "flight_log_us_per_flight": parts["log"] / flights * 1e6,
            "parquet_copy_s": parts["parquet"],
            "checkpoint_writes": int(parts["checkpoint_writes"]),
            "checkpoint_s": parts["checkpoint"],
            "result_file_s": parts["result"],
            "rest_us_per_batch": parts["rest"] / n * 1e6,
            "checkpoint_share": parts["checkpoint"] / parts["run"],
        },
    }


def _timed_parts(run: Any) -> dict[str, float]:
    """``run()`` (one ``quadmpc tune`` in this process) with the parts of its loop timed from inside: the flights
    (``FlightObjective.evaluate``), the tuner's ``ask`` and ``tell``, the per-flight log (appending and writing its
    blocks), its Parquet copy, the checkpoint writes and the result file. Every timer is a wrapper put on the class
    or module for this run only (a few perf_counter calls per batch) and taken off after it. Returns each part's
    seconds, the whole ``run``'s, the ``rest`` of it and the number of ``checkpoint_writes``."""
    import tuners.base as base
    import tuners.cli.tune as cli_tune
    import tuners.run as run_mod
    from tuners._io import EvaluationLog
    from tuners.objective import FlightObjective

    writes = 0
    timing = False  # a timed part is running: a part called inside it (append's or finish's flush) is its time
    where: dict[str, list[tuple[Any, str]]] = {
        "evaluate": [(FlightObjective, "evaluate")],
        "ask": [(base.Tuner, "ask")],
        "tell": [(base.Tuner, "tell")],
        "log": [(EvaluationLog, "append"), (EvaluationLog, "flush")],
        "parquet": [(EvaluationLog, "finish")],  # closes the file first (nothing waits by then: flushed at the end)
        "checkpoint": [(run_mod, "_write_checkpoint")],
        "result": [(cli_tune, "write_json_atomic")],
    }
    acc = dict.fromkeys(where, 0.0)
    saved = []

    def timer(f: Any, key: str) -> Any:
        def timed(*a: Any, **k: Any) -> Any:
            nonlocal timing, writes
            if timing:
                return f(*a, **k)
            timing = True
            t = time.perf_counter()
            try:
                return f(*a, **k)
            finally:
                acc[key] += time.perf_counter() - t
                timing = False
                writes += key == "checkpoint"

        return timed

    for key, places in where.items():
        for owner, name in places:
            f = owner.__dict__[name]
            saved.append((owner, name, f))
            setattr(owner, name, timer(f, key))
    try:
        t = time.perf_counter()
        if run() != 0:
            raise RuntimeError("quadmpc tune failed inside the benchmark")
        whole = time.perf_counter() - t
    finally:
        for owner, name, f in saved:
            setattr(owner, name, f)
    return {**acc, "run": whole, "rest": whole - sum(acc.values()), "checkpoint_writes": float(writes)}


# ------------------------------------------------------------------------------------ protocol projection


def _committed_runs() -> dict[tuple[str, str, int], float]:
    path = Path(__file__).resolve().parents[2] / "results" / "reproduction" / "runs.csv"
    if not path.exists():
        return {}
    with open(path, newline="") as fh:
        return {(r["tuner"], r["trajectory"], int(r["seed"])): float(r["best_fitness"]) for r in csv.DictReader(fh)}


def protocol_projection(runs: int, workers: int | None = None) -> dict[str, Any]:
    """Run ``runs`` complete runs of every method of ``quadmpc reproduce`` (paper budget, all cores); project 20.

    The plan is ordered run index first, so ``runs`` runs are ``runs`` complete sets of the protocol's
    (tuner, trajectory) pairs (with the references and the robustness flights). The protocol's 120 runs keep
    the pool busy to the end but for the last run, so it is projected from the work rather than from the
    subset's own wall time (six runs on two processes leave one idle for minutes): ``(sum of the runs' wall
    times) x 20 / runs / processes + the longest run``. The same from the workers' CPU time says what the work
    takes when the cores are not shared with other jobs. Processes, one per core, each flying its flights on
    one thread: whole runs are independent, so processes need no per-batch synchronisation, and numba threads
    inside them would oversubscribe the cores.
    """
    import resource

    from tuners.experiments.protocol import PAPER_BUDGET
    from tuners.experiments.reproduce import reproduce

    committed = _committed_runs()
    n_workers = workers or os.cpu_count() or 1
    with tempfile.TemporaryDirectory() as d:
        c0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        t = time.perf_counter()
        reproduce(d, runs=runs, budget=PAPER_BUDGET, workers=n_workers, log=lambda _m: None, report=False)
        wall = time.perf_counter() - t
        c1 = resource.getrusage(resource.RUSAGE_CHILDREN)  # the pool's workers, reaped when it closed
        cpu = (c1.ru_utime - c0.ru_utime) + (c1.ru_stime - c0.ru_stime)
        mine, walls = {}, {}
        for f in sorted((Path(d) / "runs").glob("*.json")):
            r = json.loads(f.read_text())
            s = r["spec"]
            key = (s["tuner"], s["trajectory"], int(s["seed"]))
            mine[key] = float(r["best_fitness"])
            walls[key] = float(r["wall_time"])
    same = {k: v for k, v in mine.items() if k in committed}
    rel = [abs(v - committed[k]) / abs(committed[k]) for k, v in same.items()]
    tail = max(walls.values())
    return {
        "measured_runs": len(mine),
        "workers": n_workers,
        "wall_s": wall,
        "runs_wall_s": sum(walls.values()),
        "worker_cpu_s": cpu,
        "projected_20_runs_min": (sum(walls.values()) * 20 / runs / n_workers + tail) / 60.0,
        "projected_20_runs_min_from_cpu": (cpu * 20 / runs / n_workers + tail) / 60.0,
        "compared_with_committed": len(same),
        "identical_best_fitness": sum(1 for k, v in same.items() if v == committed[k]),
        "max_rel_difference": max(rel) if rel else None,
        "runs": {
            f"{k[0]}/{k[1]}/{k[2]}": {"best": v, "committed": committed.get(k), "wall_s": walls[k]}
            for k, v in mine.items()
        },
    }


# ---------------------------------------------------------------------------------------------- report


def measure(args: argparse.Namespace) -> dict[str, Any]:
    import quadmpc_env as q

    ref = eb.find_reference(args.reference)
    res: dict[str, Any] = {"machine": eb.machine(), "reference_dir": None if ref is None else str(ref)}
    if ref is not None:
        res["reference"] = [
            eb.reference_ratios(ref, nc, 5 if args.quick else 9) for nc in RATIO_NCS[: 1 if args.quick else 3]
        ]
    res["startup"] = eb.startup(ref, reps=1 if args.quick else 2)
    res["tune"] = [tune_overhead(budget=300 if args.quick else 2050, reps=2 if args.quick else 3)]
    if not args.quick:  # a run of 2,050 flights of 2 s takes 0.3 s: more repeats for the best of them
        res["tune"].append(tune_overhead(duration=2.0, budget=2050, reps=6))
    if args.protocol_runs > 0:
        res["protocol"] = protocol_projection(args.protocol_runs)
    res["engines"] = eb.engines(quick=args.quick, osqp_flights=args.osqp_flights)
    res["realism"] = eb.realism(quick=args.quick)
    res["profile"] = eb.profile(q.DEFAULT_PARAMS.replace(Np=20, Nc=5))
    res["scaling"] = eb.scaling(quick=args.quick)
    res["targets"] = targets(res)
    return res


def targets(r: dict[str, Any]) -> dict[str, bool | None]:
    """The engine issue's goals, as checks (None: not measured in this run)."""
    t: dict[str, bool | None] = {}
    by_nc = {x["nc"]: x for x in r.get("reference", [])}
    for nc in RATIO_NCS:
        x = by_nc.get(nc)
        t[f"fly_over_reference_le_1.0_nc{nc}"] = None if x is None else x["fly_ratio"] <= 1.0
        t[f"batch_over_reference_le_0.75_nc{nc}"] = None if x is None else x["batch_ratio"] <= 0.75
    s = r["startup"]
    t["cold_first_flight_le_reference_cold"] = (
        None if "cold_over_reference" not in s else s["cold_over_reference"] <= 1.0
    )
    t["no_second_compile_after_first_flight"] = all(v < 0.5 for k, v in s["cold"].items() if k.startswith("then_"))
    t["cached_first_flight_with_imports_le_1s"] = s["cached"]["import_and_first_flight_s"] <= 1.0
    # goal 3: the paper's flights within 10 %; on short flights the checkpoints must not dominate (the short run's
    # overhead itself is reported, not checked: format_report says where it goes)
    full = [x for x in r["tune"] if x["duration_s"] is None]
    t["tune_within_10pct_of_fly_batch"] = None if not full else all(x["overhead"] <= 0.10 for x in full)
    short = [x["parts"] for x in r["tune"] if x["duration_s"] is not None]
    t["checkpoints_le_5pct_of_short_flight_runs"] = (
        None if not short else all(q["checkpoint_share"] <= 0.05 for q in short)
    )
    p = r.get("protocol")
    t["protocol_20_runs_le_90min"] = None if p is None else p["projected_20_runs_min"] <= 90.0
    t["speedup_vs_osqp_ge_100"] = r["engines"]["speedup_numba_vs_osqp"] >= 100
    real = r.get("realism")
    t["realistic_step_le_1.3x_nominal"] = None if real is None else real["over_nominal"]["realistic"] <= 1.3
    return t


def format_report(r: dict[str, Any], check: bool = False) -> str:
    m = r["machine"]
    lines = [
        f"quadmpc bench: {m['cpus']} CPUs, numba {m['numba']}, numpy {m.get('numpy', '?')} (AVX-512 kernels: "
        f"{'yes' if m.get('numpy_avx512') else 'no'}), load average {m['load_average']}",
        "every figure below is a ratio or a pair measured side by side in this run",
        "",
    ]
    if r.get("reference"):
        lines += [
            f"per control step beside the hand-written reference ({r['reference_dir']}; composite, Np = 20, 1 thread):",
            f"  {'Nc':>4}{'reference us':>14}{'fly us':>10}{'ratio':>8}{'fly_batch us':>15}{'ratio':>8}",
        ]
        for x in r["reference"]:
            lines.append(
                f"  {x['nc']:>4}{x['reference_us']:>14.3f}{x['fly_us']:>10.3f}{x['fly_ratio']:>8.2f}"
                f"{x['batch_us']:>15.3f}{x['batch_ratio']:>8.2f}"
            )
    else:
        lines.append("per control step beside the reference: skipped (no shared/perfref here; --reference DIR)")
    s = r["startup"]
    c, w = s["cold"], s["cached"]
    lines += ["", f"fresh processes (best of {s['reps']}):"]
    if "reference_cold" in s:
        rc = s["reference_cold"]
        lines.append(
            f"  first flight, empty cache (compile)   {c['first_flight_s']:6.2f} s   with imports "
            f"{c['import_and_first_flight_s']:.2f} s; the reference's cold compile {rc['first_flight_s']:.2f} s, "
            f"with imports {rc['import_and_first_flight_s']:.2f} s: ratio {s['cold_over_reference']:.2f}"
        )
    else:
        lines.append(f"  first flight, empty cache (compile)   {c['first_flight_s']:6.2f} s")
    one = s["cold_one_process"]
    lines.append(
        f"  the same compiled in its own process alone (QUADMPC_COMPILE_HELPER=0) {one['first_flight_s']:.2f} s, "
        f"with imports {one['import_and_first_flight_s']:.2f} s"
        + ("" if s["compile_helper"] else " (the cold runs above had no helper either: switched off or one core)")
    )
    lines.append(
        "  then, same process: " + ", ".join(f"{k[5:-2]} {v:.3f} s" for k, v in c.items() if k.startswith("then_"))
    )
    lines.append(
        f"  first flight, filled cache            {w['first_flight_s']:6.3f} s   with imports "
        f"{w['import_and_first_flight_s']:.3f} s   (the compile notice appeared: {c['announced']}, "
        f"silent when cached: {w['silent']})"
    )
    lines += ["", "the tuning loop (quadmpc tune beside fly_batch flying the same batches):"]
    for x in r["tune"]:
        d = "full length" if x["duration_s"] is None else f"{x['duration_s']:g} s flights"
        lines.append(
            f"  {x['tuner']} on {x['trajectory']} ({d}), {x['flights']} flights in {x['batches']} batches of "
            f"~{x['batch_size']}: tune {x['tune_flights_per_s']:.0f} flights/s, fly_batch "
            f"{x['fly_batch_flights_per_s']:.0f} flights/s, overhead {100 * x['overhead']:+.1f} %"
        )
        if "overhead_without_flight_log" in x:
            lines.append(
                f"    without the per-flight log (--no-flight-log) {100 * x['overhead_without_flight_log']:+.1f} %; "
                f"the log costs {x['flight_log_us_per_flight']:.0f} us per flight"
            )
        q = x.get("parts")
        if q is not None:
            lines.append(
                f"    one more run timed inside ({1e3 * q['run_s']:.0f} ms, flights {1e3 * q['flights_s']:.0f} ms): "
                f"per batch ask {q['ask_us_per_batch']:.0f} us, tell {q['tell_us_per_batch']:.0f} us, the rest of "
                f"the command {q['rest_us_per_batch']:.0f} us; the log {q['flight_log_us_per_flight']:.1f} us per "
                f"flight and its Parquet copy {1e3 * q['parquet_copy_s']:.1f} ms; {q['checkpoint_writes']} checkpoint "
                f"writes {1e3 * q['checkpoint_s']:.1f} ms ({100 * q['checkpoint_share']:.1f} % of the run); the "
                f"result file {1e3 * q['result_file_s']:.1f} ms"
            )
    p = r.get("protocol")
    if p is not None:
        lines += [
            "",
            f"paper protocol: {p['measured_runs']} runs at the paper's budget on {p['workers']} processes in "
            f"{p['wall_s'] / 60:.1f} min ({p['runs_wall_s'] / 60:.1f} min of runs, {p['worker_cpu_s'] / 60:.1f} min "
            f"of CPU) -> 20 runs projected {p['projected_20_runs_min']:.0f} min (from the CPU time, cores not "
            f"shared: {p['projected_20_runs_min_from_cpu']:.0f} min); best fitness "
            f"identical to the committed reproduction in {p['identical_best_fitness']} of "
            f"{p['compared_with_committed']}",
        ]
        if not m.get("numpy_avx512", True):
            lines.append(
                "  (the committed runs were written where numpy runs its AVX-512 sin/cos/exp/log kernels; here it "
                "runs the C library's, so a run can take another path: docs/experiments.md)"
            )
    e, pr = r["engines"], r["profile"]
    lines += [
        "",
        f"OSQP reference path {e['osqp_s_per_flight']:.3f} s per flight, compiled {e['numba_s_per_flight']:.4f} s "
        f"({e['speedup_numba_vs_osqp']:.0f}x); batch of {e['batch_flights']}: {e['flights_per_s_1thread']:.0f} "
        f"flights/s on 1 thread, {e['flights_per_s_all_threads']:.0f} on {e['threads']} (x{e['parallel_speedup']:.2f})",
        f"one control step (Nc = {pr['nc']}): RK4 {pr['rk4_step_us']:.3f} us, box QP "
        f"{pr['qp_unconstrained_us']:.3f} us (bounds active {pr['qp_bounds_active_us']:.3f} us), PID "
        f"{pr['pid_step_us']:.4f} us, per-flight set-up {pr['per_flight_setup_us']:.2f} us",
        "",
        "us per control step by flight length (composite, 1 thread): "
        + ", ".join(f"{x['duration_s']:.0f} s {x['us_per_step']:.3f}" for x in r["scaling"]["length"]),
    ]
    real = r.get("realism")
    if real is not None:
        lines += [
            "",
            f"per control step under each scenario beside the ideal flight ({real['flights']} {real['trajectory']} "
            f"flights of {real['duration_s']:g} s, 1 thread, alternating; 'vanishing' = every effect at a vanishing "
            "size, the physics alone):",
            "  " + "".join(f"{k:>12}" for k in real["us_per_step"]),
            "  " + "".join(f"{v:>9.3f} us" for v in real["us_per_step"].values()),
            "  " + "".join(f"{v:>11.2f}x" for v in real["over_nominal"].values()),
            f"  realistic / nominal {real['over_nominal']['realistic']:.2f}x; a new realization of realistic's "
            f"streams (per scenario seed, cached) {real['realize_ms']:.1f} ms",
        ]
    hs = r["scaling"]["horizon"]
    lines.append(f"us per control step by horizon ({hs['duration_s']:.0f} s composite):")
    lines.append("  Np \\ Nc " + "".join(f"{nc:>9}" for nc in hs["Nc"]))
    for np_, row in zip(hs["Np"], hs["us_per_step"], strict=True):
        lines.append(f"  {np_:>7} " + "".join(f"{v:>9.3f}" if v == v else f"{'-':>9}" for v in row))
    if check:
        lines.append("")
        lines.append("targets (--check):")
        for k, v in r["targets"].items():
            lines.append(f"  {'PASS' if v else 'not measured' if v is None else 'FAIL'}  {k}")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    r = measure(args)
    print(format_report(r, check=args.check))
    if args.json:
        args.json.write_text(json.dumps(r, indent=2, default=float))
    if args.plot:
        eb.plot_scaling(r, args.plot)
    if args.check and any(v is False for v in r["targets"].values()):
        return 1
    return 0


__all__ = ["add_parser", "format_report", "measure", "protocol_projection", "targets", "tune_overhead"]
