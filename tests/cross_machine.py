"""Comparing with data written on another machine.

numpy picks its float64 ``sin``, ``cos``, ``exp`` and ``log`` by CPU: its own AVX-512 kernels where the CPU has
AVX-512, the C library's elsewhere, and the two differ by one ulp for some inputs. The reference trajectories
(``np.sin`` / ``np.cos`` of the time grid) and the decoding of log-scaled parameters (``np.exp`` / ``np.log``) go
through them, so a flight or a decoded parameter can differ in its last digits between an AVX-512 machine (the
ones that wrote this repository's data) and an AVX2-only one. Counts, flags and texts never do.
"""

from __future__ import annotations

from typing import Any

import pytest

from quadmpc_env.bench import numpy_avx512

#: Largest relative difference of a float from data written on a machine with other numpy kernels.
CROSS_MACHINE_REL = 1e-12


def assert_same_numbers(got: dict[str, Any], want: dict[str, Any]) -> None:
    """``got == want`` where numpy runs the data's kernels; elsewhere the same keys, every float within
    :data:`CROSS_MACHINE_REL` relative and everything else equal."""
    if numpy_avx512():  # as on the machines that wrote the data
        assert got == want
        return
    assert got.keys() == want.keys()
    for k, w in want.items():
        g = got[k]
        if isinstance(w, float) and isinstance(g, float):
            assert g == pytest.approx(w, rel=CROSS_MACHINE_REL, abs=0.0), k
        else:
            assert g == w, k
