"""The OSQP reference path: the same control period as the compiled engine, with every QP solved by OSQP.

It calls the shared step kernels of ``closed_loop`` from Python, on the same per-flight bundle, and hands the
three QPs of each period (altitude, x, y) to three OSQP problems that are set up once per flight and then
updated (Hessian values, linear term, bounds) and warm-started at every step. Tolerances
``eps_abs = eps_rel = 1e-13`` with solution polishing make the answer independent of them to well below the
1e-6 the agreement tests ask.

If OSQP does not report ``solved`` (or ``solved inaccurate``), the documented fallback is the box-clipped
unconstrained minimizer ``clip(-H^{-1} f, lb, ub)``; every fallback is counted in the ``qp_fallbacks`` metric.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator, Sequence

import numpy as np
import scipy.sparse as sp

from quadmpc_env._jit import announced_entry_kernel
from quadmpc_env._types import FloatArray
from quadmpc_env.closed_loop import (
    N_RESULT,
    S_OK,
    altitude_qp,
    apply_inputs,
    attitude_loop,
    control_horizon,
    count_fallbacks,
    end_period_scenario,
    finalize,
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
from quadmpc_env.work import QP_X, QP_Y, QP_Z, SUB_XY, SUB_Z, V_F, V_LB, V_UB, V_X, FlightWork

OSQP_SETTINGS: dict[str, object] = {
    "verbose": False,
    "eps_abs": 1e-13,
    "eps_rel": 1e-13,
    "polishing": True,
    "polish_refine_iter": 5,
    "max_iter": 200000,
    "warm_starting": True,
}


@contextlib.contextmanager
def _quiet_stdout() -> Iterator[None]:
    """Silence OSQP's C-level notes (it prints "Polishing not needed" even with verbose=False)."""
    try:
        fd = os.dup(1)
    except OSError:
        yield
        return
    try:
        with open(os.devnull, "w") as devnull:
            os.dup2(devnull.fileno(), 1)
            yield
    finally:
        os.dup2(fd, 1)
        os.close(fd)


class _BoxQP:
    """One OSQP problem ``min 1/2 x'Hx + f'x, lb <= x <= ub`` with a dense upper-triangular Hessian pattern."""

    def __init__(self, n: int) -> None:
        import osqp

        self.n = n
        rows, cols = np.triu_indices(n)
        order = np.lexsort((rows, cols))  # CSC order: by column, then row
        self.rows, self.cols = rows[order], cols[order]
        self.solver = osqp.OSQP()
        self.ready = False

    def _triu(self, H: FloatArray) -> sp.csc_matrix:
        return sp.csc_matrix((H[self.rows, self.cols], (self.rows, self.cols)), shape=(self.n, self.n))

    def solve(self, H: FloatArray, f: FloatArray, lb: FloatArray, ub: FloatArray, out: FloatArray) -> bool:
        if not self.ready:
            self.solver.setup(
                self._triu(H), f.copy(), sp.eye(self.n, format="csc"), lb.copy(), ub.copy(), **OSQP_SETTINGS
            )
            self.ready = True
        else:
            self.solver.update(Px=H[self.rows, self.cols], q=f, l=lb, u=ub)
        res = self.solver.solve(raise_error=False)
        status = str(res.info.status).lower()
        if status in ("solved", "solved inaccurate") and res.x is not None and np.all(np.isfinite(res.x)):
            out[:] = res.x
            return True
        out[:] = np.clip(np.linalg.solve(H, -f), lb, ub)
        return False


@announced_entry_kernel("the OSQP engine's compiled steps")
def _begin(w: FlightWork, record: bool) -> None:
    start_flight(w)
    start_mpc(w)
    if record:
        record_start(w)


@announced_entry_kernel("the OSQP engine's compiled steps")
def _altitude(w: FlightWork, k: int) -> float:
    observe_scenario(w, k)
    return altitude_qp(w, w.ref[k], view_trig(w))


@announced_entry_kernel("the OSQP engine's compiled steps")
def _planar(w: FlightWork, k: int, u1ref: float) -> tuple[float, float, float]:
    u1 = thrust(w, u1ref)
    uxr, uyr = planar_qp(w, w.ref[k], u1)
    return u1, uxr, uyr


@announced_entry_kernel("the OSQP engine's compiled steps")
def _end_period(w: FlightWork, k: int, u1: float, uxr: float, uyr: float, failed: int, record: bool) -> int:
    count_fallbacks(w, -1 if failed > 0 else 1, -1 if failed > 1 else 1, -1 if failed > 2 else 1)
    a_phi, a_theta, a_psi = attitude_loop(w, w.qp[QP_X, V_X, 0] + uxr, w.qp[QP_Y, V_X, 0] + uyr, view_trig(w))
    apply_inputs(w, u1, a_phi, a_theta, a_psi)
    return end_period_scenario(w, k, w.ref[k + 1], record, int(w.cfg[C_NSTEPS]))


@announced_entry_kernel("the OSQP engine's compiled steps")
def _end(w: FlightWork, status: int, steps: int, out: FloatArray) -> None:
    finalize(w, status, steps, out)


def fly_flight_osqp(w: FlightWork, record: bool, out: FloatArray) -> None:
    """Same contract as :func:`quadmpc_env.numba_engine.fly_flight`, with OSQP solving the three QPs of every
    period. The steps between the QPs are the compiled engine's kernels (``closed_loop``), called through the
    small compiled segments above."""
    _begin(w, record)
    n_steps = int(w.cfg[C_NSTEPS])
    nc = w.nc
    qps = [_BoxQP(nc) for _ in range(3)]
    hz, hxy = w.hess[SUB_Z], w.hess[SUB_XY]
    qz, qx, qy = w.qp[QP_Z], w.qp[QP_X], w.qp[QP_Y]
    status = S_OK
    steps = 0
    with _quiet_stdout():
        for k in range(n_steps):
            u1ref = _altitude(w, k)
            failed = 0 if qps[QP_Z].solve(hz, qz[V_F], qz[V_LB], qz[V_UB], qz[V_X]) else 1
            u1, uxr, uyr = _planar(w, k, u1ref)
            failed += 0 if qps[QP_X].solve(hxy, qx[V_F], qx[V_LB], qx[V_UB], qx[V_X]) else 1
            failed += 0 if qps[QP_Y].solve(hxy, qy[V_F], qy[V_LB], qy[V_UB], qy[V_X]) else 1
            status = _end_period(w, k, u1, uxr, uyr, failed, record)
            steps = k + 1
            if status != S_OK:
                break
    _end(w, status, steps, out)


def run_batch_osqp(
    P: FloatArray,
    plant: FloatArray,
    ctrl: FloatArray,
    ref: FloatArray,
    cfg: FloatArray,
    scenarios: Sequence[FlightScenario | None] | None = None,
) -> FloatArray:
    """Fly the physical parameter rows ``P`` (n, 28) one after another; the result rows (n, N_RESULT).

    ``scenarios``: as :func:`quadmpc_env.numba_engine.run_batch` takes it.
    """
    out = np.zeros((P.shape[0], N_RESULT))
    for i in range(P.shape[0]):
        pv = np.ascontiguousarray(P[i])
        fs = None if scenarios is None else scenarios[i]
        w = FlightWork.allocate(control_horizon(pv))
        if fs is None:
            w = w.for_flight(pv, cfg, plant, ctrl, ref)
        else:
            w = w.for_flight(pv, cfg, fs.plant, ctrl, ref, scenario=fs.arrays)
        fly_flight_osqp(w, False, out[i])
    return out


__all__ = ["OSQP_SETTINGS", "fly_flight_osqp", "run_batch_osqp"]
