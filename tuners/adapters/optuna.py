"""Optuna's samplers as tuners: ``optuna-tpe``, ``optuna-cmaes`` and the multi-objective ``optuna-nsga2``
(optional extra ``optuna``).

Each tuner drives an in-memory :class:`optuna.Study` through Optuna's ask/tell interface
(``study.ask(distributions)`` / ``study.tell(trial, value)``), one trial per candidate, minimizing the fitness:

* the coordinates are declared with fixed distributions: ``FloatDistribution(-1, 1)`` for every normalized
  coordinate, and for the 28 parameters ``IntDistribution(1, 10)`` for Nc and ``IntDistribution(5, 40)`` for
  Np (their decoded scale), mapped back to the normalized vector exactly as :func:`quadmpc_env.params.encode`
  does (:mod:`tuners.adapters._common`); ``integers=False`` declares them as floats too;
* one :meth:`ask` asks ``batch_size`` trials before any is told (so an executor can fly them in parallel);
  TPE handles the running ones with its constant liar, CMA-ES assigns them to its current generation;
* rows that the run loop does not tell (the budget ends inside a batch) are told as ``TrialState.FAIL``:
  Optuna then treats them as never evaluated;
* Optuna's per-trial INFO log lines are silenced during the calls (its warnings are kept), and BLAS runs on
  one thread (see :func:`tuners.adapters._common.single_blas_thread`).

State and resume: the study's trials (state, value(s), parameters, system attributes), the study's system
attributes (NSGA-II caches its parent populations there) and the states of the
sampler's random generators (its own and its independent sampler's); restoring adds the trials to a new
in-memory study in order (same trial numbers) and sets the generators, so the next ask is bit-identical.
TPE is a function of the trials and its generator, so that is its whole state. Optuna's CMA-ES keeps its
optimizer in the trials' system attributes as Optuna's own pickle (hex text, as in any Optuna storage): an
``optuna-cmaes`` state therefore runs Optuna's unpickling when it is resumed; resume only states you
trust. The sampler is seeded with ``seed`` (hashed below ``2**32``). The generators are reached through
Optuna's private attributes (checked when the tuner is built: another layout raises ``BackendUnavailable``).
"""

from __future__ import annotations

import importlib.util
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from typing import TYPE_CHECKING, Any

import numpy as np

from quadmpc_env._types import FloatArray, IntArray
from tuners._checks import check_int
from tuners.adapters._common import (
    coordinate_names,
    integer_params,
    random_state_from_json,
    random_state_to_json,
    seed32,
    single_blas_thread,
)
from tuners.base import Tuner
from tuners.errors import BackendUnavailable, InvalidOption, InvalidState
from tuners.registry import register

if importlib.util.find_spec("optuna") is None:
    raise ImportError("the optuna-tpe, optuna-cmaes and optuna-nsga2 tuners need optuna: pip install 'quadmpc[optuna]'")

if TYPE_CHECKING:
    import optuna


@contextmanager
def _quiet() -> Iterator[None]:
    """Around Optuna's calls: one BLAS thread, and no INFO line per told trial (warnings are kept)."""
    import optuna

    level = optuna.logging.get_verbosity()
    optuna.logging.set_verbosity(max(level, optuna.logging.WARNING))
    try:
        with single_blas_thread():
            yield
    finally:
        optuna.logging.set_verbosity(level)


def _check_bool(name: str, value: object) -> bool:
    if not isinstance(value, bool):
        raise InvalidOption(f"{name}={value!r}: expected true or false")
    return value


