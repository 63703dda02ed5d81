"""The contract every registered tuner must honour (parametrized over the registry, like Optuna's sampler suite).

ask/tell shapes and validation, refusal of foreign candidates, seeded determinism, the exact budget, resume
identity from every checkpoint, and the JSON state round trip. Analytic objectives only: the simulator is not
involved, so these tests are about the tuners themselves.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from tuners import Tuner, available, make_tuner, tune
from tuners.errors import InvalidState, ProtocolError, TunerError
from tuners.testing import TunerContract, TunerFactory, sphere, steps

NAMES = [*available(), "ng:NGOpt"]


def test_the_registry_has_the_issue_names():
    assert {"coop-pso", "pso", "ga", "random", "fixed"} <= set(NAMES)


class TestContract(TunerContract):
    """The shipped contract suite (:mod:`tuners.testing`), run on every registered tuner."""

    @pytest.fixture(params=NAMES)
    def factory(self, request: pytest.FixtureRequest) -> TunerFactory:
        return TunerFactory(request.param)


class _Forgetful(Tuner):
    """Random search that forgets part of its state: a counter shifts its draws but is not saved."""

    def __init__(self, dim: int = 28, *, seed: int | None = 0, batch_size: int = 4) -> None:
        super().__init__(dim, seed=seed)
        self.batch_size = batch_size
        self._calls = 0

    def _ask(self) -> np.ndarray:
        self._calls += 1
        return np.clip(self._rng.uniform(-1, 1, (self.batch_size, self.dim)) * (1.0 / self._calls), -1, 1)

    def _tell(self, index, fitness) -> None:
        self._record()

    def _get_state(self) -> dict:
        return {}

    def _set_state(self, state) -> None:
        if state != {}:
            raise InvalidState("bad")


class _Unrecorded(Tuner):
    """An option that is validated but never stored: its resume would silently differ."""

    def __init__(self, dim: int = 28, *, seed: int | None = 0, scale: float = 1.0) -> None:
        super().__init__(dim, seed=seed)
        self._scale = float(scale)

    def _ask(self) -> np.ndarray:
        return self._rng.uniform(-1, 1, (3, self.dim)) * self._scale

    def _tell(self, index, fitness) -> None:
        self._record()

    def _get_state(self) -> dict:
        return {}

    def _set_state(self, state) -> None:
        return None


def test_the_contract_suite_fails_a_tuner_whose_resume_differs(tmp_path) -> None:
    suite = TunerContract()
    with pytest.raises(AssertionError, match="resume from checkpoint"):
        suite.test_resume_from_every_checkpoint_is_bit_identical(TunerFactory(_Forgetful), tmp_path)
    with pytest.raises(TunerError, match="must store its option 'scale'"):
        _Unrecorded(scale=0.5)


@pytest.mark.parametrize("name", ["coop-pso", "pso", "ga"])
def test_generation_limit_finishes_the_tuner(name):
    extra = {"population_size": 10} if name == "ga" else {}
    t = make_tuner(name, seed=0, max_generations=2, **extra)
    steps(t, sphere, 100)
    assert t.finished
    assert t.generation == 3  # generations 0 (initial), 1, 2
    with pytest.raises(ProtocolError):
        t.ask()
    r = tune(make_tuner(name, seed=0, max_generations=2, **extra), sphere, 10**6)
    assert r.finished and r.evaluations == t.evaluations


def test_best_fitness_is_never_nan_or_inf_in_results():
    r = tune(make_tuner("random", seed=0), sphere, 120)
    assert math.isfinite(r.best_fitness)
    json.dumps(r.to_dict(), allow_nan=False)


def test_told_rows_are_matched_to_the_asked_batch_lowest_index_first() -> None:
    """_match_rows: the batch as asked (or its prefix) takes the one-comparison path; permuted rows, duplicates
    and foreign rows the per-row lookup; both give each told row the lowest unused asked index."""
    import numpy as np

    from tuners.base import _match_rows

    asked = np.array([[0.1, 0.2], [0.3, 0.4], [0.1, 0.2], [0.5, 0.6]])
    for told, index, foreign in (
        (asked, [0, 1, 2, 3], []),
        (asked[:3], [0, 1, 2], []),
        (asked[[2, 0]], [0, 2], []),  # the two equal rows: lowest index first, whichever was told first
        (asked[[3, 1]], [3, 1], []),
        (np.vstack([asked[:1], [[0.9, 0.9]], asked[:1], asked[:1]]), None, [1, 3]),  # unknown row; one told 3 times
    ):
        got, bad = _match_rows(asked, told)
        assert bad == foreign and (index is None or got.tolist() == index)


def test_told_rows_with_negative_zero_match_bit_for_bit_on_both_paths() -> None:
    import numpy as np

    from tuners.base import _match_rows

    asked = np.array([[-0.0, 0.5], [0.25, 0.5]])
    assert _match_rows(asked, asked.copy())[1] == [] and _match_rows(asked, asked[::-1].copy())[1] == []
    told = asked + 0.0  # -0.0 -> 0.0: a different row, bit for bit, on the fast path as on the slow one
    assert _match_rows(asked, told)[1] == [0] and _match_rows(asked, told[::-1].copy())[1] == [1]
