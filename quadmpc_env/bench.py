"""Measurements of the compiled engine, each taken side by side with what it is compared to, in one run.

* :func:`reference_ratios`: the engine beside the hand-written numba reference of ``shared/perfref`` (a timing
  yardstick outside the project, see its README): microseconds per control step of the reference flight,
  ``fly`` (recording) and ``fly_batch`` (25 flights) on the same composite flight, Np = 20, alternating, one
  thread, in a fresh process per control horizon (the reference fixes Nc when it compiles);
* :func:`startup`: fresh processes alternating with the reference's: the first flight with an empty cache (a
  compile), then every other entry point in that process (none may compile again), the first flight with a
  filled cache;
* :func:`engines`: the OSQP reference path against the compiled engine; batches on 1 thread and on all;
* :func:`profile` and the scaling tables: where a control step's time goes, and how it grows with the
  flight's length and the horizons.

``quadmpc bench`` (``tuners/cli/bench.py``) runs them, adds the tuning loop's overhead and the paper
protocol's projected time, and prints one report; its targets are checks behind ``--check``.
"""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from quadmpc_env._jit import entry_kernel
from quadmpc_env._types import FloatArray, IntArray
from quadmpc_env.boxqp import solve_box_qp
from quadmpc_env.closed_loop import P_RXY, control_horizon, start_flight, start_mpc
from quadmpc_env.config import FlightConfig
from quadmpc_env.model import QuadrotorModel, rk4_step
from quadmpc_env.mpc import N_REF, qp_terms
from quadmpc_env.pid import pid_coefficients, pid_step
from quadmpc_env.work import FlightWork

#: The flight of the reference comparison (``shared/perfref/compare.py``): composite, 80 s, Np = 20.
REFERENCE_TRAJECTORY = "composite"
REFERENCE_NP = 20
REFERENCE_BATCH = 25
#: Where the reference is looked for when ``--reference`` is not given (relative to the working directory, then
#: to the project checkout).
REFERENCE_CANDIDATES = ("../shared/perfref", str(Path(__file__).resolve().parents[2] / "shared" / "perfref"))


def find_reference(path: str | os.PathLike[str] | None = None) -> Path | None:
    """The perfref directory (``flight_nb.py`` and ``common.py``), or None when it is not on this machine."""
    env = os.environ.get("QUADMPC_PERFREF")
    for cand in ([path] if path is not None else []) + ([env] if env else []) + list(REFERENCE_CANDIDATES):
        p = Path(cand)
        if (p / "flight_nb.py").is_file() and (p / "common.py").is_file():
            return p.resolve()
    return None


def best_time(fn: Callable[[], object], repeat: int) -> float:
    """Best wall time of ``repeat`` calls (the least disturbed by other load on a shared machine)."""
    best = float("inf")
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


def _python(code: str, env: dict[str, str]) -> dict[str, Any]:
    """Run ``code`` in a fresh interpreter; it prints one JSON object as its last line."""
    t = time.perf_counter()
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=False)
    wall = time.perf_counter() - t
    if out.returncode != 0:
        raise RuntimeError(f"benchmark subprocess failed ({out.returncode}): {out.stderr.strip()[-2000:]}")
    res: dict[str, Any] = json.loads(out.stdout.strip().splitlines()[-1])
    res["process_s"] = wall
    res["stderr"] = out.stderr
    return res


# ------------------------------------------------------------------------------------ the reference ratios

_REFERENCE_WORKER = """
import os, sys, time, json
os.environ["NUMBA_NUM_THREADS"] = "1"
sys.path.insert(0, {ref!r})
import numpy as np
import common
common.NC = {nc}
t0 = time.perf_counter()
import flight_nb
flight_nb.flight_v3(common.DEFAULT_PARAMS)
cold = time.perf_counter() - t0
from dataclasses import replace
import quadmpc_env
from quadmpc_env.params import DEFAULT_PARAMS, encode
p = replace(DEFAULT_PARAMS, Np=common.NP, Nc={nc})
batch = np.repeat(encode(p)[None, :], {batch}, axis=0)
quadmpc_env.fly(p, {traj!r}); quadmpc_env.fly_batch(batch, {traj!r})
ref, fly, bat = [], [], []
for _ in range({reps}):
    t = time.perf_counter(); flight_nb.flight_v3(common.DEFAULT_PARAMS); ref.append(time.perf_counter() - t)
    t = time.perf_counter(); quadmpc_env.fly(p, {traj!r}); fly.append(time.perf_counter() - t)
    t = time.perf_counter(); quadmpc_env.fly_batch(batch, {traj!r}); bat.append((time.perf_counter() - t) / {batch})
n = common.NSTEPS
print(json.dumps({{"nc": {nc}, "np": common.NP, "steps": n, "reference_compile_s": cold,
    "reference_us": float(np.median(ref)) * 1e6 / n, "fly_us": float(np.median(fly)) * 1e6 / n,
    "batch_us": float(np.median(bat)) * 1e6 / n}}))
"""


