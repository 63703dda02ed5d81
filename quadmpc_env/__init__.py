"""quadmpc_env: the MPC-PID quadrotor stack of the paper, its closed-loop flight, and ``QuadMPCTune-v0``.

``import quadmpc_env`` registers the Gymnasium environment ``QuadMPCTune-v0``.
"""

from __future__ import annotations

from importlib import metadata as _metadata

from quadmpc_env import scenarios
from quadmpc_env._moved import install as _install_moved
from quadmpc_env.config import FlightConfig
from quadmpc_env.envs import QuadMPCTuneEnv, QuadMPCTuneVectorEnv, register_envs
from quadmpc_env.flight import BatchResult, Flight, fly, fly_batch
from quadmpc_env.model import QuadrotorModel
from quadmpc_env.params import DEFAULT_PARAMS, PARAM_NAMES, ControllerParams, decode, encode
from quadmpc_env.scenario import Gust, Scenario, scale_model
from quadmpc_env.trajectories import Trajectory

try:  # one version source: the installed distribution's metadata (pyproject.toml)
    __version__ = _metadata.version("quadmpc")
except _metadata.PackageNotFoundError:  # a source tree that was never installed
    __version__ = "0+unknown"

register_envs()

#: Modules of the first round's flat layout -> where they live now (they still import, with a warning).
MOVED_MODULES: dict[str, str] = {
    "quadmpc_env.suite": "quadmpc_env.trajectories.suite",
    "quadmpc_env.random_trajectories": "quadmpc_env.trajectories.random_smooth",
}
_install_moved(MOVED_MODULES)

__all__ = [
    "DEFAULT_PARAMS",
    "PARAM_NAMES",
    "BatchResult",
    "ControllerParams",
    "Flight",
    "FlightConfig",
    "Gust",
    "QuadMPCTuneEnv",
    "QuadMPCTuneVectorEnv",
    "QuadrotorModel",
    "Scenario",
    "Trajectory",
    "decode",
    "encode",
    "fly",
    "fly_batch",
    "scale_model",
    "scenarios",
]