class _OptunaTuner(Tuner):
    """The Study, the declared distributions and the replay log shared by the Optuna tuners."""

    def __init__(self, dim: int, *, seed: int | None, batch_size: int, integers: bool, objectives: int = 1) -> None:
        super().__init__(dim, seed=seed)
        self._n_obj = check_int("objectives", objectives, 1)
        from optuna.distributions import BaseDistribution, FloatDistribution, IntDistribution

        self.batch_size = check_int("batch_size", batch_size, 1)
        self.integers = _check_bool("integers", integers)
        self._ints = {p.index: p for p in integer_params(self.dim, self.integers)}
        self._names = coordinate_names(self.dim)
        self._distributions: dict[str, BaseDistribution] = {
            name: (
                IntDistribution(self._ints[i].low, self._ints[i].high) if i in self._ints else FloatDistribution(-1, 1)
            )
            for i, name in enumerate(self._names)
        }
        self._trials: list[int] = []

    def _make_sampler(self) -> optuna.samplers.BaseSampler:
        raise NotImplementedError

    def _reset(self) -> None:
        import optuna

        with _quiet():
            self._study = optuna.create_study(directions=["minimize"] * self._n_obj, sampler=self._make_sampler())
        self._trials = []

    @property
    def n_objectives(self) -> int:
        return self._n_obj

    @property
    def study(self) -> optuna.Study:
        """The underlying Optuna study (read it; asking or telling through it desynchronizes the tuner)."""
        return self._study

    def _vector(self, params: dict[str, Any]) -> FloatArray:
        x = np.empty(self.dim, dtype=np.float64)
        for i, name in enumerate(self._names):
            p = self._ints.get(i)
            x[i] = p.to_normalized(int(params[name])) if p is not None else float(params[name])
        return np.clip(x, -1.0, 1.0)

    def _ask(self) -> FloatArray:
        with _quiet():
            trials = [self._study.ask(self._distributions) for _ in range(self.batch_size)]
        self._trials = [t.number for t in trials]
        return np.array([self._vector(t.params) for t in trials], dtype=np.float64)

    def _tell(self, index: IntArray, fitness: FloatArray) -> None:
        from optuna.trial import TrialState

        told = {int(i) for i in index}
        with _quiet():
            for i, f in zip(index, fitness, strict=True):
                value = [float(v) for v in f] if self._n_obj > 1 else float(f)
                self._study.tell(self._trials[int(i)], value)
            for i, trial in enumerate(self._trials):
                if i not in told:
                    self._study.tell(trial, state=TrialState.FAIL)
        self._trials = []
        self._record()

    def _rng_holders(self) -> list[Any]:
        """The sampler's ``LazyRandomState`` objects (its own and its independent sampler's)."""
        raise NotImplementedError

    def _system_attrs(self, trials: list[optuna.trial.FrozenTrial]) -> list[dict[str, Any]]:
        """The system attributes of ``trials`` that the state keeps (all of them by default)."""
        return [dict(t.system_attrs) for t in trials]

    def _check_rng_holders(self) -> None:
        import optuna

        for holder in self._rng_holders():
            if not isinstance(getattr(holder, "rng", None), np.random.RandomState):
                raise BackendUnavailable(
                    f"{self.name}: Optuna {optuna.__version__} keeps its sampler's random state where this adapter "
                    "does not look; it was written for Optuna 3.5-5.x"
                )

    def _get_state(self) -> dict[str, Any]:
        import optuna

        frozen = self._study.get_trials(deepcopy=False)
        trials = []
        for t, attrs in zip(frozen, self._system_attrs(frozen), strict=True):
            params = [t.params[name] for name in self._names] if t.params else None
            value = (list(t.values) if t.values is not None else None) if self._n_obj > 1 else t.value
            trials.append([t.state.name, value, params, attrs])
        study_attrs = self._study._storage.get_study_system_attrs(self._study._study_id)
        return {
            "optuna": optuna.__version__,
            "study_attrs": dict(study_attrs),  # e.g. NSGA-II's cached parent populations
            "trials": trials,
            "rng": [random_state_to_json(h.rng) for h in self._rng_holders()],
            "asked": [int(n) for n in self._trials],
        }

    def _set_state(self, state: Any) -> None:
        import optuna
        from optuna.trial import TrialState

        what = f"malformed {self.name} state"
        if not isinstance(state, dict) or not {"trials", "rng", "asked"} <= set(state):
            raise InvalidState(f"{what}: expected a dict with trials, rng and asked")
        trials, rngs, asked = state["trials"], state["rng"], state["asked"]
        if not isinstance(trials, list) or not isinstance(rngs, list) or not isinstance(asked, list):
            raise InvalidState(f"{what}: trials, rng and asked must be lists")
        if len(rngs) != len(self._rng_holders()):
            raise InvalidState(f"{what}: {len(rngs)} random states for {len(self._rng_holders())} generators")
        frozen = []
        try:
            for n, (state_name, value, params, system_attrs) in enumerate(trials):
                st = TrialState[state_name]
                if st not in (TrialState.COMPLETE, TrialState.FAIL, TrialState.RUNNING):
                    raise ValueError(f"trial {n} has state {state_name}")
                if not isinstance(system_attrs, dict):
                    raise TypeError(f"trial {n}: system_attrs must be a dict")
                p = {} if params is None else dict(zip(self._names, params, strict=True))
                done = st == TrialState.COMPLETE
                if done and self._n_obj > 1 and (not isinstance(value, list) or len(value) != self._n_obj):
                    raise ValueError(f"trial {n}: expected {self._n_obj} objective values, got {value!r}")
                frozen.append(
                    optuna.trial.create_trial(
                        state=st,
                        value=float(value) if done and self._n_obj == 1 else None,
                        values=[float(v) for v in value] if done and self._n_obj > 1 else None,
                        params=p,
                        distributions={k: self._distributions[k] for k in p},
                        system_attrs=system_attrs,
                    )
                )
            numbers = [int(n) for n in asked]
            if any(not 0 <= n < len(frozen) or frozen[n].state != TrialState.RUNNING for n in numbers):
                raise ValueError("asked trials must be running trials of the study")
            states = [random_state_from_json(r) for r in rngs]
        except (KeyError, TypeError, ValueError) as exc:
            raise InvalidState(f"{what}: {type(exc).__name__}: {exc}") from None
        study_attrs = state.get("study_attrs", {})  # states written before it was kept hold none
        if not isinstance(study_attrs, dict):
            raise InvalidState(f"{what}: study_attrs must be a dict")
        self._reset()
        with _quiet():
            for t in frozen:
                self._study.add_trial(t)
            for key, value in study_attrs.items():
                self._study._storage.set_study_system_attr(self._study._study_id, str(key), value)
        for holder, rs in zip(self._rng_holders(), states, strict=True):
            holder.rng.set_state(rs)
        self._trials = numbers


