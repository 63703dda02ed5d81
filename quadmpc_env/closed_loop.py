"""The pieces of one control period shared by both flight engines.

A control period at ``t_k = k dt`` is: altitude QP -> thrust U1; x-y QPs (with that U1) -> u_x, u_y;
eq. (22) -> phi_ref, theta_ref (psi_ref = 0); three PIDs (eq. (25)) -> U2..U4 (eq. (26)), saturated;
RK4 over ``[t_k, t_k+1]`` with U held; then the error at ``t_k+1`` is measured, sampled for eq. (35) and checked
for divergence. The compiled engine (``engine.py``) and the OSQP reference path (``osqp_engine.py``) both run
exactly this sequence through the kernels below; they differ only in the QP solver.
"""

from __future__ import annotations

import math

import numpy as np

from quadmpc_env._jit import kernel
from quadmpc_env._types import FloatArray
from quadmpc_env.config import (
    C_DT,
    C_MAX_ERR,
    C_MAX_RATE,
    C_MAX_TILT,
    C_NSTEPS,
    C_SAMPLE_EVERY,
    C_SUBSTEPS,
    C_X0,
    C_Y0,
    C_Z0,
)  # fmt: skip
from quadmpc_env.model import M_G, M_IX, M_IY, M_IZ, M_M, rk4_step
from quadmpc_env.mpc import attitude_references, prediction_matrices
from quadmpc_env.pid import N_PID_COEF, N_PID_STATE, pid_coefficients, pid_step

# Physical parameter vector indices (PARAM_NAMES order).
(
    P_QZ1, P_QZ2, P_RZ, P_GZ1, P_GZ2, P_QXY1, P_QXY2, P_RXY, P_GXY1, P_GXY2, P_NC, P_NP,
    P_KP_TH, P_KI_TH, P_KD_TH, P_N_TH, P_KP_PSI, P_KI_PSI, P_KD_PSI, P_N_PSI,
    P_KP_PHI, P_KI_PHI, P_KD_PHI, P_N_PHI, P_U1B, P_U2B, P_U3B, P_U4B,
) = range(28)  # fmt: skip

# Accumulator layout.
A_SUM_ERR, A_SUM_ERR2, A_MAX_ERR, A_N_SAMPLES, A_LAST_ERR, A_SUM_THRUST2, A_SUM_TORQUE2, A_N_SAT, A_FALLBACKS = range(9)
N_ACC = 9

# Result row layout of a flight (fly_batch returns one row per flight).
(
    R_FITNESS, R_RMSE, R_MAX_ERR, R_FINAL_ERR, R_MEAN_ERR, R_THRUST_RMS, R_TORQUE_RMS, R_SAT_FRAC,
    R_FALLBACKS, R_STATUS, R_CRASH_TIME, R_STEPS, R_SAMPLES,
) = range(13)  # fmt: skip
N_RESULT = 13
RESULT_NAMES: tuple[str, ...] = (
    "fitness", "rmse", "max_error", "final_error", "mean_error", "thrust_rms", "torque_rms",
    "saturated_fraction", "qp_fallbacks", "status", "crash_time", "steps", "samples",
)  # fmt: skip

# Divergence status codes.
S_OK, S_NONFINITE, S_POSITION, S_TILT, S_RATE = range(5)
STATUS_REASONS: dict[int, str] = {
    S_OK: "",
    S_NONFINITE: "non-finite state",
    S_POSITION: "position error beyond max_position_error",
    S_TILT: "roll or pitch beyond max_tilt",
    S_RATE: "Euler-angle rate beyond max_angular_rate",
}

# PID rows: roll, pitch, yaw.
PID_PHI, PID_THETA, PID_PSI = 0, 1, 2


@kernel
def horizons(pv: FloatArray) -> tuple[int, int]:
    """(Nc, Np) from the physical vector, with Nc <= Np enforced (the decoding already does this)."""
    np_ = int(pv[P_NP])
    nc = int(pv[P_NC])
    if nc > np_:
        nc = np_
    if nc < 1:
        nc = 1
    return nc, np_


