"""The compiled engine: bit-identity (with the committed reproduction, across threads), layouts, the old module name."""

from __future__ import annotations

import importlib
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import quadmpc_env as q
from quadmpc_env import _jit, closed_loop, numba_engine
from quadmpc_env._layout import LayoutError, check_layout
from quadmpc_env.params import PARAM_NAMES
from quadmpc_env.trajectories import PAPER_TRAJECTORIES
from tests.cross_machine import assert_same_numbers

REFERENCES = Path(__file__).resolve().parents[2] / "results" / "reproduction" / "references.json"


@pytest.mark.parametrize("name", PAPER_TRAJECTORIES)
def test_flights_reproduce_the_committed_reproduction_bit_for_bit(name: str) -> None:
    """``references.json`` was written by the reproduction (engine of commit 827d603): every metric it holds
    (metrics added since, such as the effort metrics of the realism issue, are not in it): exactly where numpy
    runs the AVX-512 kernels the data was written with, each float within 1e-12 relative elsewhere
    (:mod:`tests.cross_machine` says why). Measured on an AVX2-only AMD EPYC: ``complex_helical``'s default flight
    differs in the 15th digit (fitness 10.529714863873238 against 10.529714863873243); the other flights are exact.
    """
    from baselines.manual_pid import fly_manual_pid

    ref = json.loads(REFERENCES.read_text())
    for got, want in (
        (q.fly(q.DEFAULT_PARAMS, name).metrics, ref["default_mpc_pid"][name]),
        (fly_manual_pid(name).metrics, ref["manual_pid"][name]),
    ):
        assert_same_numbers({k: got[k] for k in want}, want)


def test_threads_bundles_and_horizons_do_not_change_a_flight(monkeypatch: pytest.MonkeyPatch) -> None:
    """More threads than cores, horizons mixed in one batch, divergent flights among them: same rows as serial."""
    rng = np.random.default_rng(7)
    A = np.clip(q.encode(q.DEFAULT_PARAMS) + rng.normal(0, 0.4, (24, 28)), -1, 1)
    A[:8] = rng.uniform(-1, 1, (8, 28))  # some of these diverge
    serial = q.fly_batch(A, "composite", duration=6.0, parallel=False)
    monkeypatch.setattr(numba_engine, "_n_threads", lambda: 5)
    threaded = q.fly_batch(A, "composite", duration=6.0, parallel=True)
    assert np.array_equal(serial.rows, threaded.rows)
    assert serial.crashed.any() and len({int(q.decode(a).Nc) for a in A}) > 3
    for i in (0, 9, 23):
        assert q.fly(A[i], "composite", duration=6.0).metrics == serial.metrics(i)


@pytest.mark.parametrize("substeps", [1, 2])
def test_every_period_of_a_flight_is_one_plant_step_from_its_recorded_state(substeps: int) -> None:
    """The flight loop computes the sines and cosines of the state once per period, for the controllers and the
    plant's first RK4 stage: each recorded state must be ``QuadrotorModel.step`` (which computes its own) of the one
    before with the period's inputs, bit for bit, on a tuned and on a random controller."""
    rng = np.random.default_rng(3)
    model = q.QuadrotorModel()
    for action in (q.encode(q.DEFAULT_PARAMS), rng.uniform(-0.5, 0.5, 28)):
        f = q.fly(action, "complex_helical", duration=4.0, substeps=substeps)
        assert len(f.t) > 100 and np.abs(f.attitude).max() > 1e-3  # a flight that tilts, not a hover at zero
        for k in range(len(f.t) - 1):
            assert np.array_equal(model.step(f.state[k], f.inputs[k], f.config.dt, substeps), f.state[k + 1]), k


def test_a_failing_flight_in_a_thread_raises_in_the_caller(monkeypatch: pytest.MonkeyPatch) -> None:
    def broken(w: object, record: bool, out: np.ndarray) -> None:
        raise RuntimeError("boom")

    monkeypatch.setattr(numba_engine, "fly_flight", broken)
    monkeypatch.setattr(numba_engine, "_n_threads", lambda: 3)
    with pytest.raises(RuntimeError, match="boom"):
        q.fly_batch(np.zeros((6, 28)), "spiral", duration=1.0)


