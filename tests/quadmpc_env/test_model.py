from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from quadmpc_env.errors import InvalidConfig
from quadmpc_env.model import QuadrotorModel


def forward_eq7(model: QuadrotorModel, om: np.ndarray) -> np.ndarray:
    """Eq. (7) with DESIGN's corrected U3, written independently of the model code."""
    s = om**2
    return np.array(
        [
            model.b * s.sum(),
            model.l * model.b * (-s[1] + s[3]),
            model.l * model.b * (-s[0] + s[2]),
            model.d * (s[0] - s[1] + s[2] - s[3]),
        ]
    )


def test_hover_is_an_equilibrium() -> None:
    m = QuadrotorModel()
    d = m.derivatives(np.zeros(12), np.array([m.m * m.g, 0, 0, 0]))
    assert np.allclose(d, 0.0, atol=1e-15)


def test_table1_defaults() -> None:
    m = QuadrotorModel()
    assert (m.l, m.m, m.Ix, m.Iy, m.Iz) == (0.24, 1.0, 8e-3, 8e-3, 14.2e-3)
    assert (m.Jr, m.b, m.d, m.g) == (1.08e-6, 54.2e-6, 1.1e-6, 9.81)
    assert (m.Kx, m.Ky, m.Kz, m.Kphi, m.Ktheta, m.Kpsi) == (0.048, 0.11, 0.046, 0.03, 0.03, 0.01)


def test_torques_enter_without_extra_arm_length() -> None:
    # DESIGN correction 1: Ix phidd = U2 (not l U2) at zero rates
    m = QuadrotorModel()
    U = np.array([m.m * m.g, 0.01, -0.02, 0.003])
    d = m.derivatives(np.zeros(12), U)
    assert d[9] == pytest.approx(0.01 / m.Ix, rel=1e-12)
    assert d[10] == pytest.approx(-0.02 / m.Iy, rel=1e-12)
    assert d[11] == pytest.approx(0.003 / m.Iz, rel=1e-12)


def test_rotor_speed_inversion_round_trips_with_signed_pitch_torque(rng: np.random.Generator) -> None:
    m = QuadrotorModel()
    for _ in range(50):
        om = rng.uniform(150, 300, 4)
        U = forward_eq7(m, om)
        assert np.allclose(m.rotor_speeds(U), om, rtol=1e-10)
    # both pitch torque signs are reachable (DESIGN correction 2)
    assert forward_eq7(m, np.array([250.0, 200, 200, 200]))[2] < 0
    assert forward_eq7(m, np.array([200.0, 200, 250, 200]))[2] > 0


def test_translational_dynamics_follow_rotation_matrix() -> None:
    m = QuadrotorModel()
    s = np.zeros(12)
    s[3:6] = [0.1, 0.2, 0.3]
    phi, th, psi = s[3:6]
    U = np.array([12.0, 0, 0, 0])
    d = m.derivatives(s, U)
    Rt3 = np.array(
        [
            np.cos(phi) * np.sin(th) * np.cos(psi) + np.sin(phi) * np.sin(psi),
            np.cos(phi) * np.sin(th) * np.sin(psi) - np.sin(phi) * np.cos(psi),
            np.cos(phi) * np.cos(th),
        ]
    )
    assert np.allclose(d[6:9], (Rt3 * 12.0 - [0, 0, m.m * m.g]) / m.m, rtol=1e-12)


@pytest.mark.parametrize("substeps", [1, 4])
def test_rk4_matches_solve_ivp(substeps: int, rng: np.random.Generator) -> None:
    m = QuadrotorModel()
    s0 = np.concatenate([rng.normal(0, 1, 3), rng.normal(0, 0.2, 3), rng.normal(0, 0.5, 3), rng.normal(0, 0.5, 3)])
    U = np.array([10.5, 0.02, -0.01, 0.005])
    dt = 0.01
    s = s0.copy()
    for _ in range(100):  # 1 s
        s = m.step(s, U, dt, substeps)
    ref = solve_ivp(lambda t, y: m.derivatives(y, U), (0, 1.0), s0, method="DOP853", rtol=1e-12, atol=1e-12)
    err = np.abs(s - ref.y[:, -1]).max()
    assert err < (1e-6 if substeps == 1 else 1e-8)


def test_rk4_is_fourth_order() -> None:
    m = QuadrotorModel()
    s0 = np.zeros(12)
    s0[3:6] = [0.3, -0.2, 0.1]
    s0[9:12] = [1.0, -0.5, 0.3]
    U = np.array([11.0, 0.05, -0.03, 0.01])
    ref = solve_ivp(lambda t, y: m.derivatives(y, U), (0, 0.5), s0, method="DOP853", rtol=1e-13, atol=1e-13).y[:, -1]
    errs = []
    for n in (10, 20):
        s = s0.copy()
        for _ in range(n):
            s = m.step(s, U, 0.5 / n)
        errs.append(np.abs(s - ref).max())
    assert 12 < errs[0] / errs[1] < 20  # 2^4 = 16


@pytest.mark.parametrize("substeps", [1, 3])
def test_rk4_step_is_the_classic_scheme_on_eq6_bit_for_bit(substeps: int, rng: np.random.Generator) -> None:
    """The compiled RK4 (whose first stage takes the sines and cosines its caller computed) against the textbook
    scheme on ``derivatives``, written here in the same operation order: equal to the last bit, with more than one
    substep too (the later substeps' first stages compute their own)."""
    m = QuadrotorModel()
    for _ in range(20):
        s0 = np.concatenate([rng.normal(0, 1, 3), rng.normal(0, 0.3, 3), rng.normal(0, 0.5, 3), rng.normal(0, 1, 3)])
        U = np.array([10.0, 0.0, 0.0, 0.0]) + rng.normal(0, [1.0, 0.05, 0.05, 0.01])
        dt = 0.01
        h = dt / substeps
        s = s0.copy()
        for _ in range(substeps):
            k1 = m.derivatives(s, U)
            k2 = m.derivatives(s + 0.5 * h * k1, U)
            k3 = m.derivatives(s + 0.5 * h * k2, U)
            k4 = m.derivatives(s + h * k3, U)
            s = s + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        assert np.array_equal(m.step(s0, U, dt, substeps), s)


def test_bad_shapes_and_values_raise() -> None:
    m = QuadrotorModel()
    with pytest.raises(ValueError, match=r"state must have shape \(12,\)"):
        m.derivatives(np.zeros(11), np.zeros(4))
    with pytest.raises(ValueError, match=r"U must have shape \(4,\)"):
        m.derivatives(np.zeros(12), np.zeros(3))
    with pytest.raises(InvalidConfig, match="m=-1.0"):
        QuadrotorModel(m=-1.0)
    with pytest.raises(InvalidConfig, match="Ix=nan"):
        QuadrotorModel(Ix=float("nan"))
