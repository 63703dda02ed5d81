"""The compiled flight engine: one compiled kernel per flight, and batches spread over a few threads.

:func:`fly_flight` is the whole closed loop of one flight in one numba kernel: the step kernels of
``closed_loop`` with every QP solved by the exact active-set solver of ``boxqp``. It flies the ideal flight (and
a scenario that only changes the plant's parameters); :func:`fly_flight_realistic`, the same loop with the
scenario steps (``closed_loop.observe_scenario``, ``closed_loop.plant_step_scenario``), flies moving air, rotor
dynamics and imperfect sensing. They are the only kernels the engine compiles, each once, when a flight first
needs it: ``fly`` (recording), ``fly_batch`` (serial or threaded), both environments and the tuners all call
them (:func:`flight_kernel` picks, once per batch), so a fresh process compiles the ideal flight's kernel once,
whatever it does first, and the realism only if it flies a scenario that needs it.

Batches (:func:`run_batch`) run the same kernel on a handful of Python threads (kept between batches): the
kernel releases the GIL (``nogil``), each thread takes the next flight from a shared counter and flies it with
its own work bundle, and writes the flight's own result row. A flight's numbers therefore never depend on the
thread count or on which thread flew it: serial, threaded and single flights are bit-identical. (A ``prange``
kernel would do the same, at the price of a parallel compilation of the whole loop that took longer than the
loop itself.)

The x and y QPs of a period share their Hessian, so its Cholesky factor is computed once for both. One solver
kernel (``boxqp.solve_box_qps``) solves them and, alone, the altitude QP: one solver to compile, not two.
"""

from __future__ import annotations

import os
import queue
import threading
from collections.abc import Callable, Sequence

import numpy as np

from quadmpc_env._jit import DISABLE_JIT, announced_entry_kernel
from quadmpc_env._types import FloatArray
from quadmpc_env.boxqp import solve_box_qps
from quadmpc_env.closed_loop import (
    N_RESULT,
    S_OK,
    altitude_qp,
    apply_inputs,
    attitude_loop,
    control_horizon,
    count_fallbacks,
    end_period,
    end_period_scenario,
    finalize,
    observe,
    observe_scenario,
    planar_qp,
    record_start,
    start_flight,
    start_mpc,
    thrust,
    view_trig,
)  # fmt: skip
from quadmpc_env.config import C_NSTEPS
from quadmpc_env.realism import FlightScenario
from quadmpc_env.work import QP_X, QP_Y, QP_Z, SUB_XY, SUB_Z, V_X, FlightWork

assert QP_Y == QP_X + 1, "the x and y QPs are one (2, 5, nc) slice of FlightWork.qp for boxqp.solve_box_qps"


