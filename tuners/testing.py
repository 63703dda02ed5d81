"""The contract every tuner must honour, shipped for plug-in authors (as ``optuna.testing`` ships its sampler tests).

Subclass :class:`TunerContract` in a test module of your own and name your tuner; pytest then runs the whole
suite on it::

    # tests/test_my_tuner.py
    from tuners.testing import TunerContract

    class TestMyTuner(TunerContract):
        tuner = "my_package.my_module:MyTuner"   # or the class itself, or a registered name
        options = {"population": 10}              # constructor options for every test (optional)

The suite checks the ask/tell protocol (shapes, the box, order, validation of what is told, refusal of
candidates that were not asked for, prefixes and subsets), that ``best`` is the best told, seeded determinism,
the exact flight budget, the history records, the JSON state round trip (also with a batch outstanding), that
states of other configurations are refused, that a run resumed from *every* checkpoint ends bit-identically,
that options rebuild the tuner and that unknown options are refused by name. Analytic objectives only (a
shifted sphere and Rastrigin in 28 dimensions): the simulator is not involved, so a failure is the tuner's.

A tuner that does not use its seed (a fixed vector) sets the class attribute ``uses_seed = False``. The suite
needs pytest (the ``dev`` extra).
"""

from __future__ import annotations

import itertools
import json
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

try:
    import pytest
except ImportError as exc:  # pragma: no cover - the suite is for test runs
    raise ImportError("tuners.testing needs pytest: pip install 'quadmpc[dev]' (or pytest)") from exc

from quadmpc_env._types import FloatArray
from tuners.base import Tuner
from tuners.errors import InvalidOption, InvalidState, InvalidTell, ProtocolError, UnknownOption
from tuners.objective import Evaluation
from tuners.registry import get_tuner_class, make_tuner, tuner_options
from tuners.run import TuneResult, tune

DIM = 28
#: The optimum of the test functions: inside the box, off-centre, different in every coordinate.
SHIFT = 0.4 * np.sin(np.arange(1, DIM + 1))


def sphere(X: FloatArray) -> FloatArray:
    """Shifted sphere on the normalized box, minimum 0 at :data:`SHIFT`."""
    return np.asarray(np.sum((np.atleast_2d(X) - SHIFT) ** 2, axis=1), dtype=np.float64)


def rastrigin(X: FloatArray) -> FloatArray:
    """Shifted Rastrigin: ``z = 2.56 (x - shift)`` in [-3.6, 3.6], minimum 0 at :data:`SHIFT`."""
    z = 2.56 * (np.atleast_2d(X) - SHIFT)
    return np.asarray(10.0 * z.shape[1] + np.sum(z**2 - 10.0 * np.cos(2.0 * np.pi * z), axis=1), dtype=np.float64)


def objective_values(f: Callable[[FloatArray], FloatArray], X: FloatArray, n_objectives: int = 1) -> FloatArray:
    """What a tuner is told for ``X``: ``f(X)`` ``(n,)``, or for a multi-objective tuner ``(n, m)`` with ``f`` first
    and conflicting spheres centred elsewhere after it (so the Pareto front is not one point)."""
    f0 = f(X)
    if n_objectives == 1:
        return f0
    A = np.atleast_2d(X)
    cols = [f0] + [np.sum((A + SHIFT * (k / (n_objectives - 1)) - 0.3) ** 2, axis=1) for k in range(1, n_objectives)]
    return np.stack(cols, axis=1)


class Counting:
    """An objective that records every batch it evaluated (``n_objectives`` > 1: a multi-objective one, see
    :func:`objective_values`)."""

    def __init__(self, f: Callable[[FloatArray], FloatArray] = sphere, n_objectives: int = 1) -> None:
        self.f = f
        self.n_objectives = n_objectives
        self.batches: list[FloatArray] = []

    def __call__(self, X: FloatArray) -> FloatArray:
        return self.evaluate(X).fitness

    def evaluate(self, X: FloatArray) -> Evaluation:
        self.batches.append(np.array(X))
        V = objective_values(self.f, X, self.n_objectives)
        if self.n_objectives == 1:
            return Evaluation(fitness=V)
        return Evaluation(fitness=V[:, 0].copy(), objectives=V)

    @property
    def rows(self) -> int:
        return sum(len(b) for b in self.batches)


