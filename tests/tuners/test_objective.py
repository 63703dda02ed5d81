"""FlightObjective's scores, aggregates and multi-objective mode, and the NSGA-II tuner that uses it."""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np
import pytest

from quadmpc_env.errors import InvalidConfig
from quadmpc_env.params import DEFAULT_PARAMS, encode
from tuners import make_tuner, tune
from tuners.errors import EvaluationError, InvalidOption
from tuners.objective import DIVERGED_SCORE, FlightObjective, check_score, flight_score, parse_aggregate

SHORT = {"duration": 2.0}
X0 = np.asarray([encode(DEFAULT_PARAMS), np.zeros(28)])


def test_aggregates_of_scenario_flights() -> None:
    V = np.array([[1.0, 5.0, 2.0, 4.0], [3.0, 3.0, 3.0, 3.0]])
    np.testing.assert_array_equal(parse_aggregate("mean")(V), [3.0, 3.0])
    np.testing.assert_array_equal(parse_aggregate("worst")(V), [5.0, 3.0])
    np.testing.assert_array_equal(parse_aggregate("cvar:0.5")(V), [4.5, 3.0])  # mean of the worst 2 of 4
    np.testing.assert_array_equal(parse_aggregate("cvar:0.3")(V), [4.5, 3.0])  # ceil(1.2) = 2
    np.testing.assert_array_equal(parse_aggregate("cvar:0.25")(V), [5.0, 3.0])
    np.testing.assert_array_equal(parse_aggregate("cvar:1")(V), parse_aggregate("mean")(V))
    for bad in ("median", "cvar:0", "cvar:1.5", "cvar:x", "cvar:", 3):
        with pytest.raises(InvalidConfig, match="aggregate="):
            parse_aggregate(bad)


def test_scores_are_checked_by_name() -> None:
    assert check_score("sed") == "sed" and check_score("rmse") == "rmse"
    with pytest.raises(InvalidConfig, match="did you mean 'sed'"):
        check_score("sde")
    with pytest.raises(InvalidConfig, match="objective"):
        FlightObjective("spiral", objective=[], **SHORT)


def test_the_default_objective_is_eq_35_and_its_description_is_unchanged() -> None:
    plain = FlightObjective("spiral", **SHORT)
    named = FlightObjective("spiral", objective="sed", aggregate="mean", **SHORT)
    assert plain.describe() == named.describe() and "score" not in plain.describe()
    np.testing.assert_array_equal(plain(X0), named(X0))
    assert plain.n_objectives == 1 and plain.evaluate(X0).objectives is None


def _rmse(metrics: dict[str, Any]) -> float:
    return float(metrics["rmse"]) * 100.0


def _raises(metrics: dict[str, Any]) -> float:
    raise RuntimeError("boom")


def test_a_metric_score_and_a_callable_score() -> None:
    sed = FlightObjective("spiral", **SHORT).evaluate(X0)
    rmse = FlightObjective("spiral", objective="rmse", **SHORT).evaluate(X0)
    np.testing.assert_array_equal(rmse.fitness, [m["rmse"] for m in sed.metrics])
    assert [m["sed"] for m in rmse.metrics] == sed.fitness.tolist()  # the flight's eq. (35) stays in the metrics
    custom = FlightObjective("spiral", objective=_rmse, **SHORT)
    np.testing.assert_allclose(custom(X0), 100.0 * rmse.fitness, rtol=0, atol=0)
    assert custom.describe()["score"].endswith("test_objective._rmse")
    with pytest.raises(EvaluationError, match="boom"):
        FlightObjective("spiral", objective=_raises, **SHORT)(X0)


def test_multi_objective_evaluation_and_diverged_flights() -> None:
    obj = FlightObjective("spiral", objective=["sed", "torque_rms"], **SHORT)
    ev = obj.evaluate(X0)
    assert obj.n_objectives == 2 and ev.objectives is not None and ev.objectives.shape == (2, 2)
    np.testing.assert_array_equal(ev.fitness, ev.objectives[:, 0])
    np.testing.assert_array_equal(ev.objectives[:, 1], [m["torque_rms"] for m in ev.metrics])
    # a flight that diverges at once scores the worst on every metric score, whatever it flew
    crash = FlightObjective("spiral", objective=["sed", "torque_rms"], max_position_error=1e-3, **SHORT).evaluate(X0)
    assert all(m["crashed"] for m in crash.metrics)
    np.testing.assert_array_equal(crash.objectives[:, 1], [DIVERGED_SCORE, DIVERGED_SCORE])
    assert flight_score("rmse", {"fitness": 1.0, "crashed": True, "rmse": 0.0}, 10) == DIVERGED_SCORE


def test_nsga2_tunes_two_scores_and_reports_a_non_dominated_front() -> None:
    obj = FlightObjective("spiral", objective=["sed", "torque_rms"], **SHORT)
    r = tune(make_tuner("optuna-nsga2", seed=0, population_size=10), obj, 40)
    assert r.pareto is not None and len(r.pareto) >= 2
    vals = np.array([p["values"] for p in r.pareto])
    for i, a in enumerate(vals):  # nobody on the front dominates anybody else on it
        others = np.delete(vals, i, axis=0)
        assert not np.any(np.all(others <= a, axis=1) & np.any(others < a, axis=1))
    assert vals[:, 0].min() == r.best_fitness and set(r.pareto[0]["params"]) >= {"Qz1", "U4B"}
    json.dumps(r.to_dict(), allow_nan=False)
    again = obj.evaluate(np.array([p["vector"] for p in r.pareto]))  # the values are the flights' values
    np.testing.assert_array_equal(again.objectives, vals)


