"""The per-flight work-buffer bundle: every array one flight's step loop reads or writes.

One :class:`FlightWork` serves one flight at a time (a batch reuses one bundle per thread and control
horizon). Its arrays are allocated once, by :meth:`FlightWork.allocate`; the kernels never allocate (see
``_jit.py``). The compiled engine, the OSQP reference path and the PID cascade all run their flights through
this one bundle and the step kernels of ``closed_loop`` that take it, so a field added here reaches every
engine.

A bundle also carries the flight's inputs, set by the caller per flight (:meth:`FlightWork.for_flight`): the
physical parameters ``pv``, the packed configuration ``cfg``, the reference samples ``ref``, the recording
arrays, and two model arrays, ``plant`` (what eq. (6) integrates) and ``ctrl`` (what the controllers assume:
the MPC's m and g, the inertias of eq. (26)). They differ under a scenario's plant-model mismatch. Likewise ``x``
is the true plant state (the 12 of DESIGN.md, then the four rotor speeds) and ``y`` the state the controllers
see (``observe``: the plant state, or under a scenario its noisy, delayed measurement); the fitness and the
divergence checks read ``x`` only, the controllers ``y`` only. A scenario's per-flight inputs are ``scn`` (its
packed settings, all zero for the paper's ideal flight), ``wind`` and ``noise`` (its realized streams,
:mod:`quadmpc_env.disturbances`); :mod:`quadmpc_env.realism` is what reads them.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from quadmpc_env._layout import check_layout
from quadmpc_env._types import FloatArray, IntArray
from quadmpc_env.boxqp import QP_ROWS
from quadmpc_env.config import N_CONFIG
from quadmpc_env.model import N_MODEL, N_PLANT, PLANT_STATE_NAMES, ROTOR_NAMES, STATE_NAMES
from quadmpc_env.mpc import N_REF
from quadmpc_env.params import N_PARAMS
from quadmpc_env.pid import N_PID_COEF, N_PID_STATE
from quadmpc_env.realism import HIST_ROWS, NOMINAL_NOISE, NOMINAL_SCN, NOMINAL_WIND

#: State entries the controllers see (DESIGN.md's 12).
N_MEASURED = len(STATE_NAMES)

#: Metric accumulators of a flight (``acc``), summed over its control periods.
ACC_NAMES: tuple[str, ...] = (
    "sum_err", "sum_err2", "max_err", "n_samples", "last_err", "sum_thrust2", "sum_torque2", "n_sat", "fallbacks",
    "tv_phi", "tv_theta", "tv_psi", "tv_torque", "sum_rotor_rate2",
    "prev_phi", "prev_theta", "prev_psi", "prev_u2", "prev_u3", "prev_u4",
    "prev_om1", "prev_om2", "prev_om3", "prev_om4",
)  # fmt: skip
N_ACC = len(ACC_NAMES)
A_SUM_ERR = ACC_NAMES.index("sum_err")
A_SUM_ERR2 = ACC_NAMES.index("sum_err2")
A_MAX_ERR = ACC_NAMES.index("max_err")
A_N_SAMPLES = ACC_NAMES.index("n_samples")
A_LAST_ERR = ACC_NAMES.index("last_err")
A_SUM_THRUST2 = ACC_NAMES.index("sum_thrust2")
A_SUM_TORQUE2 = ACC_NAMES.index("sum_torque2")
A_N_SAT = ACC_NAMES.index("n_sat")
A_FALLBACKS = ACC_NAMES.index("fallbacks")
A_TV_PHI = ACC_NAMES.index("tv_phi")  # roll, pitch, yaw follow
A_TV_THETA = ACC_NAMES.index("tv_theta")
A_TV_PSI = ACC_NAMES.index("tv_psi")
A_TV_TORQUE = ACC_NAMES.index("tv_torque")
A_SUM_ROTOR_RATE2 = ACC_NAMES.index("sum_rotor_rate2")
A_PREV_PHI = ACC_NAMES.index("prev_phi")  # theta, psi follow
A_PREV_THETA = ACC_NAMES.index("prev_theta")
A_PREV_PSI = ACC_NAMES.index("prev_psi")
A_PREV_U2 = ACC_NAMES.index("prev_u2")  # U3, U4 follow
A_PREV_U3 = ACC_NAMES.index("prev_u3")
A_PREV_U4 = ACC_NAMES.index("prev_u4")
A_PREV_OM1 = ACC_NAMES.index("prev_om1")  # rotors 2-4 follow
A_PREV_OM2 = ACC_NAMES.index("prev_om2")
A_PREV_OM3 = ACC_NAMES.index("prev_om3")
A_PREV_OM4 = ACC_NAMES.index("prev_om4")
check_layout(globals(), "A_", ACC_NAMES)

#: Derived per-flight constants (``k``), computed once by ``start_flight``.
CONST_NAMES: tuple[str, ...] = ("hover_thrust", "thrust_saturated", "n_total_samples")
N_CONST = len(CONST_NAMES)
K_HOVER_THRUST = CONST_NAMES.index("hover_thrust")
K_THRUST_SATURATED = CONST_NAMES.index("thrust_saturated")
K_N_TOTAL_SAMPLES = CONST_NAMES.index("n_total_samples")
check_layout(globals(), "K_", CONST_NAMES)

#: The two MPC subsystems (first index of ``mpc_m``, ``mpc_f``, ``hess``, ``chol``).
SUBSYSTEMS: tuple[str, ...] = ("altitude", "planar")
SUB_Z = SUBSYSTEMS.index("altitude")
SUB_XY = SUBSYSTEMS.index("planar")
check_layout(globals(), "SUB_", SUBSYSTEMS)

#: The three QPs of a control period (first index of ``qp``) and the vectors of each (second index).
QPS: tuple[str, ...] = ("z", "x", "y")
QP_Z = QPS.index("z")
QP_X = QPS.index("x")
QP_Y = QPS.index("y")
check_layout(globals(), "QP_", QPS)
QP_VECTORS: tuple[str, ...] = QP_ROWS  # the box-QP solver's layout (boxqp.QP_ROWS)
V_F = QP_VECTORS.index("f")
V_LB = QP_VECTORS.index("lb")
V_UB = QP_VECTORS.index("ub")
V_X = QP_VECTORS.index("solution")
V_FREE = QP_VECTORS.index("unconstrained")
check_layout(globals(), "V_", QP_VECTORS)

#: Attitude loop rows of ``pidc``/``pids`` and of ``att``: roll, pitch, yaw.
AXES: tuple[str, ...] = ("phi", "theta", "psi")
PID_PHI = AXES.index("phi")
PID_THETA = AXES.index("theta")
PID_PSI = AXES.index("psi")
check_layout(globals(), "PID_", AXES)

#: What a flight that does not record gets as its recording arrays (never written).
NO_RECORDING_X = np.zeros((1, N_PLANT))
NO_RECORDING_U = np.zeros((1, 4))
NO_RECORDING_ATT = np.zeros((1, 3))
NO_RECORDING_Y = np.zeros((1, N_MEASURED))


class FlightWork(NamedTuple):
    """Every buffer of one flight's step loop (see the module docstring); shapes for control horizon ``nc``.

    The first thirteen fields are the flight's inputs, set by the caller for each flight (:meth:`for_flight`); the
    kernels only read them (the ``rec_*`` arrays are written when recording). The others are the flight's
    work buffers, set up by ``start_flight``.

    Attributes:
        pv: (28,) physical parameters (PARAM_NAMES order). cfg: (N_CONFIG,) packed configuration.
        plant, ctrl: (N_MODEL,) the plant's and the controllers' model (``QuadrotorModel.as_array``).
        ref: (n_steps + 1, N_REF) reference samples at ``t_k = k dt`` (``mpc.REF_*`` columns).
        rec_x, rec_u, rec_att: the recording, (n_steps + 1, N_PLANT), (n_steps + 1, 4), (n_steps + 1, 3): the
            state at every instant t_k, the inputs and attitude references of period k (placeholders when the
            flight does not record).
        rec_ua: (n_steps + 1, 4) the applied inputs at the end of period k (placeholder when not recording).
        rec_y: (n_steps + 1, N_MEASURED) what the controllers saw in period k (recorded only when a scenario's
            sensing is imperfect; otherwise a placeholder: they saw the state).
        scn: (N_SCENARIO,) the scenario's packed settings (``realism.X_*``; zeros: the paper's ideal flight).
        wind: (n_steps * substeps, 3) the wind of every plant step [m/s]. noise: (n_steps + 1, N_MEASURED) the
            measurement noise of every period (both placeholders when the scenario has none).
        k: (N_CONST,) derived per-flight constants (``K_*``).
        x: (N_PLANT,) true plant state (``PLANT_STATE_NAMES``). y: (N_MEASURED,) the state the controllers see.
        u: (4,) U1..U4 the controllers command over the current period (saturated, section 3.2).
        ua: (4,) the inputs the plant gets: ``u`` itself for the ideal plant; under a scenario, eq. (7) of the
            rotor speeds at the end of the period. att: (3,) attitude references of the period.
        acc: (N_ACC,) metric accumulators (``A_*``). rk: (5, N_PLANT) RK4 stages.
        pidc: (3, N_PID_COEF) eq. (25)'s coefficients. pids: (3, N_PID_STATE) the PIDs' states.
        mpc_m: (2, nc, nc) and mpc_f: (2, nc, 2) the condensed-QP matrices M, F per subsystem (``SUB_*``).
        hess: (2, nc, nc) this period's Hessians. chol: (2, nc, nc) their Cholesky factors.
        qp: (3, 5, nc) per QP (``QP_*``) its linear term, bounds, solution and unconstrained minimizer (``V_*``).
        qpv: (3, nc), qpm: (2, nc, nc), qpi: (2 nc,) box-QP scratch. gam: (2, nc) prediction-matrix scratch.
        hist: (HIST_ROWS, N_MEASURED) the ring buffer of measurements a delay reads from.
    """

    pv: FloatArray
    cfg: FloatArray
    plant: FloatArray
    ctrl: FloatArray
    ref: FloatArray
    rec_x: FloatArray
    rec_u: FloatArray
    rec_att: FloatArray
    rec_ua: FloatArray
    rec_y: FloatArray
    scn: FloatArray
    wind: FloatArray
    noise: FloatArray
    k: FloatArray
    x: FloatArray
    y: FloatArray
    u: FloatArray
    ua: FloatArray
    att: FloatArray
    acc: FloatArray
    rk: FloatArray
    pidc: FloatArray
    pids: FloatArray
    mpc_m: FloatArray
    mpc_f: FloatArray
    hess: FloatArray
    chol: FloatArray
    qp: FloatArray
    qpv: FloatArray
    qpm: FloatArray
    qpi: IntArray
    gam: FloatArray
    hist: FloatArray

    @classmethod
    def allocate(cls, nc: int) -> FlightWork:
        """Fresh buffers for flights with control horizon ``nc`` (inputs are placeholders until :meth:`for_flight`)."""
        z = np.zeros
        return cls(
            pv=z(N_PARAMS), cfg=z(N_CONFIG), plant=z(N_MODEL), ctrl=z(N_MODEL), ref=z((2, N_REF)),
            rec_x=NO_RECORDING_X, rec_u=NO_RECORDING_U, rec_att=NO_RECORDING_ATT, rec_ua=NO_RECORDING_U,
            rec_y=NO_RECORDING_Y, scn=NOMINAL_SCN, wind=NOMINAL_WIND, noise=NOMINAL_NOISE,
            k=z(N_CONST), x=z(N_PLANT), y=z(N_MEASURED), u=z(4), ua=z(4), att=z(3), acc=z(N_ACC), rk=z((5, N_PLANT)),
            pidc=z((3, N_PID_COEF)), pids=z((3, N_PID_STATE)),
            mpc_m=z((2, nc, nc)), mpc_f=z((2, nc, 2)), hess=z((2, nc, nc)), chol=z((2, nc, nc)),
            qp=z((3, len(QP_VECTORS), nc)), qpv=z((3, nc)), qpm=z((2, nc, nc)), qpi=np.zeros(2 * nc, dtype=np.int64),
            gam=z((2, nc)), hist=z((HIST_ROWS, N_MEASURED)),
        )  # fmt: skip

    def for_flight(
        self,
        pv: FloatArray,
        cfg: FloatArray,
        plant: FloatArray,
        ctrl: FloatArray,
        ref: FloatArray,
        rec: tuple[FloatArray, ...] | None = None,
        scenario: tuple[FloatArray, FloatArray, FloatArray] | None = None,
    ) -> FlightWork:
        """These buffers with one flight's inputs (C-contiguous float64 arrays).

        ``rec`` is the recording ``(state, inputs, attitude_ref[, applied_inputs, measured])`` of a recording
        flight, None otherwise. ``scenario`` is ``(scn, wind, noise)`` (``realism.FlightScenario.arrays``), None
        for the paper's ideal flight.
        """
        rx, ru, ra, rua, ry = (NO_RECORDING_X, NO_RECORDING_U, NO_RECORDING_ATT, NO_RECORDING_U, NO_RECORDING_Y)
        if rec is not None:
            rx, ru, ra = rec[0], rec[1], rec[2]
            if len(rec) > 3:
                rua, ry = rec[3], rec[4]
            else:  # a recording without them still gets rows to write (the kernels write every recording array)
                rua, ry = np.empty((rx.shape[0], 4)), np.empty((rx.shape[0], N_MEASURED))
            if rx.shape[1] != N_PLANT or rua.shape[0] != rx.shape[0] or ry.shape[0] != rx.shape[0]:
                raise ValueError(f"recording arrays of {rx.shape[0]} rows, the state with {N_PLANT} columns")
        scn, wind, noise = (NOMINAL_SCN, NOMINAL_WIND, NOMINAL_NOISE) if scenario is None else scenario
        return self._replace(
            pv=pv, cfg=cfg, plant=plant, ctrl=ctrl, ref=ref, rec_x=rx, rec_u=ru, rec_att=ra, rec_ua=rua, rec_y=ry,
            scn=scn, wind=wind, noise=noise,
        )  # fmt: skip

    @property
    def nc(self) -> int:
        return int(self.qp.shape[2])


__all__ = [
    "ACC_NAMES",
    "CONST_NAMES",
    "NO_RECORDING_ATT",
    "NO_RECORDING_U",
    "NO_RECORDING_X",
    "NO_RECORDING_Y",
    "N_ACC",
    "N_MEASURED",
    "N_PLANT",
    "PLANT_STATE_NAMES",
    "ROTOR_NAMES",
    "FlightWork",
]
