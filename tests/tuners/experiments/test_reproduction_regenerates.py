"""The committed reproduction (results/reproduction, code 827d603) regenerates with today's engine, bit for bit."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest

from quadmpc_env.bench import numpy_avx512
from tuners.experiments.protocol import PAPER_BUDGET, RunSpec, run_one

RUNS = Path(__file__).resolve().parents[3] / "results" / "reproduction" / "runs.csv"


@pytest.mark.slow
@pytest.mark.skipif(
    not numpy_avx512(),
    reason="the committed runs were written where numpy runs its AVX-512 sin/cos/exp/log kernels; with the C "
    "library's a tuning run can take another path (docs/experiments.md, tests/cross_machine.py)",
)
def test_a_committed_run_regenerates_exactly(tmp_path: Path) -> None:
    """GA on spiral, seed 0 (about a minute): best fitness and its complex-helical transfer flight, exactly."""
    with open(RUNS, newline="") as fh:
        row = next(r for r in csv.DictReader(fh) if (r["tuner"], r["trajectory"], r["seed"]) == ("ga", "spiral", "0"))
    res = run_one(RunSpec("ga", "spiral", 0, PAPER_BUDGET, transfer=("complex_helical",)), tmp_path)
    assert res["best_fitness"] == float(row["best_fitness"])
    assert res["transfer"]["complex_helical"]["fitness"] == float(row["complex_helical_fitness"])
