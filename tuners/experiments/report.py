"""The reproduction report: Tables 3-5 beside the paper's values, the statistics, Figs. 5-11, CSV and JSON.

``write_report(directory)`` reads ``runs/*.json``, ``references.json`` and ``settings.json`` written by
``quadmpc reproduce`` and writes ``report.md``, ``report.json``, ``runs.csv``, ``tables.csv`` and the figures
(``fig05_spiral_timeseries.png`` ... ``fig11_swarms.png``, ``convergence.png``). It works on a partial
study too (it states how many runs each number rests on).
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from tuners.experiments.plots import convergence_plot
from tuners.experiments.stats import comparison_table

#: The paper's printed Tables 3-5: method -> (mean, std, best, p-value); PID has only its single fitness.
PAPER_TABLES: dict[str, dict[str, tuple[float | None, float | None, float | None, float | None]]] = {
    "spiral": {
        "coop-pso": (36.59, 3.111, 32.17, None), "ga": (39.80, 2.564, 34.16, 0.001),
        "pso": (38.47, 2.052, 35.06, 0.029), "manual PID": (None, None, 40.86, 6.67e-06),
    },
    "composite": {
        "coop-pso": (89.47, 4.075, 82.49, None), "ga": (97.12, 5.076, 84.86, 5.99e-06),
        "pso": (94.97, 6.082, 83.94, 0.002), "manual PID": (None, None, 94.47, 2.72e-05),
    },
    "complex_helical": {
        "coop-pso": (106.81, 4.777, 98.75, None), "ga": (112.25, 5.960, 101.89, 0.003),
        "pso": (110.51, 3.356, 100.19, 0.007), "manual PID": (None, None, 10e05, 0.0),
    },
}  # fmt: skip
TABLE_NUMBER = {"spiral": 3, "composite": 4, "complex_helical": 5}
METHOD_ORDER = ("coop-pso", "ga", "pso")
FIG_NUMBERS = {"spiral": (5, 6), "composite": (7, 8), "complex_helical": (9, 10)}

DIFFERENCES = [
    "Fitness sampling: eq. (35) summed every 0.01 s (the control period); the paper does not state its "
    "sampling, so absolute fitness values are not comparable with its tables: compare rankings and ratios.",
    "Start state: at rest at the origin. The spiral and composite references start 1.1 m and 2.2 m away, so "
    "their initial transient is a large share of every method's fitness; complex helical starts at the origin.",
    "Trajectory durations: spiral 50 s and complex helical 60 s are our choice (the paper gives 80 s only for "
    "the composite).",
    "Parameter ranges: the paper gives none; ours are in quadmpc_env/params.py (BOUNDS). The attainable "
    "fitness depends on them.",
    "The x-y MPC has a tilt bound |u_x|, |u_y| <= sin(0.5 rad) (the paper states no x-y bound).",
    "Three misprints of eq. (6)/(7) are corrected (see quadmpc_env/model.py); the PID of eq. (25) has no "
    "anti-windup, as printed.",
    "GA: MATLAB-style defaults (population 200, elite 10, crossover fraction 0.8, scattered crossover, "
    "Gaussian mutation applied to the decoded values); the paper does not list its GA settings.",
    "PSO: 50 particles x 401 generations = 20,050 flights, the same coefficients as COOP-PSO (Table 2).",
    "Manual PID: our own hand-tuned cascade (baselines/manual_pid.py), not the paper's gains (not published).",
]


#: Where the reproduction's conclusions are tested against the settings the paper leaves open (issue 13).
STUDY_POINTER = (
    "Whether these conclusions survive the settings the paper leaves open (start state, sampling, ranges, tilt "
    "limit, swarm start, budgets, feed-forward, control period, the closest-to-the-paper combination): "
    "[results/study_free_settings/study.md](../study_free_settings/study.md). Its verdict: GA's lead survives every "
    "variant (COOP-PSO's mean is never significantly below GA's on a tuned table); COOP-PSO's robustness advantage of "
    "Table 5 appears only when flights start on the reference."
)


def _load(root: Path) -> tuple[list[dict[str, Any]], dict[str, Any], dict[str, Any]]:
    runs = [json.loads(p.read_text()) for p in sorted((root / "runs").glob("*.json"))]
    refs = json.loads((root / "references.json").read_text()) if (root / "references.json").exists() else {}
    settings = json.loads((root / "settings.json").read_text()) if (root / "settings.json").exists() else {}
    return runs, refs, settings


def samples_for(runs: list[dict[str, Any]], table: str) -> dict[str, list[float]]:
    """Method -> fitness values of one table: tuned-on fitness (Tables 3, 4) or transfer fitness (Table 5)."""
    out: dict[str, list[float]] = {m: [] for m in METHOD_ORDER}
    for r in sorted(runs, key=lambda r: (r["spec"]["tuner"], r["spec"]["seed"])):
        spec = r["spec"]
        if spec["tuner"] not in out:
            continue
        if table == "complex_helical":
            if spec["trajectory"] == "spiral" and "complex_helical" in r.get("transfer", {}):
                out[spec["tuner"]].append(float(r["transfer"]["complex_helical"]["fitness"]))
        elif spec["trajectory"] == table:
            out[spec["tuner"]].append(float(r["best_fitness"]))
    return {m: v for m, v in out.items() if v}


def transfer_divergences(runs: list[dict[str, Any]]) -> dict[str, list[int]]:
    """Method -> ``[diverged, flown]``: how many spiral-tuned parameter sets diverged on complex helical."""
    out: dict[str, list[int]] = {}
    for r in runs:
        t = r.get("transfer", {}).get("complex_helical")
        if r["spec"]["trajectory"] != "spiral" or t is None or r["spec"]["tuner"] not in METHOD_ORDER:
            continue
        c = out.setdefault(r["spec"]["tuner"], [0, 0])
        c[0] += bool(t.get("crashed"))
        c[1] += 1
    return out


def search_dynamics(runs: list[dict[str, Any]], budget: int) -> dict[str, dict[str, dict[str, Any]]]:
    """Trajectory -> method -> how much each run still gained after a quarter of its budget, and resets.

    ``late_gain_pct``: median and max over runs of ``100 (best at budget/4 - final best) / final best``: near
    zero means the search had stalled by then. For COOP-PSO also the median number of generations in which
    each swarm was reset (Algorithm 1's restart when a swarm has collapsed onto its best).
    """
    out: dict[str, dict[str, dict[str, Any]]] = {}
    quarter = budget / 4
    for r in runs:
        h = [e for e in r.get("history", []) if e.get("best_fitness") is not None]
        if not h:
            continue
        traj, tuner = r["spec"]["trajectory"], r["spec"]["tuner"]
        d = out.setdefault(traj, {}).setdefault(tuner, {"gains": [], "reset_mpc": [], "reset_pid": []})
        at_q = next((e["best_fitness"] for e in h if e["evaluations"] >= quarter), h[-1]["best_fitness"])
        final = h[-1]["best_fitness"]
        d["gains"].append(100.0 * (at_q - final) / final if final > 0 else 0.0)
        if "reset_mpc" in h[0]:
            d["reset_mpc"].append(sum(bool(e.get("reset_mpc")) for e in h))
            d["reset_pid"].append(sum(bool(e.get("reset_pid")) for e in h))
    for methods in out.values():
        for d in methods.values():
            g = np.asarray(d.pop("gains"))
            d["runs"] = int(g.size)
            d["late_gain_pct_median"] = float(np.median(g))
            d["late_gain_pct_max"] = float(g.max())
            for k in ("reset_mpc", "reset_pid"):
                v = d.pop(k)
                d[f"{k}_median"] = float(np.median(v)) if v else None
    return out


def _fmt(v: float | None, digits: int = 3) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "-"
    if v != 0 and (abs(v) < 1e-3 or abs(v) >= 1e5):
        return f"{v:.2e}"
    return f"{v:.{digits}f}" if abs(v) < 100 else f"{v:.2f}"


def build_tables(runs: list[dict[str, Any]], refs: dict[str, Any]) -> dict[str, Any]:
    """Tables 3-5 as dicts: our rows (summary, CI, p-values) and the paper's printed rows."""
    tables: dict[str, Any] = {}
    for traj in ("spiral", "composite", "complex_helical"):
        samples = samples_for(runs, traj)
        pid = refs.get("manual_pid", {}).get(traj, {}).get("fitness")
        usable = {m: v for m, v in samples.items() if len(v) >= 2}
        entry: dict[str, Any] = {"n_runs": {m: len(v) for m, v in samples.items()}, "paper": PAPER_TABLES[traj]}
        if "coop-pso" in usable:
            rows = comparison_table(usable, "coop-pso", {"manual PID": float(pid)} if pid is not None else None)
            entry["rows"] = [r.to_dict() for r in rows]
        else:
            entry["rows"] = []
        if traj == "complex_helical":
            entry["transfer_diverged"] = transfer_divergences(runs)
        entry["default_mpc_pid"] = refs.get("default_mpc_pid", {}).get(traj, {}).get("fitness")
        entry["manual_pid"] = pid
        entry["manual_pid_crashed"] = refs.get("manual_pid", {}).get(traj, {}).get("crashed")
        tables[traj] = entry
    return tables


def conclusions(tables: dict[str, Any]) -> list[str]:
    """The paper's claims, each checked against our numbers: held / did not hold, with the figures."""
    out: list[str] = []
    for traj in ("spiral", "composite", "complex_helical"):
        rows = {r["method"]: r for r in tables[traj]["rows"]}
        if "coop-pso" not in rows:
            out.append(f"Table {TABLE_NUMBER[traj]} ({traj}): not enough runs yet.")
            continue
        c = rows["coop-pso"]
        for other in ("ga", "pso"):
            if other not in rows:
                continue
            o = rows[other]
            lower_mean = c["mean"] < o["mean"]
            significant = o["student_pvalue"] is not None and o["student_pvalue"] < 0.03
            sig = significant and lower_mean
            other_way = significant and not lower_mean
            lower_best = c["best"] < o["best"]
            out.append(
                f"Table {TABLE_NUMBER[traj]} ({traj}): COOP-PSO mean {_fmt(c['mean'])} vs {other.upper()} "
                f"{_fmt(o['mean'])} -> lower mean {'HELD' if lower_mean else 'DID NOT HOLD'}; Student p = "
                f"{_fmt(o['student_pvalue'])} (Welch {_fmt(o['welch_pvalue'])}, Mann-Whitney "
                f"{_fmt(o['mann_whitney_pvalue'])}) -> significant at 0.03 {'HELD' if sig else 'DID NOT HOLD'}"
                f"{f' (significant the other way: {other.upper()} is lower)' if other_way else ''}; "
                f"best {_fmt(c['best'])} vs {_fmt(o['best'])} -> lower best {'HELD' if lower_best else 'DID NOT HOLD'}."
            )
        pid = tables[traj]["manual_pid"]
        if traj == "complex_helical":
            div = tables[traj].get("transfer_diverged", {})
            n_div = sum(d for d, _ in div.values())
            n_all = sum(n for _, n in div.values())
            pid_failed = bool(tables[traj]["manual_pid_crashed"])
            out.append(
                f"Table 5 (robustness): spiral-tuned parameters keep tracking complex helical: {n_all - n_div} of "
                f"{n_all} parameter sets flew it without diverging ("
                + ", ".join(f"{m.upper()} {n - d}/{n}" for m, (d, n) in sorted(div.items()))
                + f") -> {'HELD' if n_div == 0 else 'DID NOT HOLD'}. The paper's manual PID fails there (fitness "
                f"1e6); ours {'also diverged' if pid_failed else f'did not fail (fitness {_fmt(pid)})'} -> "
                f"{'HELD' if pid_failed else 'DID NOT HOLD'}."
            )
        if pid is not None:
            beat = all(rows[m]["mean"] < pid for m in METHOD_ORDER if m in rows)
            out.append(
                f"Table {TABLE_NUMBER[traj]} ({traj}): all tuned MPC-PID means below the manual PID's {_fmt(pid)} -> "
                f"{'HELD' if beat else 'DID NOT HOLD'}"
                + (" (the manual PID diverged)" if tables[traj]["manual_pid_crashed"] else "")
                + "."
            )
    return out


def markdown_table(traj: str, entry: dict[str, Any]) -> list[str]:
    n = TABLE_NUMBER[traj]
    lines = [
        f"### Table {n}: {traj}" + (" (robustness: spiral-tuned parameters)" if traj == "complex_helical" else ""),
        "",
        "| method | runs | mean | std | best | 95% CI of mean (bootstrap) | p Student | p Welch | p Mann-Whitney "
        "| paper mean | paper std | paper best | paper p |",
        "|---|---:|---:|---:|---:|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    paper = entry["paper"]
    for r in entry["rows"]:
        m = r["method"]
        pm = paper.get(m, (None, None, None, None))
        if r["value"] is not None:  # the fixed PID value: one-sample test of COOP-PSO against it
            lines.append(
                f"| {m} | 1 | - | - | {_fmt(r['value'])} | - | {_fmt(r['one_sample_pvalue'])} (one-sample) | - | - "
                f"| - | - | {_fmt(pm[2])} | {_fmt(pm[3])} |"
            )
            continue
        ci = f"[{_fmt(r['ci_low'])}, {_fmt(r['ci_high'])}]" if r["ci_low"] is not None else "-"
        lines.append(
            f"| {m} | {r['n']} | {_fmt(r['mean'])} | {_fmt(r['std'])} | {_fmt(r['best'])} | {ci} "
            f"| {_fmt(r['student_pvalue'])} | {_fmt(r['welch_pvalue'])} | {_fmt(r['mann_whitney_pvalue'])} "
            f"| {_fmt(pm[0])} | {_fmt(pm[1])} | {_fmt(pm[2])} | {_fmt(pm[3])} |"
        )
    if entry["default_mpc_pid"] is not None:
        lines.append(f"\nHand-tuned MPC-PID default (`DEFAULT_PARAMS`): {_fmt(entry['default_mpc_pid'])}.")
    return lines


def _select_run(runs: list[dict[str, Any]], traj: str, seed: int = 0) -> dict[str, Any] | None:
    """A randomly selected COOP-PSO run (seeded), as the paper's figures show one of its 20 runs."""
    cands = sorted((r for r in runs if r["spec"]["tuner"] == "coop-pso" and r["spec"]["trajectory"] == traj),
                   key=lambda r: r["spec"]["seed"])  # fmt: skip
    if not cands:
        return None
    return cands[int(np.random.default_rng(seed).integers(len(cands)))]


def _figures(root: Path, runs: list[dict[str, Any]], settings: dict[str, Any]) -> dict[str, str]:
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    import quadmpc_env as q
    from quadmpc_env.plotting import plot_path3d, plot_timeseries

    flight_kw = dict(settings.get("flight", {}))
    figs: dict[str, str] = {}
    chosen = {"spiral": _select_run(runs, "spiral"), "composite": _select_run(runs, "composite")}
    chosen["complex_helical"] = chosen["spiral"]
    for traj, run in chosen.items():
        if run is None:
            continue
        fl = q.fly(np.asarray(run["best_vector"]), traj, **flight_kw)
        a, b = FIG_NUMBERS[traj]
        src = f"COOP-PSO run seed {run['spec']['seed']} tuned on {run['spec']['trajectory']}"
        figs[f"fig{a:02d}"] = plot_timeseries(
            fl, root / f"fig{a:02d}_{traj}_timeseries.png", title=f"Fig. {a} ({traj}): {src}, fitness {fl.fitness:.2f}"
        ).name
        figs[f"fig{b:02d}"] = plot_path3d(
            fl, root / f"fig{b:02d}_{traj}_path3d.png", title=f"Fig. {b} ({traj}): {src}"
        ).name
    # Fig. 11: per-swarm best fitness per generation
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for ax, traj in zip(axes, ("spiral", "composite"), strict=True):
        run = chosen[traj]
        if run is None:
            continue
        h = run["history"]
        gen = [e["generation"] for e in h]
        ax.plot(gen, [e.get("best_fitness_mpc") for e in h], label="MPC swarm (P1)")
        ax.plot(gen, [e.get("best_fitness_pid") for e in h], label="PID swarm (P2)", ls="--")
        ax.set_yscale("log")
        ax.set_xlabel("generation")
        ax.set_ylabel("best fitness")
        ax.set_title(f"Fig. 11 ({traj}): COOP-PSO seed {run['spec']['seed']}")
        ax.legend()
        ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(root / "fig11_swarms.png", dpi=110)
    plt.close(fig)
    figs["fig11"] = "fig11_swarms.png"
    # convergence: median and IQR of best-so-far fitness over runs, per tuner
    panels = {
        traj: {
            m: [r["history"] for r in runs if r["spec"]["tuner"] == m and r["spec"]["trajectory"] == traj]
            for m in METHOD_ORDER
        }
        for traj in ("spiral", "composite")
    }
    convergence_plot(panels, root / "convergence.png")
    figs["convergence"] = "convergence.png"
    return figs


def write_report(directory: str | Path) -> Path:
    """Write every report file into ``directory``; returns the path of ``report.md``."""
    root = Path(directory)
    runs, refs, settings = _load(root)
    tables = build_tables(runs, refs)
    concl = conclusions(tables)
    figs = _figures(root, runs, settings) if runs else {}
    with (root / "runs.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["tuner", "trajectory", "seed", "budget", "evaluations", "best_fitness", "complex_helical_fitness",
                    "complex_helical_crashed", "wall_time_s", "failures"])  # fmt: skip
        for r in sorted(runs, key=lambda r: (r["spec"]["trajectory"], r["spec"]["tuner"], r["spec"]["seed"])):
            t = r.get("transfer", {}).get("complex_helical", {})
            w.writerow([r["spec"]["tuner"], r["spec"]["trajectory"], r["spec"]["seed"], r["budget"], r["evaluations"],
                        r["best_fitness"], t.get("fitness", ""), t.get("crashed", ""), round(r["wall_time"], 2),
                        r["failure_count"]])  # fmt: skip
    with (root / "tables.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        header: list[str] | None = None
        for traj, entry in tables.items():
            for row in entry["rows"]:
                if header is None:
                    header = ["table", "trajectory", *row]
                    w.writerow(header)
                w.writerow([TABLE_NUMBER[traj], traj, *row.values()])
    planned = (
        int(settings.get("runs", 0))
        * len(settings.get("tuners", METHOD_ORDER))
        * len(settings.get("tuned_on", ("spiral", "composite")))
    )
    dynamics = search_dynamics(runs, int(settings.get("budget") or 1))
    report = {"settings": settings, "tables": tables, "conclusions": concl, "figures": figs, "n_runs": len(runs),
              "n_planned": planned, "references": refs, "search_dynamics": dynamics}  # fmt: skip
    (root / "report.json").write_text(json.dumps(report, indent=2, default=float))
    md = ["# Reproduction of Tables 3-5 and Figs. 5-11", ""]
    cmds = settings.get("commands", [])
    if cmds:
        md += ["Produced by:", ""] + [f"    {c['command']}    # started {c['started']}" for c in cmds] + [""]
    md += [
        f"Settings: {settings.get('runs', '?')} runs per method and trajectory, {settings.get('budget', '?')} flights "
        f"per run (every method the same), seeds {settings.get('seed0', 0)}..; flight settings "
        f"{settings.get('flight') or 'defaults'}. Runs finished: {len(runs)}"
        + (
            f" of {planned} planned: **an interim report of a study still running**; every number states how "
            "many runs it rests on."
            if len(runs) < planned
            else f" of {planned}."
        ),
        "",
        "Fitness is eq. (35) sampled every 0.01 s (lower is better). p-values compare each method's sample with "
        "COOP-PSO's (two-sided): Student's two-sample t-test is the paper's test; Welch's t-test and Mann-Whitney U "
        "show whether a conclusion rests on equal variances or normality. The PID row is the paper's one-sample "
        "t-test of COOP-PSO's runs against the single manual-PID fitness.",
        "",
        "## What held and what did not",
        "",
        *[f"- {c}" for c in concl],
        "",
        STUDY_POINTER,
        "",
        "## Tables",
        "",
    ]
    for traj, entry in tables.items():
        md += [*markdown_table(traj, entry), ""]
    if dynamics:
        md += [
            "## Search dynamics",
            "",
            "How much each run still improved after a quarter of its budget (percent of its final best fitness; "
            "near 0 = stalled by then), and for COOP-PSO the median number of generations in which each swarm "
            "was reset (of the run's generations).",
            "",
            "| trajectory | method | runs | late gain median [%] | late gain max [%] | resets MPC swarm "
            "| resets PID swarm |",
            "|---|---|---:|---:|---:|---:|---:|",
        ]
        for traj, methods in dynamics.items():
            for m, d in sorted(methods.items()):
                md.append(
                    f"| {traj} | {m} | {d['runs']} | {d['late_gain_pct_median']:.2f} | {d['late_gain_pct_max']:.2f} "
                    + "".join(
                        f"| {'-' if v is None else f'{v:.0f}'} " for v in (d["reset_mpc_median"], d["reset_pid_median"])
                    )
                    + "|"
                )
        md += [""]
    md += ["## Figures", ""]
    for key, name in figs.items():
        md += [f"![{key}]({name})", ""]
    md += ["## Settings that differ from the paper, and their effect", "", *[f"- {d}" for d in DIFFERENCES], ""]
    md += ["Every run's result (best parameters, history, metrics) is in `runs/*.json`; `runs.csv` and "
           "`tables.csv` summarize them; `report.json` holds every number of this page.", ""]  # fmt: skip
    out = root / "report.md"
    out.write_text("\n".join(md))
    return out


__all__ = [
    "PAPER_TABLES",
    "build_tables",
    "conclusions",
    "samples_for",
    "search_dynamics",
    "transfer_divergences",
    "write_report",
]
