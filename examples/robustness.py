"""Robustness study (issue 12, part 4): parameters tuned under ideal and realistic conditions, flown under every
named scenario at held-out scenario seeds; whether the COOP-PSO / GA / PSO ranking survives.

    python examples/robustness.py [--out results/robustness] [--workers 2] [--adopt results/study_free_settings]

Runs ``examples/studies/robustness.toml`` as a ``quadmpc study`` (resumable: stop it and run it again), adopting
finished runs with the same result key from ``--adopt`` (the free-settings study's base runs are exactly the ideal
runs of this study), then writes ``report.md`` with:

(a) the ideal-tuned parameters under every scenario: mean fitness, worst, CVaR (worst 20 %), crashes, roll TV;
(b) the realistic-tuned parameters under the same held-out scenario seeds;
(c) the ranking claims, tested as the study report tests them (Welch's t-test, one-sided, alpha 0.05);
(d) Fig. 5-style plots: the best ideal-tuned and the best realistic-tuned COOP-PSO parameters flown in ``realistic``;

beside ``scenarios.csv`` (one row per variant, trajectory, tuner and scenario) and the study's own report
(``study.md``, ``rankings.csv``, ``claims.csv``).
"""

from __future__ import annotations

import argparse
import csv
import json
import shutil
import sys
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SPEC = ROOT / "examples" / "studies" / "robustness.toml"
#: The tail the pooled CVaR averages.
ALPHA = 0.2


def adopt(study: Any, out: Path, source: Path) -> int:
    """Copy finished runs of ``study`` found under ``source`` (same key = same settings, same result)."""
    from tuners.experiments.protocol import is_finished, result_path

    n = 0
    for spec in study.specs():
        src = result_path(spec, source)
        if not is_finished(spec, out) and src.exists():
            dst = result_path(spec, out)
            dst.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(src, dst)
            n += 1
    return n


def cvar(values: np.ndarray, alpha: float = ALPHA) -> float:  # type: ignore[type-arg]
    """The mean of the worst ``alpha`` of ``values``: FlightObjective's ``cvar:ALPHA`` aggregate."""
    from tuners.objective import parse_aggregate

    return float(parse_aggregate(f"cvar:{alpha:g}")(np.asarray(values, dtype=np.float64)[None, :])[0])


def scenario_rows(study: Any, out: Path) -> list[dict[str, Any]]:
    """One row per variant, trajectory, tuner and evaluated scenario, pooling every run's held-out flights."""
    from tuners.experiments.protocol import is_finished, run_one

    rows = []
    for v in study.variants:
        pooled: dict[tuple[str, str, str], dict[str, list[Any]]] = {}
        for spec in v.specs():
            if not is_finished(spec, out):
                continue
            r = run_one(spec, out)
            for name in spec.evaluated:
                e = r["evaluation"][spec.evaluation_label(name)]
                p = pooled.setdefault((spec.trajectory, spec.tuner, name), {"fitness": [], "roll_tv": [], "runs": []})
                p["fitness"] += e["fitness"]
                p["roll_tv"].append(e["roll_tv"])
                p["runs"].append(e["mean"])
                p.setdefault("crashes", []).append(e["crashes"])
        for (traj, tuner, name), p in pooled.items():
            f = np.asarray(p["fitness"], dtype=np.float64)
            rows.append({
                "variant": v.name, "trajectory": traj, "tuner": tuner, "scenario": name, "runs": len(p["runs"]),
                "flights": len(f), "mean": float(f.mean()), "median": float(np.median(f)), "worst": float(f.max()),
                f"cvar_{ALPHA:g}": cvar(f), "crashes": int(sum(p["crashes"])),
                "roll_tv": float(np.mean([x for x in p["roll_tv"] if x is not None])),
                "best_run_mean": float(min(p["runs"])),
            })  # fmt: skip
    return rows


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def markdown_table(rows: list[dict[str, Any]], keys: list[str]) -> list[str]:
    out = [
        "| " + " | ".join(keys) + " |",
        "|" + "|".join("---" if k in ("tuner", "scenario") else "---:" for k in keys) + "|",
    ]
    out += ["| " + " | ".join(_fmt(r[k]) for k in keys) + " |" for r in rows]
    return out