@dataclass(frozen=True)
class TunerFactory:
    """Builds the tuner under test: ``factory(seed=..., **more_options)``."""

    spec: Any
    options: dict[str, Any] = field(default_factory=dict)
    dim: int = DIM

    @property
    def cls(self) -> type[Tuner]:
        return self.spec if isinstance(self.spec, type) else get_tuner_class(self.spec)

    @property
    def name(self) -> str:
        return self.cls.name

    def __call__(self, seed: int | None = 0, **options: Any) -> Tuner:
        opts = {**self.options, **options}
        if isinstance(self.spec, type):
            built: Tuner = self.spec(self.dim, seed=seed, **opts)
            return built
        return make_tuner(self.spec, self.dim, seed=seed, **opts)

    def batch_size(self) -> int:
        return len(self(seed=0).ask())

    @property
    def n_objectives(self) -> int:
        return self(seed=0).n_objectives

    def objective(self, f: Callable[[FloatArray], FloatArray] = sphere) -> Counting:
        """``f`` as an objective for :func:`tune` with as many objectives as the tuner takes."""
        return Counting(f, self.n_objectives)

    def odd_budget(self) -> int:
        """Four and a half first batches: about five batches, the last one truncated (in batches, not flights, so
        that tuners with expensive steps stay cheap to test)."""
        k = self.batch_size()
        return 4 * k + max(1, k // 2)


def comparable(result: TuneResult) -> dict[str, Any]:
    """A result without what may differ between identical runs (wall time, executor)."""
    d = result.to_dict()
    d.pop("wall_time")
    d.pop("executor")
    return d


def steps(tuner: Tuner, f: Callable[[FloatArray], FloatArray], n: int) -> list[FloatArray]:
    """Run ``n`` ask/tell steps with objective ``f`` (:func:`objective_values` for the tuner); returns the asked
    batches."""
    asked = []
    for _ in range(n):
        if tuner.finished:
            break
        X = tuner.ask()
        asked.append(X)
        tuner.tell(X, told(tuner, f, X))
    return asked


def told(tuner: Tuner, f: Callable[[FloatArray], FloatArray], X: FloatArray) -> FloatArray:
    """What ``tuner`` is told for ``X`` with objective ``f`` (see :func:`objective_values`)."""
    return objective_values(f, X, tuner.n_objectives)


class TunerContract:
    """The contract suite: subclass it, set :attr:`tuner` (and :attr:`options`), and pytest runs every test.

    Attributes:
        tuner: a registered name, an import path ``"package.module:Class"``, or the class itself.
        options: constructor options used by every test.
        dim: the number of parameters the tuner is tested with (28, the quadrotor's).
    """

    tuner: ClassVar[Any] = None
    options: ClassVar[dict[str, Any]] = {}
    dim: ClassVar[int] = DIM

    @pytest.fixture
    def factory(self) -> TunerFactory:
        """The tuner under test; override it (e.g. parametrized) to run the suite on several tuners."""
        if self.tuner is None:
            raise TypeError(f"{type(self).__name__}: set the class attribute 'tuner' to the tuner under test")
        return TunerFactory(self.tuner, dict(self.options), self.dim)

    # -- ask/tell ------------------------------------------------------------------------------------------
    def test_ask_shape_dtype_box(self, factory: TunerFactory) -> None:
        t = factory(seed=0)
        X = t.ask()
        assert X.dtype == np.float64 and X.ndim == 2 and X.shape[1] == factory.dim and X.shape[0] >= 1
        assert np.all(np.isfinite(X)) and np.all(np.abs(X) <= 1.0)
        assert t.pending is not None and np.array_equal(t.pending, X)

    def test_every_asked_batch_stays_in_the_box(self, factory: TunerFactory) -> None:
        t = factory(seed=3)
        for X in steps(t, rastrigin, 10):
            assert np.all(np.abs(X) <= 1.0)

    def test_protocol_order(self, factory: TunerFactory) -> None:
        t = factory(seed=0)
        with pytest.raises(ProtocolError):
            t.tell(np.zeros((1, factory.dim)), told(t, sphere, np.zeros((1, factory.dim))))
        with pytest.raises(ProtocolError):
            _ = t.best
        X = t.ask()
        with pytest.raises(ProtocolError):
            t.ask()
        t.tell(X, told(t, sphere, X))
        assert t.pending is None

    def test_tell_validates_shapes_and_fitness(self, factory: TunerFactory) -> None:
        t = factory(seed=0)
        X = t.ask()
        f = told(t, sphere, X)
        bad_calls: list[tuple[Any, Any]] = [
            (X[:, :-1], f),  # wrong width
            (X, f[:-1] if len(f) > 1 else np.zeros((2, *f.shape[1:]))),  # fitness length
            (X, np.full(f.shape, np.nan)),  # non-finite
            (X, np.full(f.shape, np.inf)),
            (np.zeros((0, factory.dim)), np.zeros(0)),  # nothing told
            (np.vstack([X, X]), np.concatenate([f, f])),  # more rows than asked
            ("not numbers", f),
        ]
        for C, F in bad_calls:
            with pytest.raises(InvalidTell):
                t.tell(C, F)
            assert t.pending is not None  # a refused tell leaves the batch outstanding
        t.tell(X, f)

    def test_refuses_candidates_it_did_not_ask_for(self, factory: TunerFactory) -> None:
        t = factory(seed=0)
        X = t.ask()
        f = told(t, sphere, X)
        modified = X.copy()
        modified[0, 5] = np.nextafter(modified[0, 5], 2.0) if modified[0, 5] < 1.0 else 0.0
        with pytest.raises(InvalidTell, match="not asked for"):
            t.tell(modified, f)
        with pytest.raises(InvalidTell, match="not asked for"):
            t.tell(np.random.default_rng(9).uniform(-1, 1, X.shape), f)
        if len(X) > 1:  # a row told twice is refused too
            with pytest.raises(InvalidTell):
                t.tell(np.vstack([X[:1], X[:1]]), f[:2])
        t.tell(X, f)

    def test_a_prefix_or_a_shuffled_subset_is_accepted(self, factory: TunerFactory) -> None:
        t = factory(seed=0)
        X = t.ask()
        k = max(1, len(X) // 2)
        t.tell(X[:k], told(t, sphere, X[:k]))  # what the run loop does at the end of the budget
        assert t.evaluations == k
        if not t.finished:
            Y = t.ask()
            idx = np.random.default_rng(1).permutation(len(Y))[: max(1, len(Y) - 1)]
            t.tell(Y[idx].tolist(), told(t, sphere, Y[idx]).tolist())  # lists, any order
            assert t.evaluations == k + len(idx)

    def test_best_is_the_best_told(self, factory: TunerFactory) -> None:
        t = factory(seed=0)
        seen_x, seen_f = [], []
        for X in steps(t, sphere, 5):
            seen_x.append(X)
            seen_f.append(sphere(X))  # the first objective is what best follows
        allx, allf = np.vstack(seen_x), np.concatenate(seen_f)
        x, f = t.best
        assert f == allf.min()
        assert np.array_equal(x, allx[np.argmin(allf)])

    # -- runs ----------------------------------------------------------------------------------------------
    def test_seeded_determinism(self, factory: TunerFactory) -> None:
        budget = 3 * factory.batch_size() + 1
        a = tune(factory(seed=7), factory.objective(), budget)
        b = tune(factory(seed=7), factory.objective(), budget)
        assert comparable(a) == comparable(b)
        if factory.cls.uses_seed:  # a fixed vector is the same whatever the seed
            c = tune(factory(seed=8), factory.objective(), budget)
            assert not np.array_equal(a.best_vector, c.best_vector)

    def test_exact_budget(self, factory: TunerFactory) -> None:
        obj = factory.objective()
        budget = factory.odd_budget()
        r = tune(factory(seed=0), obj, budget)
        assert obj.rows == r.evaluations
        if not r.finished:
            assert r.evaluations == budget
        assert r.evaluations <= budget
        assert r.history[-1]["evaluations"] <= r.evaluations

    def test_history_records(self, factory: TunerFactory) -> None:
        t = factory(seed=0)
        steps(t, sphere, 6)
        h = t.history
        assert h, "at least one generation completes in 6 batches"
        for i, rec in enumerate(h):
            assert rec["generation"] == i
            assert {"generation", "evaluations", "best_fitness"} <= set(rec)
        assert [r["evaluations"] for r in h] == sorted(r["evaluations"] for r in h)
        assert all(a["best_fitness"] >= b["best_fitness"] for a, b in itertools.pairwise(h))
        json.dumps(h, allow_nan=False)

    # -- state and resume ----------------------------------------------------------------------------------
    def test_state_round_trip_through_json(self, factory: TunerFactory) -> None:
        t = factory(seed=11)
        steps(t, rastrigin, 3)
        state = t.state_dict()
        text = json.dumps(state, allow_nan=False)  # only JSON types, no NaN/inf
        restored = Tuner.from_state(json.loads(text))
        assert type(restored) is type(t)
        assert restored.state_dict() == state
        assert type(t).from_state(json.loads(text)).state_dict() == state
        for _ in range(4):  # both continue identically, bit for bit
            if t.finished:
                assert restored.finished
                break
            X, Y = t.ask(), restored.ask()
            assert np.array_equal(X, Y)
            t.tell(X, told(t, rastrigin, X))
            restored.tell(Y, told(t, rastrigin, Y))
        assert restored.state_dict() == t.state_dict()

    def test_state_with_an_outstanding_batch(self, factory: TunerFactory) -> None:
        t = factory(seed=2)
        X = t.ask()
        restored = Tuner.from_state(json.loads(json.dumps(t.state_dict())))
        assert restored.pending is not None and np.array_equal(restored.pending, X)
        with pytest.raises(ProtocolError):
            restored.ask()
        restored.tell(X, told(t, sphere, X))
        t.tell(X, told(t, sphere, X))
        assert restored.state_dict() == t.state_dict()

    def test_state_of_another_configuration_is_refused(self, factory: TunerFactory) -> None:
        t = factory(seed=1)
        steps(t, sphere, 1)
        state = t.state_dict()
        with pytest.raises(InvalidState):
            factory(seed=2).load_state_dict(state)
        with pytest.raises(InvalidState):
            factory(seed=1).load_state_dict({**state, "rng": {"bit_generator": "MT19937"}})
        with pytest.raises(InvalidState):
            factory(seed=1).load_state_dict({"format": "something else"})
        with pytest.raises(InvalidState):
            Tuner.from_state({**state, "options": {**state["options"], "bogus": 1}})
        # a malformed algorithm part leaves the tuner as it was
        fresh = factory(seed=1)
        before = fresh.state_dict()
        with pytest.raises(InvalidState):
            fresh.load_state_dict({**state, "algorithm": {"x": "garbage"}})
        assert fresh.state_dict() == before
        other = "pso" if factory.name != "pso" else "random"
        with pytest.raises(InvalidState):
            get_tuner_class(other).from_state(state)

    def test_resume_from_every_checkpoint_is_bit_identical(self, factory: TunerFactory, tmp_path: Path) -> None:
        ckpt = tmp_path / "run.ckpt.json"
        snapshots: list[str] = []
        budget = factory.odd_budget()
        full = tune(
            factory(seed=5), factory.objective(), budget, checkpoint=ckpt,
            callbacks=[lambda p: snapshots.append(ckpt.read_text())],
        )  # fmt: skip
        assert snapshots, "a checkpoint after every batch"
        reference = comparable(full)
        for i, text in enumerate(snapshots):
            path = tmp_path / f"snap{i}.json"
            path.write_text(text)
            resumed = tune(factory(seed=5), factory.objective(), budget, checkpoint=path, resume=True)
            assert comparable(resumed) == reference, f"resume from checkpoint {i} differs"

    # -- options -------------------------------------------------------------------------------------------
    def test_unknown_option_is_rejected_naming_the_accepted_ones(self, factory: TunerFactory) -> None:
        with pytest.raises(UnknownOption) as err:
            make_tuner(factory.name if not isinstance(factory.spec, type) else _path(factory.cls), no_such_option=1)
        assert isinstance(err.value, TypeError)
        msg = str(err.value)
        assert "no_such_option" in msg
        for accepted in tuner_options(factory.cls):
            assert accepted in msg
        with pytest.raises(TypeError):  # direct construction too (Python's own check)
            factory.cls(factory.dim, seed=0, **{"no_such_option": 1})

    def test_bad_common_arguments(self, factory: TunerFactory) -> None:
        for kwargs in ({"seed": -1}, {"seed": 1.5}, {"seed": True}):
            with pytest.raises(InvalidOption):
                factory(**kwargs)
        with pytest.raises(InvalidOption):
            factory.cls(0, seed=0, **factory.options)

    def test_seed_none_draws_and_records_a_seed(self, factory: TunerFactory) -> None:
        t = factory(seed=None)
        assert isinstance(t.seed, int) and t.seed >= 0
        again = factory(seed=t.seed)
        assert np.array_equal(t.ask(), again.ask())

    def test_options_rebuild_the_tuner(self, factory: TunerFactory) -> None:
        t = factory(seed=4)
        json.dumps(t.options)
        twin = type(t)(t.dim, seed=t.seed, **t.options)
        assert twin.state_dict() == t.state_dict()


def _path(cls: type[Tuner]) -> str:
    return f"{cls.__module__}:{cls.__qualname__}"


__all__ = [
    "DIM", "SHIFT", "Counting", "TunerContract", "TunerFactory", "comparable", "objective_values", "rastrigin",
    "sphere", "steps", "told",
]  # fmt: skip