def _flight_kernel(
    realism: bool, what: str, estimate_s: float, alone_s: float
) -> Callable[[FlightWork, bool, FloatArray], None]:
    """The flight kernel, with (``realism``) or without the scenario steps of ``closed_loop``.

    ``realism`` is a constant of the kernel (a closure variable): numba prunes the branch it does not take before
    typing, so the kernel without realism contains none of its code (nor compiles it). Both kernels come from
    this one definition and are cached on disk side by side (numba keys a closure's cache entry by its variables).
    """

    @announced_entry_kernel(what, helped=True, estimate_s=estimate_s, alone_s=alone_s)
    def fly_flight(w: FlightWork, record: bool, out: FloatArray) -> None:
        """Fly the flight of ``w``'s inputs (``FlightWork.for_flight``); write its result row into ``out``
        (N_RESULT,).

        With ``record`` the state, inputs and attitude references of every instant go to ``w.rec_x``,
        ``w.rec_u``, ``w.rec_att`` (n_steps + 1 rows; rows after a divergence are left as they were).
        """
        start_flight(w)
        start_mpc(w)
        if record:
            record_start(w)
        n_steps = int(w.cfg[C_NSTEPS])
        ref = w.ref
        hz = w.hess[SUB_Z]
        lz = w.chol[SUB_Z]
        hxy = w.hess[SUB_XY]
        lxy = w.chol[SUB_XY]
        qz = w.qp[QP_Z : QP_Z + 1]  # (1, 5, nc): the altitude QP
        qxy = w.qp[QP_X : QP_Y + 1]  # (2, 5, nc): the x and the y QP
        status = S_OK
        steps = 0
        for k in range(n_steps):
            if realism:
                observe_scenario(w, k)
            else:
                observe(w, k)
            t = view_trig(w)  # once per period; in the ideal flight also the plant's (y is x)
            u1ref = altitude_qp(w, ref[k], t)
            sz, _ = solve_box_qps(hz, lz, qz, w.qpv, w.qpm, w.qpi)  # the altitude QP alone
            u1 = thrust(w, u1ref)
            uxr, uyr = planar_qp(w, ref[k], u1)
            sx, sy = solve_box_qps(hxy, lxy, qxy, w.qpv, w.qpm, w.qpi)  # one factor for x and y (same Hessian)
            count_fallbacks(w, sz, sx, sy)
            a_phi, a_theta, a_psi = attitude_loop(w, qxy[0, V_X, 0] + uxr, qxy[1, V_X, 0] + uyr, t)
            apply_inputs(w, u1, a_phi, a_theta, a_psi)
            if realism:
                status = end_period_scenario(w, k, ref[k + 1], record, n_steps)
            else:
                status = end_period(w, k, t, ref[k + 1], record, n_steps)  # plant_step, measure, record_step
            steps = k + 1
            if status != S_OK:
                break
        finalize(w, status, steps, out)

    return fly_flight


#: The flight kernel of the ideal flight, and of a scenario that only changes the plant's parameters.
fly_flight = _flight_kernel(False, "the flight engine", 7, 10)  # cold compile with the helper / alone, 2 cores
#: The flight kernel of a scenario with moving air, rotor dynamics or imperfect sensing (compiled when first needed).
fly_flight_realistic = _flight_kernel(True, "the flight engine's realism (wind, rotors, sensors)", 8, 11)


def flight_kernel(realistic: bool) -> Callable[[FlightWork, bool, FloatArray], None]:
    """The kernel that flies a flight: :data:`fly_flight_realistic` when ``realistic``
    (``FlightScenario.realistic``), else :data:`fly_flight`."""
    return fly_flight_realistic if realistic else fly_flight


def _n_threads() -> int:
    """Threads for a parallel batch: numba's thread setting (``NUMBA_NUM_THREADS``, ``numba.set_num_threads``)."""
    if DISABLE_JIT:
        return 1
    import numba
    from numba.np.ufunc import parallel as _parallel

    # numba.get_num_threads() starts numba's threading layer; it is only consulted once something started it
    # (numba.set_num_threads does), otherwise the configured default is the answer without the start-up cost.
    if getattr(_parallel, "_is_initialized", False):
        return int(numba.get_num_threads())
    return int(getattr(numba.config, "NUMBA_NUM_THREADS", 1))


class _Pool:
    """Worker threads kept between batches (starting threads for every batch cost milliseconds).

    Each worker waits for a job, flies flights of it until none is left, and reports. A forked child starts
    with no workers (``os.register_at_fork``): the parent's threads do not exist there.
    """

    def __init__(self) -> None:
        self.threads: list[threading.Thread] = []
        self.jobs: queue.SimpleQueue[Callable[[], None] | None] = queue.SimpleQueue()
        self.lock = threading.Lock()

    def run(self, job: Callable[[], None], helpers: int) -> None:
        """Run ``job`` on ``helpers`` worker threads and in the calling thread; returns when all are done."""
        with self.lock:
            while len(self.threads) < helpers:
                t = threading.Thread(target=self._work, name="quadmpc-flight", daemon=True)
                t.start()
                self.threads.append(t)
        done = threading.Semaphore(0)

        def helper() -> None:
            try:
                job()
            finally:
                done.release()

        for _ in range(helpers):
            self.jobs.put(helper)
        try:
            job()
        finally:
            for _ in range(helpers):
                done.acquire()

    def _work(self) -> None:
        while True:
            job = self.jobs.get()
            if job is None:
                return
            job()


