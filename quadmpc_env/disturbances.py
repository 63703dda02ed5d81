"""What a :class:`~quadmpc_env.scenario.Scenario` puts into a flight: wind samples and measurement noise, drawn once.

:func:`realize` turns a scenario into arrays the flight kernels read (they draw no random numbers themselves):

* **wind** ``(n_plant_steps, 3)`` [m/s], earth frame, held over each RK4 plant step (zero-order hold; the
  turbulence bandwidths here are below 2 rad/s, the plant steps at 100 Hz or faster): the constant wind, plus
  Dryden turbulence, plus the discrete and random 1-cosine gusts. Eq. (6)'s translational drag acts on the
  airspeed ``velocity - wind`` (:mod:`quadmpc_env.model`).
* **noise** ``(n_steps + 1, 12)``, in the plant state's order: what is added to the true state before the
  controllers see it (position, attitude, velocity and Euler-rate channels of ``Scenario.sensor_noise``).

**Dryden turbulence** (MIL-F-8785C, 3.7.2.2, the low-altitude form, h >= 10 ft): with the mean wind speed V as
the transport speed (Taylor's frozen turbulence; V is floored at 1 m/s, a drone meeting calm air at walking
speed), scale lengths ``L_w = h``, ``L_u = L_v = h / (0.177 + 0.000823 h)^1.2`` (h in feet in the formula) and
intensities ``sigma_u = sigma_v = sigma_w / (0.177 + 0.000823 h)^0.4``, the velocity spectra are shaped by

    H_u(s) = 1 / (1 + (L_u / V) s),     H_v(s) = (1 + sqrt(3) (L_v / V) s) / (1 + (L_v / V) s)^2   (and w as v).

Each filter is discretized exactly for white-noise input over the plant step (Van Loan's method) and scaled
so that the stationary standard deviation is the specified one (tests check variance and correlation time);
the filters start (after a burn-in) in their stationary distribution. ``u`` lies along the mean wind's
horizontal direction (earth x in calm air), ``v`` across it, ``w`` vertical.

**Random streams.** Turbulence, random gusts and noise each have their own generator
``PCG64(SeedSequence([seed, stream]))``, so adding one effect does not change the realization of another, and a
stream's first samples do not depend on the flight's length. Every flight of a batch that shares a scenario
meets the same realization (common random numbers: parameter sets are compared in the same air).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from quadmpc_env._types import FloatArray
from quadmpc_env.scenario import Scenario

FEET = 0.3048
#: Stream numbers of the scenario's generators.
STREAM_TURBULENCE, STREAM_GUSTS, STREAM_NOISE = 1, 2, 3
#: Slowest transport speed of the frozen turbulence [m/s].
MIN_TRANSPORT_SPEED = 1.0


@dataclass(frozen=True, eq=False)
class Realization:
    """The disturbance arrays of one flight (see the module docstring)."""

    wind: FloatArray
    noise: FloatArray


def dryden_scales(sigma_w: float, altitude: float) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """``((L_u, L_v, L_w) [m], (sigma_u, sigma_v, sigma_w) [m/s])`` of MIL-F-8785C's low-altitude model."""
    h = altitude / FEET
    k = 0.177 + 0.000823 * h
    lu = h / k**1.2 * FEET
    lw = h * FEET
    su = sigma_w / k**0.4
    return (lu, lu, lw), (su, su, sigma_w)


def _discrete_filter(a: FloatArray, b: FloatArray, h: float) -> tuple[FloatArray, FloatArray]:
    """Exact discretization of ``x' = A x + B eta`` (unit white noise) over ``h``: ``(Ad, chol(Qd))``."""
    from scipy.linalg import cholesky, expm

    n = a.shape[0]
    m = np.zeros((2 * n, 2 * n))
    m[:n, :n] = -a
    m[:n, n:] = b @ b.T
    m[n:, n:] = a.T
    e = expm(m * h)
    ad = e[n:, n:].T
    qd = ad @ e[:n, n:]
    qd = 0.5 * (qd + qd.T)
    return ad, cholesky(qd + 1e-300 * np.eye(n), lower=True)


def _shaping(tau: float, second_order: bool) -> tuple[FloatArray, FloatArray, FloatArray]:
    """State-space ``(A, B, C)`` of ``1/(1 + tau s)`` or ``(1 + sqrt(3) tau s) / (1 + tau s)^2``."""
    if not second_order:
        return np.array([[-1.0 / tau]]), np.array([[1.0]]), np.array([[1.0 / tau]])
    # controllable canonical form of (sqrt(3) tau s + 1) / (tau^2 s^2 + 2 tau s + 1)
    a = np.array([[0.0, 1.0], [-1.0 / tau**2, -2.0 / tau]])
    b = np.array([[0.0], [1.0]])
    c = np.array([[1.0 / tau**2, math.sqrt(3.0) / tau]])
    return a, b, c


#: The shaping filters start from a burn-in of this many time constants (their state is then stationary to 2e-9).
BURN_IN_TAUS = 20.0


@functools.lru_cache(maxsize=256)
def _filter_design(tau: float, second_order: bool, h: float) -> tuple[FloatArray, FloatArray, FloatArray, float]:
    """``(Ad, chol(Qd), C, stationary output standard deviation)`` of a shaping filter discretized over ``h``
    (independent of the seed: computed once per scenario geometry and flight step)."""
    from scipy.linalg import solve_discrete_lyapunov

    a, b, c = _shaping(tau, second_order)
    ad, lq = _discrete_filter(a, b, h)
    p = solve_discrete_lyapunov(ad, lq @ lq.T)  # stationary state covariance
    return ad, lq, c, math.sqrt(float((c @ p @ c.T)[0, 0]))


