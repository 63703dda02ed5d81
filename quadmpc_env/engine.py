"""Deprecated: the compiled engine's module is now :mod:`quadmpc_env.numba_engine`.

``import quadmpc_env.engine`` keeps working (with a ``DeprecationWarning``): this module re-exports the new
names (``fly_flight``, ``run_batch`` with the new arguments are in ``numba_engine``) and keeps the old entry
points with their old arguments as thin wrappers over the new engine: :func:`simulate` (one flight, separate
reference and recording arrays), :func:`simulate_serial`, :func:`simulate_parallel` and :func:`run_batch`
(``refs`` as a ``(position, velocity, acceleration)`` tuple, one model for plant and controllers).
"""

from __future__ import annotations

import warnings

import numpy as np

from quadmpc_env import numba_engine
from quadmpc_env._types import FloatArray
from quadmpc_env.closed_loop import control_horizon
from quadmpc_env.numba_engine import fly_flight, map_flights
from quadmpc_env.work import N_PLANT, FlightWork

warnings.warn(
    "quadmpc_env.engine is deprecated; import quadmpc_env.numba_engine (fly_flight, run_batch, map_flights)",
    DeprecationWarning,
    stacklevel=2,
)


def _ref(ref_p: FloatArray, ref_v: FloatArray, ref_a: FloatArray) -> FloatArray:
    return np.ascontiguousarray(np.concatenate([ref_p, ref_v, ref_a], axis=1), dtype=np.float64)


def simulate(
    pv: FloatArray,
    mp: FloatArray,
    ref_p: FloatArray,
    ref_v: FloatArray,
    ref_a: FloatArray,
    cfg: FloatArray,
    record: bool,
    rec_state: FloatArray,
    rec_u: FloatArray,
    rec_att: FloatArray,
    out: FloatArray,
) -> None:
    """The old one-flight entry point (``mp`` for plant and controllers)."""
    pv = np.ascontiguousarray(pv, dtype=np.float64)
    w = FlightWork.allocate(control_horizon(pv))
    # the old recording has the 12 states of DESIGN.md; the plant now also carries its rotor speeds
    state = rec_state
    if record:  # rows the flight does not reach keep what they held
        state = np.full((rec_state.shape[0], N_PLANT), np.nan)
        state[:, : rec_state.shape[1]] = rec_state
    rec = (state, rec_u, rec_att) if record else None
    fly_flight(w.for_flight(pv, cfg, mp, mp, _ref(ref_p, ref_v, ref_a), rec), bool(record), out)
    if record:
        rec_state[:] = state[:, : rec_state.shape[1]]


def run_batch(
    P: FloatArray, mp: FloatArray, refs: tuple[FloatArray, FloatArray, FloatArray], cfg: FloatArray, parallel: bool
) -> FloatArray:
    """The old batch entry point: result rows (n, N_RESULT)."""
    return numba_engine.run_batch(P, mp, mp, _ref(*refs), cfg, parallel)


def simulate_serial(
    P: FloatArray,
    mp: FloatArray,
    ref_p: FloatArray,
    ref_v: FloatArray,
    ref_a: FloatArray,
    cfg: FloatArray,
    out: FloatArray,
) -> None:
    out[:] = run_batch(P, mp, (ref_p, ref_v, ref_a), cfg, False)


def simulate_parallel(
    P: FloatArray,
    mp: FloatArray,
    ref_p: FloatArray,
    ref_v: FloatArray,
    ref_a: FloatArray,
    cfg: FloatArray,
    out: FloatArray,
) -> None:
    out[:] = run_batch(P, mp, (ref_p, ref_v, ref_a), cfg, True)


__all__ = ["fly_flight", "map_flights", "run_batch", "simulate", "simulate_parallel", "simulate_serial"]