@kernel
def controller_matrices(
    pv: FloatArray, dt: float, Mz: FloatArray, Fz: FloatArray, Mxy: FloatArray, Fxy: FloatArray, pidc: FloatArray
) -> None:
    """Per-flight constants: the condensed-QP matrices of both subsystems and the PID coefficients."""
    nc, np_ = horizons(pv)
    prediction_matrices(np_, nc, dt, pv[P_QZ1], pv[P_QZ2], pv[P_GZ1], pv[P_GZ2], Mz, Fz)
    prediction_matrices(np_, nc, dt, pv[P_QXY1], pv[P_QXY2], pv[P_GXY1], pv[P_GXY2], Mxy, Fxy)
    pid_coefficients(pv[P_KP_PHI], pv[P_KI_PHI], pv[P_KD_PHI], pv[P_N_PHI], dt, pidc[PID_PHI])
    pid_coefficients(pv[P_KP_TH], pv[P_KI_TH], pv[P_KD_TH], pv[P_N_TH], dt, pidc[PID_THETA])
    pid_coefficients(pv[P_KP_PSI], pv[P_KI_PSI], pv[P_KD_PSI], pv[P_N_PSI], dt, pidc[PID_PSI])


@kernel
def initial_state(cfg: FloatArray, s: FloatArray) -> None:
    """At rest, level, yaw 0, at the configured start position."""
    for i in range(12):
        s[i] = 0.0
    s[0] = cfg[C_X0]
    s[1] = cfg[C_Y0]
    s[2] = cfg[C_Z0]


