"""The steps of one control period, shared by every flight loop, over the per-flight bundle ``work.FlightWork``.

A control period at ``t_k = k dt``:

1. :func:`observe`: the controllers' view ``y`` of the plant state ``x``, exact (under a scenario,
   :func:`observe_scenario`: noisy and delayed, ``realism.sense``);
   then :func:`view_trig`: the sines and cosines of its Euler angles, computed once for the period;
2. :func:`altitude_qp`: the altitude QP of eqs. (12)-(16); the engine solves it; :func:`thrust` applies the
   first move (eq. (17)) -> U1;
3. :func:`planar_qp`: the x and y QPs of eqs. (18)-(20) with that U1; the engine solves them -> u_x, u_y
   (eq. (21));
4. :func:`attitude_loop`: eq. (22) -> phi_ref, theta_ref (psi_ref = 0), then the three PIDs of eq. (25) ->
   angular accelerations;
5. :func:`apply_inputs`: :func:`torques` (eq. (26), ``U2..U4 = I u``), then :func:`saturate` (the limits of
   section 3.2) -> the U held over the period;
6. :func:`plant_step`: RK4 of eq. (6) over ``[t_k, t_k+1]``, its first stage with step 1's sines and cosines (under a
   scenario, :func:`plant_step_scenario`:
   in moving air, with rotor dynamics, ``realism.scenario_plant_step``);
7. :func:`measure`: the true state at ``t_k+1``: :func:`track_error` (its eq. (35) sample), the effort metrics
   (:func:`effort`), then :func:`divergence` -> a status.

The compiled engine (``numba_engine.py``), the OSQP reference path (``osqp_engine.py``) and the PID cascade
(``pid_cascade.py``, which replaces steps 2-3) run exactly these kernels; the engines differ only in the QP
solver. :func:`start_flight` sets a bundle up for a flight (its per-flight constants are computed there once),
:func:`finalize` turns the accumulators into the result row.

The ``*_scenario`` steps are separate kernels so that a flight loop without them (the ideal flight's) does not
contain the realism kernels at all (compiling them added 1.4-3.5 s of CPU to an ideal flight's cold start).

The steps of a period are inline kernels (compiled into the flight loop); steps 6-7 of the ideal flight are one
kernel, :func:`end_period`, compiled on its own (a cold start compiles it in a second process) and then inlined by
LLVM; what runs once per flight (:func:`start_flight`, :func:`start_mpc`, :func:`finalize`) is compiled on its own
and called: the flight kernel's own code is a third smaller, and its compile (which grows faster than its size)
about 0.15 s shorter.
"""

from __future__ import annotations

import math

from quadmpc_env._jit import inline_kernel, kernel, late_inline_kernel
from quadmpc_env._layout import check_layout
from quadmpc_env._scalar import clip
from quadmpc_env._types import FloatArray
from quadmpc_env.config import (
    C_DT,
    C_MAX_ERR,
    C_MAX_RATE,
    C_MAX_TILT,
    C_NSTEPS,
    C_SAMPLE_EVERY,
    C_START,
    C_SUBSTEPS,
    C_UMAX,
    C_X0,
    C_Y0,
    C_Z0,
)  # fmt: skip
from quadmpc_env.model import M_G, M_IX, M_IY, M_IZ, M_M, euler_trig, rk4_calm, rotor_speed_tuple
from quadmpc_env.mpc import (
    REF_P,
    REF_V,
    altitude_problem,
    attitude_references,
    planar_problem,
    prediction_matrices,
)
from quadmpc_env.params import PARAM_NAMES
from quadmpc_env.pid import pid_coefficients, pid_step
from quadmpc_env.realism import X_DELAY_STEPS, X_ROTORS, X_SENSE, hover_rotor_speed, scenario_plant_step, sense
from quadmpc_env.work import (
    A_FALLBACKS,
    A_LAST_ERR,
    A_MAX_ERR,
    A_N_SAMPLES,
    A_N_SAT,
    A_PREV_OM1,
    A_PREV_PHI,
    A_PREV_U2,
    A_SUM_ERR,
    A_SUM_ERR2,
    A_SUM_ROTOR_RATE2,
    A_SUM_THRUST2,
    A_SUM_TORQUE2,
    A_TV_PHI,
    A_TV_TORQUE,
    K_HOVER_THRUST,
    K_N_TOTAL_SAMPLES,
    K_THRUST_SATURATED,
    PID_PHI,
    PID_PSI,
    PID_THETA,
    QP_X,
    QP_Y,
    QP_Z,
    SUB_XY,
    SUB_Z,
    V_F,
    V_LB,
    V_UB,
    V_X,
    FlightWork,
)  # fmt: skip

