"""``quadmpc leaderboard``: any set of tuners on the benchmark suite, at equal budgets and seeds, ranked.

Every tuner (a registered name, an import path ``package.module:Class`` or an entry point of the group
``quadmpc.tuners``) runs ``--seeds`` times on every trajectory of the suite with the same flight budget;
runs are checkpointed and resumable (``tuners.experiments.protocol``). Then, per trajectory:

* methods ranked by mean best fitness over seeds (lower is better), with a 95% percentile-bootstrap
  confidence interval of the mean;
* a significance mark against the leader: Welch's t-test of each method against the leader (one-sided,
  "this method's mean is higher"), Holm-corrected over the methods of that trajectory; ``*`` marks
  p_Holm < 0.05. With fewer than 2 seeds no test is made.

The aggregate view ranks methods by their mean rank over the trajectories (ties share the average rank),
with the number of trajectories each method leads. Markdown, CSV and JSON are written to ``--out``.
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import csv
import json
import os
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from scipy.stats import rankdata

from quadmpc_env.errors import QuadMPCError
from quadmpc_env.trajectories.suite import SUITE
from tuners.errors import AllFlightsFailed, InvalidOption
from tuners.experiments.protocol import RunSpec, init_worker, is_finished, portable_command, report_failures, run_one
from tuners.experiments.stats import bootstrap_mean_ci, holm_bonferroni, welch_t_test
from tuners.run import write_json_atomic

ALPHA = 0.05
#: Fewest runs per method for an interval or a test: below it a table says "n too small" instead.
MIN_RUNS_FOR_STATISTICS = 5
TOO_SMALL = "n too small"


def _std(x: np.ndarray) -> float | None:  # type: ignore[type-arg]
    """Sample standard deviation; exactly 0 for identical values (np.std leaves rounding noise there)."""
    if x.size < 2:
        return None
    return 0.0 if float(np.ptp(x)) == 0.0 else float(x.std(ddof=1))


def rank_trajectory(results: dict[str, list[float]]) -> list[dict[str, Any]]:
    """Rows for one trajectory, best mean first: mean, std, best, CI, p vs leader (Welch, Holm), mark.

    Intervals and tests need :data:`MIN_RUNS_FOR_STATISTICS` runs (of the method, and of the leader for a test);
    with fewer, ``ci_*`` and ``p_*`` are ``None`` and ``statistics`` is False (tables say "n too small").
    """
    rows: list[dict[str, Any]] = []
    for m, v in results.items():
        x = np.asarray(v, dtype=np.float64)
        row: dict[str, Any] = {
            "method": m, "n": int(x.size), "mean": float(x.mean()), "std": _std(x),
            "best": float(x.min()), "ci_low": None, "ci_high": None, "p_vs_leader": None, "p_holm": None,
            "significantly_worse": False, "statistics": x.size >= MIN_RUNS_FOR_STATISTICS,
        }  # fmt: skip
        if x.size >= MIN_RUNS_FOR_STATISTICS:
            ci = bootstrap_mean_ci(x)
            row["ci_low"], row["ci_high"] = ci.low, ci.high
        rows.append(row)
    rows.sort(key=lambda r: (r["mean"], r["method"]))
    leader = rows[0]
    others = [r for r in rows[1:] if r["n"] >= MIN_RUNS_FOR_STATISTICS and leader["n"] >= MIN_RUNS_FOR_STATISTICS]
    if others:
        lx = np.asarray(results[leader["method"]], dtype=np.float64)
        ps = [
            welch_t_test(np.asarray(results[r["method"]], dtype=np.float64), lx, alternative="greater").pvalue
            for r in others
        ]
        for r, p, q in zip(others, ps, holm_bonferroni(ps), strict=True):
            r["p_vs_leader"], r["p_holm"] = float(p), float(q)
            r["significantly_worse"] = bool(q < ALPHA)
    ranks = rankdata([r["mean"] for r in rows], method="average")
    for r, k in zip(rows, ranks, strict=True):
        r["rank"] = float(k)
    return rows


def aggregate(per_traj: dict[str, list[dict[str, Any]]]) -> list[dict[str, Any]]:
    """Mean rank over trajectories (a method missing on a trajectory is ranked last there), and wins."""
    methods = sorted({r["method"] for rows in per_traj.values() for r in rows})
    out = []
    for m in methods:
        ranks, wins = [], 0
        for rows in per_traj.values():
            found = [r for r in rows if r["method"] == m]
            ranks.append(found[0]["rank"] if found else float(len(methods)))
            wins += int(bool(found) and rows[0]["method"] == m)
        out.append({"method": m, "mean_rank": float(np.mean(ranks)), "wins": wins, "trajectories": len(ranks)})
    out.sort(key=lambda r: (r["mean_rank"], -r["wins"], r["method"]))
    return out


def _fmt(v: float | None) -> str:
    if v is None:
        return "-"
    return f"{v:.3g}" if abs(v) < 1e-3 else f"{v:.4g}"


def _ci_text(r: dict[str, Any]) -> str:
    if not r.get("statistics", True):
        return TOO_SMALL
    return f"[{_fmt(r['ci_low'])}, {_fmt(r['ci_high'])}]" if r["ci_low"] is not None else "-"


def _p_text(r: dict[str, Any], leader: dict[str, Any]) -> str:
    if r is leader:
        return "-"
    if not (r.get("statistics", True) and leader.get("statistics", True)):
        return TOO_SMALL
    return _fmt(r["p_holm"])


def _description(meta: dict[str, Any]) -> str:
    period = (meta.get("flight") or {}).get("sample_period", 0.01)
    robust = meta.get("robust")
    track = (
        f" Robust track: tuned under {', '.join(robust['scenarios'])} (scenario seeds {robust['train_seeds']}, "
        f"{robust['aggregate']} over them), ranked by the mean fitness of the best parameters flown under "
        f"{', '.join(robust['eval_scenarios'])} at {len(robust['eval_seeds'])} held-out scenario seeds "
        f"({robust['eval_seeds'][0]}-{robust['eval_seeds'][-1]})."
        if robust
        else ""
    )
    return (
        f"Tuners {', '.join(meta['tuners'])}; {meta['budget']} evaluations per run; seeds {meta['seeds']}; flight "
        f"settings {meta['flight'] or 'defaults'}.{track} Fitness: eq. (35), sampled every {period} s, lower is "
        "better. `*`: "
        "significantly worse than the trajectory's leader (Welch's t-test, one-sided, Holm-corrected over the "
        f"methods, p < {ALPHA}). Intervals (95 % percentile bootstrap of the mean) and tests need at least "
        f"{MIN_RUNS_FOR_STATISTICS} runs per method; with fewer the tables say '{TOO_SMALL}'."
    )


def write_outputs(
    root: Path,
    per_traj: dict[str, list[dict[str, Any]]],
    agg: list[dict[str, Any]],
    meta: dict[str, Any],
    *,
    values: dict[str, dict[str, list[float]]] | None = None,
    histories: dict[str, dict[str, list[list[dict[str, Any]]]]] | None = None,
) -> Path:
    """leaderboard.md, .csv (one row per trajectory and method), .json, the plots (``values`` / ``histories``
    given: the final fitness of every run as dots with intervals, the median convergence with IQR bands) and a
    self-contained ``index.html`` with the tables and plots inlined, ready to publish."""
    (root / "leaderboard.json").write_text(
        json.dumps({"meta": meta, "aggregate": agg, "trajectories": per_traj}, indent=2)
    )
    keys = ["rank", "method", "n", "mean", "std", "best", "ci_low", "ci_high", "p_vs_leader", "p_holm",
            "significantly_worse"]  # fmt: skip
    with (root / "leaderboard.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["trajectory", *keys])
        for traj, rows in per_traj.items():
            for r in rows:
                w.writerow([traj, *(r[k] for k in keys)])
        for r in agg:
            w.writerow(["(aggregate)", r["mean_rank"], r["method"], *[""] * (len(keys) - 2)])
    plots: list[tuple[str, str]] = []
    if values is not None:
        from tuners.experiments.plots import dot_plot

        dot_plot(values, per_traj, root / "leaderboard_fitness.png", methods=list(meta["tuners"]),
                 title="final best fitness of every run (dots); mean with its 95% bootstrap CI (black)")  # fmt: skip
        plots.append(("leaderboard_fitness.png", "Final best fitness per tuner and trajectory"))
    if histories is not None:
        from tuners.experiments.plots import convergence_plot

        convergence_plot(histories, root / "leaderboard_convergence.png")
        plots.append(("leaderboard_convergence.png", "Convergence: median best fitness over the runs, IQR band"))
    md = [
        "# quadmpc leaderboard", "", f"Produced by: `{meta['command']}`", "", _description(meta), "",
        "## Aggregate (mean rank over trajectories)", "", "| place | method | mean rank | trajectories led |",
        "|---:|---|---:|---:|",
        *[f"| {i + 1} | {r['method']} | {r['mean_rank']:.2f} | {r['wins']}/{r['trajectories']} |"
          for i, r in enumerate(agg)],
        "", "## Per trajectory", "",
    ]  # fmt: skip
    for traj, rows in per_traj.items():
        md += [f"### {traj}", "", "| rank | method | seeds | mean | 95% CI | std | best | p vs leader (Holm) |",
               "|---:|---|---:|---:|---|---:|---:|---:|"]  # fmt: skip
        for r in rows:
            mark = " *" if r["significantly_worse"] else ""
            md.append(
                f"| {r['rank']:g} | {r['method']}{mark} | {r['n']} | {_fmt(r['mean'])} | {_ci_text(r)} "
                f"| {_fmt(r['std'])} | {_fmt(r['best'])} | {_p_text(r, rows[0])} |"
            )
        md.append("")
    md += [f"![{caption}]({name})" for name, caption in plots]
    out = root / "leaderboard.md"
    out.write_text("\n".join(md) + "\n")
    (root / "index.html").write_text(_html(per_traj, agg, meta, root, plots))
    return out


def _html(
    per_traj: dict[str, list[dict[str, Any]]],
    agg: list[dict[str, Any]],
    meta: dict[str, Any],
    root: Path,
    plots: list[tuple[str, str]],
) -> str:
    """A self-contained page: the tables, the plots inlined as data URIs, no script and nothing fetched."""
    import base64
    import html

    e = html.escape

    def table(head: list[str], body: list[list[str]]) -> str:
        th = "".join(f"<th>{e(h)}</th>" for h in head)
        rows = "".join("<tr>" + "".join(f"<td>{c}</td>" for c in r) + "</tr>" for r in body)
        return f"<table><thead><tr>{th}</tr></thead><tbody>{rows}</tbody></table>"

    parts = [
        "<!doctype html><html lang='en'><head><meta charset='utf-8'><title>quadmpc leaderboard</title>",
        "<style>body{font:15px/1.45 system-ui,sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;color:#222}"
        "table{border-collapse:collapse;margin:.6em 0 1.4em}th,td{border:1px solid #ccc;padding:.25em .6em;"
        "text-align:right}th{background:#f3f3f3}td:nth-child(2){text-align:left}img{max-width:100%}"
        "code{background:#f3f3f3;padding:0 .2em}.worse{color:#a00}</style></head><body>",
        "<h1>quadmpc leaderboard</h1>",
        f"<p>Produced by: <code>{e(meta['command'])}</code></p>",
        f"<p>{e(_description(meta))}</p>",
        "<h2>Aggregate (mean rank over trajectories)</h2>",
        table(
            ["place", "method", "mean rank", "trajectories led"],
            [
                [str(i + 1), e(r["method"]), f"{r['mean_rank']:.2f}", f"{r['wins']}/{r['trajectories']}"]
                for i, r in enumerate(agg)
            ],
        ),
        "<h2>Per trajectory</h2>",
    ]
    for traj, rows in per_traj.items():
        body = [
            [f"{r['rank']:g}", e(r["method"]) + (" <span class='worse'>*</span>" if r["significantly_worse"] else ""),
             str(r["n"]), _fmt(r["mean"]), e(_ci_text(r)), _fmt(r["std"]), _fmt(r["best"]), e(_p_text(r, rows[0]))]
            for r in rows
        ]  # fmt: skip
        parts += [f"<h3>{e(traj)}</h3>", table(["rank", "method", "seeds", "mean", "95% CI", "std", "best",
                                                 "p vs leader (Holm)"], body)]  # fmt: skip
    for name, caption in plots:
        data = base64.b64encode((root / name).read_bytes()).decode("ascii")
        parts += [f"<h2>{e(caption)}</h2>", f"<img alt='{e(caption)}' src='data:image/png;base64,{data}'>"]
    parts.append("</body></html>")
    return "\n".join(parts) + "\n"


def leaderboard(
    tuners: Sequence[str],
    out: str | os.PathLike[str],
    *,
    budget: int,
    seeds: int,
    trajectories: Sequence[str] = SUITE,
    seed0: int = 0,
    workers: int | None = None,
    flight: dict[str, Any] | None = None,
    options: dict[str, dict[str, Any]] | None = None,
    command: str = "quadmpc leaderboard",
    log: Callable[[str], None] = print,
    scenarios: Sequence[str] = (),
    train_scenario_seeds: int = 4,
    scenario_aggregate: str = "mean",
    eval_scenario_seeds: int = 0,
    eval_scenarios: Sequence[str] = (),
) -> Path:
    """Run (or resume) every tuner x trajectory x seed and write the leaderboard; returns leaderboard.md.

    The robust track: with ``scenarios``, every run tunes under them (each realized with scenario seeds
    ``0 .. train_scenario_seeds - 1``, combined by ``scenario_aggregate``); with ``eval_scenario_seeds`` > 0 the best
    parameters of every run are flown under ``eval_scenarios`` (default: ``scenarios``) at that many held-out
    scenario seeds (from ``HELD_OUT_SEED0``, never trained on), and tuners are ranked by that mean fitness.
    """
    from quadmpc_env.scenarios import get as get_scenario
    from quadmpc_env.trajectories import get as get_trajectory
    from tuners.registry import get_tuner_class

    for t in tuners:
        get_tuner_class(t)  # unknown names fail now, with the closest suggestion
    for tr in trajectories:
        get_trajectory(tr)
    root = Path(out)
    root.mkdir(parents=True, exist_ok=True)
    flight = dict(flight or {})
    options = dict(options or {})
    for name in (*scenarios, *eval_scenarios):
        get_scenario(name)  # unknown names fail now, with the closest suggestion
    eval_names = list(eval_scenarios or scenarios)
    if eval_scenario_seeds and not eval_names:
        raise InvalidOption("eval_scenario_seeds without a scenario (expected --scenario or --eval-scenario)")
    scenario = (
        {"scenarios": list(scenarios), "scenario_seeds": train_scenario_seeds, "aggregate": scenario_aggregate}
        if scenarios
        else {}
    )
    evaluate = {"scenarios": eval_names, "seeds": eval_scenario_seeds} if eval_scenario_seeds else {}
    specs = [
        RunSpec(t, tr, seed0 + k, budget, options=dict(options.get(t, {})), flight=flight, scenario=scenario,
                evaluate=evaluate)
        for k in range(seeds) for tr in trajectories for t in tuners
    ]  # fmt: skip
    todo = [s for s in specs if not is_finished(s, root)]
    log(
        f"leaderboard: {len(specs)} runs ({len(tuners)} tuners x {len(trajectories)} trajectories x {seeds} seeds), "
        f"{len(todo)} to go"
    )
    t0 = time.perf_counter()
    results: dict[str, dict[str, list[float]]] = {tr: {t: [] for t in tuners} for tr in trajectories}
    if todo:
        n = max(1, min(workers or os.cpu_count() or 1, len(todo)))
        with cf.ProcessPoolExecutor(max_workers=n, initializer=init_worker) as pool:
            futs = {pool.submit(run_one, s, root): s for s in todo}
            for i, fut in enumerate(cf.as_completed(futs), 1):
                s = futs[fut]
                r = fut.result()
                log(
                    f"  [{i}/{len(todo)}] {s.tuner} on {s.trajectory} seed {s.seed}: {r['best_fitness']:.4g} "
                    f"({time.perf_counter() - t0:.0f} s)"
                )
    finished = []
    histories: dict[str, dict[str, list[list[dict[str, Any]]]]] = {tr: {t: [] for t in tuners} for tr in trajectories}
    for s in specs:
        r = run_one(s, root)  # reads the finished result
        finished.append(r)
        if evaluate:  # the robust track ranks on the held-out flights
            held = [r["evaluation"][s.evaluation_label(n)]["mean"] for n in eval_names]
            results[s.trajectory][s.tuner].append(float(np.mean(held)))
        else:
            results[s.trajectory][s.tuner].append(float(r["best_fitness"]))
        histories[s.trajectory][s.tuner].append(r["history"])
    per_traj = {tr: rank_trajectory(res) for tr, res in results.items()}
    agg = aggregate(per_traj)
    meta = {"command": command, "tuners": list(tuners), "budget": budget, "seeds": list(range(seed0, seed0 + seeds)),
            "trajectories": list(trajectories), "flight": flight, "options": options}  # fmt: skip
    if scenarios or evaluate:
        meta["robust"] = {
            "scenarios": list(scenarios) or ["nominal"],
            "train_seeds": list(range(train_scenario_seeds)) if scenarios else [],
            "aggregate": scenario_aggregate, "eval_scenarios": eval_names,
            "eval_seeds": specs[0].held_out_seeds() if evaluate else [],
        }  # fmt: skip
    write_json_atomic(root / "settings.json", meta, indent=2)
    path = write_outputs(root, per_traj, agg, meta, values=results, histories=histories)
    report_failures(finished, log)  # after the outputs: a run that lost every flight makes the call fail
    return path


def add_parser(sub: Any) -> None:
    p = sub.add_parser("leaderboard", help="rank tuners on the benchmark suite at equal budgets and seeds",
                       description=(__doc__ or "").split("\n\n")[0])  # fmt: skip
    p.add_argument("--tuners", required=True, help="comma-separated tuner names or import paths (package.module:Class)")
    p.add_argument(
        "--trajectories", default=",".join(SUITE), help=f"comma-separated (default: the suite, {', '.join(SUITE)})"
    )
    p.add_argument("--budget", type=int, required=True, help="flights per run, the same for every tuner")
    p.add_argument("--seeds", type=int, required=True, help="runs per tuner and trajectory (seeds 0..K-1 + --seed)")
    p.add_argument("--seed", type=int, default=0, help="first seed (default 0)")
    p.add_argument("--workers", type=int, help="processes (default: all cores)")
    p.add_argument("--duration", type=float, help="override every flight's length [s]")
    p.add_argument("--out", type=Path, required=True, help="output directory (resumable)")
    g = p.add_argument_group("robust track (quadmpc_env.scenarios)")
    g.add_argument("--scenario", action="append", default=[], metavar="NAME",
                   help="tune under this named scenario (repeatable), e.g. realistic")  # fmt: skip
    g.add_argument("--train-scenario-seeds", type=int, default=4, metavar="K",
                   help="scenario seeds 0..K-1 each evaluation is flown at while tuning (default 4)")  # fmt: skip
    g.add_argument("--aggregate", default="mean", help="how the training flights combine: mean | worst | cvar:ALPHA")
    g.add_argument("--eval-scenario-seeds", type=int, metavar="N",
                   help="rank on the best parameters flown at N held-out scenario seeds "
                        "(default: 20 with --scenario)")  # fmt: skip
    g.add_argument("--eval-scenario", action="append", default=[], metavar="NAME",
                   help="the scenarios of the held-out flights (repeatable; default: the --scenario ones)")  # fmt: skip
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    tuners = [t.strip() for t in args.tuners.split(",") if t.strip()]
    trajs = [t.strip() for t in args.trajectories.split(",") if t.strip()]
    if not tuners or args.budget < 1 or args.seeds < 1:
        print("quadmpc leaderboard: need at least one tuner, --budget >= 1 and --seeds >= 1", file=sys.stderr)
        return 2
    flight = {"duration": args.duration} if args.duration is not None else {}
    eval_seeds = args.eval_scenario_seeds
    if eval_seeds is None:
        eval_seeds = 20 if (args.scenario or args.eval_scenario) else 0
    if args.train_scenario_seeds < 1 or eval_seeds < 0:
        print("quadmpc leaderboard: need --train-scenario-seeds >= 1 and --eval-scenario-seeds >= 0", file=sys.stderr)
        return 2
    try:
        path = leaderboard(
            tuners, args.out, budget=args.budget, seeds=args.seeds, trajectories=trajs, seed0=args.seed,
            workers=args.workers, flight=flight, command=portable_command(sys.argv[1:]), scenarios=args.scenario,
            train_scenario_seeds=args.train_scenario_seeds, scenario_aggregate=args.aggregate,
            eval_scenario_seeds=eval_seeds, eval_scenarios=args.eval_scenario,
        )  # fmt: skip
    except AllFlightsFailed as exc:
        print(f"quadmpc leaderboard: failed: {exc}", file=sys.stderr)
        return 1
    except (KeyError, ValueError, QuadMPCError) as exc:
        print(f"quadmpc leaderboard: error: {exc}", file=sys.stderr)
        return 2
    print(path.read_text())
    return 0


__all__ = ["aggregate", "leaderboard", "rank_trajectory"]