_POOL = _Pool()


def _reset_pool() -> None:
    global _POOL
    _POOL = _Pool()


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_reset_pool)


_THREAD_BUNDLES = threading.local()


def _bundles() -> dict[int, FlightWork]:
    """This thread's work bundles, one per control horizon, kept from batch to batch."""
    d: dict[int, FlightWork] | None = getattr(_THREAD_BUNDLES, "by_nc", None)
    if d is None:
        d = _THREAD_BUNDLES.by_nc = {}
    return d


def map_flights(ncs: list[int], fly_one: Callable[[int, FlightWork], None], parallel: bool) -> None:
    """Call ``fly_one(i, w)`` for every flight ``i`` (``len(ncs)`` of them), ``w`` a bundle for horizon ``ncs[i]``.

    With ``parallel`` the flights are spread over :func:`_n_threads` threads, dynamically (each thread takes the
    next unflown flight); every thread keeps one bundle per horizon (from batch to batch). ``fly_one`` must call a
    ``nogil`` kernel that writes only flight ``i``'s outputs, so that the outputs do not depend on the threads.
    An exception in any thread stops the batch (after the flights in progress) and is raised here.
    """
    n = len(ncs)
    threads = min(_n_threads(), n) if parallel else 1
    lock = threading.Lock()
    nxt = [0]
    errors: list[BaseException] = []

    def job() -> None:
        bundles = _bundles()
        try:
            while True:
                with lock:
                    i = nxt[0]
                    nxt[0] += 1
                if i >= n or errors:
                    return
                w = bundles.get(ncs[i])
                if w is None:
                    w = bundles[ncs[i]] = FlightWork.allocate(ncs[i])
                fly_one(i, w)
        except BaseException as exc:  # re-raised in the calling thread
            errors.append(exc)

    if threads > 1:
        _POOL.run(job, threads - 1)
    else:
        job()
    if errors:
        raise errors[0]


def run_batch(
    P: FloatArray,
    plant: FloatArray,
    ctrl: FloatArray,
    ref: FloatArray,
    cfg: FloatArray,
    parallel: bool,
    scenarios: Sequence[FlightScenario | None] | None = None,
) -> FloatArray:
    """Fly the physical parameter rows ``P`` (n, 28); returns the result rows (n, N_RESULT), in order.

    ``scenarios`` gives row i its scenario's arrays (``realism.flight_scenario``; its true plant replaces
    ``plant``), None entries (or no sequence) the ideal flight. Threaded with ``parallel`` (:func:`map_flights`);
    the rows are bit-identical to a serial run.
    """
    out = np.zeros((P.shape[0], N_RESULT))
    Pc = np.ascontiguousarray(P, dtype=np.float64)

    # one kernel for the whole batch: an ideal row flies bit-identically in either
    fly = flight_kernel(scenarios is not None and any(fs is not None and fs.realistic for fs in scenarios))

    def fly_one(i: int, w: FlightWork) -> None:
        fs = None if scenarios is None else scenarios[i]
        if fs is None:
            fly(w.for_flight(Pc[i], cfg, plant, ctrl, ref), False, out[i])
        else:
            fly(w.for_flight(Pc[i], cfg, fs.plant, ctrl, ref, scenario=fs.arrays), False, out[i])

    map_flights([control_horizon(Pc[i]) for i in range(Pc.shape[0])], fly_one, parallel)
    return out


__all__ = ["flight_kernel", "fly_flight", "fly_flight_realistic", "map_flights", "run_batch"]