# Physical parameter vector indices, derived from PARAM_NAMES (checked below: each name exactly once).
P_QZ1 = PARAM_NAMES.index("Qz1")
P_QZ2 = PARAM_NAMES.index("Qz2")
P_RZ = PARAM_NAMES.index("Rz")
P_GZ1 = PARAM_NAMES.index("Gz1")
P_GZ2 = PARAM_NAMES.index("Gz2")
P_QXY1 = PARAM_NAMES.index("Qxy1")
P_QXY2 = PARAM_NAMES.index("Qxy2")
P_RXY = PARAM_NAMES.index("Rxy")
P_GXY1 = PARAM_NAMES.index("Gxy1")
P_GXY2 = PARAM_NAMES.index("Gxy2")
P_NC = PARAM_NAMES.index("Nc")
P_NP = PARAM_NAMES.index("Np")
P_KP_TH = PARAM_NAMES.index("KP_theta")
P_KI_TH = PARAM_NAMES.index("KI_theta")
P_KD_TH = PARAM_NAMES.index("KD_theta")
P_N_TH = PARAM_NAMES.index("N_theta")
P_KP_PSI = PARAM_NAMES.index("KP_psi")
P_KI_PSI = PARAM_NAMES.index("KI_psi")
P_KD_PSI = PARAM_NAMES.index("KD_psi")
P_N_PSI = PARAM_NAMES.index("N_psi")
P_KP_PHI = PARAM_NAMES.index("KP_phi")
P_KI_PHI = PARAM_NAMES.index("KI_phi")
P_KD_PHI = PARAM_NAMES.index("KD_phi")
P_N_PHI = PARAM_NAMES.index("N_phi")
P_U1B = PARAM_NAMES.index("U1B")
P_U2B = PARAM_NAMES.index("U2B")
P_U3B = PARAM_NAMES.index("U3B")
P_U4B = PARAM_NAMES.index("U4B")
check_layout(globals(), "P_", PARAM_NAMES)

#: Result row of a flight (fly_batch returns one row per flight), by name; ``R_*`` index it.
RESULT_NAMES: tuple[str, ...] = (
    "fitness", "rmse", "max_error", "final_error", "mean_error", "thrust_rms", "torque_rms",
    "saturated_fraction", "qp_fallbacks", "status", "crash_time", "steps", "samples",
    "roll_tv", "pitch_tv", "yaw_tv", "torque_tv", "rotor_rate_rms",
)  # fmt: skip
N_RESULT = len(RESULT_NAMES)
R_FITNESS = RESULT_NAMES.index("fitness")
R_RMSE = RESULT_NAMES.index("rmse")
R_MAX_ERR = RESULT_NAMES.index("max_error")
R_FINAL_ERR = RESULT_NAMES.index("final_error")
R_MEAN_ERR = RESULT_NAMES.index("mean_error")
R_THRUST_RMS = RESULT_NAMES.index("thrust_rms")
R_TORQUE_RMS = RESULT_NAMES.index("torque_rms")
R_SAT_FRAC = RESULT_NAMES.index("saturated_fraction")
R_FALLBACKS = RESULT_NAMES.index("qp_fallbacks")
R_STATUS = RESULT_NAMES.index("status")
R_CRASH_TIME = RESULT_NAMES.index("crash_time")
R_STEPS = RESULT_NAMES.index("steps")
R_SAMPLES = RESULT_NAMES.index("samples")
R_ROLL_TV = RESULT_NAMES.index("roll_tv")  # pitch, yaw follow
R_PITCH_TV = RESULT_NAMES.index("pitch_tv")
R_YAW_TV = RESULT_NAMES.index("yaw_tv")
R_TORQUE_TV = RESULT_NAMES.index("torque_tv")
R_ROTOR_RATE_RMS = RESULT_NAMES.index("rotor_rate_rms")
check_layout(globals(), "R_", RESULT_NAMES)

