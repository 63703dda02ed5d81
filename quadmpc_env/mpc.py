"""The error-state MPC position controller of eqs. (11)-(22), as condensed box-constrained QPs.

Both subsystems share one structure. For each axis the error state is ``e = [p - p_ref, v - v_ref]`` and the
forward-Euler error model (eqs. (12)-(13), (18)-(19)) is

    e(k+1) = A e(k) + beta(k) [0, 1]^T u~(k),    A = [[1, dt], [0, 1]]

with ``beta = dt cos(theta) cos(phi) / m`` for the altitude (input error ``u~ = U1 - U1_ref``) and
``beta = dt U1(k) / m`` for x and for y (input errors ``u~ = u_x - u_x,ref``, ``u_y - u_y,ref``). The reference
inputs come from the trajectory's acceleration through the virtual reference vehicle of eq. (10) (eq. (8)
without drag): ``U1_ref = m (a_z,ref + g) / (cos theta cos phi)``, ``u_x,ref = m a_x,ref / U1``,
``u_y,ref = m a_y,ref / U1``. Because A and B are block diagonal, the x-y problem of eq. (20) splits
exactly into an x and a y problem with the same Hessian.

Over the prediction horizon Np the controller chooses Nc input errors; moves after the Nc-th hold the last
one (standard move blocking). The cost of eqs. (14)/(20) is

    J = sum_{j=1}^{Np-1} e_j' Q e_j + e_Np' G e_Np + sum_{i=0}^{Nc-1} R u~_i^2,

``Q = diag(Q1, Q2)``, ``G = diag(G1, G2)`` from the parameters (the same Qxy, Gxy, Rxy for x and y). With the
predictions ``e = Phi e0 + beta Gamma0 u~`` this is ``1/2 u~' H u~ + f' u~`` with

    H = 2 (beta^2 Gamma0' W Gamma0 + R I),    f = 2 beta Gamma0' W Phi e0.

``M = Gamma0' W Gamma0`` (Nc x Nc) and ``F = Gamma0' W Phi`` (Nc x 2) depend only on the parameters and dt,
so they are computed once per flight; each control period costs two tiny matrix scalings.

Bounds (section 3.2): ``U1`` in ``[0, U1B]`` gives ``u~`` in ``[-U1_ref, U1B - U1_ref]``; for x-y the paper
gives no limit, so ``|u_x|, |u_y| <= sin(tilt_limit)`` (FlightConfig), which also keeps eq. (22)
invertible. The current step's bounds apply to all Nc moves. Only the first move is applied (eqs. (17), (21)).

Eq. (22) with ``psi_ref = 0`` and the measured ``psi`` gives the attitude references:
``phi_ref = asin(u_x sin psi - u_y cos psi)`` and ``theta_ref = asin((u_x cos psi + u_y sin psi) / cos phi_ref)``.
"""

from __future__ import annotations

import math

from quadmpc_env._jit import inline_kernel, kernel
from quadmpc_env._scalar import clip
from quadmpc_env._types import FloatArray

#: Columns of one reference sample (a row of ``Trajectory.sample_rows``): position, velocity, acceleration.
REF_NAMES: tuple[str, ...] = ("x", "y", "z", "xd", "yd", "zd", "xdd", "ydd", "zdd")
N_REF = len(REF_NAMES)
REF_P = REF_NAMES.index("x")  # x, y, z follow
REF_V = REF_NAMES.index("xd")
REF_A = REF_NAMES.index("xdd")

#: Altitude factor cos(theta) cos(phi) is floored here in U1_ref and B_z: beyond ~87 degrees of tilt the
#: altitude model has no authority; the flight is declared divergent well before (FlightConfig.max_tilt).
MIN_VERTICAL_FACTOR = 0.05


@kernel
def prediction_matrices(
    Np: int,
    Nc: int,
    dt: float,
    q1: float,
    q2: float,
    g1: float,
    g2: float,
    M: FloatArray,
    F: FloatArray,
    gam: FloatArray,
) -> None:
    """``M = Gamma0' W Gamma0`` (Nc, Nc) and ``F = Gamma0' W Phi`` (Nc, 2) for the double-integrator error model.

    Row j of the predictions (j = 1..Np): ``e_j = A^j e0 + beta sum_{i<j} A^{j-1-i} B0 u~_{min(i, Nc-1)}``,
    ``A^n = [[1, n dt], [0, 1]]`` and ``A^n B0 = [n dt, 1]``; weight ``W_j = Q`` for j < Np and ``G`` at j = Np.
    ``gam`` (2, Nc) is scratch: the position and velocity rows of Gamma0 for one j.
    """
    for a in range(Nc):
        F[a, 0] = 0.0
        F[a, 1] = 0.0
        for b in range(Nc):
            M[a, b] = 0.0
    gp = gam[0]  # Gamma0 row for position (element per move), rebuilt per j
    gv = gam[1]
    for j in range(1, Np + 1):
        for a in range(Nc):
            gp[a] = 0.0
            gv[a] = 0.0
        for i in range(j):
            c = i if i < Nc - 1 else Nc - 1
            gp[c] += (j - 1 - i) * dt
            gv[c] += 1.0
        w1 = q1 if j < Np else g1
        w2 = q2 if j < Np else g2
        # Phi_j = [[1, j dt], [0, 1]]
        for a in range(Nc):
            F[a, 0] += gp[a] * w1
            F[a, 1] += gp[a] * w1 * (j * dt) + gv[a] * w2
            for b in range(Nc):
                M[a, b] += gp[a] * w1 * gp[b] + gv[a] * w2 * gv[b]


