"""The OSQP reference path: the same control period as the compiled engine, with every QP solved by OSQP.

It calls the shared kernels of ``closed_loop``/``mpc`` from Python and hands the three QPs of each period
(altitude, x, y) to three OSQP problems that are set up once per flight and then updated (Hessian values,
linear term, bounds) and warm-started at every step. Tolerances ``eps_abs = eps_rel = 1e-10`` with solution
polishing make the answer independent of them to well below the 1e-6 the agreement tests ask.

If OSQP does not report ``solved`` (or ``solved inaccurate``), the documented fallback is the box-clipped
unconstrained minimizer ``clip(-H^{-1} f, lb, ub)``; every fallback is counted in the ``qp_fallbacks`` metric.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator

import numpy as np
import scipy.sparse as sp

from quadmpc_env._types import FloatArray
from quadmpc_env.closed_loop import (
    A_FALLBACKS,
    N_RESULT,
    P_RXY,
    P_RZ,
    P_U1B,
    S_OK,
    allocate_controller,
    controller_matrices,
    finalize,
    finish_step,
    horizons,
    record_step,
    start_flight,
)  # fmt: skip
from quadmpc_env.config import C_DT, C_NSTEPS, C_UMAX
from quadmpc_env.model import M_G, M_M
from quadmpc_env.mpc import altitude_problem, planar_problem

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


def simulate_osqp(
    pv: FloatArray,
    mp: FloatArray,
    ref_p: FloatArray,
    ref_v: FloatArray,
    ref_a: FloatArray,
    cfg: FloatArray,
    record: bool,
    rec_state: FloatArray,
    rec_u: FloatArray,
    rec_att: FloatArray,
    out: FloatArray,
) -> None:
    """Same contract as :func:`quadmpc_env.engine.simulate`, with OSQP as the QP solver."""
    dt = float(cfg[C_DT])
    n_steps = int(cfg[C_NSTEPS])
    m = float(mp[M_M])
    g = float(mp[M_G])
    umax = float(cfg[C_UMAX])
    nc, _ = horizons(pv)
    b = allocate_controller(nc)
    controller_matrices(pv, dt, b["Mz"], b["Fz"], b["Mxy"], b["Fxy"], b["pidc"])
    Hz = np.empty((nc, nc))
    Hxy = np.empty((nc, nc))
    vec = np.empty((12, nc))
    fz, lbz, ubz, xz = vec[0], vec[1], vec[2], vec[3]
    fx, lbx, ubx, xx = vec[4], vec[5], vec[6], vec[7]
    fy, lby, uby, xy = vec[8], vec[9], vec[10], vec[11]
    s, U, att, acc, rk_work = start_flight(cfg, record, rec_state)
    rz, rxy, u1b = float(pv[P_RZ]), float(pv[P_RXY]), float(pv[P_U1B])
    qz, qx, qy = _BoxQP(nc), _BoxQP(nc), _BoxQP(nc)
    status = S_OK
    steps = 0
    with _quiet_stdout():
        for k in range(n_steps):
            u1ref = altitude_problem(
                s, ref_p[k], ref_v[k], ref_a[k], m, g, dt, b["Mz"], b["Fz"], rz, u1b, Hz, fz, lbz, ubz
            )
            if not qz.solve(Hz, fz, lbz, ubz, xz):
                acc[A_FALLBACKS] += 1.0
            u1 = min(max(xz[0] + u1ref, 0.0), u1b)
            uxr, uyr = planar_problem(
                s,
                ref_p[k],
                ref_v[k],
                ref_a[k],
                u1,
                m,
                g,
                dt,
                b["Mxy"],
                b["Fxy"],
                rxy,
                umax,
                Hxy,
                fx,
                fy,
                lbx,
                ubx,
                lby,
                uby,
            )
            if not qx.solve(Hxy, fx, lbx, ubx, xx):
                acc[A_FALLBACKS] += 1.0
            if not qy.solve(Hxy, fy, lby, uby, xy):
                acc[A_FALLBACKS] += 1.0
            status = finish_step(
                k,
                s,
                u1,
                xx[0] + uxr,
                xy[0] + uyr,
                pv,
                mp,
                cfg,
                b["pidc"],
                b["pids"],
                ref_p[k + 1],
                rk_work,
                acc,
                U,
                att,
            )
            steps = k + 1
            if record:
                record_step(k, n_steps, s, U, att, rec_state, rec_u, rec_att)
            if status != S_OK:
                break
    finalize(acc, status, steps, cfg, out)


def run_batch_osqp(
    P: FloatArray, mp: FloatArray, refs: tuple[FloatArray, FloatArray, FloatArray], cfg: FloatArray
) -> FloatArray:
    out = np.zeros((P.shape[0], N_RESULT))
    dummy = np.empty((1, 12))
    for i in range(P.shape[0]):
        simulate_osqp(
            np.ascontiguousarray(P[i]), mp, refs[0], refs[1], refs[2], cfg, False, dummy, dummy, dummy, out[i]
        )
    return out


__all__ = ["OSQP_SETTINGS", "run_batch_osqp", "simulate_osqp"]