def default_rows(study: Any) -> list[dict[str, Any]]:
    """The hand-tuned default parameters (no tuning) at the same held-out scenario seeds: the reference row."""
    from quadmpc_env.params import DEFAULT_PARAMS, encode
    from tuners.experiments.protocol import RunSpec, held_out_evaluation

    base = study.variants[0]
    rows = []
    for traj in base.trajectories:
        spec = RunSpec("fixed", traj, 0, 1, flight=dict(base.flight), evaluate=dict(base.evaluate))
        for e in held_out_evaluation(spec, encode(DEFAULT_PARAMS), spec.evaluated).values():
            f = np.asarray(e["fitness"], dtype=np.float64)
            rows.append({
                "variant": "default", "trajectory": traj, "tuner": "default", "scenario": e["scenario"], "runs": 1,
                "flights": len(f), "mean": float(f.mean()), "median": float(np.median(f)), "worst": float(f.max()),
                f"cvar_{ALPHA:g}": cvar(f), "crashes": e["crashes"], "roll_tv": e["roll_tv"],
                "best_run_mean": float(f.mean()),
            })  # fmt: skip
    return rows


def conclusions(rows: list[dict[str, Any]], result: dict[str, Any], trajectories: list[str]) -> list[str]:
    """Statements computed from the tables (so a rerun cannot leave them stale)."""

    def pick(variant: str, traj: str, scenario: str) -> list[dict[str, Any]]:
        return [r for r in rows if r["variant"] == variant and r["trajectory"] == traj and r["scenario"] == scenario]

    out = []
    for traj in trajectories:
        ideal, robust, default = (
            pick("base", traj, "realistic"),
            pick("realistic", traj, "realistic"),
            pick("default", traj, "realistic"),
        )
        crash = lambda rs: f"{sum(r['crashes'] for r in rs)}/{sum(r['flights'] for r in rs)}"  # noqa: E731
        med = lambda rs: ", ".join(f"{r['tuner']} {r['median']:.4g}" for r in rs)  # noqa: E731
        out.append(
            f"* **{traj}, held-out `realistic` flights:** parameters tuned under ideal conditions diverge in "
            f"{crash(ideal)} flights (medians {med(ideal)}); tuned under `realistic`, in {crash(robust)} "
            f"(medians {med(robust)}); the untuned hand-tuned defaults in {crash(default)} (median {med(default)})."
        )
        nominal_ideal, nominal_robust = pick("base", traj, "nominal"), pick("realistic", traj, "nominal")
        out.append(
            f"* **{traj}, the price of robustness on the ideal plant:** nominal fitness of the ideal-tuned sets "
            f"{med(nominal_ideal)}; of the realistic-tuned sets {med(nominal_robust)} (medians)."
        )
    for c in result["claims"]:
        held = [f"{v}: {t}" for v, per in c["per_variant"].items() for t, vd in per.items() if vd["verdict"] == "holds"]
        rev = [
            f"{v}: {t}" for v, per in c["per_variant"].items() for t, vd in per.items() if vd["verdict"] == "reversed"
        ]
        n = sum(len(per) for per in c["per_variant"].values())
        out.append(
            f"* **{c['claim']}** (of {n} tables): holds on {', '.join(held) or 'none'}; reversed on "
            f"{', '.join(rev) or 'none'}; not significant elsewhere."
        )
    return out


def fig5(study: Any, out: Path) -> list[tuple[str, str, dict[str, Any]]]:
    """(d): per trajectory, the best COOP-PSO run of each variant (lowest held-out realistic mean) flown in
    ``realistic`` at the first held-out seed; returns (png, caption, metrics)."""
    from quadmpc_env import scenarios
    from quadmpc_env.plotting import plot_timeseries
    from tuners.experiments.protocol import is_finished, run_one

    made = []
    (out / "plots").mkdir(exist_ok=True)
    for traj in study.variants[0].trajectories:
        for v in study.variants:
            runs = [(s, run_one(s, out)) for s in v.specs()
                    if s.tuner == "coop-pso" and s.trajectory == traj and is_finished(s, out)]  # fmt: skip
            if not runs:
                continue
            spec, r = min(runs, key=lambda sr: sr[1]["evaluation"][sr[0].evaluation_label("realistic")]["mean"])
            seed = spec.held_out_seeds()[0]
            flight = spec.objective(traj).flight(
                np.asarray(r["best_vector"]), scenarios.get("realistic").with_seed(seed)
            )
            png = out / "plots" / f"fig5_{traj}_{v.name}_in_realistic.png"
            m = flight.metrics
            plot_timeseries(
                flight, png,
                title=f"{traj}, COOP-PSO tuned {'ideal' if v.name == 'base' else v.name} (seed {spec.seed}), "
                f"flown in realistic (seed {seed}): fitness {m['fitness']:.1f}, roll TV {m['roll_tv']:.3g} rad/s"
                + (" DIVERGED" if m["crashed"] else ""),
            )  # fmt: skip
            made.append((png.name, f"{traj}: COOP-PSO tuned {v.name}, flown in realistic seed {seed}", m))
    return made