#: Divergence status codes, by the reason a flight stopped ('' for a completed flight); ``S_*`` index it.
STATUS_NAMES: tuple[str, ...] = (
    "", "non-finite state", "position error beyond max_position_error", "roll or pitch beyond max_tilt",
    "Euler-angle rate beyond max_angular_rate",
)  # fmt: skip
S_OK = STATUS_NAMES.index("")
S_NONFINITE = STATUS_NAMES.index("non-finite state")
S_POSITION = STATUS_NAMES.index("position error beyond max_position_error")
S_TILT = STATUS_NAMES.index("roll or pitch beyond max_tilt")
S_RATE = STATUS_NAMES.index("Euler-angle rate beyond max_angular_rate")
check_layout(globals(), "S_", STATUS_NAMES)
STATUS_REASONS: dict[int, str] = dict(enumerate(STATUS_NAMES))

#: ``cfg[C_START]`` values (``FlightConfig.start``, in ``config.STARTS`` order).
START_ORIGIN, START_REFERENCE = 0, 1


@inline_kernel
def horizons(pv: FloatArray) -> tuple[int, int]:
    """(Nc, Np) from the physical vector, with Nc <= Np enforced (the decoding already does this)."""
    np_ = int(pv[P_NP])
    nc = int(pv[P_NC])
    if nc > np_:
        nc = np_
    if nc < 1:
        nc = 1
    return nc, np_


def control_horizon(pv: FloatArray) -> int:
    """Nc of a physical vector by :func:`horizons`' rule, evaluated in Python (sizes a flight's bundle)."""
    return int(getattr(horizons, "py_func", horizons)(pv)[0])


@inline_kernel
def initial_state(w: FlightWork) -> None:
    """Level, yaw 0, rates 0; at rest at the start position, or at the reference's position and velocity at t = 0;
    the rotors at the true plant's hover speed (``realism.hover_rotor_speed``)."""
    x = w.x
    cfg = w.cfg
    for i in range(12):
        x[i] = 0.0
    om = hover_rotor_speed(w.plant, w.scn)
    for i in range(12, x.shape[0]):
        x[i] = om
    if int(cfg[C_START]) == START_REFERENCE:
        for i in range(3):
            x[i] = w.ref[0, REF_P + i]
            x[6 + i] = w.ref[0, REF_V + i]
    else:
        x[0] = cfg[C_X0]
        x[1] = cfg[C_Y0]
        x[2] = cfg[C_Z0]


@kernel
def start_flight(w: FlightWork) -> None:
    """Set ``w`` up for the flight of its inputs: compute the per-flight constants, reset every state.

    Per-flight constants: the coefficients of eq. (25) for the three attitude PIDs and the derived scalars of
    ``w.k``. The MPC-PID stack then calls :func:`start_mpc` (the PID cascade has no MPC). If the flight records,
    row 0 of the recording gets the initial state.
    """
    pv = w.pv
    cfg = w.cfg
    dt = cfg[C_DT]
    pid_coefficients(pv[P_KP_PHI], pv[P_KI_PHI], pv[P_KD_PHI], pv[P_N_PHI], dt, w.pidc[PID_PHI])
    pid_coefficients(pv[P_KP_TH], pv[P_KI_TH], pv[P_KD_TH], pv[P_N_TH], dt, w.pidc[PID_THETA])
    pid_coefficients(pv[P_KP_PSI], pv[P_KI_PSI], pv[P_KD_PSI], pv[P_N_PSI], dt, w.pidc[PID_PSI])
    for a in range(w.pids.shape[0]):
        for b in range(w.pids.shape[1]):
            w.pids[a, b] = 0.0
    for i in range(w.acc.shape[0]):
        w.acc[i] = 0.0
    for i in range(4):
        w.u[i] = 0.0
        w.ua[i] = 0.0
    for i in range(3):
        w.att[i] = 0.0
    w.k[K_HOVER_THRUST] = w.plant[M_M] * w.plant[M_G]
    w.k[K_THRUST_SATURATED] = pv[P_U1B] * (1.0 - 1e-12)
    w.k[K_N_TOTAL_SAMPLES] = int(cfg[C_NSTEPS]) // int(cfg[C_SAMPLE_EVERY])
    initial_state(w)
    for i in range(4):  # the rates of the effort metrics start from the initial state (torques: zero)
        w.acc[A_PREV_OM1 + i] = w.x[12 + i]
    for i in range(3):
        w.acc[A_PREV_PHI + i] = w.x[3 + i]


