"""Named flight scenarios: ``nominal`` (the paper's ideal flight) and six of real-world conditions.

``get(name)`` gives a :class:`~quadmpc_env.scenario.Scenario` (seed 0; ``.with_seed(k)`` draws another
realization); ``NAMES`` lists them. The numbers and where they come from (Table 1's quadrotor: 1 kg, 0.24 m
arms, thrust coefficient b = 54.2e-6 N s^2, so the hover rotor speed is sqrt(m g / (4 b)) = 212.7 rad/s):

* ``nominal``: nothing added.
* ``windy``: a constant 4.5 m/s breeze, (4, 2, 0) m/s: Beaufort force 3 ("gentle breeze", 3.4-5.4 m/s), a day a
  small multirotor is still flown outdoors.
* ``gusty``: a 3 m/s mean wind with light Dryden turbulence and discrete gusts. MIL-F-8785C (3.7.2.2, the
  low-altitude form) sets ``sigma_w = 0.1 W20`` with the wind at 20 ft ``W20`` = 15 knots for light turbulence,
  so sigma_w = 0.77 m/s (sigma_u = sigma_v = 1.49 m/s at the 5 m flight altitude); 1-cosine gusts (3.7.2.4)
  arrive at random, one per 20 s on average, peaks of standard deviation 1.5 m/s horizontally, lasting 0.5-2 s.
* ``noisy``: measurement noise of an onboard state estimate, with a 10 ms (one control period) delay.
  Standard deviations: position 0.02 m, velocity 0.05 m/s (an indoor positioning system or vision-aided
  estimate; PX4's EKF2 takes 0.1 m / 0.1 m/s as the default noise of external-vision position and velocity,
  EKF2_EVP_NOISE / EKF2_EVV_NOISE, and fuses them with the IMU to better than that), attitude 0.01 rad
  (0.6 deg, a typical attitude estimate) and angular rates 0.015 rad/s (PX4's default gyro noise, EKF2_GYR_NOISE).
* ``mismatch``: the true vehicle carries a 10 % heavier payload with 10 % larger inertias, its rotors give 5 % less
  thrust (worn propellers, a sagging battery) and 10 % more drag torque, and the aerodynamic damping is 20 % larger
  than the controllers' model (Table 1) says.
* ``actuated``: rotor speeds lag with a first-order time constant of 0.02 s (the motor model of the RotorS and
  PX4 Gazebo multirotor simulators uses 0.0125 s spinning up and 0.025 s spinning down) and are bounded to
  [0, 300.8] rad/s, a thrust-to-weight ratio of 2 (a common sizing; hover at about half throttle).
* ``realistic``: all of the above together.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from quadmpc_env.errors import InvalidConfig, unknown_name
from quadmpc_env.model import QuadrotorModel
from quadmpc_env.scenario import Scenario, scale_model

_TABLE1 = QuadrotorModel()
#: Rotor speed at which the four rotors give twice the Table 1 vehicle's weight [rad/s].
ROTOR_SPEED_MAX = math.sqrt(2.0 * _TABLE1.m * _TABLE1.g / (4.0 * _TABLE1.b))


def _windy() -> Scenario:
    return Scenario(name="windy", wind=(4.0, 2.0, 0.0))


def _gusty() -> Scenario:
    return Scenario(
        name="gusty", wind=(3.0, 0.0, 0.0), turbulence=0.1 * 15 * 0.514444, turbulence_altitude=5.0,
        gust_rate=0.05, gust_amplitude=1.5, gust_duration=(0.5, 2.0),
    )  # fmt: skip


def _noisy() -> Scenario:
    return Scenario(name="noisy", sensor_noise=(0.02, 0.05, 0.01, 0.015), delay_steps=1)


def _mismatch() -> Scenario:
    plant = scale_model(_TABLE1, mass=1.1, inertia=1.1, thrust=0.95, drag=1.1, damping=1.2)
    return Scenario(name="mismatch", plant=plant)


def _actuated() -> Scenario:
    return Scenario(name="actuated", motor_tau=0.02, rotor_speed_min=0.0, rotor_speed_max=ROTOR_SPEED_MAX)


def _realistic() -> Scenario:
    g, n, m, a = _gusty(), _noisy(), _mismatch(), _actuated()
    return Scenario(
        name="realistic", plant=m.plant, wind=g.wind, turbulence=g.turbulence,
        turbulence_altitude=g.turbulence_altitude, gust_rate=g.gust_rate, gust_amplitude=g.gust_amplitude,
        gust_duration=g.gust_duration, motor_tau=a.motor_tau, rotor_speed_min=a.rotor_speed_min,
        rotor_speed_max=a.rotor_speed_max, sensor_noise=n.sensor_noise, delay_steps=n.delay_steps,
    )  # fmt: skip


_FACTORIES: dict[str, Callable[[], Scenario]] = {
    "nominal": lambda: Scenario(name="nominal"),
    "windy": _windy,
    "gusty": _gusty,
    "noisy": _noisy,
    "mismatch": _mismatch,
    "actuated": _actuated,
    "realistic": _realistic,
}
#: Every named scenario, the ideal one first.
NAMES: tuple[str, ...] = tuple(_FACTORIES)


def get(name: str | Scenario | dict[str, object] | None) -> Scenario:
    """The named scenario (seed 0); a :class:`Scenario` is returned as is, a mapping is built into one, and
    ``None`` is ``nominal``.

    Raises:
        UnknownName: an unknown name (the closest one is suggested). InvalidConfig: a bad mapping.
    """
    if name is None:
        return _FACTORIES["nominal"]()
    if isinstance(name, Scenario):
        return name
    if isinstance(name, dict):
        return Scenario.from_dict(dict(name))
    if not isinstance(name, str) or name not in _FACTORIES:
        raise unknown_name("scenario", str(name), NAMES)
    return _named(name)


@functools.cache
def _named(name: str) -> Scenario:
    """A named scenario, built once (frozen: every caller may share it; building ``realistic`` validates five
    scenarios, about 0.1 ms, which a batch of short flights would pay on every call)."""
    return _FACTORIES[name]()


#: A scenario per draw from a generator (``scenario_sampler=`` of the environment).
ScenarioSampler = Callable[[np.random.Generator], Scenario]
#: Largest scenario seed a sampler draws (exclusive).
SEED_RANGE = 2**31 - 1


def sampler(spec: object) -> ScenarioSampler | None:
    """A ``scenario_sampler=`` argument as a function ``rng -> Scenario`` (None stays None).

    ``spec`` is a callable ``rng -> Scenario`` (a name or a mapping it returns is resolved by :func:`get`), or a
    non-empty sequence of names, Scenarios or mappings: each draw picks one uniformly from ``rng``, then gives it a
    seed drawn from ``rng`` (a fresh realization of its random streams every draw; fix the seeds with a callable).

    Raises:
        InvalidConfig: an empty sequence or another type. UnknownName: an unknown name in the sequence.
    """
    if spec is None:
        return None
    if callable(spec):
        fn = spec

        def call(rng: np.random.Generator) -> Scenario:
            out: Any = fn(rng)
            if not isinstance(out, (Scenario, str, dict)):
                raise InvalidConfig(f"the scenario sampler returned {out!r}, expected a Scenario, a name or a mapping")
            return get(out)

        return call
    if isinstance(spec, Sequence) and not isinstance(spec, str) and len(spec) > 0:
        choices = tuple(get(s) for s in spec)

        def draw(rng: np.random.Generator) -> Scenario:
            pick = choices[int(rng.integers(len(choices)))]
            return pick.with_seed(int(rng.integers(SEED_RANGE)))

        return draw
    raise InvalidConfig(
        f"scenario_sampler={spec!r} (expected a callable rng -> Scenario, or a non-empty list of scenario names, "
        "Scenarios or mappings)"
    )


__all__ = ["NAMES", "ROTOR_SPEED_MAX", "SEED_RANGE", "ScenarioSampler", "get", "sampler"]