def _filtered_noise(
    rng: np.random.Generator, tau: float, sigma: float, second_order: bool, n: int, h: float
) -> FloatArray:
    """``n`` samples, spaced ``h``, of the shaped process with stationary standard deviation ``sigma``.

    The exactly discretized state recursion ``x(k+1) = Ad x(k) + w(k)``, ``y = c x``, run as rational filters of
    the noise components (``c adj(zI - Ad) / det(zI - Ad)``, :func:`scipy.signal.lfilter`) after a burn-in of
    :data:`BURN_IN_TAUS` time constants.
    """
    from scipy.signal import lfilter

    ad, lq, c, c_std = _filter_design(tau, second_order, h)
    scale = sigma / c_std
    k = ad.shape[0]
    burn = int(math.ceil(BURN_IN_TAUS * tau / h))
    w = rng.standard_normal((burn + n, k)) @ lq.T
    c1 = c[0]
    if k == 1:
        y = lfilter([0.0, c1[0]], [1.0, -ad[0, 0]], w[:, 0])
    else:
        (a11, a12), (a21, a22) = ad
        den = [1.0, -(a11 + a22), a11 * a22 - a12 * a21]
        num1 = [0.0, c1[0], -c1[0] * a22 + c1[1] * a21]
        num2 = [0.0, c1[1], c1[0] * a12 - c1[1] * a11]
        y = lfilter(num1, den, w[:, 0]) + lfilter(num2, den, w[:, 1])
    return np.asarray(scale * y[burn:], dtype=np.float64)


def _one_minus_cosine(t: FloatArray, start: float, duration: float) -> FloatArray:
    u = (t - start) / duration
    inside = (u >= 0.0) & (u <= 1.0)
    return np.where(inside, 0.5 * (1.0 - np.cos(2.0 * math.pi * np.clip(u, 0.0, 1.0))), 0.0)


def _generator(seed: int, stream: int) -> np.random.Generator:
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence([seed, stream])))


def wind_samples(scenario: Scenario, h: float, n: int) -> FloatArray:
    """The wind at the starts of ``n`` plant steps of length ``h`` [m/s], earth frame, ``(n, 3)``."""
    wind = np.tile(np.asarray(scenario.wind, dtype=np.float64), (n, 1))
    t = np.arange(n, dtype=np.float64) * h
    if scenario.turbulence > 0:
        rng = _generator(scenario.seed, STREAM_TURBULENCE)
        (lu, lv, lw), (su, sv, sw) = dryden_scales(scenario.turbulence, scenario.turbulence_altitude)
        v_mean = max(math.hypot(scenario.wind[0], scenario.wind[1]), MIN_TRANSPORT_SPEED)
        u = _filtered_noise(rng, lu / v_mean, su, False, n, h)
        v = _filtered_noise(rng, lv / v_mean, sv, True, n, h)
        w = _filtered_noise(rng, lw / v_mean, sw, True, n, h)
        horizontal = math.hypot(scenario.wind[0], scenario.wind[1])
        cx, cy = (scenario.wind[0] / horizontal, scenario.wind[1] / horizontal) if horizontal > 0 else (1.0, 0.0)
        wind[:, 0] += cx * u - cy * v
        wind[:, 1] += cy * u + cx * v
        wind[:, 2] += w
    gusts = [(g.start, g.duration, np.asarray(g.amplitude)) for g in scenario.gusts]
    if scenario.gust_rate > 0 and scenario.gust_amplitude > 0 and n > 0:
        rng = _generator(scenario.seed, STREAM_GUSTS)
        end = n * h
        start = rng.exponential(1.0 / scenario.gust_rate)
        lo, hi = scenario.gust_duration
        while start < end:
            amp = rng.standard_normal(3) * scenario.gust_amplitude * np.array([1.0, 1.0, 0.5])
            gusts.append((start, float(rng.uniform(lo, hi)), amp))
            start += rng.exponential(1.0 / scenario.gust_rate)
    for start, duration, amp in gusts:
        wind += _one_minus_cosine(t, start, duration)[:, None] * amp[None, :]
    return wind


def noise_samples(scenario: Scenario, n: int) -> FloatArray:
    """Measurement noise for ``n`` control periods, ``(n, 12)`` in the plant state's order."""
    sp, sv, sa, sr = scenario.sensor_noise
    sigma = np.array([sp] * 3 + [sa] * 3 + [sv] * 3 + [sr] * 3)
    if not np.any(sigma):
        return np.zeros((n, 12))
    out: FloatArray = _generator(scenario.seed, STREAM_NOISE).standard_normal((n, 12)) * sigma[None, :]
    return out


@functools.lru_cache(maxsize=64)
def realize(scenario: Scenario, dt: float, n_steps: int, substeps: int = 1) -> Realization:
    """The disturbance arrays of a flight of ``n_steps`` control periods ``dt`` with ``substeps`` plant steps each.

    Cached (a tuner flies the same training scenarios at every batch); the arrays are read-only.
    """
    n_plant = n_steps * substeps
    wind = wind_samples(scenario, dt / substeps, n_plant)
    noise = noise_samples(scenario, n_steps + 1)
    wind.flags.writeable = False
    noise.flags.writeable = False
    return Realization(wind=wind, noise=noise)


__all__ = ["Realization", "dryden_scales", "noise_samples", "realize", "wind_samples"]
