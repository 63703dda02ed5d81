"""Scenarios in flights: the ideal flight kept bit for bit, determinism, batches, both engines, and each effect's
physics checked against the equations it enters (eq. (6) in moving air, eq. (7) through lagged, bounded rotors,
the measurement model)."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

import quadmpc_env as q
from quadmpc_env import numba_engine
from quadmpc_env.disturbances import realize
from quadmpc_env.errors import InvalidConfig, UnknownName
from quadmpc_env.scenario import Scenario, scale_model
from quadmpc_env.trajectories import PAPER_TRAJECTORIES

TABLE1 = q.QuadrotorModel()
SCENARIO_KEYS = ("scenario", "scenario_seed")


def same_flight(a: q.Flight, b: q.Flight) -> bool:
    """Bit-identical time series and metrics (the scenario's own name and seed aside)."""
    ma = {k: v for k, v in a.metrics.items() if k not in SCENARIO_KEYS}
    mb = {k: v for k, v in b.metrics.items() if k not in SCENARIO_KEYS}
    return (
        ma == mb
        and np.array_equal(a.state, b.state)
        and np.array_equal(a.inputs, b.inputs, equal_nan=True)
        and np.array_equal(a.applied_inputs, b.applied_inputs, equal_nan=True)
    )


# -- the ideal flight ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("engine", ["numba", "osqp"])
@pytest.mark.parametrize("name", PAPER_TRAJECTORIES)
def test_nominal_is_bit_identical_to_no_scenario(name: str, engine: str) -> None:
    duration = 8.0 if engine == "numba" else 2.0
    base = q.fly(q.DEFAULT_PARAMS, name, duration=duration, engine=engine)
    for scenario in ("nominal", Scenario(), Scenario(seed=7).to_dict(), q.scenarios.get("nominal")):
        assert same_flight(base, q.fly(q.DEFAULT_PARAMS, name, duration=duration, engine=engine, scenario=scenario))
    assert base.metrics["scenario"] == "nominal" and base.scenario is None


def test_zero_effects_recover_the_ideal_flight_exactly() -> None:
    """A plant given explicitly with factors 1, zero noise without delay, zero wind: the ideal flight, bit for bit
    (these take the scenario's path, whose every effect then adds exactly nothing)."""
    base = q.fly(q.DEFAULT_PARAMS, "spiral", duration=6.0)
    for s in (
        Scenario(plant=scale_model(TABLE1, mass=1.0, inertia=1.0, thrust=1.0, drag=1.0, damping=1.0)),
        Scenario(plant=TABLE1, sensor_noise=(0.0, 0.0, 0.0, 0.0), wind=(0.0, 0.0, 0.0), seed=3),
    ):
        assert not s.is_nominal
        assert same_flight(base, q.fly(q.DEFAULT_PARAMS, "spiral", duration=6.0, scenario=s))


# -- determinism, batches, engines -----------------------------------------------------------------------------


def test_realistic_flights_are_deterministic_per_seed_and_differ_across_seeds() -> None:
    s = q.scenarios.get("realistic")
    a = q.fly(q.DEFAULT_PARAMS, "composite", duration=4.0, scenario=s.with_seed(3))
    b = q.fly(q.DEFAULT_PARAMS, "composite", duration=4.0, scenario=s.with_seed(3))
    c = q.fly(q.DEFAULT_PARAMS, "composite", duration=4.0, scenario=s.with_seed(4))
    assert same_flight(a, b)
    assert a.fitness != c.fitness and not np.array_equal(a.state, c.state)
    assert a.metrics["scenario"] == "realistic" and a.metrics["scenario_seed"] == 3


def test_a_batch_row_is_the_flight_flown_alone_serial_or_threaded(monkeypatch: pytest.MonkeyPatch) -> None:
    rng = np.random.default_rng(5)
    A = np.clip(q.encode(q.DEFAULT_PARAMS) + rng.normal(0, 0.15, (6, 28)), -1, 1)
    realistic = q.scenarios.get("realistic")
    per_row = [realistic.with_seed(1), realistic.with_seed(2), "nominal", "windy", None, {"motor_tau": 0.03}]
    serial = q.fly_batch(A, "spiral", duration=3.0, parallel=False, scenario=per_row)
    monkeypatch.setattr(numba_engine, "_n_threads", lambda: 3)
    threaded = q.fly_batch(A, "spiral", duration=3.0, parallel=True, scenario=per_row)
    assert np.array_equal(serial.rows, threaded.rows)
    for i, s in enumerate(per_row):
        alone = q.fly(A[i], "spiral", duration=3.0, scenario=s)
        assert alone.metrics == serial.metrics(i), i
    one = q.fly_batch(A[:2], "spiral", duration=3.0, scenario="gusty")
    assert [one.metrics(i)["scenario"] for i in range(2)] == ["gusty", "gusty"]
    assert one.metrics(0)["fitness"] == q.fly(A[0], "spiral", duration=3.0, scenario="gusty").fitness


def test_a_scenario_sequence_must_have_one_per_row() -> None:
    A = np.zeros((3, 28))
    with pytest.raises(InvalidConfig, match=r"scenario: a sequence of 2 scenarios for 3 rows"):
        q.fly_batch(A, "spiral", duration=1.0, scenario=["windy", "noisy"])
    with pytest.raises(UnknownName, match="windy"):
        q.fly(q.DEFAULT_PARAMS, "spiral", duration=1.0, scenario="windyy")
    with pytest.raises(InvalidConfig, match="motor_tau"):
        q.fly(q.DEFAULT_PARAMS, "spiral", duration=1.0, scenario={"motor_tau": -1.0})
    with pytest.raises(InvalidConfig, match="scenario"):
        q.fly(q.DEFAULT_PARAMS, "spiral", duration=1.0, scenario=3.5)  # type: ignore[arg-type]


@pytest.mark.parametrize("scenario", ["realistic", "actuated", "noisy"])
def test_engines_agree_under_a_scenario(scenario: str, capfd: pytest.CaptureFixture[str]) -> None:
    """The tolerance of the nominal cross-engine tests (test_engines.py): inputs to 1e-6, fitness to 1e-6."""
    rng = np.random.default_rng(11)
    for i, traj in enumerate(PAPER_TRAJECTORIES):
        v = (
            q.encode(q.DEFAULT_PARAMS)
            if i == 0
            else np.clip(q.encode(q.DEFAULT_PARAMS) + rng.normal(0, 0.1, 28), -1, 1)
        )
        s = q.scenarios.get(scenario).with_seed(i)
        a = q.fly(v, traj, duration=3.0, scenario=s)
        b = q.fly(v, traj, duration=3.0, scenario=s, engine="osqp")
        assert a.crashed == b.crashed
        assert np.abs(a.inputs - b.inputs).max() <= 1e-6, (traj, np.abs(a.inputs - b.inputs).max())
        assert a.fitness == pytest.approx(b.fitness, rel=1e-6)
        assert a.metrics["roll_tv"] == pytest.approx(b.metrics["roll_tv"], rel=1e-6)
    capfd.readouterr()


# -- the physics of each effect --------------------------------------------------------------------------------


def test_constant_wind_in_hover_tilts_until_the_drag_is_balanced() -> None:
    """Eq. (6) at rest in air moving at w: 0 = U1 (cos phi sin theta) - K_x (0 - w_x) and likewise in y (psi = 0),
    and U1 cos phi cos theta = m g - K_z w_z; so tan(theta) = -K_x w_x / (m g) with a horizontal wind along x."""
    for wind in ((3.0, 0.0, 0.0), (3.0, 2.0, 1.0)):
        f = q.fly(q.DEFAULT_PARAMS, "hover", duration=20.0, scenario=Scenario(wind=wind))
        s, u1 = f.state[-1], f.applied_inputs[-2, 0]
        phi, theta = s[3], s[4]
        assert np.abs(s[6:9]).max() < 1e-6  # at rest
        assert u1 * math.cos(phi) * math.sin(theta) == pytest.approx(-TABLE1.Kx * wind[0], rel=1e-6)
        assert -u1 * math.sin(phi) == pytest.approx(-TABLE1.Ky * wind[1], abs=1e-8, rel=1e-6)
        assert u1 * math.cos(phi) * math.cos(theta) == pytest.approx(TABLE1.m * TABLE1.g - TABLE1.Kz * wind[2])
    f = q.fly(q.DEFAULT_PARAMS, "hover", duration=20.0, scenario=Scenario(wind=(3.0, 0.0, 0.0)))
    assert math.tan(f.state[-1, 4]) == pytest.approx(-TABLE1.Kx * 3.0 / (TABLE1.m * TABLE1.g), rel=1e-6)


def test_rotor_speeds_follow_their_commands_with_the_first_order_lag() -> None:
    """Over a period with the command c held (one RK4 step per period), Omega(t + dt) = c + (Omega(t) - c)
    exp(-dt / tau) exactly, c being eq. (7) inverted for the commanded U with the model's coefficients."""
    tau = 0.02
    f = q.fly(q.DEFAULT_PARAMS, "spiral", duration=3.0, scenario=Scenario(motor_tau=tau))
    om = f.rotor_speeds
    hover = math.sqrt(TABLE1.m * TABLE1.g / (4 * TABLE1.b))
    assert np.allclose(om[0], hover, rtol=1e-15)
    e = math.exp(-f.config.dt / tau)
    for k in range(0, len(om) - 1, 17):
        c = TABLE1.rotor_speeds(f.inputs[k])
        assert np.allclose(om[k + 1], c + (om[k] - c) * e, rtol=1e-12), k
    # the plant gets eq. (7) of its rotor speeds: not the commanded torques
    b, lb, d = TABLE1.b, TABLE1.l * TABLE1.b, TABLE1.d
    s = om**2
    eq7 = np.stack(
        [b * s.sum(1), lb * (s[:, 3] - s[:, 1]), lb * (s[:, 2] - s[:, 0]), d * (s[:, 0] - s[:, 1] + s[:, 2] - s[:, 3])],
        1,
    )
    assert np.allclose(f.applied_inputs[:-1], eq7[1:], rtol=1e-12, atol=1e-15)
    assert np.abs(f.applied_inputs[:-1, 1:] - f.inputs[:-1, 1:]).max() > 1e-4


def test_a_vanishing_motor_lag_approaches_the_ideal_flight() -> None:
    """On a flight whose commands the rotors can realize (every squared speed of eq. (7) inverted > 0: the take-off
    and hold of ``hover``; the paper's trajectories ask for more torque than the rotors give in a few early
    periods, which the mixer clips)."""
    ideal = q.fly(q.DEFAULT_PARAMS, "hover", duration=5.0)
    gaps = []
    for tau in (0.02, 0.005, 1e-3, 1e-5, 1e-7):
        f = q.fly(q.DEFAULT_PARAMS, "hover", duration=5.0, scenario=Scenario(motor_tau=tau))
        gaps.append(np.abs(f.state - ideal.state).max())
    assert all(a > b for a, b in itertools.pairwise(gaps)), gaps
    assert gaps[-1] < 1e-7  # the mean input over a step differs from the command by O(tau / dt)
    # tau = 0 through the rotors (the same mixer both ways): the ideal flight up to the eq. (7) round trip
    f = q.fly(q.DEFAULT_PARAMS, "hover", duration=5.0, scenario=Scenario(rotor_speed_max=1e6))
    assert np.abs(f.state - ideal.state).max() < 1e-12


def test_the_lagged_plant_converges_in_the_plant_step() -> None:
    """Rotor lag, wind and a thrust mismatch together, with finer plant steps (``substeps``): the state converges
    at second order (the step-mean inputs are exact for the rotors, the body sees them held over each step)."""
    s = Scenario(wind=(3.0, 1.0, 0.0), motor_tau=0.02, rotor_speed_max=300.0, plant=scale_model(TABLE1, thrust=0.95))
    runs = [q.fly(q.DEFAULT_PARAMS, "hover", duration=5.0, scenario=s, substeps=n).state for n in (1, 2, 4, 16)]
    e1, e2, e4 = (np.abs(r - runs[-1]).max() for r in runs[:3])
    assert 3.0 < e1 / e2 < 5.0 and 3.0 < e2 / e4 < 5.0, (e1, e2, e4)


def test_the_rotor_speed_bound_limits_the_thrust() -> None:
    """With Omega <= Omega_max the four rotors give at most U1 = 4 b Omega_max^2, whatever is commanded."""
    om_max = 218.0  # hover at 212.7 rad/s: 5 % thrust margin, less than the spiral's climb asks
    f = q.fly(q.DEFAULT_PARAMS, "spiral", duration=5.0, scenario=Scenario(rotor_speed_max=om_max))
    cap = 4 * TABLE1.b * om_max**2
    assert f.rotor_speeds.max() <= om_max
    assert f.applied_inputs[:-1, 0].max() <= cap * (1 + 1e-12)
    assert f.applied_inputs[:-1, 0].max() == pytest.approx(cap, rel=1e-9)  # reached: the bound binds
    assert f.inputs[:-1, 0].max() > cap * 1.01  # the MPC asked for more


def test_a_thrust_mismatch_scales_the_applied_thrust() -> None:
    """Ideal motors whose true thrust coefficient is 0.95 b: the mixer's speeds give 0.95 of the commanded U1."""
    s = Scenario(plant=scale_model(TABLE1, thrust=0.95))
    f = q.fly(q.DEFAULT_PARAMS, "hover", duration=4.0, scenario=s)  # realizable commands (see above)
    assert np.allclose(f.applied_inputs[:-1, 0], 0.95 * f.inputs[:-1, 0], rtol=1e-12)
    assert np.allclose(f.applied_inputs[:-1, 1:3], 0.95 * f.inputs[:-1, 1:3], rtol=1e-9, atol=1e-15)
    mass = q.fly(q.DEFAULT_PARAMS, "spiral", duration=4.0, scenario=Scenario(plant=scale_model(TABLE1, mass=1.2)))
    assert np.array_equal(mass.applied_inputs[:-1], mass.inputs[:-1])  # the mixer is exact: U applied as asked
    assert mass.fitness > q.fly(q.DEFAULT_PARAMS, "spiral", duration=4.0).fitness


def test_the_controllers_see_the_noisy_delayed_measurement_and_the_fitness_the_truth() -> None:
    noise = (0.02, 0.05, 0.01, 0.015)
    s = Scenario(sensor_noise=noise, delay_steps=2, seed=4)
    f = q.fly(q.DEFAULT_PARAMS, "spiral", duration=4.0, scenario=s)
    n_steps = len(f.t) - 1
    r = realize(s, f.config.dt, n_steps, 1)
    x = f.state
    for k in range(n_steps):
        j = max(k - 2, 0)
        assert np.array_equal(f.measured[k], x[j] + r.noise[j]), k
    sd = (f.measured[2:-1] - x[:-3]).std(0)
    want = np.array([noise[0]] * 3 + [noise[2]] * 3 + [noise[1]] * 3 + [noise[3]] * 3)
    assert np.allclose(sd, want, rtol=0.15)
    err = np.linalg.norm(x[1:, :3] - f.reference[1:], axis=1)
    assert f.fitness == pytest.approx(err.sum(), rel=1e-12)  # eq. (35) on the true positions
    late = q.fly(q.DEFAULT_PARAMS, "spiral", duration=4.0, scenario=Scenario(delay_steps=1))
    assert np.array_equal(late.measured[1:-1], late.state[:-2]) and np.array_equal(late.measured[0], late.state[0])


# -- the effort metrics ----------------------------------------------------------------------------------------


@pytest.mark.parametrize("scenario", [None, "realistic"])
def test_effort_metrics_follow_their_definitions(scenario: str | None) -> None:
    f = q.fly(q.DEFAULT_PARAMS, "spiral", duration=5.0, scenario=scenario)
    m, T = f.metrics, f.metrics["steps"] * f.config.dt
    for i, name in enumerate(("roll_tv", "pitch_tv", "yaw_tv")):
        assert m[name] == pytest.approx(np.abs(np.diff(f.state[:, 3 + i])).sum() / T, rel=1e-9, abs=1e-15)
    ua = np.vstack([np.zeros(4), f.applied_inputs[:-1]])
    assert m["torque_tv"] == pytest.approx(np.abs(np.diff(ua[:, 1:], axis=0)).sum() / T, rel=1e-9)
    rate = np.diff(f.rotor_speeds, axis=0) / f.config.dt
    assert m["rotor_rate_rms"] == pytest.approx(math.sqrt(np.mean(rate**2)), rel=1e-9)
    assert all(
        math.isfinite(m[k]) and m[k] >= 0 for k in ("roll_tv", "pitch_tv", "yaw_tv", "torque_tv", "rotor_rate_rms")
    )


def test_engines_agree_under_realistic_on_the_nominal_test_set(capfd: pytest.CaptureFixture[str]) -> None:
    """test_engines.py's protocol under ``realistic`` (a scenario seed per flight): every flight the same
    divergence verdict; the well-conditioned ones (a 1e-9 m nudge of the start moves the inputs < 1e-6) inputs to
    1e-6 and fitness to 1e-6 relative. Measured: 36 flights, 16 diverged, 10 well-conditioned, max |dU| 2e-10."""
    rng = np.random.default_rng(0)
    base = q.encode(q.DEFAULT_PARAMS)
    realistic = q.scenarios.get("realistic")
    tracked = 0
    for i in range(36):
        v = np.clip(base + rng.normal(0, 0.35 if i < 24 else 0.1, 28), -1, 1)
        traj, s = PAPER_TRAJECTORIES[i % 3], realistic.with_seed(i)
        a = q.fly(v, traj, duration=6.0, scenario=s)
        b = q.fly(v, traj, duration=6.0, scenario=s, engine="osqp")
        assert a.crashed == b.crashed, i
        if a.crashed:
            continue
        nudged = q.fly(v, traj, duration=6.0, scenario=s, start_position=(1e-9, -1e-9, 1e-9))
        if np.abs(a.inputs - nudged.inputs).max() > 1e-6:
            continue
        tracked += 1
        assert np.abs(a.inputs - b.inputs).max() <= 1e-6, i
        assert a.fitness == pytest.approx(b.fitness, rel=1e-6)
    capfd.readouterr()
    assert tracked >= 5
