"""The report of a ``quadmpc study``: per-variant rankings, the claims table, dot plots, CSV and JSON.

For each variant and each table (a trajectory tuned on, or ``trajectory->transfer``: the best vectors of the
runs on ``trajectory`` flown on ``transfer``), the tuners are ranked by mean fitness (lower is better) with a
95 % percentile-bootstrap interval of the mean, the median, the best run and one-sided Welch tests of every
tuner against that table's leader, Holm-corrected over the tuners (as ``quadmpc leaderboard`` does). Each
table also tests every tuner against the *base leader* (the tuner that leads the same table in the base variant)
with two-sided Welch tests, Holm-corrected: whether the base's winner stays ahead, falls behind or ties under the
variant (``vs base leader``: ``better`` / ``worse`` at p < 0.05 after correction, else ``tie``).

A claim ``A < B on STAT`` gets one verdict per variant and table:

* ``mean``: Welch's t-test, one-sided; ``holds`` when A's mean is lower and p < alpha, ``reversed`` when A's mean
  is higher and the test the other way has p < alpha, else ``not significant``;
* ``median``: the same with the Mann-Whitney U test;
* ``best``: A's best run below B's (one number per method: no test; ``holds`` or ``reversed``).

With fewer than two runs per method no test is made (``too few runs``). The claims table then counts, per claim
and table, in how many variants it holds, is reversed, or is not significant.
"""

from __future__ import annotations

import csv
import json
import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from tuners.experiments.leaderboard import rank_trajectory
from tuners.experiments.plots import dot_plot
from tuners.experiments.protocol import is_finished, run_one
from tuners.experiments.stats import holm_bonferroni, mann_whitney_u, welch_t_test
from tuners.run import write_json_atomic

if TYPE_CHECKING:
    from tuners.experiments.study import Claim, Study, Variant

HOLDS, REVERSED, NOT_SIGNIFICANT, TOO_FEW = "holds", "reversed", "not significant", "too few runs"


def table_samples(variant: Variant, table: str, root: Path) -> tuple[dict[str, list[float]], dict[str, int]]:
    """Per tuner, the finished runs' fitness on ``table`` (seed order), and how many of them diverged there."""
    from tuners.experiments.study import EVAL_SEP, TRANSFER_SEP

    traj, _, transfer = table.partition(TRANSFER_SEP)
    traj, _, evaluated = traj.partition(EVAL_SEP)
    values: dict[str, list[float]] = {t: [] for t in variant.tuners}
    crashed: dict[str, int] = dict.fromkeys(variant.tuners, 0)
    for spec in variant.specs():
        if spec.trajectory != traj or not is_finished(spec, root):
            continue
        r = run_one(spec, root)
        if evaluated:
            e = r["evaluation"][spec.evaluation_label(evaluated)]
            values[spec.tuner].append(float(e["mean"]))
            crashed[spec.tuner] += int(e["crashes"] > 0)
        elif transfer:
            m = r["transfer"][transfer]
            values[spec.tuner].append(float(m["fitness"]))
            crashed[spec.tuner] += int(bool(m.get("crashed")))
        else:
            values[spec.tuner].append(float(r["best_fitness"]))
            crashed[spec.tuner] += int(bool((r.get("best_metrics") or {}).get("crashed")))
    return values, crashed


def verdict(claim: Claim, left: Sequence[float], right: Sequence[float]) -> dict[str, Any]:
    """One claim on one table of one variant (see the module docstring)."""
    a, b = np.asarray(left, dtype=np.float64), np.asarray(right, dtype=np.float64)
    out: dict[str, Any] = {"n_left": int(a.size), "n_right": int(b.size), "p": None}
    if a.size == 0 or b.size == 0:
        return {**out, "verdict": TOO_FEW, "left": None, "right": None}
    if claim.statistic == "best":
        lv, rv = float(a.min()), float(b.min())
        return {**out, "left": lv, "right": rv, "verdict": HOLDS if lv < rv else REVERSED}
    stat = np.mean if claim.statistic == "mean" else np.median
    lv, rv = float(stat(a)), float(stat(b))
    out.update(left=lv, right=rv)
    if a.size < 2 or b.size < 2:
        return {**out, "verdict": TOO_FEW}
    test = welch_t_test if claim.statistic == "mean" else mann_whitney_u
    p_less = test(a, b, alternative="less").pvalue
    p_greater = test(a, b, alternative="greater").pvalue
    if lv < rv and p_less < claim.alpha:
        return {**out, "p": float(p_less), "verdict": HOLDS}
    if lv > rv and p_greater < claim.alpha:
        return {**out, "p": float(p_greater), "verdict": REVERSED}
    return {**out, "p": float(min(p_less, p_greater)), "verdict": NOT_SIGNIFICANT}