@register("optuna-tpe")
class OptunaTPE(_OptunaTuner):
    """Optuna's Tree-structured Parzen Estimator (``optuna.samplers.TPESampler``) through ask/tell.

    The first ``n_startup_trials`` trials are random (Optuna's independent sampler), then each trial maximizes
    TPE's expected-improvement ratio over ``n_ei_candidates`` draws; trials asked in the same batch see each
    other through the constant liar (running trials count as bad ones).

    Args:
        dim: number of parameters. seed: the sampler's seed (hashed below ``2**32``).
        batch_size: trials per ask (>= 1). Default 8 (one checkpoint per 8 flights; 1 is the sequential TPE).
        n_startup_trials: random trials first (>= 0). Default 10 (Optuna's).
        n_ei_candidates: candidates scored per trial (>= 1). Default 24 (Optuna's).
        multivariate: the multivariate TPE (joint density over all coordinates) or ``None`` for Optuna's
            default (False up to Optuna 4, see its docs for later versions).
        integers: declare Nc and Np as integers (only with ``dim = 28``). Default True.
    """

    def __init__(
        self,
        dim: int = 28,
        *,
        seed: int | None = 0,
        batch_size: int = 8,
        n_startup_trials: int = 10,
        n_ei_candidates: int = 24,
        multivariate: bool | None = None,
        integers: bool = True,
    ) -> None:
        super().__init__(dim, seed=seed, batch_size=batch_size, integers=integers)
        self.n_startup_trials = check_int("n_startup_trials", n_startup_trials, 0)
        self.n_ei_candidates = check_int("n_ei_candidates", n_ei_candidates, 1)
        self.multivariate = None if multivariate is None else _check_bool("multivariate", multivariate)
        self._reset()
        self._check_rng_holders()

    def _rng_holders(self) -> list[Any]:
        sampler: Any = self._study.sampler
        return [getattr(sampler, "_rng", None), getattr(getattr(sampler, "_random_sampler", None), "_rng", None)]

    def _make_sampler(self) -> optuna.samplers.BaseSampler:
        import optuna

        kwargs: dict[str, Any] = {} if self.multivariate is None else {"multivariate": self.multivariate}
        with warnings.catch_warnings():
            # constant_liar (and multivariate) were experimental before Optuna 4; we choose them knowingly
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            return optuna.samplers.TPESampler(
                seed=seed32(self.seed),
                n_startup_trials=self.n_startup_trials,
                n_ei_candidates=self.n_ei_candidates,
                constant_liar=True,
                **kwargs,
            )


