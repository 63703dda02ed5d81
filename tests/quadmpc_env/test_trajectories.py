from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from quadmpc_env import trajectories as T
from quadmpc_env.errors import InvalidTrajectory, UnknownName


def fd(f, t: np.ndarray, h: float = 1e-5) -> np.ndarray:  # type: ignore[no-untyped-def]
    return (f(t + h) - f(t - h)) / (2 * h)


@pytest.mark.parametrize("name", T.PAPER_TRAJECTORIES)
def test_analytic_derivatives_match_finite_differences(name: str) -> None:
    tr = T.get(name)
    t = np.linspace(0.05, tr.duration - 0.05, 997)
    if name == "composite":  # derivatives jump at the piece boundaries: stay away from them
        t = t[np.min(np.abs(t[:, None] - np.array([22.0, 38.0, 65.0])), axis=1) > 1e-3]
    assert np.allclose(fd(tr.position, t), tr.velocity(t), atol=1e-7)
    assert np.allclose(fd(tr.velocity, t), tr.acceleration(t), atol=1e-7)


def test_paper_equations_and_durations() -> None:
    sp, co, ch = T.get("spiral"), T.get("composite"), T.get("complex_helical")
    assert (sp.duration, co.duration, ch.duration) == (50.0, 80.0, 60.0)
    assert np.allclose(sp.position(2.0), [0.5 * np.cos(1.0), 1.2, 0.5 * np.sin(1.0)])
    assert np.allclose(co.position(30.0), [6.52 - 0.266 * 30, 0.367 * 30 - 7.62, 0.22 * 30 - 0.68])
    assert np.allclose(co.position(70.0), [-6.166, 5.73, 8.7 - 0.066 * 70])
    assert np.allclose(co.position(50.0), [-6 + 1.2 * np.cos(25.0), 6 + 1.2 * np.sin(25.0), 12.5 - 6.25])
    assert np.allclose(ch.position(3.0), [np.cos(1.8) - np.cos(1.5) ** 3, 0.9, np.sin(0.6) - np.sin(1.2) ** 3])
    assert np.allclose(ch.position(0.0), 0.0)


def test_sample_shapes() -> None:
    p, v, a = T.get("spiral").sample(0.01, 100)
    assert p.shape == v.shape == a.shape == (101, 3)
    assert np.allclose(p[50], T.get("spiral").position(0.5))


def test_from_function_finite_difference_accuracy() -> None:
    def f(t: float) -> tuple[float, float, float]:
        return (np.sin(t), np.cos(2 * t), t**3 / 10)

    tr = T.Trajectory.from_function(f, 5.0, name="mine")
    t = np.linspace(0.0, 5.0, 51)
    assert np.allclose(tr.velocity(t), np.stack([np.cos(t), -2 * np.sin(2 * t), 0.3 * t**2], 1), atol=1e-9)
    assert np.allclose(tr.acceleration(t), np.stack([-np.sin(t), -4 * np.cos(2 * t), 0.6 * t], 1), atol=1e-6)
    assert tr.name == "mine" and tr.duration == 5.0


def test_from_function_vectorized_and_given_derivatives() -> None:
    tr = T.Trajectory.from_function(
        lambda t: np.stack([t, 2 * t, 0 * t], axis=-1),
        3.0,
        velocity=lambda t: np.stack([1 + 0 * t, 2 + 0 * t, 0 * t], axis=-1),
    )
    assert np.allclose(tr.velocity(np.array([0.5, 1.0])), [[1, 2, 0], [1, 2, 0]])
    assert np.allclose(tr.acceleration(1.0), 0.0, atol=1e-6)


def test_from_waypoints_is_c2_and_interpolates() -> None:
    times = [0.0, 2.0, 4.0, 7.0]
    pts = [[0, 0, 0], [1, 0, 1], [1, 2, 1.5], [0, 3, 1]]
    tr = T.Trajectory.from_waypoints(times, pts)
    assert np.allclose(tr.position(np.array(times)), pts)
    assert tr.duration == 7.0
    assert np.allclose(tr.velocity(0.0), 0.0) and np.allclose(tr.velocity(7.0), 0.0)  # clamped
    eps = 1e-7
    for knot in (2.0, 4.0):
        for fn in (tr.position, tr.velocity, tr.acceleration):
            assert np.allclose(fn(knot - eps), fn(knot + eps), atol=1e-5)
    assert np.allclose(tr.position(9.0), pts[-1])  # held after the end
    shifted = T.Trajectory.from_waypoints([10.0, 12.0], [[0, 0, 0], [1, 1, 1]])
    assert shifted.duration == 2.0 and np.allclose(shifted.position(0.0), 0.0)