def test_single_and_multi_objective_mismatches_are_refused_before_flying() -> None:
    multi = FlightObjective("spiral", objective=["sed", "rmse"], **SHORT)
    with pytest.raises(InvalidOption, match="optuna-nsga2"):
        tune(make_tuner("pso", seed=0), multi, 10)
    with pytest.raises(InvalidOption, match="2 objective"):
        tune(make_tuner("optuna-nsga2", seed=0), FlightObjective("spiral", **SHORT), 10)
    with pytest.raises(InvalidOption, match="at least 2"):
        make_tuner("optuna-nsga2", objectives=1)
    assert math.isfinite(multi(X0).sum())


def test_sed_plus_effort_adds_the_documented_weights_on_the_chatter_metrics() -> None:
    from tuners.objective import EFFORT_WEIGHTS

    sed = FlightObjective("spiral", **SHORT).evaluate(X0)
    effort = FlightObjective("spiral", objective="sed+effort", **SHORT)
    ev = effort.evaluate(X0)
    n = effort.n_samples
    for m_sed, m, f in zip(sed.metrics, ev.metrics, ev.fitness, strict=True):
        extra = sum(w * m[k] for k, w in EFFORT_WEIGHTS.items()) * n
        assert f == pytest.approx(m_sed["fitness"] + extra, rel=1e-12)
        assert m["sed"] == m_sed["fitness"] and extra > 0
    assert {"roll_tv", "pitch_tv", "torque_tv"} <= set(EFFORT_WEIGHTS)


def test_scenario_objectives_fly_each_vector_once_per_scenario_seed_and_aggregate() -> None:
    from quadmpc_env import fly, scenarios

    obj = FlightObjective("spiral", scenarios=["windy", "noisy"], scenario_seeds=[0, 5], aggregate="worst", **SHORT)
    assert obj.flights_per_evaluation == 4
    ev = obj.evaluate(X0)
    for row, x in enumerate(X0):
        singles = [fly(x, "spiral", scenario=scenarios.get(n).with_seed(s), **SHORT).fitness
                   for n in ("windy", "noisy") for s in (0, 5)]  # fmt: skip
        assert ev.fitness[row] == max(singles)  # bit for bit: a batch flies what single flights fly
        assert ev.metrics[row]["sed"] == pytest.approx(np.mean(singles)) and ev.metrics[row]["scenarios"] == 4
    mean = FlightObjective("spiral", scenarios=["windy", "noisy"], scenario_seeds=[0, 5], **SHORT)(X0)
    assert np.all(mean <= ev.fitness)  # the mean of four flights never exceeds their worst
    assert obj.describe()["aggregate"] == "worst" and len(obj.describe()["scenarios"]) == 4
    # the ideal objective is untouched by the scenario machinery
    np.testing.assert_array_equal(FlightObjective("spiral", scenarios=["nominal"], **SHORT)(X0),
                                  FlightObjective("spiral", **SHORT)(X0))  # fmt: skip


def test_a_scenario_run_is_reproducible_and_differs_from_the_ideal_one() -> None:
    kw = {"scenarios": ["realistic"], "scenario_seeds": 2, **SHORT}
    a = tune(make_tuner("random", seed=3), FlightObjective("spiral", **kw), budget=8)
    b = tune(make_tuner("random", seed=3), FlightObjective("spiral", **kw), budget=8)
    ideal = tune(make_tuner("random", seed=3), FlightObjective("spiral", **SHORT), budget=8)
    assert a.best_fitness == b.best_fitness and a.best_vector.tolist() == b.best_vector.tolist()
    assert a.best_fitness != ideal.best_fitness
    assert json.loads(json.dumps(a.to_dict()))["objective"]["scenarios"][0]["name"] == "realistic"


def test_scenario_flights_are_labelled_with_the_scenario_flown() -> None:
    """The metrics of a scenario objective's flights name the scenario and seed flown (they said 'nominal', seed 0,
    for every flight: the labels were taken from the ideal case)."""
    import numpy as np

    from tuners.objective import FlightObjective

    x = np.full((1, 28), 0.5)
    windy = FlightObjective("spiral", duration=1.0, scenarios="windy")
    assert (windy.evaluate(x).metrics[0]["scenario"], windy.evaluate(x).metrics[0]["scenario_seed"]) == ("windy", 0)
    seeded = FlightObjective("spiral", duration=1.0, scenarios="realistic", scenario_seeds=[3, 4])
    assert [(f["scenario"], f["scenario_seed"]) for f in seeded.flights(x)] == [("realistic", 3), ("realistic", 4)]
    row = seeded.evaluate(x).metrics[0]  # a row's mean over its flights: the shared name, no single seed
    assert (row["scenario"], row["scenario_seed"], row["scenarios"]) == ("realistic", None, 2)
    assert FlightObjective("spiral", duration=1.0).evaluate(x).metrics[0]["scenario"] == "nominal"