@kernel
def start_mpc(w: FlightWork) -> None:
    """The MPC's per-flight constants: the condensed-QP matrices M, F of both subsystems (``prediction_matrices``)."""
    pv = w.pv
    dt = w.cfg[C_DT]
    nc, np_ = horizons(pv)
    prediction_matrices(np_, nc, dt, pv[P_QZ1], pv[P_QZ2], pv[P_GZ1], pv[P_GZ2], w.mpc_m[SUB_Z], w.mpc_f[SUB_Z], w.gam)
    prediction_matrices(
        np_, nc, dt, pv[P_QXY1], pv[P_QXY2], pv[P_GXY1], pv[P_GXY2], w.mpc_m[SUB_XY], w.mpc_f[SUB_XY], w.gam
    )


@inline_kernel
def observe(w: FlightWork, k: int) -> None:
    """The state the controllers see in period k of an ideal flight: the plant state, exactly."""
    for i in range(w.y.shape[0]):
        w.y[i] = w.x[i]


@inline_kernel
def observe_scenario(w: FlightWork, k: int) -> None:
    """The state the controllers see in period k under a scenario: :func:`observe`'s, or with imperfect sensing
    the scenario's measurement of it (``realism.sense``: noisy, delayed)."""
    if w.scn[X_SENSE] == 0.0:
        observe(w, k)
    else:
        sense(w.x, w.noise, w.hist, w.y, int(w.scn[X_DELAY_STEPS]), k)


@inline_kernel
def view_trig(w: FlightWork) -> tuple[float, float, float, float, float, float]:
    """The sines and cosines of the Euler angles the controllers see (``model.euler_trig`` of ``w.y``), computed
    once per period after :func:`observe` and handed to :func:`altitude_qp`, :func:`attitude_loop` and, in the ideal
    flight, where ``y`` is ``x`` exactly, :func:`plant_step`."""
    return euler_trig(w.y)


@inline_kernel
def altitude_qp(w: FlightWork, r: FloatArray, t: tuple[float, float, float, float, float, float]) -> float:
    """Fill the altitude QP (``w.hess[SUB_Z]``, ``w.qp[QP_Z]``) for reference sample ``r``; returns U1_ref [N].
    ``t``: :func:`view_trig`."""
    q = w.qp[QP_Z]
    return float(altitude_problem(
        w.y, t[1], t[3], r, w.ctrl[M_M], w.ctrl[M_G], w.cfg[C_DT], w.mpc_m[SUB_Z], w.mpc_f[SUB_Z], w.pv[P_RZ],
        w.pv[P_U1B], w.hess[SUB_Z], q[V_F], q[V_LB], q[V_UB],
    ))  # fmt: skip


@inline_kernel
def thrust(w: FlightWork, u1ref: float) -> float:
    """Eq. (17): U1 = U1_ref + the first move of the altitude QP's solution, within [0, U1B]."""
    return clip(w.qp[QP_Z, V_X, 0] + u1ref, 0.0, w.pv[P_U1B])


@inline_kernel
def planar_qp(w: FlightWork, r: FloatArray, u1: float) -> tuple[float, float]:
    """Fill the x and y QPs (one Hessian ``w.hess[SUB_XY]``) for thrust ``u1``; returns (u_x,ref, u_y,ref)."""
    qx = w.qp[QP_X]
    qy = w.qp[QP_Y]
    return planar_problem(
        w.y, r, u1, w.ctrl[M_M], w.ctrl[M_G], w.cfg[C_DT], w.mpc_m[SUB_XY], w.mpc_f[SUB_XY], w.pv[P_RXY],
        w.cfg[C_UMAX], w.hess[SUB_XY], qx[V_F], qy[V_F], qx[V_LB], qx[V_UB], qy[V_LB], qy[V_UB],
    )  # fmt: skip


@inline_kernel
def attitude_loop(
    w: FlightWork, ux: float, uy: float, t: tuple[float, float, float, float, float, float]
) -> tuple[float, float, float]:
    """Eq. (22) -> ``w.att``, then the three PIDs of eq. (25); returns the angular accelerations (phi, theta, psi).

    Errors are reference minus measured angle (see ``pid.py`` on the sign). ``t``: :func:`view_trig` (eq. (22)
    reads the measured yaw's sine and cosine).
    """
    y = w.y
    phi_r, theta_r = attitude_references(ux, uy, t[4], t[5])
    w.att[PID_PHI] = phi_r
    w.att[PID_THETA] = theta_r
    w.att[PID_PSI] = 0.0
    a_phi = pid_step(w.pidc[PID_PHI], w.pids[PID_PHI], phi_r - y[3])
    a_theta = pid_step(w.pidc[PID_THETA], w.pids[PID_THETA], theta_r - y[4])
    a_psi = pid_step(w.pidc[PID_PSI], w.pids[PID_PSI], 0.0 - y[5])
    return a_phi, a_theta, a_psi


