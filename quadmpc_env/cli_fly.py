"""``quadmpc fly``: fly the default (or a given) parameter set on a trajectory, print metrics, save plots."""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path
from typing import Any

from quadmpc_env.config import ENGINES
from quadmpc_env.errors import InvalidTrajectory, QuadMPCError
from quadmpc_env.params import DEFAULT_PARAMS, ControllerParams
from quadmpc_env.scenario import Scenario
from quadmpc_env.trajectories import Trajectory, names


def add_parser(sub: Any) -> None:
    p = sub.add_parser(
        "fly",
        help="fly one closed-loop flight and plot it",
        description="Fly the MPC-PID stack on a trajectory with the default or a given parameter file.",
    )
    p.add_argument(
        "--trajectory",
        default="spiral",
        help=f"a trajectory name ({', '.join(names())}) or a waypoint file: FILE.json "
        '({"times": [...], "points": [[x, y, z], ...]}) or FILE.csv (columns t, x, y, z; a header line)',
    )
    p.add_argument("--params", type=Path, help="JSON file mapping the 28 parameter names to physical values")
    p.add_argument("--engine", default="numba", choices=ENGINES, help="flight engine (default: numba)")
    p.add_argument("--out", type=Path, help="directory for metrics.json, timeseries.png, path3d.png and inputs.png")
    p.add_argument("--duration", type=float, help="flight length [s] (default: the trajectory's)")
    p.add_argument("--sample-period", type=float, help="fitness sampling period [s] (default 0.01)")
    p.add_argument(
        "--scenario",
        default=None,
        help="flight conditions: a scenario name (nominal, windy, gusty, noisy, mismatch, actuated, realistic) or "
        "FILE.json (an object of Scenario fields, as Scenario.to_dict writes them); default: the paper's ideal "
        "flight",
    )
    p.add_argument("--scenario-seed", type=int, help="the scenario's seed (its wind, gusts and noise realization)")
    p.set_defaults(func=run)


def load_params(path: Path) -> ControllerParams:
    """Read a parameter file: a JSON object with the 28 names, or a tune result with ``best_params``."""
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise QuadMPCError(f"cannot read parameter file {path}: {exc}") from exc
    if isinstance(data, dict) and "best_params" in data and isinstance(data["best_params"], dict):
        data = data["best_params"]
    return ControllerParams.from_dict(data)


def load_trajectory(spec: str) -> str | Trajectory:
    """A registered name, or a waypoint file (``.json`` or ``.csv``) as a C2 spline through its points.

    Raises:
        InvalidTrajectory: an unreadable or malformed file (naming it and what is expected).
    """
    path = Path(spec)
    if path.suffix.lower() not in (".json", ".csv"):
        return spec
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise InvalidTrajectory(f"cannot read waypoint file {spec!r}: {exc.strerror}") from None
    try:
        if path.suffix.lower() == ".json":
            data = json.loads(text)
            if not isinstance(data, dict) or set(data) - {"times", "points", "name"} or {"times", "points"} - set(data):
                raise InvalidTrajectory(f"{spec}: expected an object with 'times' and 'points' (and optionally 'name')")
            times, points = data["times"], data["points"]
        else:
            rows = list(csv.reader(text.splitlines()))
            header = [h.strip().lower() for h in rows[0]] if rows else []
            if header != ["t", "x", "y", "z"]:
                raise InvalidTrajectory(f"{spec}: expected the header line 't,x,y,z', got {rows[0] if rows else []}")
            values = [[float(v) for v in r] for r in rows[1:] if r]
            times, points = [v[0] for v in values], [v[1:] for v in values]
    except (json.JSONDecodeError, ValueError, IndexError) as exc:
        if isinstance(exc, InvalidTrajectory):
            raise
        raise InvalidTrajectory(f"waypoint file {spec!r} is malformed: {exc}") from None
    return Trajectory.from_waypoints(times, points, name=path.stem)


def load_scenario(spec: str | None, seed: int | None) -> Scenario | None:
    """A scenario name or a JSON file of :class:`Scenario` fields, with ``seed`` if given (None: no scenario).

    Raises:
        QuadMPCError: an unreadable file; InvalidConfig / UnknownName: a bad scenario.
    """
    from quadmpc_env.scenarios import get

    if spec is None:
        return None if seed is None else get("nominal").with_seed(seed)
    if spec.lower().endswith(".json"):
        path = Path(spec)
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError) as exc:
            raise QuadMPCError(f"cannot read scenario file {spec}: {exc}") from exc
        if isinstance(data, dict) and "name" not in data:
            data["name"] = path.stem
        scenario = get(data if isinstance(data, dict) else str(data))
    else:
        scenario = get(spec)
    return scenario if seed is None else scenario.with_seed(seed)


def run(args: argparse.Namespace) -> int:
    from quadmpc_env.flight import fly

    overrides: dict[str, Any] = {"engine": args.engine}
    if args.duration is not None:
        overrides["duration"] = args.duration
    if args.sample_period is not None:
        overrides["sample_period"] = args.sample_period
    try:
        params = load_params(args.params) if args.params else DEFAULT_PARAMS
        scenario = load_scenario(args.scenario, args.scenario_seed)
        flight = fly(params, load_trajectory(args.trajectory), scenario=scenario, **overrides)
    except (QuadMPCError, ValueError, KeyError) as exc:
        print(f"quadmpc fly: error: {exc}", file=sys.stderr)
        return 2
    m = flight.metrics
    width = max(len(k) for k in m)
    print(f"trajectory {flight.trajectory}, engine {args.engine}, {m['steps']} control steps of {flight.config.dt} s")
    if scenario is None:
        print("scenario nominal (the paper's ideal flight)")
    else:
        changes = scenario.changes()
        if "plant" in changes:  # the true plant's fields that differ from the controllers' model
            model = flight.config.model.to_dict()
            changes["plant"] = {k: v for k, v in changes["plant"].items() if v != model[k]}
        print(f"scenario {scenario.name}, seed {scenario.seed}: {json.dumps(changes) if changes else 'ideal'}")
    for k, v in m.items():
        print(f"  {k:<{width}}  {v:.6g}" if isinstance(v, float) else f"  {k:<{width}}  {v}")
    if args.out:
        from quadmpc_env.plotting import plot_inputs, plot_path3d, plot_timeseries

        args.out.mkdir(parents=True, exist_ok=True)
        record = {
            "trajectory": flight.trajectory,
            "metrics": m,
            "scenario": None if scenario is None else scenario.to_dict(),
            "params": flight.params.to_dict(),
            "config": flight.config.to_dict(),
        }
        (args.out / "metrics.json").write_text(json.dumps(record, indent=2))
        plot_timeseries(flight, args.out / "timeseries.png")
        plot_path3d(flight, args.out / "path3d.png")
        plot_inputs(flight, args.out / "inputs.png")
        print(f"wrote metrics.json, timeseries.png, path3d.png and inputs.png to {args.out}")
    return 0