@pytest.mark.parametrize(
    ("times", "points", "match"),
    [
        ([0, 1, 1], [[0, 0, 0]] * 3, "strictly increasing"),
        ([0, 2, 1], [[0, 0, 0]] * 3, "strictly increasing"),
        ([0, 1], [[0, 0, 0], [1, 1, np.nan]], "finite"),
        ([0, np.inf], [[0, 0, 0], [1, 1, 1]], "finite"),
        ([0, 1], [[0, 0], [1, 1]], r"shape \(n, 3\)"),
        ([0, 1, 2], [[0, 0, 0], [1, 1, 1]], "entries but points"),
        ([0], [[0, 0, 0]], "at least 2"),
        ([[0, 1]], [[0, 0, 0], [1, 1, 1]], "1-D"),
        ([0, 2.225073858507203e-309], [[0, 0, 0], [0, 0, 1]], "too close"),  # schemathesis: a 500 from /v1/evaluate
    ],
)
def test_from_waypoints_rejects_bad_input(times: object, points: object, match: str) -> None:
    with pytest.raises(InvalidTrajectory, match=match):
        T.Trajectory.from_waypoints(times, points)
    assert issubclass(InvalidTrajectory, ValueError)


def test_from_function_rejects_bad_input() -> None:
    with pytest.raises(ValueError, match="duration"):
        T.Trajectory.from_function(lambda t: (0, 0, 0), -1.0)
    with pytest.raises(ValueError, match="callable"):
        T.Trajectory.from_function(3.0, 1.0)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="3 values"):
        T.Trajectory.from_function(lambda t: (0.0, 1.0), 1.0)
    with pytest.raises(ValueError, match="non-finite"):
        T.Trajectory.from_function(lambda t: (1.0 / (t - 0.5) if t != 0.5 else np.nan, 0.0, 0.0), 1.0)


def test_unknown_name_suggests_closest() -> None:
    with pytest.raises(UnknownName, match="did you mean 'spiral'"):
        T.get("spirl")


def test_describe_is_fixed_size_and_deterministic() -> None:
    a = T.describe(T.get("composite"))
    b = T.describe(T.get("composite"))
    assert a.shape == (T.DESCRIPTOR_SIZE,) and np.array_equal(a, b)
    assert not np.allclose(a, T.describe(T.get("spiral")))


@pytest.mark.parametrize(
    ("name", "cx", "cz"),
    [("complex_helical_chirp", lambda t: (0.5 * t) ** 3, lambda t: (0.4 * t) ** 3),
     ("complex_helical_chirp_t3", lambda t: 0.5 * t**3, lambda t: 0.4 * t**3)],
)  # fmt: skip
def test_the_chirp_readings_of_eq_40_and_their_derivatives(name: str, cx: Any, cz: Any) -> None:
    c = T.get(name)
    t = np.array([0.0, 1.0, 2.5, 7.0])
    np.testing.assert_allclose(c.position(t)[:, 0], np.cos(0.6 * t) - np.cos(cx(t)), rtol=0, atol=1e-15)
    np.testing.assert_allclose(c.position(t)[:, 2], np.sin(0.2 * t) - np.sin(cz(t)), rtol=0, atol=1e-15)
    h = 1e-6
    for ti in (0.5, 1.5, 3.0):
        fd_v = (c.position(ti + h) - c.position(ti - h)) / (2 * h)
        fd_a = (c.velocity(ti + h) - c.velocity(ti - h)) / (2 * h)
        np.testing.assert_allclose(c.velocity(ti), fd_v, rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(c.acceleration(ti), fd_a, rtol=1e-5, atol=1e-4)
    assert name in T.names() and c.duration == 60.0
    assert not np.allclose(c.position(t), T.get("complex_helical").position(t))  # the readings differ