@inline_kernel
def torques(w: FlightWork, a_phi: float, a_theta: float, a_psi: float) -> tuple[float, float, float]:
    """Eq. (26): ``U2, U3, U4 = I_x u_phi, I_y u_theta, I_z u_psi`` with the controllers' inertias."""
    return w.ctrl[M_IX] * a_phi, w.ctrl[M_IY] * a_theta, w.ctrl[M_IZ] * a_psi


@inline_kernel
def saturate(w: FlightWork, u1: float, u2: float, u3: float, u4: float) -> None:
    """The limits of section 3.2 -> ``w.u``, the inputs held over the period; counts saturation and effort.

    U1 arrives already within [0, U1B] (``thrust``); U2..U4 are clipped to [-UiB, UiB]. A period counts as
    saturated when any input is at a limit.
    """
    pv = w.pv
    u2b = pv[P_U2B]
    u3b = pv[P_U3B]
    u4b = pv[P_U4B]
    sat = u2 >= u2b or u2 <= -u2b or u3 >= u3b or u3 <= -u3b or u4 >= u4b or u4 <= -u4b
    sat = sat or u1 >= w.k[K_THRUST_SATURATED] or u1 <= 0.0
    U = w.u
    U[0] = u1
    U[1] = clip(u2, -u2b, u2b)
    U[2] = clip(u3, -u3b, u3b)
    U[3] = clip(u4, -u4b, u4b)
    acc = w.acc
    if sat:
        acc[A_N_SAT] += 1.0
    dth = U[0] - w.k[K_HOVER_THRUST]
    acc[A_SUM_THRUST2] += dth * dth
    acc[A_SUM_TORQUE2] += U[1] * U[1] + U[2] * U[2] + U[3] * U[3]


@inline_kernel
def apply_inputs(w: FlightWork, u1: float, a_phi: float, a_theta: float, a_psi: float) -> None:
    """Eq. (26) then the saturation: the attitude loop's accelerations and the thrust -> ``w.u``."""
    u2, u3, u4 = torques(w, a_phi, a_theta, a_psi)
    saturate(w, u1, u2, u3, u4)


@inline_kernel
def plant_step(w: FlightWork, k: int, t: tuple[float, float, float, float, float, float]) -> None:
    """The ideal plant over control period k: RK4 of eq. (6) with ``w.u`` held (``substeps`` steps of dt/substeps).

    ``t`` is ``model.euler_trig`` of the plant state ``w.x`` at the period's start, the RK4's first stage's: in the
    ideal flight :func:`view_trig` (:func:`observe` makes ``y`` equal ``x``, bit for bit).

    ``w.ua`` gets the inputs applied (``w.u``) and ``w.x[12:16]`` the rotor speeds eq. (7) inverted gives for
    ``w.u`` (the speeds of the gyroscopic term).
    """
    x = w.x
    u = w.u
    o1, o2, o3, o4 = rotor_speed_tuple(u, w.plant)
    rk4_calm(x, u, o1 - o2 + o3 - o4, w.cfg[C_DT], int(w.cfg[C_SUBSTEPS]), w.plant, w.rk, t)
    x[12] = o1
    x[13] = o2
    x[14] = o3
    x[15] = o4
    for i in range(4):
        w.ua[i] = u[i]


@inline_kernel
def plant_step_scenario(w: FlightWork, k: int) -> None:
    """The plant over control period k under a scenario: ``realism.scenario_plant_step`` (which writes ``w.ua``
    and ``w.x[12:16]`` as :func:`plant_step` does). Without moving air and rotor dynamics it is :func:`plant_step`'s
    arithmetic, bit for bit; the loop then contains one copy of the plant instead of two (compile time)."""
    scenario_plant_step(w.x, w.u, w.ua, w.plant, w.ctrl, w.scn, w.wind, w.rk, w.cfg[C_DT], int(w.cfg[C_SUBSTEPS]), k)