def against_base_leader(table: dict[str, Any], leader: str, alpha: float = 0.05) -> None:
    """Set ``base_leader`` on ``table`` and, on each of its rows, ``p_base_holm`` and ``vs_base_leader``."""
    table["base_leader"] = leader
    values = table["values"]
    lx = np.asarray(values.get(leader, []), dtype=np.float64)
    others = [r for r in table["rows"] if r["method"] != leader and len(values[r["method"]]) >= 2]
    for r in table["rows"]:
        r["p_base_holm"], r["vs_base_leader"] = None, ("base leader" if r["method"] == leader else None)
    if lx.size < 2 or not others:
        return
    ps = [welch_t_test(np.asarray(values[r["method"]], dtype=np.float64), lx).pvalue for r in others]
    for r, q in zip(others, holm_bonferroni(ps), strict=True):
        r["p_base_holm"] = float(q)
        worse = r["mean"] > float(lx.mean())
        r["vs_base_leader"] = ("worse" if worse else "better") if q < alpha else "tie"


def reference_flights(flight: dict[str, Any]) -> dict[str, Any]:
    """The manual PID cascade and the hand-tuned MPC-PID default on the paper's three trajectories, flown at a
    variant's flight settings (each derivative filter N capped at 1/dt, which keeps the Euler filter's pole in
    [0, 1) when a variant slows the control period down)."""
    import dataclasses

    from baselines.manual_pid import MANUAL_PID_GAINS
    from quadmpc_env import DEFAULT_PARAMS, FlightConfig, fly
    from quadmpc_env.pid_cascade import fly_cascade

    config = FlightConfig.from_kwargs(None, **flight)

    def capped(p: Any) -> Any:
        names = [f.name for f in dataclasses.fields(p) if f.name.startswith("N_")]
        return dataclasses.replace(p, **{n: min(getattr(p, n), 1.0 / config.dt) for n in names})

    out: dict[str, Any] = {"manual_pid": {}, "default_mpc_pid": {}}
    for traj in ("spiral", "composite", "complex_helical"):
        out["manual_pid"][traj] = fly_cascade(capped(MANUAL_PID_GAINS), traj, config).metrics
        out["default_mpc_pid"][traj] = fly(capped(DEFAULT_PARAMS), traj, config).metrics
    return out


def paper_tables(variant: Variant, root: Path) -> dict[str, Any]:
    """Tables 3-5 of a variant as the reproduction report builds them (the paper's figures beside), with the
    paper's claims checked: ``{"tables": ..., "conclusions": [...]}``."""
    from tuners.experiments.report import build_tables, conclusions

    runs = [run_one(s, root) for s in variant.specs() if is_finished(s, root)]
    tables = build_tables(runs, reference_flights(variant.flight))
    return {"tables": tables, "conclusions": conclusions(tables)}


