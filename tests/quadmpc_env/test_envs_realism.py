"""``QuadMPCTune-v0`` under scenarios: the checkers, seeded samplers, and the vector envs."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import quadmpc_env as q
from quadmpc_env.envs import QuadMPCTuneEnv, QuadMPCTuneVectorEnv
from quadmpc_env.errors import InvalidConfig

ENV_ID = "quadmpc_env:QuadMPCTune-v0"
FLIGHT = {"trajectory": "spiral", "duration": 2.0}


def windy_or_noisy(rng: np.random.Generator) -> q.Scenario:
    return q.scenarios.get("windy" if rng.random() < 0.5 else "noisy").with_seed(int(rng.integers(1000)))


SETTINGS = [
    {"scenario": "realistic"},
    {"scenario": q.scenarios.get("gusty").with_seed(3)},
    {"scenario_sampler": ["realistic", "windy", "actuated"]},
    {"scenario_sampler": windy_or_noisy},
]


@pytest.mark.parametrize("kwargs", SETTINGS, ids=["name", "Scenario", "list", "callable"])
def test_gymnasium_and_sb3_check_env_pass_silently(kwargs: dict) -> None:
    sb3 = pytest.importorskip("stable_baselines3.common.env_checker", reason="stable-baselines3 not installed")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(gym.make(ENV_ID, **FLIGHT, **kwargs).unwrapped)
        sb3.check_env(QuadMPCTuneEnv(**FLIGHT, **kwargs), warn=True)


def test_a_scenario_env_flies_the_scenario() -> None:
    env = gym.make(ENV_ID, **FLIGHT, scenario="realistic")
    _, info = env.reset(seed=0)
    assert info["scenario"] == "realistic"
    a = q.encode(q.DEFAULT_PARAMS)
    _, reward, _, _, info = env.step(a)
    assert reward == -q.fly(a, "spiral", duration=2.0, scenario="realistic").fitness
    assert info["scenario"] == "realistic" and "roll_tv" in info


def test_the_sampler_is_seeded_by_reset() -> None:
    a = q.encode(q.DEFAULT_PARAMS)

    def rollout(seed: int) -> list[tuple[str, int, float]]:
        env = gym.make(ENV_ID, **FLIGHT, scenario_sampler=["realistic", "windy", "noisy"])
        env.reset(seed=seed)
        out = []
        for _ in range(4):
            _, r, _, _, info = env.step(a)
            out.append((info["scenario"], info["scenario_seed"], r))
        return out

    first = rollout(5)
    assert first == rollout(5)
    assert first != rollout(6)
    assert len({s for _, s, _ in first}) == 4  # a fresh scenario seed per flight
    for name, seed, r in first:  # each reward is that scenario's flight
        assert r == -q.fly(a, "spiral", duration=2.0, scenario=q.scenarios.get(name).with_seed(seed)).fitness


def test_the_vector_envs_take_a_scenario_and_a_sampler() -> None:
    a = q.encode(q.DEFAULT_PARAMS)
    actions = np.stack([a, np.clip(a + 0.1, -1, 1)])
    single = [-q.fly(r, "spiral", duration=2.0, scenario="windy").fitness for r in actions]
    for mode in ("sync", "vector_entry_point"):
        venv = gym.make_vec(ENV_ID, num_envs=2, vectorization_mode=mode, scenario="windy", **FLIGHT)
        venv.reset(seed=0)
        _, rewards, _, _, infos = venv.step(actions)
        assert np.array_equal(rewards, single), mode
        assert list(infos["scenario"]) == ["windy", "windy"]
        venv.close()
    runs = []
    for _ in range(2):
        venv = QuadMPCTuneVectorEnv(2, scenario_sampler=["realistic", "gusty"], **FLIGHT)
        venv.reset(seed=9)
        runs.append(venv.step(actions)[1])
    assert np.array_equal(runs[0], runs[1])


def test_bad_scenario_arguments() -> None:
    with pytest.raises(InvalidConfig, match="both given"):
        QuadMPCTuneEnv(**FLIGHT, scenario="windy", scenario_sampler=["noisy"])
    with pytest.raises(InvalidConfig, match="ideal plant only"):
        QuadMPCTuneEnv(**FLIGHT, controller="pid_cascade", scenario="windy")
    with pytest.raises(InvalidConfig, match="scenario_sampler"):
        QuadMPCTuneEnv(**FLIGHT, scenario_sampler=[])
    with pytest.raises(KeyError, match="windy"):
        QuadMPCTuneEnv(**FLIGHT, scenario="windyy")