def reference_ratios(reference: Path, nc: int, reps: int = 9) -> dict[str, Any]:
    """``compare.py``'s three timings at control horizon ``nc``, in a fresh process (reference compiled uncached).

    Returns microseconds per control step of the reference, ``fly`` and ``fly_batch`` (per flight, batch of 25;
    medians of ``reps`` alternating repetitions, one thread) and the ratios project / reference.
    """
    code = _REFERENCE_WORKER.format(
        ref=str(reference), nc=int(nc), reps=int(reps), batch=REFERENCE_BATCH, traj=REFERENCE_TRAJECTORY
    )
    r = _python(code, dict(os.environ, PP_NUMBA_CACHE="0", NUMBA_NUM_THREADS="1"))
    r.pop("stderr")
    r["fly_ratio"] = r["fly_us"] / r["reference_us"]
    r["batch_ratio"] = r["batch_us"] / r["reference_us"]
    return r


# ------------------------------------------------------------------------------------------- start-up

_PROJECT_START = """
import time, json
t0 = time.perf_counter()
import numpy as np
import quadmpc_env as q
t1 = time.perf_counter()
q.fly(q.DEFAULT_PARAMS, "composite")
t2 = time.perf_counter()
from quadmpc_env import _compile_helper
times = {"import_s": t1 - t0, "first_flight_s": t2 - t1, "helper": _compile_helper.started()}
if {others}:
    import gymnasium as gym
    def timed(name, fn):
        t = time.perf_counter(); fn(); times[name] = time.perf_counter() - t
    A = np.repeat(q.encode(q.DEFAULT_PARAMS)[None], 4, 0)
    timed("then_fly_batch_s", lambda: q.fly_batch(A, "spiral", duration=2.0))
    timed("then_fly_batch_serial_s", lambda: q.fly_batch(A, "spiral", duration=2.0, parallel=False))
    env = gym.make("quadmpc_env:QuadMPCTune-v0", trajectory="spiral", duration=2.0)
    env.reset(seed=0)
    timed("then_env_step_s", lambda: env.step(env.action_space.sample()))
    venv = gym.make_vec("quadmpc_env:QuadMPCTune-v0", num_envs=4, vectorization_mode="vector_entry_point",
                        trajectory="spiral", duration=2.0)
    venv.reset(seed=0)
    timed("then_vector_env_step_s", lambda: venv.step(venv.action_space.sample()))
print(json.dumps(times))
"""

_REFERENCE_START = """
import os, sys, time, json
t0 = time.perf_counter()
sys.path.insert(0, {ref!r})
import common, flight_nb
t1 = time.perf_counter()
flight_nb.flight_v3(common.DEFAULT_PARAMS)
t2 = time.perf_counter()
print(json.dumps({{"import_s": t1 - t0, "first_flight_s": t2 - t1}}))
"""