@register("optuna-cmaes")
class OptunaCmaEs(_OptunaTuner):
    """Optuna's CMA-ES (``optuna.samplers.CmaEsSampler``, the ``cmaes`` library) through ask/tell.

    One ask is one CMA-ES generation of ``batch_size`` = population trials. Optuna infers CMA-ES's search
    space from completed trials, so the very first batch is drawn by its independent (uniform) sampler and
    the evolution starts with the second; the integer coordinates are declared as integers and CMA-ES
    searches them on a continuous relaxation rounded to the grid (``with_margin=True`` is Optuna's CMA-ES
    with margin, which keeps them from freezing; an experimental Optuna feature that warns).

    Args:
        dim: number of parameters. seed: the sampler's seed (hashed below ``2**32``).
        batch_size: population size = trials per ask (>= 2), or None for CMA-ES's default
            ``4 + floor(3 ln dim)`` (13 for 28 parameters).
        sigma0: initial step size in normalized units (> 0), or None for Optuna's default (a sixth of the
            narrowest range: 1/3 here).
        use_separable_cma: diagonal covariance (sep-CMA). Default False.
        with_margin: CMA-ES with margin for the integer coordinates. Default False.
        integers: declare Nc and Np as integers (only with ``dim = 28``). Default True.
    """

    def __init__(
        self,
        dim: int = 28,
        *,
        seed: int | None = 0,
        batch_size: int | None = None,
        sigma0: float | None = None,
        use_separable_cma: bool = False,
        with_margin: bool = False,
        integers: bool = True,
    ) -> None:
        from tuners._checks import check_float

        population = 4 + int(np.floor(3 * np.log(check_int("dim", dim, 1)))) if batch_size is None else batch_size
        super().__init__(dim, seed=seed, batch_size=population, integers=integers)
        if self.batch_size < 2:
            raise InvalidOption(f"batch_size={batch_size!r}: a CMA-ES population needs at least 2 members")
        self.sigma0 = None if sigma0 is None else check_float("sigma0", sigma0, 0.0, low_open=True)
        self.use_separable_cma = _check_bool("use_separable_cma", use_separable_cma)
        self.with_margin = _check_bool("with_margin", with_margin)
        if self.use_separable_cma and self.with_margin:
            raise InvalidOption("use_separable_cma and with_margin exclude each other (Optuna's CmaEsSampler)")
        self._reset()
        self._check_rng_holders()

    def _rng_holders(self) -> list[Any]:
        sampler: Any = self._study.sampler
        independent = getattr(sampler, "_independent_sampler", None)
        return [getattr(sampler, "_cma_rng", None), getattr(independent, "_rng", None)]

    def _system_attrs(self, trials: list[optuna.trial.FrozenTrial]) -> list[dict[str, Any]]:
        # Every trial carries a ~27 kB copy of the CMA-ES optimizer; Optuna only ever reads it back from the
        # last COMPLETE trial that has one (CmaEsSampler._restore_optimizer), and a running trial's becomes
        # that once told. The state keeps those copies only: the same future, 1/n of the size.
        from optuna.trial import TrialState

        keep_from = -1
        for t in trials:
            if t.state == TrialState.COMPLETE and any(k.split(":")[1:2] == ["optimizer"] for k in t.system_attrs):
                keep_from = t.number
        return [
            {
                k: v
                for k, v in t.system_attrs.items()
                if k.split(":")[1:2] != ["optimizer"] or t.number == keep_from or t.state == TrialState.RUNNING
            }
            for t in trials
        ]

    def _make_sampler(self) -> optuna.samplers.BaseSampler:
        import optuna

        if importlib.util.find_spec("cmaes") is None:
            raise BackendUnavailable("optuna-cmaes needs the cmaes package: pip install cmaes")
        return optuna.samplers.CmaEsSampler(
            seed=seed32(self.seed),
            popsize=self.batch_size,
            sigma0=self.sigma0,
            use_separable_cma=self.use_separable_cma,
            with_margin=self.with_margin,
        )