def report(study: Any, out: Path, command: str) -> Path:
    from tuners.experiments.study_report import analyse

    rows = scenario_rows(study, out) + default_rows(study)
    keys = ["variant", "trajectory", "tuner", "scenario", "runs", "flights", "mean", "median", "worst",
            f"cvar_{ALPHA:g}", "crashes", "roll_tv", "best_run_mean"]  # fmt: skip
    with (out / "scenarios.csv").open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)
    result = analyse(study, out)
    plots = fig5(study, out)
    meta = out / "study-meta.json"
    run_commands = [c["command"] for c in json.loads(meta.read_text()).get("commands", [])] if meta.exists() else []
    labels = {v.name: v.label for v in study.variants}
    md = [
        "# Robustness: tuned under ideal and realistic conditions, flown under every scenario", "",
        f"Produced by: `{command}` (the study spec: `examples/studies/robustness.toml`; the runs: "
        f"{', '.join(f'`{c}`' for c in run_commands) or 'none recorded'}; the study's own report: "
        "[study.md](study.md))",
        "",
        f"Fitness is eq. (35) on the true state, lower is better. Each cell pools every finished run's best parameters "
        f"flown at the held-out scenario seeds (1000-1019; no run trained on them): mean and median over those "
        f"flights, worst = the largest, CVaR = the mean of the worst {ALPHA:.0%}, crashes = diverged flights, roll TV "
        "= total variation of the roll angle per second (rad/s), best run = the lowest per-run mean.", "",
    ]  # fmt: skip
    md += ["## What holds", "", *conclusions(rows, result, list(study.variants[0].trajectories)), ""]
    labels["default"] = "reference: the hand-tuned default parameters (untuned), at the same held-out seeds"
    for name in ("base", "realistic", "default"):
        md += [f"## {labels.get(name, name)}", ""]
        for traj in study.variants[0].trajectories:
            sel = [r for r in rows if r["variant"] == name and r["trajectory"] == traj]
            if sel:
                md += [f"### {traj}", "", *markdown_table(sel, keys[3:4] + keys[2:3] + keys[4:]), ""]
    md += ["## (c) The ranking (Welch's t-test on the per-run means, one-sided, alpha 0.05)", ""]
    md += ["| claim | variant | table | verdict | left | right | p | n |", "|---|---|---|---|---:|---:|---:|---:|"]
    for c in result["claims"]:
        for variant, per in c["per_variant"].items():
            for table, vd in per.items():
                md.append(
                    f"| {c['claim']} | {variant} | {table} | {vd['verdict']} | {_fmt(vd['left'])} "
                    f"| {_fmt(vd['right'])} | {_fmt(vd['p'])} | {vd['n_left']}/{vd['n_right']} |"
                )
    md += ["", "Ranks per table (mean over runs; `tuner (mean)`):", ""]
    for variant, vr in result["variants"].items():
        for table, tr in vr["tables"].items():
            ranked = ", ".join(f"{r['method']} ({_fmt(r['mean'])})" for r in tr["rows"])
            md.append(f"* {variant}, {table}: {ranked}")
    md += ["", "## (d) Fig. 5-style flights in the realistic scenario", ""]
    for png, caption, m in plots:
        md += [f"![{caption}](plots/{png})", "", f"{caption}: fitness {m['fitness']:.4g}, RMSE {m['rmse']:.3g} m, "
               f"roll TV {m['roll_tv']:.3g} rad/s, torque TV {m['torque_tv']:.3g}, "
               f"crashed {m['crashed']}", ""]  # fmt: skip
    path = out / "report.md"
    path.write_text("\n".join(md) + "\n")
    return path


def main(argv: list[str] | None = None) -> int:
    from tuners.experiments.protocol import portable_command
    from tuners.experiments.study import load_spec, run_study

    p = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    p.add_argument("--out", type=Path, default=ROOT / "results" / "robustness")
    p.add_argument("--workers", type=int, default=None)
    p.add_argument("--adopt", type=Path, default=ROOT / "results" / "study_free_settings",
                   help="a study directory whose finished runs with the same key are copied in")  # fmt: skip
    p.add_argument("--report-only", action="store_true", help="write the report from the finished runs only")
    args = p.parse_args(argv)
    study = load_spec(SPEC)
    args.out.mkdir(parents=True, exist_ok=True)
    if args.adopt and args.adopt.exists():
        print(f"robustness: adopted {adopt(study, args.out, args.adopt)} finished runs from {args.adopt.name}")
    command = portable_command(sys.argv[1:], program="python examples/robustness.py")
    if not args.report_only:
        run_study(study, args.out, workers=args.workers, command=command, spec_text=SPEC.read_text())
    else:
        from tuners.experiments.study_report import write_study_report

        write_study_report(study, args.out, spec_text=SPEC.read_text())
    print(f"robustness: report written to {report(study, args.out, command)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