def startup(reference: Path | None, reps: int = 2) -> dict[str, Any]:
    """Cold and cached start of fresh processes, the project's alternating with the reference's.

    Project, empty cache (a fresh ``NUMBA_CACHE_DIR``): import, the first ``fly`` (compiles, with the compile
    helper of ``_compile_helper`` where it is enabled), then the first ``fly_batch`` (threaded and serial),
    ``env.step`` and vector-env step in the same process (they must load nothing new); the same first flight
    compiled in its own process alone (``QUADMPC_COMPILE_HELPER=0``). Project, filled cache: import and first
    flight. Reference: its first flight compiled without
    its cache (``PP_NUMBA_CACHE=0``). Each figure is the best of ``reps`` (medians too).
    """
    from quadmpc_env import _compile_helper

    proj: list[dict[str, Any]] = []
    single: list[dict[str, Any]] = []
    warm: list[dict[str, Any]] = []
    ref: list[dict[str, Any]] = []
    for _ in range(reps):
        with tempfile.TemporaryDirectory() as cache:
            env = dict(os.environ, NUMBA_CACHE_DIR=cache)
            env.pop(_compile_helper.ENV, None)
            proj.append(_python(_PROJECT_START.replace("{others}", "True"), env))
            warm.append(_python(_PROJECT_START.replace("{others}", "False"), env))
        with tempfile.TemporaryDirectory() as cache:
            env = dict(os.environ, NUMBA_CACHE_DIR=cache, **{_compile_helper.ENV: "0"})
            single.append(_python(_PROJECT_START.replace("{others}", "False"), env))
        if reference is not None:
            ref.append(_python(_REFERENCE_START.format(ref=str(reference)), dict(os.environ, PP_NUMBA_CACHE="0")))

    def summary(runs: list[dict[str, Any]]) -> dict[str, Any]:
        keys = [k for k in runs[0] if k.endswith("_s")]
        out: dict[str, Any] = {k: min(r[k] for r in runs) for k in keys}
        out["first_flight_median_s"] = float(np.median([r["first_flight_s"] for r in runs]))
        out["import_and_first_flight_s"] = min(r["import_s"] + r["first_flight_s"] for r in runs)
        return out

    res: dict[str, Any] = {
        "reps": reps,
        "cold": summary(proj),
        "cold_one_process": summary(single),
        "cached": summary(warm),
        "compile_helper": all(r["helper"] for r in proj),  # every cold first flight had the helper
    }
    res["cold"]["announced"] = all("compiling the flight engine once" in r["stderr"] for r in proj)
    res["cached"]["silent"] = not any("compiling" in r["stderr"] for r in warm)
    if ref:
        res["reference_cold"] = summary(ref)
        # from the start of the script: imports, the compile and the first flight, for both
        res["cold_over_reference"] = (
            res["cold"]["import_and_first_flight_s"] / res["reference_cold"]["import_and_first_flight_s"]
        )
    return res


# -------------------------------------------------------------------------------- engines, batches, profile


def engines(quick: bool = False, osqp_flights: int = 2) -> dict[str, Any]:
    """OSQP reference path against the compiled engine on the default composite flight; batches, 1 and all threads."""
    import quadmpc_env as q
    from quadmpc_env.flight import fly_batch
    from quadmpc_env.numba_engine import _n_threads

    traj = "composite"
    n_steps = q.FlightConfig().n_steps(80.0)
    q.fly(q.DEFAULT_PARAMS, traj)
    t_osqp = best_time(lambda: q.fly(q.DEFAULT_PARAMS, traj, engine="osqp"), max(1, osqp_flights))
    t_num = best_time(lambda: q.fly(q.DEFAULT_PARAMS, traj), 5 if quick else 20)
    rng = np.random.default_rng(0)
    n_batch = 16 if quick else 64
    A = np.clip(q.encode(q.DEFAULT_PARAMS) + rng.normal(0, 0.05, (n_batch, 28)), -1, 1)
    fly_batch(A[:2], traj)
    t1 = best_time(lambda: fly_batch(A, traj, parallel=False), 2 if quick else 3)
    tN = best_time(lambda: fly_batch(A, traj, parallel=True), 2 if quick else 3)
    crashed = int(fly_batch(A, traj).crashed.sum())
    return {
        "threads": _n_threads(),
        "osqp_s_per_flight": t_osqp,
        "osqp_us_per_step": t_osqp / n_steps * 1e6,
        "numba_s_per_flight": t_num,
        "numba_us_per_step": t_num / n_steps * 1e6,
        "speedup_numba_vs_osqp": t_osqp / t_num,
        "batch_flights": n_batch,
        "batch_crashed": crashed,
        "flights_per_s_1thread": n_batch / t1,
        "flights_per_s_all_threads": n_batch / tN,
        "parallel_speedup": t1 / tN,
        "batch_us_per_step_1thread": t1 / n_batch / n_steps * 1e6,
        "real_time_factor_1thread": 80.0 * n_batch / t1,
        "real_time_factor_all_threads": 80.0 * n_batch / tN,
    }


def _vanishing_scenario() -> Any:
    """Every effect of ``realistic`` at a vanishing size (the delay at 0 steps, through the ring buffer): the
    flight stays the ideal one, the physics runs."""
    from quadmpc_env.scenario import Scenario, scale_model

    tiny = 1e-9
    return Scenario(
        name="vanishing", plant=scale_model(QuadrotorModel(), mass=1 + tiny, thrust=1 + tiny), wind=(tiny, 0, 0),
        turbulence=tiny, gust_rate=0.05, gust_amplitude=tiny, motor_tau=1e-6, rotor_speed_min=0.0,
        rotor_speed_max=1e6, sensor_noise=(tiny,) * 4, delay_steps=0,
    )  # fmt: skip


