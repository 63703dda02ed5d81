"""``QuadMPCTune-v0``: one episode is one closed-loop flight; the action is the 28-parameter vector.

See :class:`QuadMPCTuneEnv` for the Gymnasium-style description and :class:`QuadMPCTuneVectorEnv` for the
vectorized version, which flies a whole batch in one compiled ``fly_batch`` call.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, cast

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv

from quadmpc_env._types import FloatArray
from quadmpc_env.config import FlightConfig
from quadmpc_env.errors import InvalidConfig, InvalidParameters, InvalidTrajectory, ResetNeeded, unknown_name
from quadmpc_env.flight import BatchResult, Flight, ScenarioLike, fly, fly_batch, resolve_scenario
from quadmpc_env.params import BOUNDS, MPC_PID_SPACE, N_PARAMS, PARAM_NAMES
from quadmpc_env.scenario import Scenario
from quadmpc_env.scenarios import ScenarioSampler, sampler
from quadmpc_env.space import ParameterSpace, as_real_array
from quadmpc_env.trajectories import DESCRIPTOR_SIZE, Trajectory, describe, get

TrajectorySampler = Callable[[np.random.Generator], Trajectory]

#: Observation bound: descriptors are clipped to [-OBS_LIMIT, OBS_LIMIT] (positions in m, speeds in m/s).
OBS_LIMIT = 1e4


class ActionBox(spaces.Box):
    """``Box(-1, 1, shape, float32)`` that also contains float64 arrays inside the bounds.

    float32 is the declared dtype (what stable-baselines3 and both env checkers expect). The env flies a float64
    action at full precision, so ``quadmpc_env.encode(params)`` (float64, ``decode(encode(p)) == p``) is a
    member too: ``env.action_space.contains(encode(DEFAULT_PARAMS))`` is True. Gymnasium's ``Box.contains``
    refuses float64 for a float32 box (``np.can_cast``), whatever the values.
    """

    def contains(self, x: Any) -> bool:
        if isinstance(x, np.ndarray) and x.dtype == np.float64 and x.shape == self.shape:
            return bool(np.all(np.isfinite(x)) and np.all(x >= self.low) and np.all(x <= self.high))
        return bool(super().contains(x))


def _space(ctl: Controller, bounds: Mapping[str, Any] | None) -> ParameterSpace:
    if bounds is None:
        return ctl.space
    if not isinstance(bounds, Mapping):
        raise InvalidConfig(f"parameter_bounds={bounds!r} (expected a mapping name -> (low, high))")
    return ctl.space.with_bounds(bounds)


#: ``render_mode`` values of the single env.
RENDER_MODES: tuple[str, ...] = ("human", "rgb_array")


def _check_render_mode(mode: object) -> str | None:
    if mode is None or mode == "rgb_array":
        return mode
    if mode == "human":
        if not _can_show():
            import logging

            logging.getLogger("quadmpc_env").warning(
                "render_mode='human': matplotlib's backend cannot open a window here, so nothing will be shown; "
                "use render_mode='rgb_array' for frames"
            )
        return "human"
    raise InvalidConfig(f"render_mode={mode!r} (expected None, 'rgb_array' or 'human')")


def _can_show() -> bool:
    """Whether matplotlib can open a window (an interactive backend, not Agg and friends)."""
    import matplotlib

    return matplotlib.get_backend().lower() not in ("agg", "pdf", "ps", "svg", "cairo", "template")


def _check_flights_per_episode(value: object) -> int | None:
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or int(value) < 1:
        raise InvalidConfig(f"flights_per_episode={value!r} (expected None, never ending, or an integer >= 1)")
    return int(value)


def _check_record(value: object) -> bool:
    if not isinstance(value, (bool, np.bool_)):
        raise InvalidConfig(f"record={value!r} (expected True or False)")
    return bool(value)


def _resolve_trajectory(trajectory: object, config: FlightConfig) -> Trajectory:
    """A name, a Trajectory, or a position function of time (with ``duration=`` given)."""
    if isinstance(trajectory, (str, Trajectory)):
        return get(trajectory)
    if callable(trajectory):
        if config.duration is None:
            raise InvalidConfig(
                "trajectory=<function>: pass duration=SECONDS too (the function's length), or build a "
                "quadmpc_env.Trajectory with Trajectory.from_function(f, duration) or from_waypoints(times, points)"
            )
        name = getattr(trajectory, "__name__", "custom")
        return Trajectory.from_function(trajectory, float(config.duration), name=str(name))
    raise InvalidConfig(
        f"trajectory={trajectory!r} (expected a registered name, a quadmpc_env.Trajectory, or a function "
        "t -> (x, y, z) with duration=...)"
    )


def _resolve_sampler(sampler: object) -> TrajectorySampler | None:
    if sampler is None:
        return None
    if isinstance(sampler, str):
        from quadmpc_env.trajectories.random_smooth import get_sampler

        return get_sampler(sampler)
    if not callable(sampler):
        raise InvalidConfig(
            f"trajectory_sampler={sampler!r} (expected a callable rng -> Trajectory, or a registered sampler name "
            "such as 'random_smooth')"
        )
    return cast(TrajectorySampler, sampler)


@dataclass(frozen=True)
class Controller:
    """A control stack the environment can fly: its parameter names, bounds and flight functions."""

    space: ParameterSpace
    fly: Callable[..., Flight]
    fly_batch: Callable[..., BatchResult]

    @property
    def names(self) -> tuple[str, ...]:
        return self.space.names


def _check_scenario(
    controller: str, scenario: ScenarioLike, scenario_sampler: object
) -> tuple[Scenario | None, ScenarioSampler | None]:
    """``scenario=`` and ``scenario_sampler=`` of the envs, resolved (at most one of them; MPC-PID flights only)."""
    scn = resolve_scenario(scenario)
    draw = sampler(scenario_sampler)
    if scn is not None and draw is not None:
        raise InvalidConfig("scenario= and scenario_sampler= were both given (expected one of them)")
    if (scn is not None or draw is not None) and controller != "mpc_pid":
        raise InvalidConfig(f"controller={controller!r} flies the ideal plant only (scenarios need 'mpc_pid')")
    return scn, draw


def _controllers() -> dict[str, Controller]:
    from quadmpc_env import pid_cascade as pc

    return {
        "mpc_pid": Controller(MPC_PID_SPACE, fly, fly_batch),
        "pid_cascade": Controller(pc.CASCADE_SPACE, pc.fly_cascade, pc.fly_cascade_batch),
    }


#: ``controller=`` values: the paper's MPC-PID stack, or the PID-PID cascade of section 5.1.
CONTROLLERS: tuple[str, ...] = ("mpc_pid", "pid_cascade")


def get_controller(name: str) -> Controller:
    if name not in CONTROLLERS:
        raise InvalidConfig(str(unknown_name("controller", str(name), CONTROLLERS)))
    return _controllers()[name]


def action_table_markdown(space: ParameterSpace = MPC_PID_SPACE) -> str:
    """The action table as Markdown (the docs include it; a test keeps them equal): index, name, range, scale, unit,
    and why the range is what it is."""
    rows = ["| idx | name | low | high | scale | unit | range chosen because |", "|---:|---|---:|---:|---|---|---|"]
    for i, b in enumerate(space.bounds):
        rows.append(f"| {i} | `{b.name}` | {b.low:.4g} | {b.high:.4g} | {b.scale} | {b.unit} | {b.why} |")
    return "\n".join(rows)


def _action_table() -> str:
    rows = [
        "    ====  ==========  ==========  ==========  ======  ==========",
        "    idx   name        low         high        scale   unit",
        "    ====  ==========  ==========  ==========  ======  ==========",
    ]
    for i, b in enumerate(BOUNDS):
        rows.append(f"    {i:<4}  {b.name:<10}  {b.low:<10.4g}  {b.high:<10.4g}  {b.scale:<6}  {b.unit}")
    rows.append(rows[0])
    return "\n".join(rows)


class QuadMPCTuneEnv(gym.Env[FloatArray, FloatArray]):
    __doc__ = f"""Tune the MPC-PID quadrotor stack: one step is one closed-loop flight.

    ## Description
    The paper's control stack (error-state MPC for position, eqs. (11)-(22); three PIDs for attitude,
    eqs. (25)-(26); input saturation) flies the quadrotor of eq. (6) along a reference trajectory. The
    agent chooses the 28 controller parameters; the flight's tracking error (eq. (35)) is the cost.

    ## Action Space
    ``Box(-1, 1, (28,), float32)``: the normalized parameters, decoded by ``quadmpc_env.params.decode``
    (log scale for weights and gains, integer bins for Nc and Np, ``Nc <= Np`` enforced). Physical ranges:

