"""A flight scenario: the conditions a flight meets beyond the paper's ideal plant.

A :class:`Scenario` says what the real world adds to a flight: a true plant that differs from the controller's
model (mismatch), air that moves (a constant wind, Dryden turbulence, discrete 1-cosine gusts), motors that
lag and saturate, sensors that are noisy and late. Every random stream it implies is drawn from its ``seed``,
so the same scenario gives the same flight, bit for bit, alone or in a batch, serial or parallel.
``Scenario()`` (and the named ``nominal``) change nothing: a flight with it is the paper's ideal flight.

The named scenarios, with where their numbers come from, are in :mod:`quadmpc_env.scenarios`; how each
effect enters the equations is in :mod:`quadmpc_env.disturbances` (wind, gusts, noise) and
:mod:`quadmpc_env.model` (relative airspeed in eq. (6), rotor lag and bounds).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields, replace
from typing import Any

import numpy as np

from quadmpc_env.errors import InvalidConfig
from quadmpc_env.model import QuadrotorModel

#: Names of the four sensor-noise standard deviations, in :attr:`Scenario.sensor_noise` order.
SENSOR_CHANNELS: tuple[str, ...] = ("position", "velocity", "attitude", "rates")
#: Most control steps a measurement may be delayed.
MAX_DELAY_STEPS = 100


@dataclass(frozen=True)
class Gust:
    """One discrete 1-cosine gust (MIL-F-8785C, 3.7.2.4): ``v(t) = A/2 (1 - cos(2 pi (t - start) / duration))``
    for ``start <= t <= start + duration``, zero outside; the peak ``A`` is reached at mid-gust.

    Attributes:
        start: when it begins [s]. duration: how long it lasts [s] (> 0). amplitude: peak velocity [m/s], earth frame.
    """

    start: float
    duration: float
    amplitude: tuple[float, float, float]

    def __post_init__(self) -> None:
        object.__setattr__(self, "amplitude", _vector3(self.amplitude, "gust amplitude"))
        if not (_number(self.start) and self.start >= 0):
            raise InvalidConfig(f"gust start={self.start!r} (expected a finite time >= 0 s)")
        if not (_number(self.duration) and self.duration > 0):
            raise InvalidConfig(f"gust duration={self.duration!r} (expected a finite duration > 0 s)")
        object.__setattr__(self, "start", float(self.start))
        object.__setattr__(self, "duration", float(self.duration))


def _number(v: object) -> bool:
    return not isinstance(v, bool) and isinstance(v, (int, float, np.integer, np.floating)) and math.isfinite(float(v))


def _vector3(v: object, what: str) -> tuple[float, float, float]:
    try:
        arr = np.asarray(v, dtype=np.float64)
    except (TypeError, ValueError):
        raise InvalidConfig(f"{what}={v!r} (expected 3 finite numbers)") from None
    if (
        arr.shape != (3,)
        or not np.all(np.isfinite(arr))
        or (isinstance(v, (list, tuple)) and any(isinstance(x, bool) for x in v))
    ):
        raise InvalidConfig(f"{what}={v!r} (expected 3 finite numbers)")
    return float(arr[0]), float(arr[1]), float(arr[2])


@dataclass(frozen=True)
class Scenario:
    """The conditions of a flight (frozen, validated; ``Scenario(**s.to_dict())`` rebuilds ``s``).

    Attributes:
        plant: the true quadrotor the flight integrates, or ``None`` for the controller's own model (no mismatch).
            The controllers (the MPC's model, eq. (22), the PIDs' eq. (26)) always use the flight's ``model``.
        wind: constant wind velocity [m/s], earth frame (x, y, z up).
        turbulence: Dryden turbulence intensity: the vertical standard deviation sigma_w [m/s] (MIL-HDBK-1797's
            low-altitude form: sigma_u = sigma_v = sigma_w / (0.177 + 0.000823 h)^0.4); 0 = none.
        turbulence_altitude: the altitude h [m] that sets the turbulence scales (>= 3.05 m = 10 ft, the form's
            lower limit); the flights here stay within a few metres of it.
        gusts: discrete 1-cosine gusts (:class:`Gust`) at given times.
        gust_rate: random 1-cosine gusts per second (a Poisson process drawn from ``seed``); 0 = none.
        gust_amplitude: standard deviation of each random gust's horizontal peak per axis [m/s] (vertical: half).
        gust_duration: ``(shortest, longest)`` random gust [s], drawn uniformly.
        motor_tau: first-order time constant of the rotor speeds [s]; 0 = ideal (speeds follow at once).
        rotor_speed_max, rotor_speed_min: rotor speed bounds [rad/s]; ``None`` = unbounded.
        sensor_noise: standard deviations of the noise on what the controllers measure, in
            :data:`SENSOR_CHANNELS` order: position [m], velocity [m/s], attitude [rad], Euler-angle rates [rad/s]
            (at the small angles flown, the body rates). The fitness is always measured on the true state.
        delay_steps: the controllers see the measurement of this many control periods ago (0 = none).
        seed: the seed of every random stream of the scenario.
    """

    plant: QuadrotorModel | None = None
    wind: tuple[float, float, float] = (0.0, 0.0, 0.0)
    turbulence: float = 0.0
    turbulence_altitude: float = 5.0
    gusts: tuple[Gust, ...] = ()
    gust_rate: float = 0.0
    gust_amplitude: float = 0.0
    gust_duration: tuple[float, float] = (0.5, 2.0)
    motor_tau: float = 0.0
    rotor_speed_max: float | None = None
    rotor_speed_min: float | None = None
    sensor_noise: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    delay_steps: int = 0
    seed: int = 0
    name: str = field(default="custom", compare=False)

    def __post_init__(self) -> None:
        problems: list[str] = []

        def nonneg(attr: str, upper: float = math.inf) -> None:
            v = getattr(self, attr)
            if not (_number(v) and 0 <= float(v) <= upper):
                problems.append(f"{attr}={v!r} (expected a finite number in [0, {upper:g}])")
            else:
                object.__setattr__(self, attr, float(v))

        if isinstance(self.plant, dict):
            try:
                object.__setattr__(self, "plant", QuadrotorModel.from_dict(self.plant))
            except InvalidConfig as exc:
                problems.append(f"plant: {exc}")
        elif self.plant is not None and not isinstance(self.plant, QuadrotorModel):
            problems.append(f"plant={self.plant!r} (expected None, a QuadrotorModel or a mapping of its fields)")
        for attr in ("wind",):
            try:
                object.__setattr__(self, attr, _vector3(getattr(self, attr), attr))
            except InvalidConfig as exc:
                problems.append(str(exc))
        nonneg("turbulence", 50.0)
        nonneg("gust_rate", 10.0)
        nonneg("gust_amplitude", 50.0)
        nonneg("motor_tau", 1.0)
        if not (_number(self.turbulence_altitude) and 3.048 <= float(self.turbulence_altitude) <= 300.0):
            problems.append(
                f"turbulence_altitude={self.turbulence_altitude!r} (expected [3.048, 300] m: the low-altitude form)"
            )
        else:
            object.__setattr__(self, "turbulence_altitude", float(self.turbulence_altitude))
        try:
            gusts = tuple(g if isinstance(g, Gust) else Gust(**dict(g)) for g in self.gusts)
            object.__setattr__(self, "gusts", gusts)
        except (TypeError, ValueError) as exc:
            problems.append(f"gusts: {exc} (expected a sequence of Gust or of mappings start/duration/amplitude)")
        try:
            lo, hi = self.gust_duration
            ok = _number(lo) and _number(hi) and 0 < float(lo) <= float(hi) <= 60
        except (TypeError, ValueError):
            ok = False
        if not ok:
            problems.append(f"gust_duration={self.gust_duration!r} (expected (shortest, longest) in (0, 60] s)")
        else:
            object.__setattr__(self, "gust_duration", (float(lo), float(hi)))
        for attr in ("rotor_speed_max", "rotor_speed_min"):
            v = getattr(self, attr)
            if v is not None:
                if not (_number(v) and float(v) >= 0):
                    problems.append(f"{attr}={v!r} (expected None or a finite speed >= 0 rad/s)")
                else:
                    object.__setattr__(self, attr, float(v))
        if (
            isinstance(self.rotor_speed_max, float)
            and isinstance(self.rotor_speed_min, float)
            and not self.rotor_speed_min < self.rotor_speed_max
        ):
            problems.append(
                f"rotor_speed_min={self.rotor_speed_min} must be below rotor_speed_max={self.rotor_speed_max}"
            )
        if isinstance(self.rotor_speed_max, float) and self.rotor_speed_max <= 0:
            problems.append(f"rotor_speed_max={self.rotor_speed_max} (expected > 0 rad/s)")
        try:
            noise = tuple(float(v) for v in self.sensor_noise)
            ok = len(noise) == 4 and all(_number(v) and v >= 0 for v in noise)
            ok = ok and not any(isinstance(v, bool) for v in self.sensor_noise)
        except (TypeError, ValueError):
            ok, noise = False, ()
        if not ok:
            channels = ", ".join(SENSOR_CHANNELS)
            problems.append(f"sensor_noise={self.sensor_noise!r} (expected 4 standard deviations >= 0: {channels})")
        else:
            object.__setattr__(self, "sensor_noise", noise)
        d = self.delay_steps
        if isinstance(d, bool) or not isinstance(d, (int, np.integer)) or not 0 <= int(d) <= MAX_DELAY_STEPS:
            problems.append(f"delay_steps={d!r} (expected an integer in [0, {MAX_DELAY_STEPS}])")
        else:
            object.__setattr__(self, "delay_steps", int(d))
        s = self.seed
        if isinstance(s, bool) or not isinstance(s, (int, np.integer)) or int(s) < 0:
            problems.append(f"seed={s!r} (expected an integer >= 0)")
        else:
            object.__setattr__(self, "seed", int(s))
        if not isinstance(self.name, str):
            problems.append(f"name={self.name!r} (expected a string)")
        if problems:
            raise InvalidConfig("invalid Scenario: " + "; ".join(problems))

    # -- what it changes -----------------------------------------------------------------------------------
    @property
    def moves_air(self) -> bool:
        return (
            any(self.wind)
            or self.turbulence > 0
            or bool(self.gusts)
            or (self.gust_rate > 0 and self.gust_amplitude > 0)
        )

    @property
    def has_motors(self) -> bool:
        """Whether the rotors have dynamics or bounds (the plant then carries rotor speeds as states)."""
        return self.motor_tau > 0 or self.rotor_speed_max is not None or self.rotor_speed_min is not None

    @property
    def senses_imperfectly(self) -> bool:
        return any(self.sensor_noise) or self.delay_steps > 0

    @property
    def is_nominal(self) -> bool:
        """True when the scenario changes nothing (the paper's ideal flight)."""
        return self.plant is None and not (self.moves_air or self.has_motors or self.senses_imperfectly)

    def plant_model(self, model: QuadrotorModel) -> QuadrotorModel:
        """The true plant of a flight whose controllers assume ``model``."""
        return model if self.plant is None else self.plant

    # -- variants ------------------------------------------------------------------------------------------
    def with_seed(self, seed: int) -> Scenario:
        """The same conditions with another realization of every random stream."""
        return replace(self, seed=seed)

    def replace(self, **changes: Any) -> Scenario:
        """A copy with some fields changed (validated; unknown names raise ``InvalidConfig``)."""
        known = {f.name for f in fields(self)}
        unknown = sorted(set(changes) - known)
        if unknown:
            raise InvalidConfig(f"unknown Scenario fields {unknown} (known: {', '.join(sorted(known))})")
        return replace(self, **changes)

    def changes(self) -> dict[str, Any]:
        """The fields that differ from ``Scenario()`` (:meth:`to_dict`'s values; ``name`` and ``seed`` left out)."""
        d, ideal = self.to_dict(), Scenario().to_dict()
        return {k: v for k, v in d.items() if k not in ("name", "seed") and v != ideal[k]}

    def to_dict(self) -> dict[str, Any]:
        """JSON-safe dict; ``Scenario(**d)`` gives the scenario back."""
        d = asdict(self)
        d["plant"] = None if self.plant is None else self.plant.to_dict()
        d["wind"] = list(self.wind)
        d["gusts"] = [{"start": g.start, "duration": g.duration, "amplitude": list(g.amplitude)} for g in self.gusts]
        d["gust_duration"] = list(self.gust_duration)
        d["sensor_noise"] = list(self.sensor_noise)
        return d

    @classmethod
    def from_dict(cls, d: object) -> Scenario:
        """Build from :meth:`to_dict`'s format, refusing unknown keys by name."""
        if not isinstance(d, dict):
            raise InvalidConfig(f"scenario={d!r} (expected a name, a Scenario or a mapping of its fields)")
        known = {f.name for f in fields(cls)}
        unknown = sorted(str(k) for k in d if k not in known)
        if unknown:
            from quadmpc_env.errors import unknown_name

            hint = "; ".join(str(unknown_name("Scenario field", k, sorted(known))) for k in unknown)
            raise InvalidConfig(hint)
        return cls(**d)


def scale_model(
    model: QuadrotorModel,
    *,
    mass: float = 1.0,
    inertia: float = 1.0,
    thrust: float = 1.0,
    drag: float = 1.0,
    damping: float = 1.0,
) -> QuadrotorModel:
    """A plant that differs from ``model`` by factors: mass ``m``; inertias ``Ix, Iy, Iz`` (and ``Jr``); the thrust
    coefficient ``b``; the rotor drag coefficient ``d``; the aerodynamic damping ``K_t``, ``K_r``.

    Raises:
        InvalidConfig: a factor that is not a finite number > 0.
    """
    for name, f in (("mass", mass), ("inertia", inertia), ("thrust", thrust), ("drag", drag), ("damping", damping)):
        if not (_number(f) and f > 0):
            raise InvalidConfig(f"{name}={f!r} (expected a finite factor > 0)")
    return replace(
        model,
        m=model.m * mass,
        Ix=model.Ix * inertia,
        Iy=model.Iy * inertia,
        Iz=model.Iz * inertia,
        Jr=model.Jr * inertia,
        b=model.b * thrust,
        d=model.d * drag,
        Kx=model.Kx * damping,
        Ky=model.Ky * damping,
        Kz=model.Kz * damping,
        Kphi=model.Kphi * damping,
        Ktheta=model.Ktheta * damping,
        Kpsi=model.Kpsi * damping,
    )


__all__ = ["MAX_DELAY_STEPS", "SENSOR_CHANNELS", "Gust", "Scenario", "scale_model"]