def realism(quick: bool = False) -> dict[str, Any]:
    """Microseconds per control step of every named scenario beside the ideal flight: the same batch of flights
    (default parameters perturbed, composite, one thread), timed alternately (CPU time), best of several rounds.

    ``vanishing`` has every effect of ``realistic`` at a vanishing size: its flights are the ideal ones, so its
    ratio is the cost of the physics alone; ``realistic``'s ratio adds what its harder flights cost the
    controllers (more active QP bounds). ``realize_ms``: drawing one new realization of ``realistic``'s
    streams for the flight (once per scenario seed; cached after).
    """
    import quadmpc_env as q
    from quadmpc_env.closed_loop import R_STEPS
    from quadmpc_env.disturbances import realize
    from quadmpc_env.flight import fly_batch

    traj, duration = "composite", 20.0
    rng = np.random.default_rng(0)
    A = np.clip(q.encode(q.DEFAULT_PARAMS) + rng.normal(0, 0.05, (8 if quick else 16, 28)), -1, 1)
    scenarios: list[Any] = [*q.scenarios.NAMES, _vanishing_scenario()]
    labels = [getattr(s, "name", s) for s in scenarios]
    cfg = q.FlightConfig(duration=duration)
    steps, crashed = {}, {}
    for s, label in zip(scenarios, labels, strict=True):
        flown = fly_batch(A, traj, duration=duration, parallel=False, scenario=s).rows[:, R_STEPS]
        steps[label] = float(flown.sum())
        crashed[label] = int((flown < cfg.n_steps(duration)).sum())
    best = dict.fromkeys(labels, np.inf)
    for _ in range(6 if quick else 20):
        for s, label in zip(scenarios, labels, strict=True):
            t0 = time.process_time()  # one thread: its CPU time, less disturbed by other load than the wall clock
            fly_batch(A, traj, duration=duration, parallel=False, scenario=s)
            best[label] = min(best[label], time.process_time() - t0)
    us = {k: best[k] / steps[k] * 1e6 for k in labels}
    base = q.scenarios.get("realistic")
    t_real = best_time(lambda: realize(base.with_seed(int(rng.integers(1 << 30))), cfg.dt, 2000, 1), 3)
    return {
        "trajectory": traj,
        "duration_s": duration,
        "flights": int(A.shape[0]),
        "us_per_step": us,
        "over_nominal": {k: us[k] / us["nominal"] for k in labels},
        "crashed": crashed,
        "realize_ms": 1e3 * t_real,
    }


@entry_kernel
def _bench_rk4(n: int, s0: FloatArray, U: FloatArray, mp: FloatArray, s: FloatArray, w: FloatArray) -> float:
    for _ in range(n):
        for i in range(12):
            s[i] = s0[i]
        rk4_step(s, U, 0.01, 1, mp, w)
    return float(s[0])


@entry_kernel
def _bench_qp(
    n: int,
    H: FloatArray,
    f: FloatArray,
    lb: FloatArray,
    ub: FloatArray,
    x: FloatArray,
    w: FloatArray,
    mw: FloatArray,
    iw: IntArray,
) -> float:
    acc = 0.0
    for _ in range(n):
        solve_box_qp(H, f, lb, ub, x, w, mw, iw)
        acc += x[0]
    return acc


@entry_kernel
def _bench_pid(n: int, coef: FloatArray, st: FloatArray) -> float:
    acc = 0.0
    for i in range(n):
        acc += pid_step(coef, st, 1e-3 * (i % 7))
    return acc


@entry_kernel
def _bench_setup(n: int, w: FlightWork) -> float:
    for _ in range(n):
        start_flight(w)
        start_mpc(w)
    return float(w.mpc_m[0, 0, 0])