__all__ = ["OptunaCmaEs", "OptunaTPE"]


@register("optuna-nsga2")
class OptunaNSGA2(_OptunaTuner):
    """Optuna's NSGA-II (``optuna.samplers.NSGAIISampler``) for several objectives at once, through ask/tell.

    It tunes a multi-objective objective (e.g. ``FlightObjective(objective=["sed", "roll_tv"])``): every told row
    carries one value per objective, all minimized. One ask is one generation of ``population_size`` trials (the
    first drawn uniformly at random); the next generation is bred from the non-dominated, crowding-sorted elite
    of the previous ones (uniform crossover with probability ``crossover_prob``, swapping each coordinate with
    ``swapping_prob``; mutation probability ``mutation_prob`` or Optuna's ``1 / dim``). :meth:`pareto_front`
    gives the non-dominated trials found; :attr:`best` follows the first objective.

    Args:
        dim: number of parameters. seed: the sampler's seed (hashed below ``2**32``).
        objectives: how many objectives each row has (>= 2). Default 2.
        population_size: trials per generation (>= 2). Default 50 (Optuna's).
        crossover_prob: probability that a child is a crossover (in [0, 1]). Default 0.9.
        swapping_prob: per-coordinate swap probability of the uniform crossover (in [0, 1]). Default 0.5.
        mutation_prob: per-coordinate mutation probability (in [0, 1]) or None for ``1 / dim``.
        integers: declare Nc and Np as integers (only with ``dim = 28``). Default True.
    """

    def __init__(
        self,
        dim: int = 28,
        *,
        seed: int | None = 0,
        objectives: int = 2,
        population_size: int = 50,
        crossover_prob: float = 0.9,
        swapping_prob: float = 0.5,
        mutation_prob: float | None = None,
        integers: bool = True,
    ) -> None:
        from tuners._checks import check_float

        if isinstance(objectives, int) and not isinstance(objectives, bool) and objectives < 2:
            raise InvalidOption(f"objectives={objectives!r}: NSGA-II needs at least 2 (use another tuner for one)")
        super().__init__(
            dim, seed=seed, batch_size=check_int("population_size", population_size, 2), integers=integers,
            objectives=objectives,
        )  # fmt: skip
        self.objectives = self._n_obj
        self.population_size = self.batch_size
        self.crossover_prob = check_float("crossover_prob", crossover_prob, 0.0, 1.0)
        self.swapping_prob = check_float("swapping_prob", swapping_prob, 0.0, 1.0)
        self.mutation_prob = None if mutation_prob is None else check_float("mutation_prob", mutation_prob, 0.0, 1.0)
        self._reset()
        self._check_rng_holders()

    def _rng_holders(self) -> list[Any]:
        sampler: Any = self._study.sampler
        return [getattr(sampler, "_rng", None), getattr(getattr(sampler, "_random_sampler", None), "_rng", None)]

    def _make_sampler(self) -> optuna.samplers.BaseSampler:
        import optuna

        with warnings.catch_warnings():
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            return optuna.samplers.NSGAIISampler(
                seed=seed32(self.seed),
                population_size=self.batch_size,
                crossover_prob=self.crossover_prob,
                swapping_prob=self.swapping_prob,
                mutation_prob=self.mutation_prob,
            )

    def pareto_front(self) -> list[tuple[FloatArray, list[float]]]:
        """The non-dominated told trials, ``(vector, values)`` each, sorted by the first objective."""
        with _quiet():
            best = self._study.best_trials
        out = [(self._vector(t.params), [float(v) for v in t.values]) for t in best]
        return sorted(out, key=lambda p: (p[1], p[0].tolist()))
