"""The reference trajectory type, its constructors, the registry of named ones, and the trajectory descriptor.

A :class:`Trajectory` maps time ``t`` in ``[0, duration]`` [s] to position [m], velocity [m/s] and
acceleration [m/s^2] in the earth frame (z up). The MPC needs all three: the reference inputs of
eqs. (10)-(21) follow from the acceleration, the error state from position and velocity. Users build their own
with :meth:`Trajectory.from_function` or :meth:`Trajectory.from_waypoints` and may :func:`register` them by name.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from quadmpc_env._types import FloatArray
from quadmpc_env.errors import InvalidTrajectory, unknown_name

VectorFn = Callable[[FloatArray], FloatArray]

#: Step of the finite-difference derivatives of :meth:`Trajectory.from_function` [s].
FD_STEP = 1e-3
#: Longest trajectory accepted [s] (27.8 h); a flight is further bounded by ``FlightConfig.max_steps``.
MAX_DURATION = 1e5


def _check_duration(duration: object) -> float:
    if (
        isinstance(duration, bool)
        or not isinstance(duration, (int, float, np.integer, np.floating))
        or not math.isfinite(float(duration))
        or not 0 < float(duration) <= MAX_DURATION
    ):
        raise InvalidTrajectory(f"duration={duration!r}: expected a finite number of seconds in (0, {MAX_DURATION:g}]")
    return float(duration)


#: Sampled references a trajectory keeps (:meth:`Trajectory.sample_rows`), one per (dt, n_steps).
_ROWS_KEPT = 4


@dataclass(frozen=True, eq=False)
class Trajectory:
    """A reference trajectory with analytic (or spline, or finite-difference) derivatives.

    Build one with :meth:`from_function` or :meth:`from_waypoints`; the paper's ones with :func:`get`.
    ``position``, ``velocity`` and ``acceleration`` take a scalar or a 1-D array of times and return
    shape (3,) or (n, 3).
    """

    name: str
    duration: float
    _position: VectorFn = field(repr=False)
    _velocity: VectorFn = field(repr=False)
    _acceleration: VectorFn = field(repr=False)
    description: str = ""
    _rows: dict[tuple[float, int], FloatArray] = field(default_factory=dict, init=False, repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "duration", _check_duration(self.duration))

    # -- evaluation -----------------------------------------------------------------------------
    def position(self, t: float | FloatArray) -> FloatArray:
        return self._eval(self._position, t)

    def velocity(self, t: float | FloatArray) -> FloatArray:
        return self._eval(self._velocity, t)

    def acceleration(self, t: float | FloatArray) -> FloatArray:
        return self._eval(self._acceleration, t)

    @staticmethod
    def _eval(fn: VectorFn, t: float | FloatArray) -> FloatArray:
        tt = np.asarray(t, dtype=np.float64)
        out = fn(np.atleast_1d(tt))
        return out[0] if tt.ndim == 0 else out

    def sample(self, dt: float, n_steps: int) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Position, velocity, acceleration at ``t_k = k dt``, ``k = 0..n_steps``; each (n_steps + 1, 3).

        The flight engines read the reference only from these arrays, so every kind of trajectory (analytic,
        function, spline) runs through the same compiled loop.
        """
        t = np.arange(n_steps + 1, dtype=np.float64) * dt
        return self._sample_checked(t)

    def _sample_checked(self, t: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Position, velocity and acceleration at the times ``t``, each (n, 3), all checked finite.

        Raises:
            InvalidTrajectory: a function returned a non-finite value (the first such time is named).
        """
        out = []
        for label, fn in (
            ("position", self.position),
            ("velocity", self.velocity),
            ("acceleration", self.acceleration),
        ):
            v = np.ascontiguousarray(fn(t), dtype=np.float64)
            bad = ~np.all(np.isfinite(v), axis=-1)
            if bad.any():
                k = int(np.flatnonzero(bad)[0])
                raise InvalidTrajectory(
                    f"trajectory {self.name!r} has a non-finite {label} at t={t[k]:.6g} s "
                    f"({int(bad.sum())} of {len(t)} sampled times)"
                )
            out.append(v)
        return out[0], out[1], out[2]

    def sample_rows(self, dt: float, n_steps: int) -> FloatArray:
        """:meth:`sample` as one read-only array (n_steps + 1, 9): position, velocity, acceleration per row.

        This is the layout the flight kernels read (``mpc.REF_P``, ``REF_V``, ``REF_A``). The result is kept
        (for the last few ``(dt, n_steps)``), so flying the same trajectory again costs no sampling.
        """
        key = (float(dt), int(n_steps))
        rows = self._rows.get(key)
        if rows is None:
            rows = np.ascontiguousarray(np.concatenate(self.sample(dt, n_steps), axis=1))
            rows.setflags(write=False)
            if len(self._rows) >= _ROWS_KEPT:
                self._rows.pop(next(iter(self._rows), key), None)
            self._rows[key] = rows
        return rows

    # -- constructors ---------------------------------------------------------------------------
    @classmethod
    def from_function(
        cls,
        f: Callable[[float], object],
        duration: float,
        *,
        name: str = "custom",
        velocity: Callable[[float], object] | None = None,
        acceleration: Callable[[float], object] | None = None,
    ) -> Trajectory:
        """A trajectory from a position function ``f(t) -> (x, y, z)``.

        Derivatives that are not given are computed by central finite differences with step
        ``FD_STEP`` = 1e-3 s: velocity with the 5-point stencil (error O(h^4)), acceleration with the
        5-point second-derivative stencil (error O(h^4)). ``f`` is first called with an array of times
        (it may return (n, 3) or (3, n)); if that fails or gives another shape it is called once per time.

        Args:
            f: position function of time [s] -> [m].
            duration: flight length [s], > 0.
            name: label used in results.
            velocity: optional analytic velocity with the same calling convention.
            acceleration: optional analytic acceleration with the same calling convention.

        Raises:
            InvalidTrajectory: (a ``ValueError``) if ``duration`` is not positive and finite, ``f`` is not
                callable, or ``f`` returns anything but finite 3-vectors on ``[0, duration]``.
        """
        if not callable(f):
            raise InvalidTrajectory(f"f must be callable t -> (x, y, z), got {type(f).__name__}")
        duration = _check_duration(duration)
        pos = _vectorize(f, "f")
        h = FD_STEP

        def fd_vel(t: FloatArray) -> FloatArray:
            return (-pos(t + 2 * h) + 8 * pos(t + h) - 8 * pos(t - h) + pos(t - 2 * h)) / (12 * h)

        def fd_acc(t: FloatArray) -> FloatArray:
            return (-pos(t + 2 * h) + 16 * pos(t + h) - 30 * pos(t) + 16 * pos(t - h) - pos(t - 2 * h)) / (12 * h * h)

        vel = _vectorize(velocity, "velocity") if velocity is not None else fd_vel
        acc = _vectorize(acceleration, "acceleration") if acceleration is not None else fd_acc
        # Probe the whole interval once so a bad function fails here, not mid-flight.
        probe = np.linspace(0.0, float(duration), 33)
        for label, fn in (("f", pos), ("velocity", vel), ("acceleration", acc)):
            val = fn(probe)
            if not np.all(np.isfinite(val)):
                raise InvalidTrajectory(f"{label}(t) returned non-finite values on [0, {duration}]")
        return cls(name, float(duration), pos, vel, acc, description="user function")

    @classmethod
    def from_waypoints(
        cls,
        times: object,
        points: object,
        *,
        name: str = "waypoints",
        bc_type: str = "clamped",
    ) -> Trajectory:
        """A C2 cubic spline through ``points`` (n, 3) at strictly increasing ``times`` (n,).

        Time is shifted so that the trajectory starts at ``t = 0`` (at ``points[0]``) and lasts
        ``times[-1] - times[0]``. ``bc_type="clamped"`` (default) starts and ends at rest, which suits a
        vehicle that starts at rest; ``"natural"`` has zero end accelerations instead. Outside the time
        span the spline is held at its end point (zero velocity and acceleration).

        Raises:
            InvalidTrajectory: (a ``ValueError``) for fewer than 2 points, shapes other than (n,) and
                (n, 3), non-finite values, times that are not strictly increasing, or steps between times so
                short that the spline overflows.
        """
        from scipy.interpolate import CubicSpline

        t = np.asarray(times, dtype=np.float64)
        p = np.asarray(points, dtype=np.float64)
        if t.ndim != 1:
            raise InvalidTrajectory(f"times must be a 1-D sequence, got shape {t.shape}")
        if p.ndim != 2 or p.shape[1] != 3:
            raise InvalidTrajectory(f"points must have shape (n, 3), got {p.shape}")
        if t.shape[0] != p.shape[0]:
            raise InvalidTrajectory(f"times has {t.shape[0]} entries but points has {p.shape[0]} rows")
        if t.shape[0] < 2:
            raise InvalidTrajectory(f"need at least 2 waypoints, got {t.shape[0]}")
        if not np.all(np.isfinite(t)):
            raise InvalidTrajectory(f"times must be finite; bad entries at {np.flatnonzero(~np.isfinite(t)).tolist()}")
        if not np.all(np.isfinite(p)):
            rows = np.flatnonzero(~np.all(np.isfinite(p), axis=1)).tolist()
            raise InvalidTrajectory(f"points must be finite; bad rows {rows}")
        steps = np.diff(t)
        if np.any(steps <= 0):
            k = int(np.flatnonzero(steps <= 0)[0])
            raise InvalidTrajectory(
                f"times must be strictly increasing; times[{k + 1}]={t[k + 1]} <= times[{k}]={t[k]}"
            )
        if bc_type not in ("clamped", "natural", "not-a-knot"):
            raise InvalidTrajectory(f"bc_type must be 'clamped', 'natural' or 'not-a-knot', got {bc_type!r}")
        if bc_type == "not-a-knot" and t.shape[0] < 4:
            raise InvalidTrajectory("bc_type='not-a-knot' needs at least 4 waypoints")
        t0 = t[0]
        T = float(t[-1] - t0)
        try:
            with np.errstate(over="raise", divide="raise", invalid="raise"):
                spline = CubicSpline(t - t0, p, bc_type=bc_type, axis=0)
        except FloatingPointError as e:  # steps so short (e.g. subnormal) that the slopes overflow
            raise InvalidTrajectory(
                f"times too close together for a finite spline (shortest step {float(steps.min())!r} s): {e}"
            ) from None
        d1 = spline.derivative(1)
        d2 = spline.derivative(2)
        end = p[-1].copy()

        def pos(tt: FloatArray) -> FloatArray:
            out = spline(np.clip(tt, 0.0, T))
            out[tt > T] = end
            return np.asarray(out, dtype=np.float64)

        def vel(tt: FloatArray) -> FloatArray:
            out = np.asarray(d1(np.clip(tt, 0.0, T)), dtype=np.float64)
            out[(tt > T) | (tt < 0)] = 0.0
            return out

        def acc(tt: FloatArray) -> FloatArray:
            out = np.asarray(d2(np.clip(tt, 0.0, T)), dtype=np.float64)
            out[(tt > T) | (tt < 0)] = 0.0
            return out

        return cls(name, T, pos, vel, acc, description=f"cubic spline ({bc_type}) through {t.shape[0]} waypoints")


def _vectorize(f: Callable[[float], object] | Callable[[FloatArray], object], label: str) -> VectorFn:
    """Wrap ``f`` so that it maps times (n,) to positions (n, 3), calling it vectorized when it can."""

    def scalar_loop(t: FloatArray) -> FloatArray:
        rows = []
        for ti in t:
            v = np.asarray(f(float(ti)), dtype=np.float64)  # type: ignore[arg-type]
            if v.shape != (3,):
                raise InvalidTrajectory(f"{label}(t) must return 3 values (x, y, z), got shape {v.shape}")
            rows.append(v)
        return np.array(rows, dtype=np.float64).reshape(len(t), 3)

    state = {"vectorized": True}

    def wrapped(t: FloatArray) -> FloatArray:
        if state["vectorized"] and t.shape[0] > 1:
            try:
                v = np.asarray(f(t), dtype=np.float64)  # type: ignore[arg-type]
            except Exception:
                v = None
            if v is not None:
                if v.shape == (t.shape[0], 3):
                    return v
                if v.shape == (3, t.shape[0]):
                    return np.ascontiguousarray(v.T)
            state["vectorized"] = False
        return scalar_loop(t)

    return wrapped


# ------------------------------------------------------------------------------- named trajectories


_REGISTRY: dict[str, Callable[[], Trajectory]] = {}


def register(name: str, factory: Callable[[], Trajectory]) -> None:
    """Add a named trajectory (a zero-argument factory). Re-registering a name is an error."""
    if name in _REGISTRY:
        raise ValueError(f"trajectory {name!r} is already registered")
    _REGISTRY[name] = factory


def names() -> list[str]:
    """Every registered trajectory name."""
    return list(_REGISTRY)


_INSTANCES: dict[str, Trajectory] = {}


def get(name: str | Trajectory) -> Trajectory:
    """The named trajectory (a :class:`Trajectory` is returned as is).

    A registered factory is called once; its (immutable) trajectory is then reused, with its sampled
    references (:meth:`Trajectory.sample_rows`).

    Raises:
        UnknownName: (a ``KeyError``) naming the closest registered name.
    """
    if isinstance(name, Trajectory):
        return name
    if not isinstance(name, str) or name not in _REGISTRY:
        raise unknown_name("trajectory", str(name), names())
    traj = _INSTANCES.get(name)
    if traj is None:
        traj = _INSTANCES[name] = _REGISTRY[name]()
    return traj


#: Number of time points in :func:`describe`.
DESCRIPTOR_POINTS = 16
DESCRIPTOR_SIZE = 4 + 3 * DESCRIPTOR_POINTS + 3


def describe(traj: Trajectory, n_points: int = DESCRIPTOR_POINTS) -> FloatArray:
    """A fixed-size description of a trajectory, for policies that condition on it.

    Layout (length ``4 + 3 n_points + 3``): ``[duration / 100 s, mean speed, max speed, max acceleration]``,
    then the positions at ``n_points`` equally spaced times over ``[0, duration]`` relative to the start
    point (x, y, z interleaved, [m]), then the start point itself [m]. Sampled at 100 Hz for the speed
    statistics. Deterministic: the same trajectory always gives the same vector.
    """
    T = traj.duration
    t = np.linspace(0.0, T, max(2, int(round(T * 100)) + 1))
    _, vel, acc = traj._sample_checked(t)  # a reference that is not finite somewhere fails here, before any flight
    speed = np.linalg.norm(vel, axis=1)
    amag = np.linalg.norm(acc, axis=1)
    start = traj.position(0.0)
    pts = traj.position(np.linspace(0.0, T, n_points)) - start
    head = np.array([T / 100.0, speed.mean(), speed.max(), amag.max()])
    return np.concatenate([head, pts.reshape(-1), start]).astype(np.float64)


__all__ = [
    "DESCRIPTOR_POINTS",
    "DESCRIPTOR_SIZE",
    "FD_STEP",
    "MAX_DURATION",
    "Trajectory",
    "describe",
    "get",
    "names",
    "register",
]
