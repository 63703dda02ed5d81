"""ParameterSpace: one mapping for both controllers, ranges overridable, and used by every entry point."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import quadmpc_env as q
from quadmpc_env import params as P
from quadmpc_env import pid_cascade as pc
from quadmpc_env.errors import InvalidParameters
from quadmpc_env.space import Bound, ParameterSpace


def test_both_controllers_are_spaces_and_their_parameter_classes_point_back() -> None:
    assert P.ControllerParams.SPACE is P.MPC_PID_SPACE and P.MPC_PID_SPACE.names == P.PARAM_NAMES
    assert pc.CascadeParams.SPACE is pc.CASCADE_SPACE and pc.CASCADE_SPACE.names == pc.CASCADE_PARAM_NAMES
    assert P.MPC_PID_SPACE.integers == ("Nc", "Np") and pc.CASCADE_SPACE.integers == ()
    assert P.bounds_table() == P.MPC_PID_SPACE.table() and pc.cascade_bounds_table() == pc.CASCADE_SPACE.table()


def test_the_module_functions_are_the_space_s_methods() -> None:
    rng = np.random.default_rng(0)
    A = rng.uniform(-1, 1, (50, 28))
    assert np.array_equal(P.decode_array(A), P.MPC_PID_SPACE.decode_array(A))
    assert np.array_equal(pc.decode_cascade_array(A), pc.CASCADE_SPACE.decode_array(A))
    for a in A[:5]:
        assert P.decode(a) == P.MPC_PID_SPACE.decode(a)
        p = P.decode(a)
        assert np.array_equal(P.encode(p), P.MPC_PID_SPACE.encode(p))
        assert P.decode(P.encode(p)).Nc == p.Nc


def test_with_bounds_changes_only_the_named_ranges_and_keeps_nc_below_np() -> None:
    narrow = P.MPC_PID_SPACE.with_bounds(Np=(5, 8), U2B=(0.1, 1.0))
    assert narrow.bound("Np")[1:3] == (5, 8) and narrow.bound("U2B")[1:3] == (0.1, 1.0)
    assert narrow.bound("Qz1") == P.MPC_PID_SPACE.bound("Qz1") and narrow != P.MPC_PID_SPACE
    X = np.random.default_rng(1).uniform(-1, 1, (500, 28))
    V = narrow.decode_array(X)
    np_, nc, u2b = (V[:, P.PARAM_NAMES.index(n)] for n in ("Np", "Nc", "U2B"))
    assert set(np_) == {5, 6, 7, 8} and np.all(nc <= np_) and np.all((0.1 <= u2b) & (u2b <= 1.0))
    assert np.array_equal(V[:, 0], P.decode_array(X)[:, 0])  # untouched rows decode as before
    assert isinstance(narrow.decode(X[0]), P.ControllerParams)
    assert P.MPC_PID_SPACE.with_bounds({}) == P.MPC_PID_SPACE


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ({"Npp": (5, 8)}, "did you mean 'Np'"),
        ({"Np": (8, 5)}, "low < high"),
        ({"Np": (5.5, 8)}, "integer bounds"),
        ({"Rz": (0.0, 1.0)}, "log-scale range needs low > 0"),
        ({"U1B": (10.0, float("inf"))}, "finite"),
        ({"U1B": 10.0}, r"\(low, high\) pair"),
    ],
)
def test_bad_overrides_are_refused_with_the_field_named(override: dict, message: str) -> None:
    with pytest.raises(InvalidParameters, match=message):
        P.MPC_PID_SPACE.with_bounds(override)


def test_a_space_refuses_bad_tables() -> None:
    with pytest.raises(InvalidParameters, match="duplicate"):
        ParameterSpace((Bound("a", 0, 1, "linear", "", ""), Bound("a", 0, 1, "linear", "", "")))
    with pytest.raises(InvalidParameters, match="scale"):
        ParameterSpace((Bound("a", 0, 1, "cubic", "", ""),))
    with pytest.raises(InvalidParameters, match="ordered pair"):
        ParameterSpace((Bound("a", 0, 1, "linear", "", ""),), ordered=(("a", "b"),))


def test_fly_fly_batch_and_the_env_decode_with_the_given_space() -> None:
    narrow = P.MPC_PID_SPACE.with_bounds(Np=(5, 8))
    a = np.ones(28) * 0.3
    f = q.fly(a, "spiral", duration=1.0, space=narrow)
    assert f.params.Np <= 8 and f.params == narrow.decode(a)
    b = q.fly_batch(a[None], "spiral", duration=1.0, space=narrow)
    assert b.fitness[0] == f.fitness != q.fly(a, "spiral", duration=1.0).fitness
    env = gym.make("quadmpc_env:QuadMPCTune-v0", duration=1.0, parameter_bounds={"Np": (5, 8)})
    env.reset(seed=0)
    _, reward, *_, info = env.step(a)
    assert reward == -f.fitness and info["params"]["Np"] == f.params.Np
    venv = gym.make_vec("quadmpc_env:QuadMPCTune-v0", num_envs=2, duration=1.0, parameter_bounds={"Np": (5, 8)})
    venv.reset(seed=0)
    assert np.all(venv.step(np.stack([a, a]))[1] == reward)
    with pytest.raises(InvalidParameters, match="did you mean"):
        gym.make("quadmpc_env:QuadMPCTune-v0", parameter_bounds={"Npx": (1, 2)})


@pytest.mark.parametrize("space", [P.MPC_PID_SPACE, pc.CASCADE_SPACE], ids=["mpc-pid", "cascade"])
def test_physical_rows_are_exactly_physical_of_each_row(space: ParameterSpace) -> None:
    rng = np.random.default_rng(3)
    d = len(space.names)
    A = np.vstack([rng.uniform(-1, 1, (50, d)), np.ones(d), -np.ones(d)])
    rows = space.physical_rows(A)
    for a, row in zip(A, rows, strict=True):
        expected = space.physical(a)
        assert row == [expected[n] for n in space.names]
        assert [type(v) for v in row] == [type(expected[n]) for n in space.names]  # integers stay int
    assert space.physical_rows(np.empty((0, d))) == []