@kernel
def start_flight(
    cfg: FloatArray, record: bool, rec_state: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    """Per-flight buffers ``(s, U, att_ref, acc, rk_work)`` with ``s`` at the initial state (recorded as row 0)."""
    s = np.empty(12)
    initial_state(cfg, s)
    if record:
        rec_state[0] = s
    return s, np.zeros(4), np.zeros(3), np.zeros(N_ACC), np.empty((5, 12))


@kernel
def record_step(
    k: int,
    n_steps: int,
    s: FloatArray,
    U: FloatArray,
    att_ref: FloatArray,
    rec_state: FloatArray,
    rec_u: FloatArray,
    rec_att: FloatArray,
) -> None:
    """Store control period k: its inputs and attitude references, and the state at ``t_k+1``.

    The last period's inputs are repeated at row ``n_steps`` so every recorded array has ``n_steps + 1`` rows.
    """
    rec_u[k] = U
    rec_att[k] = att_ref
    rec_state[k + 1] = s
    if k + 1 == n_steps:
        rec_u[k + 1] = U
        rec_att[k + 1] = att_ref


@kernel
def finish_step(
    k: int,
    s: FloatArray,
    u1: float,
    ux: float,
    uy: float,
    pv: FloatArray,
    mp: FloatArray,
    cfg: FloatArray,
    pidc: FloatArray,
    pids: FloatArray,
    ref_next: FloatArray,
    rk_work: FloatArray,
    acc: FloatArray,
    U: FloatArray,
    att_ref: FloatArray,
) -> int:
    """Attitude loop, plant step and bookkeeping of control period k; returns a status code (S_*).

    ``U`` receives the applied inputs and ``att_ref`` the attitude references of this period.
    """
    phi_r, theta_r = attitude_references(ux, uy, s[5])
    att_ref[0] = phi_r
    att_ref[1] = theta_r
    att_ref[2] = 0.0
    a_phi = pid_step(pidc[PID_PHI], pids[PID_PHI], phi_r - s[3])
    a_theta = pid_step(pidc[PID_THETA], pids[PID_THETA], theta_r - s[4])
    a_psi = pid_step(pidc[PID_PSI], pids[PID_PSI], 0.0 - s[5])
    # eq. (26) and the saturation limits of section 3.2
    u2b = pv[P_U2B]
    u3b = pv[P_U3B]
    u4b = pv[P_U4B]
    u1b = pv[P_U1B]
    u2 = mp[M_IX] * a_phi
    u3 = mp[M_IY] * a_theta
    u4 = mp[M_IZ] * a_psi
    sat = u2 >= u2b or u2 <= -u2b or u3 >= u3b or u3 <= -u3b or u4 >= u4b or u4 <= -u4b
    sat = sat or u1 >= u1b * (1.0 - 1e-12) or u1 <= 0.0
    U[0] = u1
    U[1] = min(max(u2, -u2b), u2b)
    U[2] = min(max(u3, -u3b), u3b)
    U[3] = min(max(u4, -u4b), u4b)
    if sat:
        acc[A_N_SAT] += 1.0
    dth = U[0] - mp[M_M] * mp[M_G]
    acc[A_SUM_THRUST2] += dth * dth
    acc[A_SUM_TORQUE2] += U[1] * U[1] + U[2] * U[2] + U[3] * U[3]
    rk4_step(s, U, cfg[C_DT], int(cfg[C_SUBSTEPS]), mp, rk_work)
    # measurement at t_{k+1}
    for i in range(12):
        if not math.isfinite(s[i]):
            return S_NONFINITE
    ex = s[0] - ref_next[0]
    ey = s[1] - ref_next[1]
    ez = s[2] - ref_next[2]
    err = math.sqrt(ex * ex + ey * ey + ez * ez)
    acc[A_LAST_ERR] = err
    if (k + 1) % int(cfg[C_SAMPLE_EVERY]) == 0:
        acc[A_SUM_ERR] += err
        acc[A_SUM_ERR2] += err * err
        acc[A_N_SAMPLES] += 1.0
        if err > acc[A_MAX_ERR]:
            acc[A_MAX_ERR] = err
    if err > cfg[C_MAX_ERR]:
        return S_POSITION
    if abs(s[3]) > cfg[C_MAX_TILT] or abs(s[4]) > cfg[C_MAX_TILT]:
        return S_TILT
    mr = cfg[C_MAX_RATE]
    if abs(s[9]) > mr or abs(s[10]) > mr or abs(s[11]) > mr:
        return S_RATE
    return S_OK


@kernel
def finalize(acc: FloatArray, status: int, steps: int, cfg: FloatArray, out: FloatArray) -> None:
    """Fill a result row from the accumulators.

    A completed flight's fitness is eq. (35), the sum of sampled distances; each sample is below
    ``max_position_error`` (or the flight would have diverged), so the fitness is below
    ``max_position_error * n_samples``. A divergent flight gets the finite penalty
    ``max_position_error * n_samples * (2 - steps_flown / n_steps)``: worse than any completed flight, and
    worse the earlier it diverged. Its other metrics describe the part that was flown.
    """
    n_steps = int(cfg[C_NSTEPS])
    n_total = n_steps // int(cfg[C_SAMPLE_EVERY])
    ns = acc[A_N_SAMPLES]
    if status == S_OK:
        out[R_FITNESS] = acc[A_SUM_ERR]
        out[R_CRASH_TIME] = -1.0
    else:
        out[R_FITNESS] = cfg[C_MAX_ERR] * n_total * (2.0 - steps / n_steps)
        out[R_CRASH_TIME] = steps * cfg[C_DT]
    out[R_RMSE] = math.sqrt(acc[A_SUM_ERR2] / ns) if ns > 0 else 0.0
    out[R_MEAN_ERR] = acc[A_SUM_ERR] / ns if ns > 0 else 0.0
    out[R_MAX_ERR] = acc[A_MAX_ERR]
    out[R_FINAL_ERR] = acc[A_LAST_ERR]
    out[R_THRUST_RMS] = math.sqrt(acc[A_SUM_THRUST2] / steps) if steps > 0 else 0.0
    out[R_TORQUE_RMS] = math.sqrt(acc[A_SUM_TORQUE2] / steps) if steps > 0 else 0.0
    out[R_SAT_FRAC] = acc[A_N_SAT] / steps if steps > 0 else 0.0
    out[R_FALLBACKS] = acc[A_FALLBACKS]
    out[R_STATUS] = status
    out[R_STEPS] = steps
    out[R_SAMPLES] = ns


def allocate_controller(nc: int) -> dict[str, FloatArray]:
    """Numpy buffers of one flight for the Python-driven (OSQP) path."""
    return {
        "Mz": np.zeros((nc, nc)),
        "Fz": np.zeros((nc, 2)),
        "Mxy": np.zeros((nc, nc)),
        "Fxy": np.zeros((nc, 2)),
        "pidc": np.zeros((3, N_PID_COEF)),
        "pids": np.zeros((3, N_PID_STATE)),
    }


__all__ = [
    "N_RESULT",
    "RESULT_NAMES",
    "STATUS_REASONS",
    "controller_matrices",
    "finalize",
    "finish_step",
    "horizons",
    "initial_state",
    "record_step",
    "start_flight",
]