@inline_kernel
def track_error(w: FlightWork, r_next: FloatArray, k: int) -> float:
    """Eq. (35): the distance to the reference at t_k+1, summed at the sampling instants (every ``sample_every``
    periods); returns it."""
    s = w.x
    ex = s[0] - r_next[REF_P]
    ey = s[1] - r_next[REF_P + 1]
    ez = s[2] - r_next[REF_P + 2]
    err = math.sqrt(ex * ex + ey * ey + ez * ez)
    acc = w.acc
    acc[A_LAST_ERR] = err
    if (k + 1) % int(w.cfg[C_SAMPLE_EVERY]) == 0:
        acc[A_SUM_ERR] += err
        acc[A_SUM_ERR2] += err * err
        acc[A_N_SAMPLES] += 1.0
        if err > acc[A_MAX_ERR]:
            acc[A_MAX_ERR] = err
    return float(err)


@inline_kernel
def divergence(w: FlightWork, err: float) -> int:
    """The divergence checks of a finite state with tracking error ``err``: S_OK or why the flight diverged."""
    s = w.x
    cfg = w.cfg
    if err > cfg[C_MAX_ERR]:
        return S_POSITION
    if abs(s[3]) > cfg[C_MAX_TILT] or abs(s[4]) > cfg[C_MAX_TILT]:
        return S_TILT
    mr = cfg[C_MAX_RATE]
    if abs(s[9]) > mr or abs(s[10]) > mr or abs(s[11]) > mr:
        return S_RATE
    return S_OK


@inline_kernel
def effort(w: FlightWork) -> None:
    """Accumulate the effort metrics of the period just flown, on the true state: the total variations of roll,
    pitch, yaw (``|angle(t_k+1) - angle(t_k)|``) and of the applied torques U2..U4, and the squared rotor-speed
    rates ``((Omega(t_k+1) - Omega(t_k)) / dt)^2`` (each rotor's mean rate over the period; summed here without
    the ``dt^2``, which :func:`finalize` divides by once)."""
    acc = w.acc
    x = w.x
    for i in range(3):
        a = x[3 + i]
        acc[A_TV_PHI + i] += abs(a - acc[A_PREV_PHI + i])
        acc[A_PREV_PHI + i] = a
        u = w.ua[1 + i]
        acc[A_TV_TORQUE] += abs(u - acc[A_PREV_U2 + i])
        acc[A_PREV_U2 + i] = u
    for i in range(4):
        o = x[12 + i]
        r = o - acc[A_PREV_OM1 + i]
        acc[A_SUM_ROTOR_RATE2] += r * r
        acc[A_PREV_OM1 + i] = o


@inline_kernel
def measure(w: FlightWork, r_next: FloatArray, k: int) -> int:
    """The true state at t_k+1: non-finite, or its tracking error (eq. (35)), the effort metrics and the
    divergence checks -> a status."""
    s = w.x
    for i in range(12):  # the rotor speeds are finite when these are (clipped square roots of the inputs)
        if not math.isfinite(s[i]):
            return S_NONFINITE
    err = track_error(w, r_next, k)
    effort(w)
    return divergence(w, err)


@inline_kernel
def count_fallbacks(w: FlightWork, s_z: int, s_x: int, s_y: int) -> None:
    """Count the QPs of a period whose solver fell back (solve count < 0) in the ``qp_fallbacks`` metric."""
    for solves in (s_z, s_x, s_y):
        if solves < 0:
            w.acc[A_FALLBACKS] += 1.0


@inline_kernel
def record_start(w: FlightWork) -> None:
    """Row 0 of the recording: the initial state."""
    for i in range(w.x.shape[0]):
        w.rec_x[0, i] = w.x[i]


