"""Runs under scenarios: keys that tell them apart, held-out evaluations, the robust leaderboard track, and a
study's ``traj@scenario`` tables."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tuners.errors import InvalidOption
from tuners.experiments.protocol import HELD_OUT_SEED0, RunSpec, run_one

FLIGHT = {"duration": 1.5}
REALISTIC = {"scenarios": ["realistic"], "scenario_seeds": 2}


def test_a_scenario_changes_the_key_and_an_ideal_run_keeps_its_earlier_key() -> None:
    ideal = RunSpec("random", "spiral", 0, 8, flight=FLIGHT)
    assert "scenario" not in ideal.fingerprint  # so the keys of runs made before scenarios still match
    tuned = RunSpec("random", "spiral", 0, 8, flight=FLIGHT, scenario=REALISTIC)
    worst = RunSpec("random", "spiral", 0, 8, flight=FLIGHT, scenario={**REALISTIC, "aggregate": "worst"})
    assert len({ideal.key, tuned.key, worst.key}) == 3
    # the held-out evaluation changes nothing the run computes
    assert RunSpec("random", "spiral", 0, 8, flight=FLIGHT, evaluate={"scenarios": ["windy"]}).key == ideal.key


@pytest.mark.parametrize(
    ("kwargs", "word"),
    [({"scenario": {"scenario": "windy"}}, "scenario keys"), ({"evaluate": {"seeds": 3}}, "evaluate=")],
)
def test_bad_scenario_settings_are_refused_naming_them(kwargs: dict[str, object], word: str) -> None:
    with pytest.raises(InvalidOption, match=word):
        RunSpec("random", "spiral", 0, 8, **kwargs)  # type: ignore[arg-type]


def test_a_held_out_evaluation_flies_the_best_vector_at_seeds_never_trained_on(tmp_path: Path) -> None:
    spec = RunSpec("random", "spiral", 0, 6, flight=FLIGHT, scenario=REALISTIC,
                   evaluate={"scenarios": ["realistic", "nominal"], "seeds": 3})  # fmt: skip
    assert spec.held_out_seeds() == [HELD_OUT_SEED0, HELD_OUT_SEED0 + 1, HELD_OUT_SEED0 + 2]
    r = run_one(spec, tmp_path)
    e = r["evaluation"][spec.evaluation_label("realistic")]
    assert e["seeds"] == spec.held_out_seeds() and len(e["fitness"]) == 3
    assert len(set(e["fitness"])) == 3  # three realizations, three flights
    assert e["mean"] == pytest.approx(np.mean(e["fitness"])) and e["worst"] == max(e["fitness"])
    assert max(e["fitness"]) >= e["cvar_0.2"] >= e["mean"]
    nominal = r["evaluation"][spec.evaluation_label("nominal")]
    assert len(set(nominal["fitness"])) == 1  # the ideal flight has nothing random
    assert e["roll_tv"] is not None and e["roll_tv"] > 0
    # a finished run asked for another evaluation gets it added, its tuning result untouched
    more = RunSpec(spec.tuner, spec.trajectory, 0, 6, flight=FLIGHT, scenario=REALISTIC,
                   evaluate={"scenarios": ["windy"], "seeds": 3})  # fmt: skip
    r2 = run_one(more, tmp_path)
    assert r2["best_fitness"] == r["best_fitness"] and more.evaluation_label("windy") in r2["evaluation"]


def test_the_robust_leaderboard_ranks_on_the_held_out_flights(tmp_path: Path) -> None:
    cmd = [sys.executable, "-m", "tuners.cli", "leaderboard", "--tuners", "random,fixed", "--trajectories", "spiral",
           "--budget", "4", "--seeds", "2", "--duration", "1.5", "--workers", "1", "--scenario", "realistic",
           "--train-scenario-seeds", "2", "--eval-scenario-seeds", "3", "--out", str(tmp_path)]  # fmt: skip
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr
    board = json.loads((tmp_path / "leaderboard.json").read_text())
    robust = board["meta"]["robust"]
    assert robust["eval_seeds"] == [HELD_OUT_SEED0, HELD_OUT_SEED0 + 1, HELD_OUT_SEED0 + 2]
    assert robust["train_seeds"] == [0, 1]
    results = [json.loads(p.read_text()) for p in (tmp_path / "runs").glob("*.json")]
    held = {}
    for r in results:
        (e,) = r["evaluation"].values()
        held.setdefault(r["spec"]["tuner"], []).append(e["mean"])
    for row in board["trajectories"]["spiral"]:
        assert row["mean"] == pytest.approx(np.mean(held[row["method"]]))  # ranked on held-out, not training
    assert "held-out scenario seeds" in (tmp_path / "leaderboard.md").read_text()
    again = subprocess.run(cmd, capture_output=True, text=True, timeout=900)
    assert again.returncode == 0 and "0 to go" in again.stdout


def test_a_bad_scenario_name_is_refused_before_any_run(tmp_path: Path) -> None:
    cmd = [sys.executable, "-m", "tuners.cli", "leaderboard", "--tuners", "random", "--budget", "4", "--seeds", "1",
           "--scenario", "stormy", "--out", str(tmp_path)]  # fmt: skip
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2 and "stormy" in proc.stderr
    assert not (tmp_path / "runs").exists()


def test_a_study_reports_held_out_tables_and_checks_claims_on_them(tmp_path: Path) -> None:
    from tuners.experiments.study import parse_spec, run_study

    study = parse_spec({
        "base": {"tuners": ["random", "fixed"], "trajectories": ["spiral"], "seeds": 2, "budget": 4,
                 "duration": 1.5, "evaluate": {"scenarios": ["windy"], "seeds": 2}},
        "variants": {"tuned_windy": {"scenario": {"scenarios": ["windy"], "scenario_seeds": 2}}},
        "claims": [{"claim": "random < fixed on mean", "tables": ["spiral@windy"]}],
    })  # fmt: skip
    assert study.variants[0].tables() == ["spiral", "spiral@windy"]
    run_study(study, tmp_path, workers=1, log=lambda _: None)
    result = json.loads((tmp_path / "study.json").read_text())
    for variant in ("base", "tuned_windy"):
        table = result["variants"][variant]["tables"]["spiral@windy"]
        assert all(len(v) == 2 for v in table["values"].values())
        assert result["claims"][0]["per_variant"][variant]["spiral@windy"]["n_left"] == 2
    with pytest.raises(Exception, match="scenario"):
        parse_spec({"base": {"tuners": ["random"], "trajectories": ["spiral"], "seeds": 1, "budget": 4,
                             "scenario": {"scenario": "windy"}}})  # fmt: skip