def test_parameter_indices_are_derived_from_the_names() -> None:
    for name in PARAM_NAMES:
        const = {"Qz1": "P_QZ1", "Nc": "P_NC", "KP_theta": "P_KP_TH", "N_phi": "P_N_PHI", "U4B": "P_U4B"}.get(name)
        if const:
            assert getattr(closed_loop, const) == PARAM_NAMES.index(name)
    ok = {"X_A": 0, "X_B": 1}
    check_layout(ok, "X_", ("a", "b"))
    with pytest.raises(LayoutError, match=r"missing \['b'\], doubled \['a'\]"):
        check_layout({"X_A": 0, "X_B": 0}, "X_", ("a", "b"))
    with pytest.raises(LayoutError, match=r"missing \['c'\]"):
        check_layout(ok, "X_", ("a", "b", "c"))


def test_the_old_engine_module_still_imports_and_warns() -> None:
    sys.modules.pop("quadmpc_env.engine", None)
    with pytest.warns(DeprecationWarning, match="quadmpc_env.numba_engine"):
        old = importlib.import_module("quadmpc_env.engine")
    assert old.fly_flight is numba_engine.fly_flight and old.map_flights is numba_engine.map_flights
    # the old entry points, with their old arguments, fly the same flights
    from quadmpc_env.flight import prepare
    from quadmpc_env.trajectories import get

    cfg = q.FlightConfig(duration=3.0)
    traj = get("spiral")
    n = cfg.n_steps(traj.duration)
    refs = traj.sample(cfg.dt, n)
    mp, packed = cfg.model.as_array(), cfg.pack(n)
    A = np.clip(q.encode(q.DEFAULT_PARAMS) + np.random.default_rng(2).normal(0, 0.2, (3, 28)), -1, 1)
    new = q.fly_batch(A, traj, cfg).rows
    assert np.array_equal(old.run_batch(q.params.decode_array(A), mp, refs, packed, True), new)
    out = np.zeros((3, new.shape[1]))
    old.simulate_serial(q.params.decode_array(A), mp, *refs, packed, out)
    assert np.array_equal(out, new)
    f = q.fly(A[0], traj, cfg)
    rec = [np.full((n + 1, k), np.nan) for k in (12, 4, 3)]
    row = np.zeros(new.shape[1])
    old.simulate(q.decode(A[0]).as_array(), mp, *refs, packed, True, *rec, row)
    assert np.array_equal(row, new[0]) and np.array_equal(rec[0], f.state) and np.array_equal(rec[1], f.inputs)
    assert prepare(traj, cfg).n_steps == n


@pytest.mark.skipif(_jit.DISABLE_JIT, reason="nothing is compiled without the JIT")
def test_a_first_call_that_compiles_says_so_once_on_stderr(
    monkeypatch: pytest.MonkeyPatch, capfd: pytest.CaptureFixture[str]
) -> None:
    def double(a: np.ndarray) -> None:
        a[0] = 2.0 * a[0]

    # A first call that takes longer than the notice's delay (a compile, or here a slow dispatch: the kernel may
    # already be in the disk cache, and a cache load can beat even a zero-second timer) is announced once.
    monkeypatch.setattr(_jit, "COMPILE_NOTICE_AFTER", 0.05)
    k = _jit.announced_entry_kernel("a test kernel")(double)
    compiled = k.dispatcher

    def slow_first(a: np.ndarray) -> None:
        time.sleep(0.5)
        compiled(a)

    monkeypatch.setattr(k, "dispatcher", slow_first)
    a = np.ones(1)
    k(a)
    monkeypatch.setattr(k, "dispatcher", compiled)
    k(a)
    assert a[0] == 4.0
    err = capfd.readouterr().err
    assert err.count("compiling a test kernel once, about") == 1 and "load it from the cache" in err
    monkeypatch.setattr(_jit, "COMPILE_NOTICE_AFTER", 60.0)
    _jit.announced_entry_kernel("a quiet kernel")(double)(a)  # done long before the notice is due
    assert capfd.readouterr().err == ""


_IDEAL_ONLY = """
import numpy as np, quadmpc_env as q
from quadmpc_env import numba_engine
from quadmpc_env.scenario import Scenario, scale_model
q.fly(q.DEFAULT_PARAMS, "spiral", duration=1.0)
heavier = Scenario(plant=scale_model(q.QuadrotorModel(), mass=1.2))  # changes the plant's parameters only
q.fly_batch(np.zeros((2, 28)), "spiral", duration=1.0, scenario=[None, heavier])
assert numba_engine.fly_flight.dispatcher.signatures
assert not numba_engine.fly_flight_realistic.dispatcher.signatures
q.fly(q.DEFAULT_PARAMS, "spiral", duration=1.0, scenario="windy")
assert numba_engine.fly_flight_realistic.dispatcher.signatures
"""


