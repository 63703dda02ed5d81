"""The compiled flight engine: the whole closed loop in one numba kernel, and a parallel batch over flights.

Every equation comes from the shared kernels (``model``, ``pid``, ``mpc``, ``closed_loop``); the QPs are
solved by the exact active-set solver of ``boxqp``. ``simulate`` flies one flight; ``simulate_batch`` flies
many with ``prange`` (one flight per iteration, each with its own buffers, so every flight's numbers are
bit-identical to a serial run whatever the thread count).
"""

from __future__ import annotations

import numpy as np

from quadmpc_env._jit import kernel, parallel_kernel, prange
from quadmpc_env._types import FloatArray
from quadmpc_env.boxqp import solve_box_qp
from quadmpc_env.closed_loop import (
    A_FALLBACKS,
    N_RESULT,
    P_RXY,
    P_RZ,
    P_U1B,
    S_OK,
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
from quadmpc_env.pid import N_PID_COEF, N_PID_STATE


@kernel
def simulate(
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
    """Fly one flight with physical parameters ``pv`` (28,); write the result row into ``out`` (N_RESULT,).

    ``ref_*`` are (n_steps + 1, 3) samples of the reference at ``t_k = k dt``. With ``record`` the state,
    inputs and attitude references at every step are written to ``rec_*`` (n_steps + 1 rows; rows after a
    divergence are left as they were).
    """
    dt = cfg[C_DT]
    n_steps = int(cfg[C_NSTEPS])
    m = mp[M_M]
    g = mp[M_G]
    umax = cfg[C_UMAX]
    nc, _ = horizons(pv)
    Mz = np.zeros((nc, nc))
    Fz = np.zeros((nc, 2))
    Mxy = np.zeros((nc, nc))
    Fxy = np.zeros((nc, 2))
    pidc = np.zeros((3, N_PID_COEF))
    pids = np.zeros((3, N_PID_STATE))
    controller_matrices(pv, dt, Mz, Fz, Mxy, Fxy, pidc)
    Hz = np.empty((nc, nc))
    Hxy = np.empty((nc, nc))
    vec = np.empty((12, nc))
    fz, lbz, ubz, xz = vec[0], vec[1], vec[2], vec[3]
    fx, lbx, ubx, xx = vec[4], vec[5], vec[6], vec[7]
    fy, lby, uby, xy = vec[8], vec[9], vec[10], vec[11]
    qp_work = np.empty((2 * nc + 3, nc))
    qp_iwork = np.empty(2 * nc, dtype=np.int64)
    s, U, att, acc, rk_work = start_flight(cfg, record, rec_state)
    rz = pv[P_RZ]
    rxy = pv[P_RXY]
    u1b = pv[P_U1B]
    status = S_OK
    steps = 0
    for k in range(n_steps):
        u1ref = altitude_problem(s, ref_p[k], ref_v[k], ref_a[k], m, g, dt, Mz, Fz, rz, u1b, Hz, fz, lbz, ubz)
        if solve_box_qp(Hz, fz, lbz, ubz, xz, qp_work, qp_iwork) < 0:
            acc[A_FALLBACKS] += 1.0
        u1 = min(max(xz[0] + u1ref, 0.0), u1b)
        uxr, uyr = planar_problem(
            s, ref_p[k], ref_v[k], ref_a[k], u1, m, g, dt, Mxy, Fxy, rxy, umax, Hxy, fx, fy, lbx, ubx, lby, uby
        )
        if solve_box_qp(Hxy, fx, lbx, ubx, xx, qp_work, qp_iwork) < 0:
            acc[A_FALLBACKS] += 1.0
        if solve_box_qp(Hxy, fy, lby, uby, xy, qp_work, qp_iwork) < 0:
            acc[A_FALLBACKS] += 1.0
        status = finish_step(
            k, s, u1, xx[0] + uxr, xy[0] + uyr, pv, mp, cfg, pidc, pids, ref_p[k + 1], rk_work, acc, U, att
        )
        steps = k + 1
        if record:
            record_step(k, n_steps, s, U, att, rec_state, rec_u, rec_att)
        if status != S_OK:
            break
    finalize(acc, status, steps, cfg, out)


@kernel
def simulate_serial(
    P: FloatArray,
    mp: FloatArray,
    ref_p: FloatArray,
    ref_v: FloatArray,
    ref_a: FloatArray,
    cfg: FloatArray,
    out: FloatArray,
) -> None:
    """Fly every row of ``P`` (n, 28) one after another; results into ``out`` (n, N_RESULT)."""
    dummy = np.empty((1, 12))
    for i in range(P.shape[0]):
        simulate(P[i], mp, ref_p, ref_v, ref_a, cfg, False, dummy, dummy, dummy, out[i])


@parallel_kernel
def simulate_parallel(
    P: FloatArray,
    mp: FloatArray,
    ref_p: FloatArray,
    ref_v: FloatArray,
    ref_a: FloatArray,
    cfg: FloatArray,
    out: FloatArray,
) -> None:
    """As :func:`simulate_serial`, with flights spread over threads by ``prange``."""
    for i in prange(P.shape[0]):
        dummy = np.empty((1, 12))
        simulate(P[i], mp, ref_p, ref_v, ref_a, cfg, False, dummy, dummy, dummy, out[i])


def run_batch(
    P: FloatArray, mp: FloatArray, refs: tuple[FloatArray, FloatArray, FloatArray], cfg: FloatArray, parallel: bool
) -> FloatArray:
    """Fly the physical parameter rows ``P`` (n, 28); returns the result rows (n, N_RESULT)."""
    out = np.zeros((P.shape[0], N_RESULT))
    Pc = np.ascontiguousarray(P, dtype=np.float64)
    if parallel and P.shape[0] > 1:
        simulate_parallel(Pc, mp, refs[0], refs[1], refs[2], cfg, out)
    else:
        simulate_serial(Pc, mp, refs[0], refs[1], refs[2], cfg, out)
    return out


__all__ = ["run_batch", "simulate", "simulate_parallel", "simulate_serial"]
