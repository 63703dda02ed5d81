"""A job tuned under a scenario (the job body's ``scenario``): it runs the FlightObjective a local tune would,
shows its conditions, refuses bad ones naming the field, and a store of the earlier schema gains the column."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import sqlalchemy as sa

from tests.tuners.service.conftest import AUTH, SMALL_JOB, TESTCLIENT_WARNING, make_client, make_config, wait_for
from tuners import FlightObjective, make_tuner, tune
from tuners.service import create_app
from tuners.service.db import SCHEMA_VERSION, create_schema

pytestmark = pytest.mark.filterwarnings(TESTCLIENT_WARNING)


@pytest.fixture
def client(tmp_path: Path) -> Iterator[Any]:
    with make_client(create_app(make_config(tmp_path, workers=1))) as c:
        yield c


@pytest.fixture
def idle(tmp_path: Path) -> Iterator[Any]:
    with make_client(create_app(make_config(tmp_path), start_workers=False)) as c:
        yield c


def test_a_scenario_job_gives_the_result_of_the_same_local_run(client: Any) -> None:
    scenario = {"name": "realistic", "seeds": 2, "aggregate": "worst"}
    body = {**SMALL_JOB, "tuner": "random", "options": {}, "budget": 12, "scenario": scenario}
    job = client.post("/v1/jobs", json=body, headers=AUTH).json()
    assert job["scenario"] == scenario

    def done() -> dict[str, Any] | None:
        j = client.get(f"/v1/jobs/{job['id']}", headers=AUTH).json()
        return j if j["status"] in ("succeeded", "failed", "cancelled") else None

    out = wait_for(done, timeout=180)
    assert out["status"] == "succeeded", out
    objective = FlightObjective(
        "spiral", duration=SMALL_JOB["duration"], scenarios=["realistic"], scenario_seeds=2, aggregate="worst"
    )
    ref = tune(make_tuner("random", seed=SMALL_JOB["seed"], budget=12), objective, budget=12)
    assert out["best_fitness"] == ref.best_fitness
    ideal = tune(
        make_tuner("random", seed=SMALL_JOB["seed"], budget=12),
        FlightObjective("spiral", duration=SMALL_JOB["duration"]),
        budget=12,
    )
    assert out["best_fitness"] != ideal.best_fitness  # the conditions changed the flights


@pytest.mark.parametrize(
    ("scenario", "field"),
    [
        ({"name": "stormy"}, "name"),
        ({"name": "windy", "seeds": 0}, "seeds"),
        ({"name": "windy", "seeds": 99}, "seeds"),
        ({"name": "windy", "aggregate": "median"}, "aggregate"),
        ({"name": "windy", "aggregate": "cvar:2"}, "aggregate"),
        ({"name": "windy", "gusts": 3}, "gusts"),
    ],
)
def test_a_bad_scenario_is_a_422_naming_the_field(idle: Any, scenario: dict[str, Any], field: str) -> None:
    r = idle.post("/v1/jobs", json={**SMALL_JOB, "scenario": scenario}, headers=AUTH)
    assert r.status_code == 422, r.text
    locs = [tuple(e["loc"]) for e in r.json()["detail"]]
    assert any(loc[:2] == ("body", "scenario") and field in loc for loc in locs), locs


def test_the_named_scenarios_are_listed(idle: Any) -> None:
    listed = idle.get("/v1/scenarios").json()
    from quadmpc_env.scenarios import NAMES

    assert [s["name"] for s in listed] == list(NAMES)
    realistic = next(s for s in listed if s["name"] == "realistic")["settings"]
    assert realistic["motor_tau"] > 0 and realistic["turbulence"] > 0


def test_a_store_of_schema_version_1_gains_the_scenario_column(tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 'old.sqlite3'}"
    engine = sa.create_engine(url)
    create_schema(engine)
    with engine.begin() as conn:  # make it what version 1 wrote: no scenario column, version 1
        conn.exec_driver_sql("ALTER TABLE jobs DROP COLUMN scenario")
        conn.exec_driver_sql("UPDATE meta SET value = '1' WHERE key = 'schema_version'")
    create_schema(engine)
    cols = {c["name"] for c in sa.inspect(engine).get_columns("jobs")}
    assert "scenario" in cols
    with engine.connect() as conn:
        version = conn.exec_driver_sql("SELECT value FROM meta WHERE key = 'schema_version'").scalar()
    assert version == str(SCHEMA_VERSION) == "2"
    engine.dispose()
