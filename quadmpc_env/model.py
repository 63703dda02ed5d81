"""The quadrotor plant: eq. (6) of the paper with the corrections fixed in docs/design.md, and an RK4 step.

State order (docs/design.md): ``[x, y, z, phi, theta, psi, xd, yd, zd, phid, thetad, psid]``;
inputs ``U = [U1, U2, U3, U4]`` (total thrust in N, body torques in N m) as in eq. (7).

The maths lives in module-level kernels over float64 arrays (compiled by numba, see ``_jit.py``); the
:class:`QuadrotorModel` dataclass only holds Table 1's numbers and packs them into the flat array the
kernels take. Both flight engines call these same kernels.

Corrections to the paper, as docs/design.md states them:

* eq. (6) multiplies U2 and U3 by the arm length l, but U2..U4 of eqs. (5) and (7) are torques that
  already contain l, and eqs. (24)/(26) use ``I_x phi'' = U2``; we use ``Ix*phidd = ... + U2 + ...``
  (likewise for theta).
* eq. (7) prints ``U3 = l b (Om1^2 + Om3^2)``, which cannot produce a pitch torque of either sign; we use
  ``U3 = l b (-Om1^2 + Om3^2)`` when recovering rotor speeds.
* eq. (6) prints the y force factor as ``cos(phi) cos(theta) sin(psi) - sin(phi) cos(psi)``; the rotation
  matrix R_t of eq. (2) and eq. (9) both give ``cos(phi) sin(theta) sin(psi) - sin(phi) cos(psi)``, which is
  what we use (the two agree at psi = 0, where the controller keeps the vehicle).

Real-world conditions (:mod:`quadmpc_env.scenario`) enter here in two places: :func:`airspeed_derivative` is eq. (6)
in moving air (the translational drag acts on the velocity relative to the air), and :func:`rotor_inputs` is
eq. (7) itself, the inputs that rotor speeds produce (a plant whose rotors lag and saturate gets its inputs from
its rotor speeds, see :mod:`quadmpc_env.realism`).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields

import numpy as np

from quadmpc_env._jit import inline_kernel, kernel
from quadmpc_env._layout import check_layout
from quadmpc_env._types import FloatArray
from quadmpc_env.errors import InvalidConfig

STATE_NAMES: tuple[str, ...] = (
    "x", "y", "z", "phi", "theta", "psi", "xd", "yd", "zd", "phid", "thetad", "psid",
)  # fmt: skip
INPUT_NAMES: tuple[str, ...] = ("U1", "U2", "U3", "U4")
#: The four rotor speeds [rad/s] (eq. (7)'s Omega_1..Omega_4), the plant states after DESIGN.md's 12.
ROTOR_NAMES: tuple[str, ...] = ("omega1", "omega2", "omega3", "omega4")
#: The state a flight integrates: DESIGN.md's 12, then the rotor speeds. With ideal motors the rotor speeds are
#: those the applied inputs imply (eq. (7) inverted) over the period just flown; with a motor lag they are states.
PLANT_STATE_NAMES: tuple[str, ...] = STATE_NAMES + ROTOR_NAMES
N_PLANT = len(PLANT_STATE_NAMES)
X_ROTOR = PLANT_STATE_NAMES.index("omega1")


@dataclass(frozen=True)
class QuadrotorModel:
    """Physical parameters of the quadrotor (Table 1 of the paper; SI units).

    Attributes:
        l: arm length [m].
        m: mass [kg].
        Ix, Iy, Iz: body moments of inertia [kg m^2].
        Jr: rotor moment of inertia [kg m^2].
        b: thrust coefficient [N s^2].
        d: drag (reactive torque) coefficient [N m s^2].
        Kx, Ky, Kz: translational aerodynamic damping [N s/m] (Table 1's K_t).
        Kphi, Ktheta, Kpsi: rotational aerodynamic damping [N m s] (Table 1's K_r).
        g: gravitational acceleration [m/s^2].
    """

    l: float = 0.24
    m: float = 1.0
    Ix: float = 8e-3
    Iy: float = 8e-3
    Iz: float = 14.2e-3
    Jr: float = 1.08e-6
    b: float = 54.2e-6
    d: float = 1.1e-6
    Kx: float = 0.048
    Ky: float = 0.11
    Kz: float = 0.046
    Kphi: float = 0.03
    Ktheta: float = 0.03
    Kpsi: float = 0.01
    g: float = 9.81

    def __post_init__(self) -> None:
        bad = []
        for f in fields(self):
            v = getattr(self, f.name)
            ok = not isinstance(v, bool) and isinstance(v, (int, float)) and math.isfinite(v)
            positive = f.name not in ("Jr", "Kx", "Ky", "Kz", "Kphi", "Ktheta", "Kpsi")
            if not ok or (positive and v <= 0) or (not positive and v < 0):
                need = "> 0" if positive else ">= 0"
                bad.append(f"{f.name}={v!r} (expected a finite number {need})")
        if bad:
            raise InvalidConfig("invalid QuadrotorModel: " + "; ".join(bad))

    @classmethod
    def from_dict(cls, d: object) -> QuadrotorModel:
        """Build from a name -> value mapping (missing names keep Table 1's values).

        Raises:
            InvalidConfig: ``d`` is not a mapping, has unknown names (each named, with the known ones), or bad values.
        """
        if not isinstance(d, dict):
            raise InvalidConfig(f"model={d!r} (expected a QuadrotorModel or a mapping of its fields)")
        known = [f.name for f in fields(cls)]
        unknown = sorted(str(k) for k in d if k not in known)
        if unknown:
            raise InvalidConfig(f"model has unknown fields {unknown} (known: {', '.join(known)})")
        return cls(**d)

    def as_array(self) -> FloatArray:
        """The parameters packed in field order (:data:`MODEL_NAMES`), the layout the kernels read (``M_*``)."""
        return np.array([float(getattr(self, n)) for n in MODEL_NAMES], dtype=np.float64)

    def to_dict(self) -> dict[str, float]:
        return asdict(self)

    @property
    def hover_thrust(self) -> float:
        """U1 that balances gravity [N]."""
        return self.m * self.g

    def derivatives(self, state: FloatArray, U: FloatArray) -> FloatArray:
        """The 12 state derivatives of eq. (6) (corrected, see module docstring) in the state order of docs/design.md.

        Args:
            state: shape (12,), ``[x, y, z, phi, theta, psi, xd, yd, zd, phid, thetad, psid]``.
            U: shape (4,), ``[U1, U2, U3, U4]``.

        Returns:
            ndarray (12,) of time derivatives.

        Raises:
            ValueError: if the shapes are wrong.
        """
        s = _as_vector(state, 12, "state")
        u = _as_vector(U, 4, "U")
        mp = self.as_array()
        out = np.empty(12)
        state_derivative(s, euler_trig(s), u, residual_rotor_speed(u, mp), mp, out)
        return out

    def rotor_speeds(self, U: FloatArray) -> FloatArray:
        """Rotor speeds [rad/s] that produce ``U``, inverting eq. (7) (corrected U3; squares clipped at 0)."""
        u = _as_vector(U, 4, "U")
        out = np.empty(4)
        rotor_speeds(u, self.as_array(), out)
        return out

    def step(self, state: FloatArray, U: FloatArray, dt: float, substeps: int = 1) -> FloatArray:
        """Advance ``state`` by ``dt`` with ``substeps`` fixed RK4 steps, holding ``U`` constant."""
        s = _as_vector(state, 12, "state").copy()
        u = _as_vector(U, 4, "U")
        work = np.empty((5, 12))
        rk4_step(s, u, float(dt), int(substeps), self.as_array(), work)
        return s


#: The packed model array's layout: the dataclass fields, in order.
MODEL_NAMES: tuple[str, ...] = tuple(f.name for f in fields(QuadrotorModel))
N_MODEL = len(MODEL_NAMES)
# Indices into the packed model array, derived from the field names (kernels use these, never numbers).
M_L = MODEL_NAMES.index("l")
M_M = MODEL_NAMES.index("m")
M_IX = MODEL_NAMES.index("Ix")
M_IY = MODEL_NAMES.index("Iy")
M_IZ = MODEL_NAMES.index("Iz")
M_JR = MODEL_NAMES.index("Jr")
M_B = MODEL_NAMES.index("b")
M_D = MODEL_NAMES.index("d")
M_KX = MODEL_NAMES.index("Kx")
M_KY = MODEL_NAMES.index("Ky")
M_KZ = MODEL_NAMES.index("Kz")
M_KPHI = MODEL_NAMES.index("Kphi")
M_KTHETA = MODEL_NAMES.index("Ktheta")
M_KPSI = MODEL_NAMES.index("Kpsi")
M_G = MODEL_NAMES.index("g")
check_layout(globals(), "M_", MODEL_NAMES)


def _as_vector(a: FloatArray, n: int, name: str) -> FloatArray:
    v = np.asarray(a, dtype=np.float64)
    if v.shape != (n,):
        raise ValueError(f"{name} must have shape ({n},), got {v.shape}")
    return v


# --------------------------------------------------------------------------------------------- kernels


@inline_kernel
def rotor_speed_tuple(U: FloatArray, mp: FloatArray) -> tuple[float, float, float, float]:
    """Invert eq. (7) (with U3 = l b (-Om1^2 + Om3^2)); squared speeds are clipped at zero."""
    a = U[0] / mp[M_B]
    bb = U[1] / (mp[M_L] * mp[M_B])
    c = U[2] / (mp[M_L] * mp[M_B])
    dd = U[3] / mp[M_D]
    sq1 = 0.25 * (a + dd) - 0.5 * c
    sq3 = 0.25 * (a + dd) + 0.5 * c
    sq2 = 0.25 * (a - dd) - 0.5 * bb
    sq4 = 0.25 * (a - dd) + 0.5 * bb
    return (
        math.sqrt(sq1) if sq1 > 0.0 else 0.0,
        math.sqrt(sq2) if sq2 > 0.0 else 0.0,
        math.sqrt(sq3) if sq3 > 0.0 else 0.0,
        math.sqrt(sq4) if sq4 > 0.0 else 0.0,
    )


@kernel
def rotor_speeds(U: FloatArray, mp: FloatArray, out: FloatArray) -> None:
    """Rotor speeds [rad/s] producing ``U`` (eq. (7) inverted) into ``out`` (4,)."""
    om1, om2, om3, om4 = rotor_speed_tuple(U, mp)
    out[0] = om1
    out[1] = om2
    out[2] = om3
    out[3] = om4


@inline_kernel
def residual_rotor_speed(U: FloatArray, mp: FloatArray) -> float:
    """Omega_r = Om1 - Om2 + Om3 - Om4 [rad/s], the speed of the gyroscopic term of eq. (6)."""
    om1, om2, om3, om4 = rotor_speed_tuple(U, mp)
    return om1 - om2 + om3 - om4


@inline_kernel
def euler_trig(s: FloatArray) -> tuple[float, float, float, float, float, float]:
    """The sines and cosines of the Euler angles ``s[3:6]`` that eq. (6) reads: ``(sin phi, cos phi, sin theta,
    cos theta, sin psi, cos psi)``. A control period computes them once for the state at its start and hands them to
    every kernel that needs them (``closed_loop``): the MPC's altitude model, eq. (22), the RK4's first stage."""
    return math.sin(s[3]), math.cos(s[3]), math.sin(s[4]), math.cos(s[4]), math.sin(s[5]), math.cos(s[5])


@inline_kernel
def airspeed_derivative(
    s: FloatArray,
    t: tuple[float, float, float, float, float, float],
    u1: float,
    u2: float,
    u3: float,
    u4: float,
    omega_r: float,
    wx: float,
    wy: float,
    wz: float,
    mp: FloatArray,
    out: FloatArray,
) -> None:
    """Eq. (6), corrected (module docstring), in air moving at ``(wx, wy, wz)`` [m/s], into ``out`` (12,);
    ``t = euler_trig(s)``.

    The translational drag acts on the airspeed, the velocity relative to the air: ``-K_x (xd - w_x)`` and likewise
    for y and z (in calm air, eq. (6) as printed: ``x - 0.0`` is ``x`` exactly, so calm air changes no bit).
    """
    sphi, cphi, sth, cth, spsi, cpsi = t
    m = mp[M_M]
    ix = mp[M_IX]
    iy = mp[M_IY]
    iz = mp[M_IZ]
    jr = mp[M_JR]
    phid = s[9]
    thd = s[10]
    psid = s[11]
    out[0] = s[6]
    out[1] = s[7]
    out[2] = s[8]
    out[3] = phid
    out[4] = thd
    out[5] = psid
    out[6] = ((cphi * sth * cpsi + sphi * spsi) * u1 - mp[M_KX] * (s[6] - wx)) / m
    out[7] = ((cphi * sth * spsi - sphi * cpsi) * u1 - mp[M_KY] * (s[7] - wy)) / m
    out[8] = (cphi * cth * u1 - m * mp[M_G] - mp[M_KZ] * (s[8] - wz)) / m
    out[9] = (thd * psid * (iy - iz) + u2 + jr * thd * omega_r - mp[M_KPHI] * phid) / ix
    out[10] = (phid * psid * (iz - ix) + u3 - jr * phid * omega_r - mp[M_KTHETA] * thd) / iy
    out[11] = (phid * thd * (ix - iy) + u4 - mp[M_KPSI] * psid) / iz


@kernel
def state_derivative(
    s: FloatArray,
    t: tuple[float, float, float, float, float, float],
    U: FloatArray,
    omega_r: float,
    mp: FloatArray,
    out: FloatArray,
) -> None:
    """Eq. (6), corrected (module docstring), in calm air, written into ``out`` (12,); ``t = euler_trig(s)``."""
    airspeed_derivative(s, t, U[0], U[1], U[2], U[3], omega_r, 0.0, 0.0, 0.0, mp, out)


@kernel
def rk4_step(s: FloatArray, U: FloatArray, dt: float, substeps: int, mp: FloatArray, work: FloatArray) -> None:
    """Advance ``s`` (its first 12 entries) in place by ``dt`` with ``substeps`` classic RK4 steps, ``U`` held.

    ``work`` is a (5, >= 12) scratch array (no allocation in the hot loop). The rotor speeds depend on U
    only, so the gyroscopic speed is computed once per call.
    """
    rk4_calm(s, U, residual_rotor_speed(U, mp), dt, substeps, mp, work, euler_trig(s))


@inline_kernel
def rk4_calm(
    s: FloatArray,
    U: FloatArray,
    omega_r: float,
    dt: float,
    substeps: int,
    mp: FloatArray,
    work: FloatArray,
    t0: tuple[float, float, float, float, float, float],
) -> None:
    """:func:`rk4_step` with the gyroscopic speed ``omega_r`` given (the nominal flight's plant step), and the sines
    and cosines of ``s``'s Euler angles at entry, ``t0 = euler_trig(s)``: the first stage's, which the control period
    has already computed for its controllers (a sixth of the step's ``sin``/``cos`` calls)."""
    h = dt / substeps
    k1 = work[0]
    k2 = work[1]
    k3 = work[2]
    k4 = work[3]
    tmp = work[4]
    t = t0
    for n in range(substeps):
        if n > 0:
            t = euler_trig(s)
        state_derivative(s, t, U, omega_r, mp, k1)
        for i in range(12):
            tmp[i] = s[i] + 0.5 * h * k1[i]
        state_derivative(tmp, euler_trig(tmp), U, omega_r, mp, k2)
        for i in range(12):
            tmp[i] = s[i] + 0.5 * h * k2[i]
        state_derivative(tmp, euler_trig(tmp), U, omega_r, mp, k3)
        for i in range(12):
            tmp[i] = s[i] + h * k3[i]
        state_derivative(tmp, euler_trig(tmp), U, omega_r, mp, k4)
        for i in range(12):
            s[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])


@inline_kernel
def rotor_inputs(o1: float, o2: float, o3: float, o4: float, mp: FloatArray) -> tuple[float, float, float, float]:
    """Eq. (7) (with the corrected U3): the inputs ``(U1, U2, U3, U4)`` that rotor speeds ``o1..o4`` [rad/s] produce.

    ``U1 = b sum Om_i^2``, ``U2 = l b (-Om2^2 + Om4^2)``, ``U3 = l b (-Om1^2 + Om3^2)``,
    ``U4 = d (Om1^2 - Om2^2 + Om3^2 - Om4^2)``; :func:`rotor_speeds` is its inverse.
    """
    s1 = o1 * o1
    s2 = o2 * o2
    s3 = o3 * o3
    s4 = o4 * o4
    b = mp[M_B]
    lb = mp[M_L] * b
    return b * (s1 + s2 + s3 + s4), lb * (s4 - s2), lb * (s3 - s1), mp[M_D] * (s1 - s2 + s3 - s4)


__all__ = [
    "INPUT_NAMES",
    "MODEL_NAMES",
    "N_MODEL",
    "N_PLANT",
    "PLANT_STATE_NAMES",
    "ROTOR_NAMES",
    "STATE_NAMES",
    "X_ROTOR",
    "QuadrotorModel",
    "airspeed_derivative",
    "euler_trig",
    "residual_rotor_speed",
    "rk4_calm",
    "rk4_step",
    "rotor_inputs",
    "rotor_speed_tuple",
    "rotor_speeds",
    "state_derivative",
]