@inline_kernel
def record_step(w: FlightWork, k: int, n_steps: int) -> None:
    """Store control period k in the recording: its inputs (commanded, and applied at its end when a scenario's
    rotors make them differ), attitude references, measurement (when a scenario's sensing makes it differ from the
    state), and the state at ``t_k+1``.

    The last period's inputs are repeated at row ``n_steps`` so every recorded array has ``n_steps + 1`` rows.
    """
    rotors = w.scn[X_ROTORS] != 0.0  # otherwise the applied inputs are the commanded ones
    sensed = w.scn[X_SENSE] != 0.0  # otherwise the measurement is the state
    for i in range(4):
        w.rec_u[k, i] = w.u[i]
    if rotors:
        for i in range(4):
            w.rec_ua[k, i] = w.ua[i]
    if sensed:
        for i in range(w.y.shape[0]):
            w.rec_y[k, i] = w.y[i]
    for i in range(3):
        w.rec_att[k, i] = w.att[i]
    for i in range(w.x.shape[0]):
        w.rec_x[k + 1, i] = w.x[i]
    if k + 1 == n_steps:
        for i in range(4):
            w.rec_u[k + 1, i] = w.u[i]
            if rotors:
                w.rec_ua[k + 1, i] = w.ua[i]
        if sensed:
            for i in range(w.y.shape[0]):
                w.rec_y[k + 1, i] = w.y[i]
        for i in range(3):
            w.rec_att[k + 1, i] = w.att[i]


@late_inline_kernel
def end_period(
    w: FlightWork,
    k: int,
    t: tuple[float, float, float, float, float, float],
    r_next: FloatArray,
    record: bool,
    n_steps: int,
) -> int:
    """The end of an ideal control period k (steps 6-7 of the module docstring): :func:`plant_step` (``t``: the
    period's :func:`view_trig`), :func:`measure` against ``r_next`` (the reference at t_k+1) and, with ``record``,
    :func:`record_step`; returns the status.

    A :func:`~quadmpc_env._jit.late_inline_kernel`: compiled on its own, so that a cold start compiles it in a second
    process while the flight kernel's own process compiles the rest (``_compile_helper``; 1.1-1.4 s less to the
    first flight on 2 cores), then inlined by LLVM into the flight loops that call it, so no call is left at run
    time (called as a function, it made flights 6-18 % slower).
    """
    plant_step(w, k, t)
    status = measure(w, r_next, k)
    if record:
        record_step(w, k, n_steps)
    return status


@inline_kernel
def end_period_scenario(w: FlightWork, k: int, r_next: FloatArray, record: bool, n_steps: int) -> int:
    """:func:`end_period` under a scenario: :func:`plant_step_scenario`, :func:`measure` against ``r_next`` and,
    with ``record``, :func:`record_step`; returns the status. Inline: its flight kernel is compiled in one piece
    (its own cold start has the scenario's plant step compiled in the second process instead)."""
    plant_step_scenario(w, k)
    status = measure(w, r_next, k)
    if record:
        record_step(w, k, n_steps)
    return status


@kernel
def finalize(w: FlightWork, status: int, steps: int, out: FloatArray) -> None:
    """Fill a result row (``R_*``) from the accumulators.

    A completed flight's fitness is eq. (35), the sum of sampled distances; each sample is below
    ``max_position_error`` (or the flight would have diverged), so the fitness is below
    ``max_position_error * n_samples``. A divergent flight gets the finite penalty
    ``max_position_error * n_samples * (2 - steps_flown / n_steps)``: worse than any completed flight, and
    worse the earlier it diverged. Its other metrics describe the part that was flown.
    """
    acc = w.acc
    cfg = w.cfg
    n_steps = int(cfg[C_NSTEPS])
    n_total = int(w.k[K_N_TOTAL_SAMPLES])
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
    flown = steps * cfg[C_DT]
    for i in range(3):
        out[R_ROLL_TV + i] = acc[A_TV_PHI + i] / flown if steps > 0 else 0.0
    out[R_TORQUE_TV] = acc[A_TV_TORQUE] / flown if steps > 0 else 0.0
    out[R_ROTOR_RATE_RMS] = math.sqrt(acc[A_SUM_ROTOR_RATE2] / (4 * steps)) / cfg[C_DT] if steps > 0 else 0.0


__all__ = [
    "N_RESULT",
    "RESULT_NAMES",
    "STATUS_REASONS",
    "altitude_qp",
    "apply_inputs",
    "attitude_loop",
    "control_horizon",
    "count_fallbacks",
    "divergence",
    "effort",
    "end_period",
    "end_period_scenario",
    "finalize",
    "horizons",
    "initial_state",
    "measure",
    "observe",
    "observe_scenario",
    "planar_qp",
    "plant_step",
    "plant_step_scenario",
    "record_start",
    "record_step",
    "saturate",
    "start_flight",
    "start_mpc",
    "thrust",
    "torques",
    "track_error",
    "view_trig",
]