{_action_table()}

    Finite actions outside [-1, 1] are clipped (reported in ``info["clipped"]``); NaN/inf raise
    ``ValueError`` naming the parameters.

    ## Observation Space
    ``Box(-1e4, 1e4, ({DESCRIPTOR_SIZE},), float32)``: a fixed description of the reference trajectory
    (``quadmpc_env.trajectories.describe``): duration/100 s, mean speed, max speed, max acceleration, 16
    positions relative to the start, the start point; clipped to +-1e4. Identical for the same trajectory.

    ## Rewards
    ``-fitness``: minus eq. (35), the sum of distances between reference and actual position over the
    sampling instants (``sample_period``, default 0.01 s). A diverging flight gets the finite penalty of
    ``closed_loop.finalize`` (worse than any completed flight).

    ## Starting State
    The vehicle at rest at ``start_position`` (default the origin), level, yaw 0; with ``start="reference"``, at
    the reference's position and velocity at t = 0, level, yaw 0.

    ## Episode End
    Every step is one complete, independent flight. By default (``flights_per_episode=None``) the episode never
    ends: ``terminated`` and ``truncated`` stay False and every step, in a single env and in every vector mode
    (``"sync"``, ``"async"``, ``"vector_entry_point"``), returns a real flight's reward (Gymnasium's next-step
    autoreset never fires, so no step returns the 0.0 of a reset). The observation after a step is the context
    of the next flight (with a ``trajectory_sampler``, the next trajectory drawn from the env's seeded
    ``np_random``). ``flights_per_episode=k`` ends the episode (``terminated=True``) after ``k`` flights
    (``k = 1``: one-step episodes, a contextual bandit in episodic form for RL libraries that want it);
    stepping an ended episode without ``reset()`` raises ``quadmpc_env.errors.ResetNeeded`` (Gymnasium's
    ``ResetNeeded``).

    ## Arguments
    ``gym.make("quadmpc_env:QuadMPCTune-v0", trajectory="spiral", controller="mpc_pid", record=False,
    trajectory_sampler=None, flights_per_episode=None, **FlightConfig fields)``. ``controller="pid_cascade"``
    flies the PID-PID cascade of section 5.1 instead (``quadmpc_env.pid_cascade``): its own 28 normalized
    parameters (outer position gains, then the same attitude gains and limits), with ``baselines.manual_pid`` as
    the hand-tuned point; everything else (observation, reward, episode) is the same. ``trajectory`` is a
    registered name, a ``Trajectory``, or a position function ``t -> (x, y, z)`` together with ``duration=``;
    ``trajectory_sampler(rng) -> Trajectory`` (or the name of a registered sampler, e.g.
    ``"random_smooth"``, see ``quadmpc_env.trajectories.random_smooth``) draws a new trajectory for every flight
    (contextual tuning); ``record=True`` puts the full ``Flight`` in ``info["flight"]``; every ``FlightConfig``
    field (``dt``, ``substeps``, ``sample_period``, ``duration``, ``start_position``, ``start``, ``feedforward``,
    ``max_position_error``, ``max_tilt``, ``max_angular_rate``, ``tilt_limit``, ``engine``, ``model``,
    ``max_steps``) is a keyword.
    ``scenario=`` (a name of ``quadmpc_env.scenarios.NAMES``, a ``Scenario`` or a mapping of its fields) flies every
    flight under those conditions (wind, turbulence, rotor lag and limits, sensor noise, plant-model mismatch;
    ``docs/scenarios.md``); ``scenario_sampler=`` (a callable ``rng -> Scenario``, or a list of names/Scenarios,
    one drawn uniformly and given a fresh seed) draws the scenario of every flight from the env's ``np_random``
    (seeded by ``reset(seed=...)``): at ``reset`` for the first flight, then after every step for the next one.
    The scenario is not observed (a hidden disturbance); ``info["scenario"]`` and ``info["scenario_seed"]`` name
    it. The reward is always measured on the true state. Scenarios need ``controller="mpc_pid"``.
    ``parameter_bounds={{"Np": (5, 20), ...}}`` replaces ranges of the table above (``ParameterSpace.with_bounds``:
    the normalized action then spans the new ranges). Unknown keywords and ill-typed values raise ``ValueError``
    naming the field.

    ## Rendering
    ``render_mode="rgb_array"``: ``render()`` returns a uint8 frame ``(400, 800, 3)`` of the last flight (its 3-D
    path against the reference, and its attitude); ``"human"`` shows it in a window after every step (needs an
    interactive matplotlib backend). Also registered as ``quadmpc/QuadMPCTune-v0``.

    ## Version History
    * v0: initial version (one flight per episode). Second round: episodes no longer end after each flight by
      default (``flights_per_episode``), so Gymnasium's sync and async vector envs never return a reset's
      0.0 reward; float64 actions are members of the action space.
    """

    metadata: dict[str, Any] = {"render_modes": list(RENDER_MODES), "render_fps": 1}  # noqa: RUF012 - Gymnasium's

    def __init__(
        self,
        trajectory: str | Trajectory | Callable[[float], Any] = "spiral",
        *,
        controller: str = "mpc_pid",
        record: bool = False,
        trajectory_sampler: TrajectorySampler | str | None = None,
        flights_per_episode: int | None = None,
        parameter_bounds: Mapping[str, Any] | None = None,
        render_mode: str | None = None,
        scenario: ScenarioLike = None,
        scenario_sampler: ScenarioSampler | list[Any] | tuple[Any, ...] | None = None,
        **config: Any,
    ) -> None:
        self.render_mode = _check_render_mode(render_mode)
        self._last_flight: Flight | None = None
        self._window: Any = None
        self.controller = controller
        self._ctl = get_controller(controller)
        self.space = _space(self._ctl, parameter_bounds)
        self.config = FlightConfig.from_kwargs(None, **config)
        self.trajectory = _resolve_trajectory(trajectory, self.config)
        self.config.n_steps(self.trajectory.duration)  # an over-long flight fails here, not at the first step
        self.record = _check_record(record)
        self.trajectory_sampler = _resolve_sampler(trajectory_sampler)
        self.flights_per_episode = _check_flights_per_episode(flights_per_episode)
        self.scenario, self.scenario_sampler = _check_scenario(controller, scenario, scenario_sampler)
        self.action_space = ActionBox(-1.0, 1.0, (N_PARAMS,), np.float32)  # type: ignore[assignment]
        self.observation_space = spaces.Box(-OBS_LIMIT, OBS_LIMIT, (DESCRIPTOR_SIZE,), np.float32)  # type: ignore[assignment]
        self._obs = self._describe(self.trajectory)
        self._flights = 0

    @staticmethod
    def _describe(traj: Trajectory) -> FloatArray:
        return np.clip(describe(traj), -OBS_LIMIT, OBS_LIMIT).astype(np.float32)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[FloatArray, dict[str, Any]]:
        super().reset(seed=seed)
        self._flights = 0
        if options:
            unknown = sorted(set(options) - {"trajectory"})
            if unknown:
                raise InvalidConfig(f"reset options {unknown} are not understood (accepted: ['trajectory'])")
            self._set_trajectory(_resolve_trajectory(options["trajectory"], self.config))
        elif self.trajectory_sampler is not None:
            self._set_trajectory(self.trajectory_sampler(self.np_random))
        info: dict[str, Any] = {"trajectory": self.trajectory.name}
        if self.scenario_sampler is not None:
            self.scenario = self.scenario_sampler(self.np_random)
        if self.scenario is not None:
            info.update(scenario=self.scenario.name, scenario_seed=self.scenario.seed)
        return self._obs.copy(), info

    def _set_trajectory(self, traj: object) -> None:
        if not isinstance(traj, Trajectory):
            raise InvalidTrajectory(f"the trajectory sampler returned {traj!r}, expected a quadmpc_env.Trajectory")
        self._obs = self._describe(traj)  # checks the reference is finite before it is observed
        self.config.n_steps(traj.duration)
        self.trajectory = traj

    def step(self, action: FloatArray) -> tuple[FloatArray, float, bool, bool, dict[str, Any]]:
        k = self.flights_per_episode
        if k is not None and self._flights >= k:
            raise ResetNeeded(
                f"the episode ended after {k} flight{'s' if k > 1 else ''} (flights_per_episode={k}); call reset()"
            )
        a, clipped = self.space.validate(action, clip=True)
        extra = {} if self.scenario is None else {"scenario": self.scenario}
        flight = self._ctl.fly(a, self.trajectory, self.config, space=self.space, **extra)
        self._flights += 1
        info: dict[str, Any] = dict(flight.metrics)
        info["clipped"] = clipped
        info["trajectory"] = self.trajectory.name
        info["controller"] = self.controller
        info["params"] = flight.params.to_dict()
        if self.record:
            info["flight"] = flight
        self._last_flight = flight
        if self.render_mode == "human":
            self.render()
        terminated = k is not None and self._flights >= k
        if not terminated and self.trajectory_sampler is not None:
            self._set_trajectory(self.trajectory_sampler(self.np_random))  # the next flight's context
        if not terminated and self.scenario_sampler is not None:
            self.scenario = self.scenario_sampler(self.np_random)  # the next flight's conditions
        return self._obs.copy(), -float(flight.fitness), terminated, False, info

    def render(self) -> np.ndarray[Any, np.dtype[np.uint8]] | None:
        """``"rgb_array"``: a uint8 frame ``(400, 800, 3)`` of the last flight (its 3-D path against the reference,
        and its attitude; before the first flight, the reference alone); ``"human"``: the same in a window (updated
        after every step; nothing where matplotlib cannot open one); ``None``: nothing.
        """
        if self.render_mode is None:
            return None
        from quadmpc_env.plotting import render_frame, render_reference

        frame = render_reference(self.trajectory) if self._last_flight is None else render_frame(self._last_flight)
        if self.render_mode == "rgb_array":
            return frame
        if not _can_show():
            return None
        import matplotlib.pyplot as plt

        if self._window is None:
            self._window = plt.figure(figsize=(8, 4))
            self._window.add_subplot(1, 1, 1).set_axis_off()
        ax = self._window.axes[0]
        ax.clear()
        ax.set_axis_off()
        ax.imshow(frame)
        plt.pause(0.001)
        return None

    def close(self) -> None:
        if self._window is not None:
            import matplotlib.pyplot as plt

            plt.close(self._window)
            self._window = None
        super().close()


class QuadMPCTuneVectorEnv(VectorEnv[FloatArray, FloatArray, FloatArray]):
    """``num_envs`` copies of :class:`QuadMPCTuneEnv` flown in one compiled, parallel ``fly_batch`` call.

    All copies share the trajectory and configuration, and the episode semantics of the single env: by default
    an episode never ends, so every step is a batch of real flights; with ``flights_per_episode=k`` every
    copy terminates after its k-th flight and is reset in the same step (``AutoresetMode.SAME_STEP``: the
    returned observations are already those of the next episode, the same trajectory descriptor). Rewards equal
    those of the single env and of Gymnasium's ``SyncVectorEnv``/``AsyncVectorEnv`` over the same actions, bit
    for bit. ``infos`` holds one array per metric with Gymnasium's ``_key`` masks (all True: every copy flies
    at every step), plus ``clipped`` (an object array of lists). ``scenario=`` flies every copy under one
    scenario; ``scenario_sampler=`` draws one per copy and step from the vector env's ``np_random`` (seeded by
    ``reset(seed=...)``), as the single env does.
    """

    metadata: dict[str, Any] = {"render_modes": [], "autoreset_mode": AutoresetMode.SAME_STEP}  # noqa: RUF012

    def __init__(
        self,
        num_envs: int = 1,
        trajectory: str | Trajectory | Callable[[float], Any] = "spiral",
        *,
        controller: str = "mpc_pid",
        parallel: bool = True,
        flights_per_episode: int | None = None,
        parameter_bounds: Mapping[str, Any] | None = None,
        render_mode: str | None = None,
        scenario: ScenarioLike = None,
        scenario_sampler: ScenarioSampler | list[Any] | tuple[Any, ...] | None = None,
        **config: Any,
    ) -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise InvalidConfig(f"num_envs={num_envs!r} (expected an integer >= 1)")
        if render_mode is not None:
            raise InvalidConfig(f"render_mode={render_mode!r}: QuadMPCTune-v0 does not render (expected None)")
        if "record" in config or "trajectory_sampler" in config:
            bad = sorted({"record", "trajectory_sampler"} & set(config))
            raise InvalidConfig(f"{bad} are not supported by the vector env (use QuadMPCTune-v0 with gym.make)")
        if not isinstance(parallel, (bool, np.bool_)):
            raise InvalidConfig(f"parallel={parallel!r} (expected True or False)")
        self.num_envs = int(num_envs)
        self.controller = controller
        self._ctl = get_controller(controller)
        self.space = _space(self._ctl, parameter_bounds)
        self.config = FlightConfig.from_kwargs(None, **config)
        self.trajectory = _resolve_trajectory(trajectory, self.config)
        self.config.n_steps(self.trajectory.duration)
        self.parallel = bool(parallel)
        self.flights_per_episode = _check_flights_per_episode(flights_per_episode)
        self.scenario, self.scenario_sampler = _check_scenario(controller, scenario, scenario_sampler)
        self.single_action_space = ActionBox(-1.0, 1.0, (N_PARAMS,), np.float32)
        self.single_observation_space = spaces.Box(-OBS_LIMIT, OBS_LIMIT, (DESCRIPTOR_SIZE,), np.float32)
        self.action_space = ActionBox(-1.0, 1.0, (self.num_envs, N_PARAMS), np.float32)
        self.observation_space = gym.vector.utils.batch_space(self.single_observation_space, self.num_envs)
        self._obs = np.tile(QuadMPCTuneEnv._describe(self.trajectory), (self.num_envs, 1))
        self._flights = 0

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[FloatArray, dict[str, Any]]:
        super().reset(seed=seed)
        if options:
            raise InvalidConfig(f"reset options {sorted(options)} are not understood by the vector env")
        self._flights = 0
        return self._obs.copy(), {}

    def step(self, actions: FloatArray) -> tuple[FloatArray, FloatArray, Any, Any, dict[str, Any]]:
        A = as_real_array(actions, "actions")
        if A.shape != (self.num_envs, N_PARAMS):
            raise InvalidParameters(f"actions must have shape ({self.num_envs}, {N_PARAMS}), got {A.shape}")
        clipped: list[list[str]] = []
        rows = np.empty_like(A)
        for i in range(self.num_envs):
            try:
                rows[i], c = self.space.validate(A[i], clip=True)
            except InvalidParameters as exc:
                raise InvalidParameters(f"actions[{i}]: {exc}") from None
            clipped.append(c)
        extra: dict[str, Any] = {}
        if self.scenario_sampler is not None:
            extra["scenario"] = [self.scenario_sampler(self.np_random) for _ in range(self.num_envs)]
        elif self.scenario is not None:
            extra["scenario"] = self.scenario
        res = self._ctl.fly_batch(rows, self.trajectory, self.config, parallel=self.parallel, space=self.space, **extra)
        infos: dict[str, Any] = {}
        for i in range(self.num_envs):  # Gymnasium's own batching of infos (arrays, nested dicts, ``_key`` masks)
            info = res.metrics(i)
            info.update(clipped=clipped[i], trajectory=self.trajectory.name, controller=self.controller,
                        params=self.space.decode(rows[i]).to_dict())  # fmt: skip
            infos = self._add_info(infos, info, i)
        self._flights += 1
        k = self.flights_per_episode
        done = k is not None and self._flights >= k
        if done:
            self._flights = 0  # SAME_STEP autoreset: the next step starts a new episode
        rewards = -res.fitness
        terminated = np.full(self.num_envs, done, dtype=np.bool_)
        truncated = np.zeros(self.num_envs, dtype=np.bool_)
        return self._obs.copy(), rewards, terminated, truncated, infos


#: The ids the env is registered under: the plain one and the namespaced alias.
ENV_IDS: tuple[str, ...] = ("QuadMPCTune-v0", "quadmpc/QuadMPCTune-v0")


def register_envs() -> None:
    """Register ``QuadMPCTune-v0`` and its namespaced alias ``quadmpc/QuadMPCTune-v0`` (idempotent)."""
    for env_id in ENV_IDS:
        if env_id in gym.registry:
            continue
        gym.register(
            id=env_id,
            entry_point="quadmpc_env.envs:QuadMPCTuneEnv",
            vector_entry_point="quadmpc_env.envs:QuadMPCTuneVectorEnv",
            disable_env_checker=False,
        )


__all__ = [
    "CONTROLLERS",
    "ENV_IDS",
    "PARAM_NAMES",
    "RENDER_MODES",
    "ActionBox",
    "Controller",
    "QuadMPCTuneEnv",
    "QuadMPCTuneVectorEnv",
    "action_table_markdown",
    "get_controller",
    "register_envs",
]
