from __future__ import annotations

import json
from pathlib import Path

import pytest

import quadmpc_env as q
from tuners.cli import main


def test_fly_prints_metrics_and_writes_plots(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    params = tmp_path / "p.json"
    params.write_text(json.dumps(q.DEFAULT_PARAMS.to_dict()))
    rc = main(
        ["fly", "--trajectory", "spiral", "--params", str(params), "--duration", "5", "--out", str(tmp_path / "o")]
    )
    assert rc == 0
    out = capsys.readouterr().out
    assert "fitness" in out and "rmse" in out
    rec = json.loads((tmp_path / "o" / "metrics.json").read_text())
    assert rec["metrics"]["fitness"] == q.fly(q.DEFAULT_PARAMS, "spiral", duration=5.0).fitness
    for png in ("timeseries.png", "path3d.png"):
        assert (tmp_path / "o" / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_fly_bad_inputs_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"Qz1": 1.0}))
    assert main(["fly", "--params", str(bad)]) == 2
    assert "missing" in capsys.readouterr().err
    assert main(["fly", "--trajectory", "spirl"]) == 2
    assert "did you mean 'spiral'" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["fly", "--engine", "nope"])


def test_fly_a_waypoint_file_and_plot_the_inputs(tmp_path):
    import json

    from tuners.cli import main

    pts = {"times": [0, 2, 4, 6], "points": [[0, 0, 0], [1, 0, 1], [1, 1, 1.5], [0, 1, 1]]}
    jf = tmp_path / "wp.json"
    jf.write_text(json.dumps(pts))
    cf = tmp_path / "wp.csv"
    cf.write_text("t,x,y,z\n" + "\n".join(f"{t},{p[0]},{p[1]},{p[2]}" for t, p in zip(pts["times"], pts["points"])))
    for f in (jf, cf):
        out = tmp_path / f.suffix[1:]
        assert main(["fly", "--trajectory", str(f), "--out", str(out)]) == 0
        rec = json.loads((out / "metrics.json").read_text())
        assert rec["trajectory"] == "wp" and rec["metrics"]["steps"] == 600
        assert (out / "inputs.png").read_bytes()[:4] == b"\x89PNG"
    bad = tmp_path / "bad.csv"
    bad.write_text("time,x,y,z\n0,0,0,0\n")
    assert main(["fly", "--trajectory", str(bad)]) == 2


def test_fly_under_a_scenario_name_or_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(["fly", "--scenario", "realistic", "--scenario-seed", "3", "--duration", "2", "--out", str(tmp_path)])
    assert rc == 0
    out = capsys.readouterr().out
    assert "scenario realistic, seed 3" in out and "roll_tv" in out and "rotor_rate_rms" in out
    rec = json.loads((tmp_path / "metrics.json").read_text())
    want = q.fly(q.DEFAULT_PARAMS, "spiral", duration=2.0, scenario=q.scenarios.get("realistic").with_seed(3))
    assert rec["metrics"]["fitness"] == want.fitness and rec["scenario"]["seed"] == 3
    assert q.Scenario(**rec["scenario"]) == want.scenario
    spec = tmp_path / "breeze.json"
    spec.write_text(json.dumps({"wind": [2.0, 0.0, 0.0], "motor_tau": 0.03}))
    assert main(["fly", "--scenario", str(spec), "--duration", "2"]) == 0
    assert 'scenario breeze, seed 0: {"wind": [2.0, 0.0, 0.0], "motor_tau": 0.03}' in capsys.readouterr().out
    assert main(["fly", "--scenario", "windyy", "--duration", "2"]) == 2
    assert "did you mean 'windy'" in capsys.readouterr().err
    spec.write_text(json.dumps({"motor_tau": -1}))
    assert main(["fly", "--scenario", str(spec), "--duration", "2"]) == 2
    assert "motor_tau" in capsys.readouterr().err