@pytest.mark.skipif(_jit.DISABLE_JIT, reason="nothing is compiled without the JIT")
def test_ideal_flights_neither_compile_nor_load_the_realism() -> None:
    """A fresh process flying ideal flights (and a scenario that only changes the plant's parameters) uses the
    kernel without the realism steps; the first flight in wind brings in the other one."""
    run = subprocess.run([sys.executable, "-c", _IDEAL_ONLY], capture_output=True, text=True, check=False)
    assert run.returncode == 0, run.stderr


@pytest.mark.skipif(_jit.DISABLE_JIT, reason="nothing is compiled without the JIT")
@pytest.mark.parametrize("enabled", [True, False])
def test_a_first_call_pauses_the_garbage_collector_and_restores_it(enabled: bool) -> None:
    import gc

    def triple(a: np.ndarray) -> None:
        a[0] = 3.0 * a[0]

    k = _jit.announced_entry_kernel("a gc test kernel")(triple)
    compiled = k.dispatcher
    seen: list[bool] = []

    def first(a: np.ndarray) -> None:
        seen.append(gc.isenabled())
        compiled(a)

    k.dispatcher = first
    was = gc.isenabled()
    try:
        (gc.enable if enabled else gc.disable)()
        a = np.ones(1)
        k(a)
        assert seen == [False] and gc.isenabled() is enabled  # paused during the first call, then as before
        k(a)
        assert seen == [False, enabled] and a[0] == 9.0  # later calls run with the collector as the caller has it
    finally:
        (gc.enable if was else gc.disable)()


_CACHE_PROBE = """
import sys
import numpy as np
import quadmpc_env as q
from quadmpc_env import bench
s0 = np.zeros(12); s0[2] = 1.0
s = np.zeros(12)
bench._bench_rk4(3, s0, np.array([9.81, 0.0, 0.0, 0.0]), q.QuadrotorModel().as_array(), s, np.zeros((5, 12)))
print(sum(bench._bench_rk4.stats.cache_hits.values()), sum(bench._bench_rk4.stats.cache_misses.values()), s[2])
assert q.__file__.startswith(sys.argv[1]), q.__file__
"""


@pytest.mark.skipif(_jit.DISABLE_JIT, reason="needs the compiler")
def test_an_edit_of_a_called_kernel_invalidates_the_cache_of_its_callers(tmp_path: Path) -> None:
    """numba checks a cached kernel against its own file only; the package's kernels are cached under a stamp of
    every source file of the package, so editing a callee (model.py's RK4, compiled into bench.py's kernel)
    recompiles its caller instead of loading the old code (with numba's check alone the third run loads it). Also
    through a symlinked path and beside an editor's dangling lock file (which must not break the import)."""
    import shutil

    real = tmp_path / "real"
    shutil.copytree(Path(q.__file__).parent, real / "quadmpc_env", ignore=shutil.ignore_patterns("__pycache__"))
    (real / "quadmpc_env" / ".#model.py").symlink_to("user@host.1234:1700000000")  # an editor's lock: dangling
    src = tmp_path / "src"
    src.symlink_to(real)  # imported through a symlinked path (numba sees the unresolved file names)
    env = {**__import__("os").environ, "PYTHONPATH": str(src), "NUMBA_CACHE_DIR": str(tmp_path / "cache")}

    def run() -> tuple[int, int, str]:
        out = subprocess.run(
            [sys.executable, "-c", _CACHE_PROBE, str(src)],
            env=env,
            cwd=tmp_path,
            capture_output=True,
            text=True,
            check=True,
        )  # not from the checkout's root: `python -c` imports from the working directory first
        hits, misses, z = out.stdout.split()
        return int(hits), int(misses), z

    first, again = run(), run()
    assert first[:2] == (0, 1) and again[:2] == (1, 0)  # compiled, then loaded
    model = src / "quadmpc_env" / "model.py"
    model.write_text(model.read_text() + "\n# an edit\n")
    assert run()[:2] == (0, 1)  # the caller recompiles after its callee's file changed
    assert run()[:2] == (1, 0) and again[2] == first[2]
    assert _jit.package_stamp() == _jit.package_stamp() and len(_jit.package_stamp()) == 64