def analyse(study: Study, root: Path) -> dict[str, Any]:
    """Rankings per variant and table, claim verdicts, and the claims summary (JSON-safe)."""
    variants: dict[str, Any] = {}
    for v in study.variants:
        tables: dict[str, Any] = {}
        for table in v.tables():
            values, crashed = table_samples(v, table, root)
            present = {t: x for t, x in values.items() if x}
            rows = rank_trajectory(present) if present else []
            for row in rows:
                row["median"] = float(np.median(values[row["method"]]))
                row["diverged"] = crashed[row["method"]]
            tables[table] = {"rows": rows, "values": values, "planned_seeds": len(v.seeds)}
        variants[v.name] = {"label": v.label, "overrides": v.overrides, "budget": v.budget, "tables": tables}
        if v.paper_tables:
            variants[v.name]["paper"] = paper_tables(v, root)
    base = variants.get(study.variants[0].name, {}).get("tables", {}) if study.variants else {}
    for vr in variants.values():
        for table, tr in vr["tables"].items():
            base_rows = base.get(table, {}).get("rows") or tr["rows"]
            if base_rows:
                against_base_leader(tr, base_rows[0]["method"])
    claims: list[dict[str, Any]] = []
    for c in study.claims:
        entry: dict[str, Any] = {"claim": c.text, "alpha": c.alpha, "statistic": c.statistic, "per_variant": {}}
        counts: dict[str, dict[str, int]] = {}
        for v in study.variants:
            per: dict[str, Any] = {}
            for table in c.tables or v.trajectories:
                if table not in variants[v.name]["tables"]:
                    continue  # a table the variant does not fly (e.g. composite in a spiral-only variant)
                values = variants[v.name]["tables"][table]["values"]
                per[table] = verdict(c, values[c.left], values[c.right])
                tally = counts.setdefault(table, {HOLDS: 0, REVERSED: 0, NOT_SIGNIFICANT: 0, TOO_FEW: 0})
                tally[per[table]["verdict"]] += 1
            entry["per_variant"][v.name] = per
        entry["counts"] = counts
        claims.append(entry)
    return {"variants": variants, "claims": claims}


def _fmt(v: float | None, digits: int = 4) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    return f"{v:.3g}" if abs(v) < 1e-3 and v != 0 else f"{v:.{digits}g}"