def profile(params: Any) -> dict[str, float]:
    """Microseconds of each component of one control period, measured in compiled loops."""
    mp = QuadrotorModel().as_array()
    pv = params.as_array()
    nc = control_horizon(pv)
    s0 = np.zeros(12)
    s0[3:6] = [0.05, -0.03, 0.01]
    U = np.array([10.0, 0.01, -0.01, 0.001])
    n = 200_000
    s, rkw = np.empty(12), np.empty((5, 12))
    _bench_rk4(10, s0, U, mp, s, rkw)
    rk4 = best_time(lambda: _bench_rk4(n, s0, U, mp, s, rkw), 3) / n * 1e6
    w = FlightWork.allocate(nc).for_flight(pv, FlightConfig().pack(100), mp, mp, np.zeros((101, N_REF)))
    _bench_setup(1, w)
    H, f = np.zeros((nc, nc)), np.zeros(nc)
    qp_terms(w.mpc_m[1], w.mpc_f[1], float(pv[P_RXY]), 0.098, 0.3, -0.1, H, f)
    x, qw, qm, qi = np.empty(nc), np.empty((3, nc)), np.empty((2, nc, nc)), np.empty(2 * nc, dtype=np.int64)
    inf = np.full(nc, 1e9)
    _bench_qp(10, H, f, -inf, inf, x, qw, qm, qi)
    qp_free = best_time(lambda: _bench_qp(n, H, f, -inf, inf, x, qw, qm, qi), 3) / n * 1e6
    x_free = np.linalg.solve(H, -f)
    lim = np.full(nc, 0.5 * np.abs(x_free).max())
    _bench_qp(10, H, f, -lim, lim, x, qw, qm, qi)
    qp_active = best_time(lambda: _bench_qp(n, H, f, -lim, lim, x, qw, qm, qi), 3) / n * 1e6
    coef = np.zeros(5)
    pid_coefficients(100.0, 1.0, 15.0, 50.0, 0.01, coef)
    st = np.zeros(4)
    _bench_pid(10, coef, st)
    pid = best_time(lambda: _bench_pid(n, coef, st), 3) / n * 1e6
    setup = best_time(lambda: _bench_setup(2000, w), 3) / 2000 * 1e6
    return {
        "nc": nc,
        "rk4_step_us": rk4,
        "qp_unconstrained_us": qp_free,
        "qp_bounds_active_us": qp_active,
        "pid_step_us": pid,
        "per_flight_setup_us": setup,
        "estimated_step_us": rk4 + 3 * qp_free + 3 * pid,
    }


def scaling(quick: bool = False) -> dict[str, Any]:
    """Microseconds per control step by flight length and by horizons (compiled, one thread)."""
    import quadmpc_env as q

    traj = "composite"

    def per_step(p: Any, duration: float, repeat: int) -> float:
        steps = q.fly(p, traj, duration=duration).metrics["steps"]
        return float(best_time(lambda: q.fly(p, traj, duration=duration), repeat) / steps * 1e6)

    lengths = []
    for L in (10.0, 20.0, 40.0, 80.0):
        us = per_step(q.DEFAULT_PARAMS, L, 3 if quick else 7)
        lengths.append({"duration_s": L, "ms_per_flight": us * L / 0.01 / 1e3, "us_per_step": us})
    nps, ncs = (5, 10, 20, 40), (1, 3, 5, 10)
    table = np.full((len(nps), len(ncs)), np.nan)
    dur = 20.0 if quick else 80.0
    for i, np_ in enumerate(nps):
        for j, nc in enumerate(ncs):
            if nc <= np_:
                table[i, j] = per_step(q.DEFAULT_PARAMS.replace(Np=np_, Nc=nc), dur, 2 if quick else 5)
    return {
        "length": lengths,
        "horizon": {"Np": list(nps), "Nc": list(ncs), "us_per_step": table.tolist(), "duration_s": dur},
    }


def numpy_avx512() -> bool:
    """Whether numpy runs its own AVX-512 kernels here. Its float64 ``sin``, ``cos``, ``exp`` and ``log`` are then
    not the C library's (they differ by one ulp for some inputs), and they enter every flight through the reference
    trajectories and the decoding of log-scaled parameters. This repository's committed results were written on
    such machines; elsewhere a flight agrees to ~1e-15 relative and a tuning run can take another path."""
    import importlib

    try:
        umath = importlib.import_module("numpy._core._multiarray_umath")
    except ImportError:  # another numpy layout: as on a machine without them
        return False
    return bool(getattr(umath, "__cpu_features__", {}).get("AVX512_SKX"))


def machine() -> dict[str, Any]:
    import numba

    return {
        "cpus": os.cpu_count(),
        "python": platform.python_version(),
        "numba": numba.__version__,
        "numpy": np.__version__,
        "numpy_avx512": numpy_avx512(),
        "platform": platform.platform(),
        "load_average": list(os.getloadavg()) if hasattr(os, "getloadavg") else None,
    }


def plot_scaling(r: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    hs = r["scaling"]["horizon"]
    table = np.array(hs["us_per_step"], dtype=float)
    fig, ax = plt.subplots(figsize=(6, 4))
    for j, nc in enumerate(hs["Nc"]):
        ax.plot(hs["Np"], table[:, j], "o-", label=f"Nc = {nc}")
    ax.set_xlabel("prediction horizon Np [steps]")
    ax.set_ylabel("us per control step")
    ax.set_title("compiled engine: cost per control step (1 thread)")
    ax.grid(True, alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


__all__ = [
    "best_time",
    "engines",
    "find_reference",
    "machine",
    "plot_scaling",
    "profile",
    "reference_ratios",
    "scaling",
    "startup",
]
