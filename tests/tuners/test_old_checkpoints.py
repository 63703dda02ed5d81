"""Checkpoints written by the code of commit 9765862 (before the second round) resume bit-identically.

``data/checkpoints_v1`` holds, for every tuner of that commit, a checkpoint taken after two told batches of a run
on the shifted Rastrigin function (and one COOP-PSO run on 1 s spiral flights), plus the result of the same run
uninterrupted, all produced by that commit's code. Resuming each checkpoint with today's code must end with
exactly that result: moving modules, declaring options differently or validating states more strictly must
not change a single number of a run a user already started.
"""

from __future__ import annotations

import gzip
import json
import shutil
from pathlib import Path

import pytest

from tests.cross_machine import assert_same_numbers
from tests.tuners.analytic import rastrigin
from tuners import make_tuner, tune
from tuners.objective import FlightObjective
from tuners.registry import tuner_options

DATA = Path(__file__).parent / "data" / "checkpoints_v1"
EXPECTED = json.loads(gzip.decompress((DATA / "expected.json.gz").read_bytes()))


def _comparable(result) -> dict:
    d = result.to_dict()
    d.pop("wall_time")
    d.pop("executor")
    return d


@pytest.mark.parametrize("tag", sorted(EXPECTED))
def test_a_checkpoint_of_the_first_round_resumes_to_the_uninterrupted_result(tag: str, tmp_path: Path) -> None:
    case = EXPECTED[tag]
    ckpt = tmp_path / "ckpt.json"
    ckpt.write_bytes(gzip.decompress((DATA / f"{tag}.json.gz").read_bytes()))
    objective = rastrigin if case["objective"] == "rastrigin" else FlightObjective("spiral", duration=1.0)
    tuner = make_tuner(case["tuner"], seed=3, **case["options"])
    result = tune(tuner, objective, case["budget"], checkpoint=ckpt, resume=True)
    got = _comparable(result)
    want = dict(case["result"])
    if case["objective"] == "rastrigin":  # the first round reported quadrotor parameters for any 28-D objective
        want["best_params"] = None
    new_options = {k: v for k, v in got["options"].items() if k not in want["options"]}
    defaults = tuner_options(type(tuner))
    assert all(defaults[k] == v for k, v in new_options.items()), new_options  # options added later, at defaults
    got["options"] = {k: v for k, v in got["options"].items() if k in want["options"]}
    if got.get("objective") is not None:  # today's FlightConfig has fields the old one lacked (all at defaults)
        old = want["objective"]["config"]
        got["objective"]["config"] = {k: v for k, v in got["objective"]["config"].items() if k in old}
    if isinstance(got.get("best_metrics"), dict) and isinstance(want.get("best_metrics"), dict):
        # metrics added since (the effort metrics, the scenario flown): the old ones must be the same numbers
        got["best_metrics"] = {k: v for k, v in got["best_metrics"].items() if k in want["best_metrics"]}
    # an RL tuner's training diagnostics (SB3's logged losses, float32 torch) depend on the CPU's math kernels:
    # MKL takes other code paths on this AMD EPYC than on the Intel machine that wrote the data (same torch
    # 2.13.0; measured: PPO's loss and approx_kl differ in the 6th-7th digit, MKL_CBWR does not remove it). They
    # are compared to float32 precision; every candidate, fitness and count stays exact.
    logged = getattr(type(tuner), "_LOGGED", ())
    for g, w in zip(got.get("history", []), want.get("history", []), strict=True):
        for k in logged:
            if isinstance(w.get(k), float) and isinstance(g.get(k), float):
                assert g[k] == pytest.approx(w[k], rel=1e-5, abs=1e-6), (g["generation"], k)
                g[k] = w[k]
    # best_params decode the best vector with np.exp / np.log, whose last digit depends on the CPU's numpy kernels
    # (tests.cross_machine; measured on an AVX2-only AMD EPYC: Qz2 13.978898371972631 against 13.97889837197263)
    if isinstance(got.get("best_params"), dict) and isinstance(want.get("best_params"), dict):
        assert_same_numbers(got["best_params"], want["best_params"])
        got["best_params"] = want["best_params"]
    assert got == want
    shutil.rmtree(tmp_path, ignore_errors=True)