def write_study_report(
    study: Study, directory: str | os.PathLike[str], *, commands: Sequence[dict[str, str]] = (), spec_text: str = ""
) -> Path:
    """study.md, study.json, runs.csv, rankings.csv, claims.csv and plots/<variant>.png; returns study.md."""
    root = Path(directory)
    result = analyse(study, root)
    plots = root / "plots"
    plots.mkdir(parents=True, exist_ok=True)
    for v in study.variants:
        tables = result["variants"][v.name]["tables"]
        dot_plot(
            {t: tr["values"] for t, tr in tables.items()}, {t: tr["rows"] for t, tr in tables.items()},
            plots / f"{v.name}.png", methods=v.tuners,
            title=f"variant {v.name}: runs (dots), mean with 95% bootstrap CI (black)",
        )  # fmt: skip
    write_json_atomic(root / "study.json", result, indent=1)
    with (root / "runs.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["variant", "tuner", "trajectory", "seed", "budget", "evaluations", "best_fitness", "transfer",
                    "transfer_fitness", "transfer_crashed", "failures", "key"])  # fmt: skip
        for v in study.variants:
            for s in v.specs():
                if not is_finished(s, root):
                    continue
                r = run_one(s, root)
                for x in s.transfer or (None,):
                    m = r["transfer"][x] if x else {}
                    w.writerow([v.name, s.tuner, s.trajectory, s.seed, s.budget, r["evaluations"], r["best_fitness"],
                                x or "", m.get("fitness", ""), m.get("crashed", ""), r.get("failure_count", 0),
                                s.key])  # fmt: skip
    with (root / "rankings.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        keys = ["rank", "method", "n", "mean", "std", "median", "best", "ci_low", "ci_high", "p_vs_leader", "p_holm",
                "significantly_worse", "diverged", "vs_base_leader", "p_base_holm"]  # fmt: skip
        w.writerow(["variant", "table", *keys])
        for name, vr in result["variants"].items():
            for table, tr in vr["tables"].items():
                for row in tr["rows"]:
                    w.writerow([name, table, *(row.get(k) for k in keys)])
    with (root / "claims.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["claim", "variant", "table", "verdict", "left", "right", "p", "n_left", "n_right"])
        for c in result["claims"]:
            for name, per in c["per_variant"].items():
                for table, vd in per.items():
                    w.writerow([c["claim"], name, table, vd["verdict"], vd["left"], vd["right"], vd["p"],
                                vd["n_left"], vd["n_right"]])  # fmt: skip
    md = _markdown(study, result, commands, spec_text)
    out = root / "study.md"
    out.write_text(md)
    return out


def _markdown(study: Study, result: dict[str, Any], commands: Sequence[dict[str, str]], spec_text: str) -> str:
    lines = ["# Study", ""]
    if commands:
        lines += ["Produced by:", "", *[f"    {c['command']}    # started {c['started']}" for c in commands], ""]
    if spec_text:
        lines += ["The spec:", "", "```toml", spec_text.rstrip(), "```", ""]
    lines += [
        "Fitness: eq. (35) at each variant's settings (lower is better). Tests: one-sided Welch (means) or "
        "Mann-Whitney (medians) at each claim's alpha; rankings test every tuner against its table's leader, "
        "Holm-corrected over the tuners; intervals are 95 % percentile bootstraps of the mean.",
        "",
        "## Claims",
        "",
    ]
    for c in result["claims"]:
        lines += [f"### {c['claim']} (alpha {c['alpha']})", ""]
        lines += ["| table | holds | reversed | not significant | too few runs |", "|---|---:|---:|---:|---:|"]
        for table, k in c["counts"].items():
            lines.append(f"| {table} | {k[HOLDS]} | {k[REVERSED]} | {k[NOT_SIGNIFICANT]} | {k[TOO_FEW]} |")
        lines += ["", "| variant | table | verdict | left | right | p |", "|---|---|---|---:|---:|---:|"]
        for name, per in c["per_variant"].items():
            for table, vd in per.items():
                vals = f"{_fmt(vd['left'])} | {_fmt(vd['right'])} | {_fmt(vd['p'], 3)}"
                lines.append(f"| {name} | {table} | {vd['verdict']} | {vals} |")
        lines.append("")
    lines += ["## Variants", ""]
    for v in study.variants:
        vr = result["variants"][v.name]
        title = f"### {v.name}" + (f": {v.label}" if v.label else "")
        lines += [title, "", f"Overrides: `{json.dumps(vr['overrides']) if vr['overrides'] else 'none (the base)'}`; "
                  f"{v.budget} flights per run; plot: `plots/{v.name}.png`.", ""]  # fmt: skip
        for table, tr in vr["tables"].items():
            n_done = sum(len(x) for x in tr["values"].values())
            lines += [f"**{table}** ({n_done} of {len(v.tuners) * tr['planned_seeds']} runs)", ""]
            lines += [f"| rank | tuner | runs | mean | 95% CI | std | median | best | diverged | p vs leader (Holm) "
                      f"| vs base leader ({tr.get('base_leader', '-')}) | p (Holm) |",
                      "|---:|---|---:|---:|---|---:|---:|---:|---:|---:|---|---:|"]  # fmt: skip
            for r in tr["rows"]:
                ci = f"[{_fmt(r['ci_low'])}, {_fmt(r['ci_high'])}]" if r["ci_low"] is not None else "-"
                mark = " *" if r["significantly_worse"] else ""
                lines.append(
                    f"| {r['rank']:g} | {r['method']}{mark} | {r['n']} | {_fmt(r['mean'])} | {ci} | {_fmt(r['std'])} "
                    f"| {_fmt(r['median'])} | {_fmt(r['best'])} | {r['diverged']} | {_fmt(r['p_holm'], 3)} "
                    f"| {r.get('vs_base_leader') or '-'} | {_fmt(r.get('p_base_holm'), 3)} |"
                )
            lines.append("")
        if "paper" in vr:
            from tuners.experiments.report import markdown_table

            lines += [f"#### Tables 3-5 in variant {v.name}, beside the paper's", "",
                      *[f"- {c}" for c in vr["paper"]["conclusions"]], ""]  # fmt: skip
            for traj, entry in vr["paper"]["tables"].items():
                lines += [*markdown_table(traj, entry), ""]
    return "\n".join(lines)


__all__ = ["analyse", "table_samples", "verdict", "write_study_report"]
