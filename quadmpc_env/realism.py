"""A scenario in a flight: what the kernels read of a :class:`~quadmpc_env.scenario.Scenario`, and the two kernels
that use it (the sensed state the controllers see, and the plant in moving air with real rotors).

:func:`flight_scenario` turns a scenario into a flight's arrays: the true plant's model array, the packed
settings ``scn`` (``X_*``), and the realized wind and noise streams (:func:`quadmpc_env.disturbances.realize`).
The paper's ideal flight has no arrays (``None``): its bundle carries :data:`NOMINAL_SCN` (all zero), and every
kernel then takes the nominal path, the exact code of a flight without scenario (bit for bit).

**Sensing** (:func:`sense`): the measurement of period k is ``x_k + noise_k`` (the true plant state plus the
realized Gaussian noise); the controllers see the measurement of ``delay_steps`` periods ago (the first one
while none that old exists), kept in a ring buffer. The fitness and the divergence checks always read the
true state.

**Plant** (:func:`scenario_plant_step`), per RK4 step of ``h = dt / substeps``:

* eq. (6) in moving air: the translational drag acts on the airspeed, ``-K_x (xd - w_x)`` etc.
  (:func:`quadmpc_env.model.airspeed_derivative`), with the realized wind held over the step;
* rotors (when the scenario has motor dynamics or bounds, or the true rotors' coefficients b, l, d differ from
  the model's): the commanded U (saturated, section 3.2) becomes rotor-speed commands through the controllers'
  mixer (eq. (7) inverted with the *model's* coefficients, squared speeds clipped at zero), clipped to
  ``[rotor_speed_min, rotor_speed_max]`` (a command that needs a negative squared speed, a torque beyond what
  the rotors can give at that thrust, gets zero for it: the thrust and torques applied then differ from those
  asked even with ideal motors); the rotor speeds, plant states, follow them with the first-order lag
  ``dOmega/dt = (Omega_cmd - Omega) / motor_tau``; the plant gets eq. (7) of its rotor speeds with the *true*
  coefficients, and the gyroscopic speed Omega_r of those speeds. So the torque the PID asks for is not the
  torque applied. Over an RK4 step the command c is constant and the lag linear and independent of the body, so
  the rotor speeds are integrated exactly, ``Omega(t) = c + (Omega_0 - c) e^(-t/tau)``, and the body gets the
  exact mean over the step of the inputs they give (eq. (7) is linear in the squared speeds, whose mean is
  analytic), held over the step as an ideal plant holds U. This is stable for any ``motor_tau``, and
  ``motor_tau -> 0`` is the ideal motor in the limit (the speeds equal to their commands at once; RK4 sampling a
  lag much faster than its step at the stage times would not converge to it). A flight starts with its rotors
  at the true plant's hover speed.

The realistic path branches on the flags of ``scn`` once per control period (``closed_loop.observe_scenario``)
and per RK4 step (:func:`scenario_plant_step`, which is also the plant of a realistic flight without moving air or
rotor dynamics: with no wind and the mixer's own rotor speeds it is the ideal plant's RK4, bit for bit); the
ideal flight's kernel contains none of it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from quadmpc_env._jit import inline_kernel, late_inline_kernel
from quadmpc_env._layout import check_layout
from quadmpc_env._scalar import clip
from quadmpc_env._types import FloatArray
from quadmpc_env.disturbances import realize
from quadmpc_env.model import (
    M_B,
    M_D,
    M_G,
    M_L,
    M_M,
    STATE_NAMES,
    QuadrotorModel,
    airspeed_derivative,
    euler_trig,
    rotor_inputs,
    rotor_speed_tuple,
)  # fmt: skip
from quadmpc_env.scenario import MAX_DELAY_STEPS, Scenario

#: The packed settings of a flight's scenario (``scn``), by name; ``X_*`` index it.
SCN_NAMES: tuple[str, ...] = (
    "air", "rotors", "sense", "delay_steps", "motor_tau", "rotor_min", "rotor_max", "lag_end", "lag_mean", "lag_mean2",
)  # fmt: skip
N_SCENARIO = len(SCN_NAMES)
X_AIR = SCN_NAMES.index("air")  # 1: the air moves (read ``wind``)
X_ROTORS = SCN_NAMES.index("rotors")  # 1: the inputs go through rotor speeds (lag, bounds or a mixer mismatch)
X_SENSE = SCN_NAMES.index("sense")  # 1: the controllers see noisy or delayed measurements (read ``noise``)
X_DELAY_STEPS = SCN_NAMES.index("delay_steps")
X_MOTOR_TAU = SCN_NAMES.index("motor_tau")
X_ROTOR_MIN = SCN_NAMES.index("rotor_min")
X_ROTOR_MAX = SCN_NAMES.index("rotor_max")
# Over an RK4 step h, with E = exp(-h / tau) (all 0 for ideal motors, tau = 0):
X_LAG_END = SCN_NAMES.index("lag_end")  # E: Omega(h) = c + (Omega(0) - c) E
X_LAG_MEAN = SCN_NAMES.index("lag_mean")  # tau / h (1 - E): the mean of e^(-t/tau) over the step
X_LAG_MEAN2 = SCN_NAMES.index("lag_mean2")  # tau / (2 h) (1 - E^2): the mean of e^(-2t/tau)
check_layout(globals(), "X_", SCN_NAMES)

N_MEASURED = len(STATE_NAMES)
#: Rows of the measurement ring buffer ``FlightWork.hist`` (the current one and MAX_DELAY_STEPS older ones).
HIST_ROWS = MAX_DELAY_STEPS + 1
#: The ideal flight's scenario arrays (never written; the streams read-only as :func:`realize`'s are, so the
#: kernels see one array type for every flight).
NOMINAL_SCN = np.zeros(N_SCENARIO)
NOMINAL_WIND = np.zeros((1, 3))
NOMINAL_NOISE = np.zeros((1, N_MEASURED))
NOMINAL_WIND.flags.writeable = False
NOMINAL_NOISE.flags.writeable = False


@dataclass(frozen=True, eq=False)
class FlightScenario:
    """A scenario's arrays for one flight (:func:`flight_scenario`).

    Attributes:
        scenario: the scenario. plant: the true plant's model array (what eq. (6) integrates).
        scn: (N_SCENARIO,) packed settings. wind: (n_steps * substeps, 3) [m/s]. noise: (n_steps + 1, 12).
    """

    scenario: Scenario
    plant: FloatArray
    scn: FloatArray
    wind: FloatArray
    noise: FloatArray

    @property
    def realistic(self) -> bool:
        """Whether the flight needs the realism kernels (moving air, rotor dynamics or imperfect sensing); a
        scenario that only changes the plant's parameters flies the ideal flight's kernel."""
        return bool(self.scn[X_AIR] or self.scn[X_ROTORS] or self.scn[X_SENSE])

    @property
    def arrays(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        """``(scn, wind, noise)``, as ``FlightWork.for_flight`` takes them."""
        return self.scn, self.wind, self.noise


def _mixer_differs(plant: QuadrotorModel, model: QuadrotorModel) -> bool:
    return (plant.b, plant.l, plant.d) != (model.b, model.l, model.d)


def pack(scenario: Scenario, model: QuadrotorModel, h: float) -> FloatArray:
    """The packed settings ``scn`` (``X_*``) of ``scenario`` for controllers assuming ``model``, plant step ``h``."""
    plant = scenario.plant_model(model)
    scn = np.zeros(N_SCENARIO)
    scn[X_AIR] = float(scenario.moves_air)
    scn[X_ROTORS] = float(scenario.has_motors or _mixer_differs(plant, model))
    scn[X_SENSE] = float(scenario.senses_imperfectly)
    scn[X_DELAY_STEPS] = scenario.delay_steps
    scn[X_MOTOR_TAU] = scenario.motor_tau
    scn[X_ROTOR_MIN] = 0.0 if scenario.rotor_speed_min is None else scenario.rotor_speed_min
    scn[X_ROTOR_MAX] = math.inf if scenario.rotor_speed_max is None else scenario.rotor_speed_max
    if scenario.motor_tau > 0:
        tau = scenario.motor_tau
        e = math.exp(-h / tau)
        scn[X_LAG_END] = e
        scn[X_LAG_MEAN] = tau / h * -math.expm1(-h / tau)
        scn[X_LAG_MEAN2] = tau / (2.0 * h) * -math.expm1(-2.0 * h / tau)
    return scn


def flight_scenario(
    scenario: Scenario, model: QuadrotorModel, dt: float, n_steps: int, substeps: int
) -> FlightScenario | None:
    """The arrays of ``scenario`` for a flight of ``n_steps`` periods ``dt`` (``substeps`` plant steps each) whose
    controllers assume ``model``; ``None`` for a scenario that changes nothing (the ideal flight's own path)."""
    if scenario.is_nominal:
        return None
    scn = pack(scenario, model, float(dt) / int(substeps))
    if scn[X_AIR] or scn[X_SENSE]:
        r = realize(scenario, float(dt), int(n_steps), int(substeps))
        wind = r.wind if scn[X_AIR] else NOMINAL_WIND
        noise = r.noise if scn[X_SENSE] else NOMINAL_NOISE
    else:
        wind, noise = NOMINAL_WIND, NOMINAL_NOISE
    return FlightScenario(scenario, scenario.plant_model(model).as_array(), scn, wind, noise)


# --------------------------------------------------------------------------------------------- kernels


@inline_kernel
def hover_rotor_speed(mp: FloatArray, scn: FloatArray) -> float:
    """The rotor speed at which plant ``mp``'s four rotors carry its weight (eq. (7)), within the rotor bounds of a
    scenario with rotors."""
    om = math.sqrt(mp[M_M] * mp[M_G] / (4.0 * mp[M_B]))
    if scn[X_ROTORS] != 0.0:
        om = clip(om, scn[X_ROTOR_MIN], scn[X_ROTOR_MAX])
    return om


@inline_kernel
def sense(x: FloatArray, noise: FloatArray, hist: FloatArray, y: FloatArray, delay: int, k: int) -> None:
    """The controllers' view ``y`` of period k: the measurement ``x + noise[k]`` of ``delay`` periods ago (ring
    buffer ``hist``; before that many periods exist, the first measurement)."""
    row = hist[k % HIST_ROWS]  # a compile-time divisor
    nz = noise[k]
    for i in range(y.shape[0]):
        row[i] = x[i] + nz[i]
    j = k - delay
    if j < 0:
        j = 0
    src = hist[j % HIST_ROWS]
    for i in range(y.shape[0]):
        y[i] = src[i]


@inline_kernel
def _lag(c: float, o: float, lo: float, hi: float, e: float, a1: float, a2: float) -> tuple[float, float, float]:
    """One rotor over an RK4 step: ``(speed at its end, mean speed, mean squared speed)`` of
    ``Omega(t) = c + (o - c) e^(-t / tau)`` (``e``, ``a1``, ``a2``: ``X_LAG_*``)."""
    d = o - c
    end = c + d * e
    if end < lo:  # rounding only: the exact solution stays within the bounds its start and target are in
        end = lo
    if end > hi:
        end = hi
    return end, c + d * a1, c * c + 2.0 * c * d * a1 + d * d * a2


@late_inline_kernel
def scenario_plant_step(
    x: FloatArray,
    u: FloatArray,
    ua: FloatArray,
    mp: FloatArray,
    ctrl: FloatArray,
    scn: FloatArray,
    wind: FloatArray,
    rk: FloatArray,
    dt: float,
    n: int,
    k: int,
) -> None:
    """The plant over control period k under the scenario (module docstring), with ``n`` RK4 steps of ``dt / n``:
    the true state ``x`` (its rotor speeds in ``x[12:16]``), the commanded inputs ``u``, the true plant ``mp``, the
    controllers' model ``ctrl``, the packed settings ``scn``, the realized ``wind``, the RK4 scratch ``rk``; the
    inputs the plant gets at the end of the period go to ``ua``.

    A :func:`~quadmpc_env._jit.late_inline_kernel`: compiled on its own (a cold start compiles it in a second
    process, ``_compile_helper``), then inlined into the flight loop by LLVM. Called as a function, its call (about
    60 words of exploded array arguments, and the loop's live values spilled around it) cost more than its physics
    (``bench.realism()``: realistic 1.40-1.49x a nominal step with the call, 1.25-1.30x inlined, on a loaded 2-core
    machine).
    """
    h = dt / n
    rotors = scn[X_ROTORS] != 0.0
    lo = scn[X_ROTOR_MIN]
    hi = scn[X_ROTOR_MAX]
    e = scn[X_LAG_END]
    a1 = scn[X_LAG_MEAN]
    a2 = scn[X_LAG_MEAN2]
    c1 = c2 = c3 = c4 = 0.0
    if rotors:
        # the controllers' mixer: eq. (7) inverted with the model's coefficients, then the rotor bounds (clip: the
        # semantics of min(max()) without numba's min/max overloads, which it calls as functions)
        c1, c2, c3, c4 = rotor_speed_tuple(u, ctrl)
        c1 = clip(c1, lo, hi)
        c2 = clip(c2, lo, hi)
        c3 = clip(c3, lo, hi)
        c4 = clip(c4, lo, hi)
        if scn[X_MOTOR_TAU] <= 0.0:  # ideal motors: the speeds are their commands at once
            x[12] = c1
            x[13] = c2
            x[14] = c3
            x[15] = c4
    else:
        o1, o2, o3, o4 = rotor_speed_tuple(u, mp)
        x[12] = o1
        x[13] = o2
        x[14] = o3
        x[15] = o4
    u1, u2, u3, u4 = u[0], u[1], u[2], u[3]
    omega_r = x[12] - x[13] + x[14] - x[15]
    wx = wy = wz = 0.0
    k1 = rk[0]
    k2 = rk[1]
    k3 = rk[2]
    k4 = rk[3]
    tmp = rk[4]
    for j in range(n):
        # the flags are read in the loop, not hoisted into locals: the compiler would otherwise duplicate the loop
        # for each combination (compile time), for a branch that costs nothing
        if scn[X_AIR] != 0.0:  # held over the RK4 step
            wr = wind[k * n + j]
            wx = wr[0]
            wy = wr[1]
            wz = wr[2]
        if scn[X_ROTORS] != 0.0:
            # eq. (7) is linear in the squared speeds: the mean inputs over the step are eq. (7) of their means
            n1, m1, q1 = _lag(c1, x[12], lo, hi, e, a1, a2)
            n2, m2, q2 = _lag(c2, x[13], lo, hi, e, a1, a2)
            n3, m3, q3 = _lag(c3, x[14], lo, hi, e, a1, a2)
            n4, m4, q4 = _lag(c4, x[15], lo, hi, e, a1, a2)
            b = mp[M_B]
            lb = mp[M_L] * b
            u1 = b * (q1 + q2 + q3 + q4)
            u2 = lb * (q4 - q2)
            u3 = lb * (q3 - q1)
            u4 = mp[M_D] * (q1 - q2 + q3 - q4)
            omega_r = m1 - m2 + m3 - m4
            x[12] = n1
            x[13] = n2
            x[14] = n3
            x[15] = n4
        # classic RK4, its four stages written out as model.rk4_calm's (in a loop, one copy of eq. (6), the
        # compile was 1.2 s shorter and the realistic flight 2-7 % slower, and varied more from process to process)
        airspeed_derivative(x, euler_trig(x), u1, u2, u3, u4, omega_r, wx, wy, wz, mp, k1)
        for i in range(12):
            tmp[i] = x[i] + 0.5 * h * k1[i]
        airspeed_derivative(tmp, euler_trig(tmp), u1, u2, u3, u4, omega_r, wx, wy, wz, mp, k2)
        for i in range(12):
            tmp[i] = x[i] + 0.5 * h * k2[i]
        airspeed_derivative(tmp, euler_trig(tmp), u1, u2, u3, u4, omega_r, wx, wy, wz, mp, k3)
        for i in range(12):
            tmp[i] = x[i] + h * k3[i]
        airspeed_derivative(tmp, euler_trig(tmp), u1, u2, u3, u4, omega_r, wx, wy, wz, mp, k4)
        for i in range(12):
            x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    if rotors:  # what the rotors give at the end of the period
        ua[0], ua[1], ua[2], ua[3] = rotor_inputs(x[12], x[13], x[14], x[15], mp)
    else:
        for i in range(4):
            ua[i] = u[i]


__all__ = [
    "HIST_ROWS",
    "MAX_DELAY_STEPS",
    "NOMINAL_NOISE",
    "NOMINAL_SCN",
    "NOMINAL_WIND",
    "N_SCENARIO",
    "SCN_NAMES",
    "FlightScenario",
    "flight_scenario",
    "hover_rotor_speed",
    "pack",
    "scenario_plant_step",
    "sense",
]