@inline_kernel
def qp_terms(
    M: FloatArray, F: FloatArray, r: float, beta: float, e0: float, e1: float, H: FloatArray, f: FloatArray
) -> None:
    """Hessian ``H = 2 (beta^2 M + r I)`` and linear term ``f = 2 beta F e`` of one axis' condensed QP."""
    n = f.shape[0]
    b2 = beta * beta
    for a in range(n):
        for b in range(n):
            H[a, b] = 2.0 * b2 * M[a, b]
        H[a, a] += 2.0 * r
        f[a] = 2.0 * beta * (F[a, 0] * e0 + F[a, 1] * e1)


@inline_kernel
def linear_term(F: FloatArray, beta: float, e0: float, e1: float, f: FloatArray) -> None:
    """``f = 2 beta F e`` (the y axis reuses the x axis' Hessian)."""
    for a in range(f.shape[0]):
        f[a] = 2.0 * beta * (F[a, 0] * e0 + F[a, 1] * e1)


@inline_kernel
def altitude_problem(
    s: FloatArray,
    cphi: float,
    cth: float,
    r: FloatArray,
    m: float,
    g: float,
    dt: float,
    M: FloatArray,
    F: FloatArray,
    rz: float,
    u1b: float,
    H: FloatArray,
    f: FloatArray,
    lb: FloatArray,
    ub: FloatArray,
) -> float:
    """Fill the altitude QP (eqs. (12)-(16)) for the measured state ``s``; returns ``U1_ref`` [N].

    ``cphi``, ``cth`` are the cosines of ``s``'s roll and pitch (``model.euler_trig``, computed once per period).
    ``r`` is the reference at this instant: position, velocity, acceleration (``REF_P``, ``REF_V``, ``REF_A``).
    """
    cc = cphi * cth
    if cc < MIN_VERTICAL_FACTOR:
        cc = MIN_VERTICAL_FACTOR
    u1ref = m * (r[REF_A + 2] + g) / cc
    beta = dt * cc / m
    qp_terms(M, F, rz, beta, s[2] - r[REF_P + 2], s[8] - r[REF_V + 2], H, f)
    for a in range(f.shape[0]):
        lb[a] = -u1ref
        ub[a] = u1b - u1ref
    return float(u1ref)


@inline_kernel
def planar_problem(
    s: FloatArray,
    r: FloatArray,
    u1: float,
    m: float,
    g: float,
    dt: float,
    M: FloatArray,
    F: FloatArray,
    rxy: float,
    umax: float,
    H: FloatArray,
    fx: FloatArray,
    fy: FloatArray,
    lbx: FloatArray,
    ubx: FloatArray,
    lby: FloatArray,
    uby: FloatArray,
) -> tuple[float, float]:
    """Fill the x and y QPs (eqs. (18)-(20)) for thrust ``u1``; returns ``(u_x,ref, u_y,ref)``.

    The thrust is floored at 1e-3 m g for the reference inputs (at zero thrust the x-y inputs have no
    effect, beta -> 0, and the QP then returns the reference input). ``r`` as in :func:`altitude_problem`.
    """
    u1e = u1 if u1 > 1e-3 * m * g else 1e-3 * m * g
    beta = dt * u1 / m
    uxr = m * r[REF_A] / u1e
    uyr = m * r[REF_A + 1] / u1e
    uxr = clip(uxr, -umax, umax)
    uyr = clip(uyr, -umax, umax)
    qp_terms(M, F, rxy, beta, s[0] - r[REF_P], s[6] - r[REF_V], H, fx)
    linear_term(F, beta, s[1] - r[REF_P + 1], s[7] - r[REF_V + 1], fy)
    for a in range(fx.shape[0]):
        lbx[a] = -umax - uxr
        ubx[a] = umax - uxr
        lby[a] = -umax - uyr
        uby[a] = umax - uyr
    return uxr, uyr


@inline_kernel
def attitude_references(ux: float, uy: float, sp: float, cp: float) -> tuple[float, float]:
    """Eq. (22) solved for ``(phi_ref, theta_ref)`` given the measured yaw's sine ``sp`` and cosine ``cp``
    (``model.euler_trig``, computed once per period; arguments clipped to [-1, 1])."""
    a = ux * sp - uy * cp
    a = clip(a, -1.0, 1.0)
    phi_ref = math.asin(a)
    b = (ux * cp + uy * sp) / math.cos(phi_ref)
    b = clip(b, -1.0, 1.0)
    return phi_ref, math.asin(b)


__all__ = [
    "MIN_VERTICAL_FACTOR",
    "N_REF",
    "REF_A",
    "REF_NAMES",
    "REF_P",
    "REF_V",
    "altitude_problem",
    "attitude_references",
    "linear_term",
    "planar_problem",
    "prediction_matrices",
    "qp_terms",
]
