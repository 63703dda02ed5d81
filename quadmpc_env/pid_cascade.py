"""The manual PID-PID cascade of section 5.1: PID position loop (outer) over the same PID attitude loop (inner).

The paper compares the tuned MPC-PID stack with "a standard PID-based control scheme for trajectory
tracking [61]": an outer loop control (OLC) regulating x, y, z and an inner loop control (ILC) regulating the
Euler angles, both PID, tuned by hand. This module is that controller, flown on the same plant with the same
fitness as the MPC-PID stack.

One control period ``t_k = k dt``:

1. Outer loop: three PIDs of eq. (25) (velocity form, the same kernels as the attitude loop) on the position
   errors ``e_i = p_i,ref - p_i``, i = x, y, z, each producing a desired acceleration ``a_i`` [m/s^2].
2. Thrust from the z row of eq. (8) solved for U1, with gravity compensated explicitly:
   ``U1 = m (g + a_z) / (cos phi cos theta)`` (the factor floored at ``mpc.MIN_VERTICAL_FACTOR``, as the MPC's
   ``U1_ref``), clipped to ``[0, U1B]``.
3. Horizontal inputs from the x, y rows of eq. (8): ``u_x = m a_x / U1``, ``u_y = m a_y / U1`` (U1 floored at
   1e-3 m g, as in ``mpc.planar_problem``), each clipped to ``+-sin(tilt_limit)`` (``FlightConfig``).
4. The rest is :func:`quadmpc_env.closed_loop.finish_step`, unchanged: eq. (22) -> ``phi_ref, theta_ref``
   (``psi_ref = 0``), the three attitude PIDs (eqs. (25)-(26)), saturation, RK4, the eq. (35) sample and the
   divergence checks; :func:`quadmpc_env.closed_loop.finalize` writes the same result row (same fitness, same
   divergence penalty). Only steps 1-3 differ from the MPC-PID stack.

Choices the paper leaves open, and ours:

* **No reference feed-forward by default.** The scheme of [61] the paper compares against is PID on the
  position error, so the default cascade sees the reference only through ``e`` (its derivative term sees
  ``v_ref - v`` through ``de/dt``). Gravity is always compensated (step 2): that is the hover operating point of
  the thrust channel, not information about the trajectory. ``feedforward=True`` adds the reference
  acceleration to the PID outputs (``a_i += a_i,ref``), the information the MPC gets through its reference inputs
  ``U1_ref, u_x,ref, u_y,ref`` (eq. (10)); it is there to measure how much of the gap between the two stacks that
  information explains, not as the baseline. ``FlightConfig(feedforward="none")`` hides the reference
  acceleration from every controller, so it silences this option too.
* **No anti-windup**, as in the attitude loop (``pid.py``): eq. (25)'s recursion keeps the unsaturated output.
* **Zero gains are allowed** (``KP, KI, KD >= 0``); the normalized action space (log scale) stays strictly
  positive, as the MPC-PID stack's does.

Parameter vector (:data:`CASCADE_PARAM_NAMES`, 28 entries): the outer gains ``KP, KI, KD, N`` for x, y, z
(indices 0-11), then the inner attitude gains and the four limits with exactly the names, order and indices of
the MPC-PID stack's PID swarm (eq. (32); indices 12-27 of ``PARAM_NAMES``). The shared layout is what lets the
cascade hand its physical vector to ``finish_step`` unchanged.

The FlightConfig ``engine`` field selects the QP solver of the MPC-PID stack; the cascade solves no QP and
always runs the compiled kernels below.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar, cast

import numpy as np

from quadmpc_env._jit import announced_entry_kernel, inline_kernel
from quadmpc_env._scalar import clip
from quadmpc_env._types import FloatArray
from quadmpc_env.closed_loop import (
    N_RESULT,
    P_KP_TH,
    P_U1B,
    S_OK,
    apply_inputs,
    attitude_loop,
    end_period,
    finalize,
    observe,
    record_start,
    start_flight,
    view_trig,
)  # fmt: skip
from quadmpc_env.config import C_DT, C_NSTEPS, C_UMAX, FlightConfig
from quadmpc_env.errors import InvalidConfig
from quadmpc_env.flight import BatchResult, Flight, Recording, check_batch, prepare
from quadmpc_env.model import M_G, M_M
from quadmpc_env.mpc import MIN_VERTICAL_FACTOR, REF_A, REF_P
from quadmpc_env.numba_engine import map_flights
from quadmpc_env.params import BOUNDS, PARAM_NAMES, PID_SLICE
from quadmpc_env.pid import N_PID_COEF, pid_coefficients, pid_step
from quadmpc_env.space import Bound, NamedParams, ParameterSpace
from quadmpc_env.trajectories import Trajectory, get
from quadmpc_env.work import FlightWork

_OUTER_NAMES: tuple[str, ...] = tuple(f"{g}_{axis}" for axis in ("x", "y", "z") for g in ("KP", "KI", "KD", "N"))
#: The cascade's 28 parameters: outer x, y, z PIDs, then the MPC-PID stack's PID swarm (eq. (32)) unchanged.
CASCADE_PARAM_NAMES: tuple[str, ...] = _OUTER_NAMES + PARAM_NAMES[PID_SLICE]
N_CASCADE_PARAMS = 28
#: Indices of the outer PIDs in the cascade vector; inner ones are closed_loop's ``P_*`` (same positions).
(
    Q_KP_X, Q_KI_X, Q_KD_X, Q_N_X, Q_KP_Y, Q_KI_Y, Q_KD_Y, Q_N_Y, Q_KP_Z, Q_KI_Z, Q_KD_Z, Q_N_Z,
) = range(12)  # fmt: skip
#: Rows of the outer PID coefficient / state arrays.
AXIS_X, AXIS_Y, AXIS_Z = 0, 1, 2
#: Outer-loop gains, which may be zero (no gain of the cascade may be negative; N and limits must be > 0).
_MAY_BE_ZERO = frozenset(n for n in CASCADE_PARAM_NAMES if not n.startswith(("N_", "U")))

# One table, as params.BOUNDS: name, low, high, scale, unit, where the range comes from. The outer PIDs map a
# position error [m] to an acceleration [m/s^2]; the inner rows are the MPC-PID stack's, so both stacks' attitude
# loops live in the same space.
CASCADE_BOUNDS: tuple[Bound, ...] = (
    *(
        b
        for axis in ("x", "y", "z")
        for b in (
            Bound(f"KP_{axis}", 0.1, 50.0, "log", "1/s^2",
                  f"{axis} P gain; sqrt(KP) = 0.3-7 rad/s, sluggish to a quarter of a 30 rad/s attitude loop"),
            Bound(f"KI_{axis}", 1e-3, 10.0, "log", "1/s^3",
                  f"{axis} I gain; integral time KP/KI from minutes (bias removal) to seconds"),
            Bound(f"KD_{axis}", 0.1, 20.0, "log", "1/s",
                  f"{axis} D gain; KD = 2 zeta sqrt(KP): zeta 0.15-1.4 at the two ends of the KP span"),
            Bound(f"N_{axis}", 1.0, 100.0, "log", "rad/s",
                  f"{axis} derivative filter; N dt <= 1 at 100 Hz keeps the Euler filter pole >= 0"),
        )
    ),
    *BOUNDS[PID_SLICE],
)  # fmt: skip
assert tuple(b.name for b in CASCADE_BOUNDS) == CASCADE_PARAM_NAMES  # module invariants, not user input
assert (P_KP_TH, P_U1B) == (CASCADE_PARAM_NAMES.index("KP_theta"), CASCADE_PARAM_NAMES.index("U1B"))


@dataclass(frozen=True)
class CascadeParams(NamedParams):
    """The 28 parameters of the PID-PID cascade in physical units (order of :data:`CASCADE_PARAM_NAMES`).

    Outer loop (one eq. (25) PID per axis, error in m, output in m/s^2): ``KP_*`` [1/s^2], ``KI_*`` [1/s^3],
    ``KD_*`` [1/s], ``N_*`` [rad/s] for ``x``, ``y``, ``z``. Inner loop and limits: as ``ControllerParams``
    (eqs. (25)-(26), (32)). Gains must be >= 0, filter coefficients and limits > 0.
    """

    KP_x: float
    KI_x: float
    KD_x: float
    N_x: float
    KP_y: float
    KI_y: float
    KD_y: float
    N_y: float
    KP_z: float
    KI_z: float
    KD_z: float
    N_z: float
    KP_theta: float
    KI_theta: float
    KD_theta: float
    N_theta: float
    KP_psi: float
    KI_psi: float
    KD_psi: float
    N_psi: float
    KP_phi: float
    KI_phi: float
    KD_phi: float
    N_phi: float
    U1B: float
    U2B: float
    U3B: float
    U4B: float

    NAMES: ClassVar[tuple[str, ...]] = CASCADE_PARAM_NAMES
    NON_NEGATIVE: ClassVar[frozenset[str]] = _MAY_BE_ZERO
    LABEL: ClassVar[str] = "cascade "
    SPACE: ClassVar[ParameterSpace]


#: The cascade's parameter space (the same mapping as the MPC-PID stack's; the cascade has no integers).
CASCADE_SPACE = ParameterSpace(CASCADE_BOUNDS, params_cls=CascadeParams, label="cascade ")
CascadeParams.SPACE = CASCADE_SPACE


# ------------------------------------------------------------------------------------ normalized space


def validate_cascade_action(action: object) -> FloatArray:
    """Check a normalized cascade vector: shape (28,), finite, inside [-1, 1].

    Raises:
        InvalidParameters: naming the offending parameters.
    """
    return CASCADE_SPACE.validate(action)[0]


def decode_cascade_array(action: FloatArray) -> FloatArray:
    """Vectorized :func:`decode_cascade` to physical float64 values; ``action`` is (28,) or (n, 28)."""
    return CASCADE_SPACE.decode_array(action)


def decode_cascade(action: object) -> CascadeParams:
    """Normalized vector (28,) in [-1, 1] -> :class:`CascadeParams`.

    With ``u = (a + 1) / 2``: ``low (high / low)^u`` for ``log`` rows, ``low + u (high - low)`` for ``linear``
    rows of :data:`CASCADE_BOUNDS` (the mapping of ``params.decode``; the cascade has no integer parameters).

    Raises:
        InvalidParameters: wrong shape, non-finite entries, or entries outside [-1, 1].
    """
    return cast(CascadeParams, CASCADE_SPACE.decode(action))


def encode_cascade(params: CascadeParams) -> FloatArray:
    """:class:`CascadeParams` -> normalized (28,), the inverse of :func:`decode_cascade` inside the bounds.

    Values outside the bounds (zero gains included) are clipped to the box, so ``decode_cascade`` returns the
    nearest point in bounds.

    Raises:
        InvalidParameters: if ``params`` is not a :class:`CascadeParams`.
    """
    return CASCADE_SPACE.encode(params)


def cascade_bounds_table() -> list[dict[str, Any]]:
    """The bounds as a list of dicts (for docs, the service and the CLI)."""
    return CASCADE_SPACE.table()


# --------------------------------------------------------------------------------------------- kernels


@inline_kernel
def cascade_coefficients(pv: FloatArray, dt: float, outc: FloatArray) -> None:
    """Per-flight constants of the outer loop: eq. (25)'s coefficients of the x, y, z PIDs.

    (The inner attitude PIDs are set up by ``closed_loop.start_flight``, as for the MPC-PID stack.)
    """
    pid_coefficients(pv[Q_KP_X], pv[Q_KI_X], pv[Q_KD_X], pv[Q_N_X], dt, outc[AXIS_X])
    pid_coefficients(pv[Q_KP_Y], pv[Q_KI_Y], pv[Q_KD_Y], pv[Q_N_Y], dt, outc[AXIS_Y])
    pid_coefficients(pv[Q_KP_Z], pv[Q_KI_Z], pv[Q_KD_Z], pv[Q_N_Z], dt, outc[AXIS_Z])


@inline_kernel
def position_step(
    s: FloatArray,
    cphi: float,
    cth: float,
    r: FloatArray,
    feedforward: float,
    m: float,
    g: float,
    umax: float,
    u1b: float,
    outc: FloatArray,
    outs: FloatArray,
) -> tuple[float, float, float]:
    """The outer loop of one control period: returns ``(U1, u_x, u_y)`` (module docstring, steps 1-3).

    ``cphi``, ``cth`` are the cosines of ``s``'s roll and pitch (``closed_loop.view_trig``); ``r`` is the reference
    sample (``mpc.REF_*`` columns); ``feedforward`` multiplies the reference acceleration added to the PID outputs
    (0 or 1).
    """
    ax = pid_step(outc[AXIS_X], outs[AXIS_X], r[REF_P] - s[0]) + feedforward * r[REF_A]
    ay = pid_step(outc[AXIS_Y], outs[AXIS_Y], r[REF_P + 1] - s[1]) + feedforward * r[REF_A + 1]
    az = pid_step(outc[AXIS_Z], outs[AXIS_Z], r[REF_P + 2] - s[2]) + feedforward * r[REF_A + 2]
    cc = cphi * cth
    if cc < MIN_VERTICAL_FACTOR:
        cc = MIN_VERTICAL_FACTOR
    u1 = clip(m * (g + az) / cc, 0.0, u1b)  # eq. (8), z row, solved for U1
    u1e = u1 if u1 > 1e-3 * m * g else 1e-3 * m * g
    ux = clip(m * ax / u1e, -umax, umax)  # eq. (8), x and y rows
    uy = clip(m * ay / u1e, -umax, umax)
    return u1, ux, uy


@announced_entry_kernel("the PID cascade's flight kernel")
def fly_cascade_flight(w: FlightWork, feedforward: float, outer: FloatArray, record: bool, out: FloatArray) -> None:
    """Fly the flight of ``w``'s inputs with the cascade (physical parameters ``w.pv``); result row into ``out``.

    Mirrors ``numba_engine.fly_flight`` with the outer PIDs in place of the MPC: ``outer`` is (2, 3,
    N_PID_COEF) scratch for their coefficients and states (N_PID_COEF >= N_PID_STATE); the rest of the control
    period is the MPC-PID stack's (``closed_loop``).
    """
    start_flight(w)
    if record:
        record_start(w)
    pv = w.pv
    cfg = w.cfg
    outc = outer[0]
    outs = outer[1]  # a state row uses its first N_PID_STATE entries
    cascade_coefficients(pv, cfg[C_DT], outc)
    for a in range(3):
        for b in range(outs.shape[1]):
            outs[a, b] = 0.0
    n_steps = int(cfg[C_NSTEPS])
    m = w.ctrl[M_M]
    g = w.ctrl[M_G]
    umax = cfg[C_UMAX]
    u1b = pv[P_U1B]
    ref = w.ref
    status = S_OK
    steps = 0
    for k in range(n_steps):
        observe(w, k)
        t = view_trig(w)
        u1, ux, uy = position_step(w.y, t[1], t[3], ref[k], feedforward, m, g, umax, u1b, outc, outs)
        a_phi, a_theta, a_psi = attitude_loop(w, ux, uy, t)
        apply_inputs(w, u1, a_phi, a_theta, a_psi)
        status = end_period(w, k, t, ref[k + 1], record, n_steps)
        steps = k + 1
        if status != S_OK:
            break
    finalize(w, status, steps, out)


def _outer_buffers() -> FloatArray:
    return np.zeros((2, 3, N_PID_COEF))


# ------------------------------------------------------------------------------------------ Python API


def _as_cascade(params: object, space: ParameterSpace) -> CascadeParams:
    if isinstance(params, CascadeParams):
        return params
    if isinstance(params, dict):
        return CascadeParams.from_dict(params)
    return cast(CascadeParams, space.decode(params))


def fly_cascade(
    params: CascadeParams | FloatArray | object,
    trajectory: str | Trajectory = "spiral",
    config: FlightConfig | None = None,
    *,
    feedforward: bool = False,
    space: ParameterSpace = CASCADE_SPACE,
    **overrides: Any,
) -> Flight:
    """Fly one closed-loop flight of the PID-PID cascade.

    Args:
        params: a :class:`CascadeParams`, a name -> value dict, or a normalized vector (28,) in [-1, 1].
        trajectory: a registered name (``spiral``, ``composite``, ``complex_helical``, ...) or a
            :class:`Trajectory`.
        config: a :class:`FlightConfig`; ``overrides`` replace its fields (unknown names raise).
        feedforward: add the reference acceleration to the outer PIDs' outputs (default off; module docstring).
        space: the mapping a normalized vector is decoded with (default :data:`CASCADE_SPACE`).

    Returns:
        A :class:`~quadmpc_env.flight.Flight` whose ``params`` is the :class:`CascadeParams` flown. A divergent
        flight is returned, not raised (``crashed``, ``crash_reason``, the finite penalty as fitness).

    Raises:
        InvalidParameters, InvalidConfig, UnknownName: for bad inputs (all ``ValueError``/``KeyError``).
    """
    _check_feedforward(feedforward)
    cfg = FlightConfig.from_kwargs(config, **overrides)
    traj = get(trajectory)
    p = _as_cascade(params, space)
    prep = prepare(traj, cfg)
    rec = Recording.allocate(prep.n_steps)
    ff = 1.0 if feedforward else 0.0
    w = FlightWork.allocate(1).for_flight(p.as_array(), prep.cfg, prep.plant, prep.ctrl, prep.ref, rec.arrays)
    fly_cascade_flight(w, ff, _outer_buffers(), True, rec.out)
    return rec.flight(p, traj.name, prep.position, cfg)


def _check_feedforward(feedforward: object) -> None:
    if not isinstance(feedforward, (bool, np.bool_)):
        raise InvalidConfig(
            f"feedforward={feedforward!r} (expected True or False: add the reference acceleration to the outer "
            "PIDs' outputs; FlightConfig's feedforward='acceleration'|'none', which decides whether the "
            "controllers see the reference acceleration at all, is set through config=FlightConfig(...))"
        )


def fly_cascade_batch(
    actions: object,
    trajectory: str | Trajectory = "spiral",
    config: FlightConfig | None = None,
    *,
    parallel: bool = True,
    physical: bool = False,
    feedforward: bool = False,
    space: ParameterSpace = CASCADE_SPACE,
    **overrides: Any,
) -> BatchResult:
    """Fly many cascade parameter vectors on one trajectory.

    Args:
        actions: (n, 28) normalized vectors in [-1, 1] (or physical values in :data:`CASCADE_PARAM_NAMES`
            order with ``physical=True``); a single (28,) vector is one flight.
        trajectory: name or :class:`Trajectory`.
        config: :class:`FlightConfig`; ``overrides`` replace fields.
        parallel: spread flights over all cores (numba threads). Results are bit-identical either way.
        physical: ``actions`` are physical values rather than normalized.
        feedforward: as in :func:`fly_cascade`.
        space: the mapping normalized rows are decoded with (default :data:`CASCADE_SPACE`).

    Returns:
        :class:`~quadmpc_env.flight.BatchResult`, one metrics row per flight, in input order.

    Raises:
        InvalidParameters: wrong shape, non-finite entries (naming row and parameter), out-of-range normalized
            entries, or physical values that :class:`CascadeParams` rejects.
    """
    _check_feedforward(feedforward)
    cfg = FlightConfig.from_kwargs(config, **overrides)
    traj = get(trajectory)
    A = check_batch(actions, space, physical=physical)
    P = np.ascontiguousarray(A if physical else space.decode_array(A))
    prep = prepare(traj, cfg)
    rows = np.zeros((P.shape[0], N_RESULT))
    ff = 1.0 if feedforward else 0.0

    def fly_one(i: int, w: FlightWork) -> None:
        fly_cascade_flight(
            w.for_flight(P[i], prep.cfg, prep.plant, prep.ctrl, prep.ref), ff, _outer_buffers(), False, rows[i]
        )

    map_flights([1] * P.shape[0], fly_one, parallel)
    return BatchResult(rows=rows, trajectory=traj.name, config=cfg)


__all__ = [
    "CASCADE_BOUNDS",
    "CASCADE_PARAM_NAMES",
    "CASCADE_SPACE",
    "N_CASCADE_PARAMS",
    "CascadeParams",
    "cascade_bounds_table",
    "cascade_coefficients",
    "decode_cascade",
    "decode_cascade_array",
    "encode_cascade",
    "fly_cascade",
    "fly_cascade_batch",
    "fly_cascade_flight",
    "position_step",
    "validate_cascade_action",
]
