"""The ask/tell interface every tuner implements (docs/design.md, "The tuner interface").

A tuner proposes normalized candidates in ``[-1, 1]^dim`` and learns from their fitness (lower is better).
The public methods here validate and book-keep; each algorithm fills in four private hooks
(``_ask``, ``_tell``, ``_get_state``, ``_set_state``), the way Nevergrad and Optuna separate the public
protocol from the method.

Protocol:

1. ``ask()`` returns a batch ``(k, dim)``; that batch is now *outstanding*. Calling ``ask()`` again before
   ``tell()`` raises :class:`~tuners.errors.ProtocolError` (the batch is available as :attr:`Tuner.pending`).
2. ``tell(candidates, fitness)`` reports the fitness of rows of the outstanding batch: all of them, or a
   subset (the run loop tells a *prefix* when the flight budget ends inside a batch). Rows are matched to
   the asked rows by exact value, in any order, each asked row at most once. Rows that were not asked for,
   wrong shapes and non-finite fitness values raise :class:`~tuners.errors.InvalidTell`, and the batch stays
   outstanding. A successful tell closes the batch: asked rows that were not told count as never evaluated
   (a particle keeps its personal best, a GA child is dropped from the population).
3. ``best`` is the best candidate told so far (first one on ties), ``history`` one record per completed
   generation, ``finished`` whether the method's own generation limit is reached.
4. ``state_dict()`` is a JSON-safe dict (RNG state included); ``Tuner.from_state(state)`` or
   ``load_state_dict(state)`` restore a tuner that continues bit-identically.
"""

from __future__ import annotations

import copy
import functools
import inspect
import math
from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping
from typing import Any, ClassVar, Self

import numpy as np

from quadmpc_env._types import FloatArray, IntArray
from tuners._checks import check_int, check_seed, float_from_json, floats_from_json, floats_to_json, json_float
from tuners._io import validate
from tuners.errors import InvalidOption, InvalidState, InvalidTell, ProtocolError, TunerError

#: Version of the layout written by :meth:`Tuner.state_dict`.
STATE_FORMAT = "quadmpc.tuner"
STATE_VERSION = 1
#: Largest ``dim`` a tuner accepts.
MAX_DIM = 10_000

_INT = {"type": "integer", "minimum": 0}
#: The part of :meth:`Tuner.state_dict` every tuner shares (the ``algorithm`` entry is each method's own and is
#: validated by its ``_set_state``; vectors are further checked for shape and range on load).
STATE_SCHEMA: dict[str, Any] = {
    "type": "object",
    "required": [
        "format",
        "version",
        "tuner",
        "dim",
        "seed",
        "options",
        "rng",
        "evaluations",
        "best",
        "pending",
        "history",
        "algorithm",
    ],
    "properties": {
        "format": {"const": STATE_FORMAT},
        "version": {"const": STATE_VERSION},
        "tuner": {"type": "string"},
        "class": {"type": ["string", "null"]},
        "dim": {"type": "integer", "minimum": 1, "maximum": MAX_DIM},
        "seed": _INT,
        "options": {"type": "object"},
        "rng": {
            "type": "object",
            "required": ["bit_generator", "state", "has_uint32", "uinteger"],
            "properties": {
                "bit_generator": {"const": "PCG64"},
                "state": {
                    "type": "object",
                    "required": ["state", "inc"],
                    "properties": {"state": _INT, "inc": _INT},
                },
                "has_uint32": {"type": "integer", "minimum": 0, "maximum": 1},
                "uinteger": _INT,
            },
        },
        "evaluations": _INT,
        "best": {
            "type": "object",
            "required": ["vector", "fitness"],
            "properties": {"vector": {"type": ["array", "null"]}, "fitness": {"type": ["number", "null"]}},
        },
        "pending": {"type": ["array", "null"]},
        "history": {"type": "array", "items": {"type": "object"}},
        "pool": {"type": "object", "properties": {"done": {"type": "boolean"}}},
    },
}


class Tuner(ABC):
    """Abstract base class of all tuners (see the module docstring for the protocol).

    Args:
        dim: number of normalized parameters (28 for the quadrotor stack).
        seed: seed of the tuner's ``numpy`` PCG64 generator. ``None`` draws a fresh seed (53 bits, from OS
            entropy) and records it in :attr:`seed`, so every run can be repeated.

    **Options are declared once, in the constructor's signature.** A subclass takes its options as explicit
    keyword-only arguments, calls ``super().__init__(dim, seed=seed)`` first, and stores each validated option
    as the attribute of the same name (``self.swarm_size = check_int("swarm_size", swarm_size, 1)``). When the
    constructor returns, :attr:`options` is recorded from the signature and those attributes (JSON-safe: arrays and
    tuples become lists), so an option cannot be forgotten in the state, and ``type(t)(t.dim, seed=t.seed,
    **t.options)`` rebuilds the tuner. A constructor argument that is resolved into another option (the fixed
    tuner's ``params`` becomes its ``vector``) is listed in ``_DERIVED_OPTIONS`` and not recorded. (Plug-ins
    written against the first round's protocol may still call :meth:`_set_options` themselves; what they set
    is then kept.) Then implement the hooks. A subclass without its own ``name`` gets ``"module:QualName"``;
    ``@register`` gives registered classes their registry name.
    """

    name: ClassVar[str] = ""
    #: Options that only decide when the method stops: a resumed run may raise them to extend it (``extend``).
    STOP_OPTIONS: ClassVar[frozenset[str]] = frozenset()
    #: Whether the candidates depend on the seed (False for a tuner that always asks for the same vector).
    uses_seed: ClassVar[bool] = True
    #: Constructor arguments that are resolved into other options and so are not recorded.
    _DERIVED_OPTIONS: ClassVar[frozenset[str]] = frozenset()
    #: How ``Tuner.from_state`` finds the class of a state (installed by :mod:`tuners.registry`).
    _state_resolver: ClassVar[Callable[[Mapping[str, Any]], type[Tuner]] | None] = None

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        if "name" not in cls.__dict__:
            cls.name = f"{cls.__module__}:{cls.__qualname__}"
        init = cls.__dict__.get("__init__")
        if init is not None and not getattr(init, "_records_options", False):

            @functools.wraps(init)
            def recording_init(self: Tuner, *args: Any, **kw: Any) -> None:
                init(self, *args, **kw)
                if type(self).__init__ is recording_init:  # the outermost constructor has finished
                    self._record_options()

            recording_init._records_options = True  # type: ignore[attr-defined]
            cls.__init__ = recording_init  # type: ignore[method-assign]

    def __init__(self, dim: int = 28, *, seed: int | None = 0) -> None:
        self._dim = check_int("dim", dim, 1, MAX_DIM)
        self._seed = check_seed(seed)
        self._rng = np.random.Generator(np.random.PCG64(self._seed))
        self._options: dict[str, Any] = {}
        self._options_set = False
        self._pool_size = 0  # a random pool that seeds the first generation (see _start_pool)
        self._pool_keep = 0
        self._pool_done = True
        self._pending: FloatArray | None = None
        self._evaluations = 0
        self._best_x: FloatArray | None = None
        self._best_f = math.inf
        self._history: list[dict[str, Any]] = []

    # -- public protocol -----------------------------------------------------------------------------
    @property
    def n_objectives(self) -> int:
        """How many objectives :meth:`tell` takes per row: 1 (a ``(m,)`` fitness), or m > 1 for a multi-objective
        tuner (a ``(m, n_objectives)`` array; its first column is what :attr:`best` and the history follow)."""
        return 1

    @property
    def dim(self) -> int:
        return self._dim

    @property
    def seed(self) -> int:
        return self._seed

    @property
    def options(self) -> dict[str, Any]:
        """The constructor options (validated, JSON-safe); ``type(t)(t.dim, seed=t.seed, **t.options)`` rebuilds it."""
        return copy.deepcopy(self._options)

    @property
    def evaluations(self) -> int:
        """Number of candidates told so far."""
        return self._evaluations

    @property
    def generation(self) -> int:
        """Number of completed generations (the initial population counts as generation 0)."""
        return len(self._history)

    @property
    def history(self) -> list[dict[str, Any]]:
        """One dict per completed generation: at least ``generation``, ``evaluations``, ``best_fitness``."""
        return copy.deepcopy(self._history)

    @property
    def pending(self) -> FloatArray | None:
        """A copy of the outstanding batch, or ``None``."""
        return None if self._pending is None else self._pending.copy()

    @property
    def finished(self) -> bool:
        """True when the method has used up its own generation limit (``ask`` then raises)."""
        return self._finished()

    @property
    def best(self) -> tuple[FloatArray, float]:
        """``(vector (dim,), fitness)`` of the best candidate told so far.

        Raises:
            ProtocolError: nothing has been told yet.
        """
        if self._best_x is None:
            raise ProtocolError(f"{self.name}: no candidate has been told yet, so there is no best")
        return self._best_x.copy(), self._best_f

    def ask(self) -> FloatArray:
        """The next batch of candidates, ``(k, dim)`` float64 in ``[-1, 1]``, ``k >= 1``.

        Raises:
            ProtocolError: a batch is outstanding (tell it first), or the tuner is :attr:`finished`.
        """
        if self._pending is not None:
            raise ProtocolError(
                f"{self.name}: a batch of {len(self._pending)} candidates is outstanding; tell() it before asking again"
            )
        if self._finished():
            raise ProtocolError(f"{self.name}: finished (its generation limit is reached); nothing more to ask")
        if not self._pool_done:
            batch = self._rng.uniform(-1.0, 1.0, size=(self._pool_size, self._dim))
        else:
            batch = np.array(self._ask(), dtype=np.float64, order="C")
        if batch.ndim != 2 or batch.shape[0] < 1 or batch.shape[1] != self._dim:
            raise TunerError(f"{type(self).__name__}._ask returned shape {batch.shape}, expected (k >= 1, {self._dim})")
        if not np.all(np.isfinite(batch)) or np.any(np.abs(batch) > 1.0):
            raise TunerError(f"{type(self).__name__}._ask returned values outside [-1, 1]")
        batch += 0.0  # -0.0 -> 0.0, so that matching told rows by value is unambiguous
        self._pending = batch
        return batch.copy()

    def tell(self, candidates: object, fitness: object) -> None:
        """Report the fitness of rows of the outstanding batch (all of them, or a subset; see the module docs).

        Args:
            candidates: ``(m, dim)`` rows returned by the last :meth:`ask`, unmodified, ``1 <= m <= k``.
            fitness: ``(m,)`` finite values, lower is better (``(m, n_objectives)`` for a multi-objective tuner).

        Raises:
            ProtocolError: no batch is outstanding.
            InvalidTell: wrong shapes, non-finite fitness, or rows that were not asked for (all problems are
                listed at once; the batch stays outstanding).
        """
        if self._pending is None:
            raise ProtocolError(f"{self.name}: tell() without an outstanding batch; call ask() first")
        k = len(self._pending)
        problems: list[str] = []
        try:
            C = np.array(candidates, dtype=np.float64)
            F = np.array(fitness, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise InvalidTell(f"{self.name}: candidates and fitness must be numeric arrays ({exc})") from None
        if C.ndim == 1 and C.shape[0] == self._dim:
            C = C[None, :]
        if F.ndim == 0:
            F = F[None]
        if C.ndim != 2 or C.shape[1] != self._dim or not 1 <= C.shape[0] <= k:
            problems.append(f"candidates have shape {C.shape}, expected (m, {self._dim}) with 1 <= m <= {k}")
        n_obj = self.n_objectives
        m_rows = C.shape[0] if C.ndim == 2 else "m"
        if n_obj > 1 and (F.ndim != 2 or F.shape != (m_rows, n_obj)):
            problems.append(f"fitness has shape {F.shape}, expected ({m_rows}, {n_obj}): one column per objective")
        elif n_obj == 1 and (F.ndim != 1 or (C.ndim == 2 and F.shape[0] != C.shape[0])):
            problems.append(f"fitness has shape {F.shape}, expected ({m_rows},)")
        elif not np.all(np.isfinite(F)):
            bad = np.flatnonzero(~np.isfinite(F))
            problems.append(f"fitness must be finite; rows {bad[:10].tolist()} are {F[bad[:10]].tolist()}")
        index = np.zeros(0, dtype=np.int64)
        if not problems:
            index, foreign = _match_rows(self._pending, C + 0.0)
            if foreign:
                problems.append(
                    f"rows {foreign[:10]} of candidates were not asked for (or were told twice, or modified); "
                    f"tell exactly the rows ask() returned"
                )
        if problems:
            raise InvalidTell(f"{self.name}.tell: " + "; ".join(problems))
        self._pending = None
        values = F
        if n_obj > 1:  # the best, the history and the pool follow the first objective; _tell gets them all
            F = F[:, 0].copy()
        self._evaluations += int(len(F))
        j = int(np.argmin(F))
        if F[j] < self._best_f:
            self._best_f = float(F[j])
            self._best_x = C[j].copy() + 0.0
        if not self._pool_done:  # the pool's best rows become the first generation's members
            order = np.argsort(F, kind="stable")[: self._pool_keep]
            self._pool_done = True
            self._seed_initial(C[order] + 0.0)
            return
        self._tell(index, values)

    # -- state ---------------------------------------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        """Everything needed to continue bit-identically, as JSON-safe dicts/lists/str/int/float/bool/None."""
        return {
            "format": STATE_FORMAT,
            "version": STATE_VERSION,
            "tuner": self.name,
            "class": f"{type(self).__module__}:{type(self).__qualname__}",
            "dim": self._dim,
            "seed": self._seed,
            "options": copy.deepcopy(self._options),
            "rng": _rng_state_to_json(self._rng),
            "evaluations": self._evaluations,
            "best": {
                "vector": None if self._best_x is None else floats_to_json(self._best_x),
                "fitness": json_float(self._best_f),
            },
            "pending": None if self._pending is None else floats_to_json(self._pending),
            "history": copy.deepcopy(self._history),
            "algorithm": self._get_state(),
        } | ({"pool": {"done": self._pool_done}} if self._pool_size else {})

    def load_state_dict(self, state: Mapping[str, Any], *, ignore_options: frozenset[str] = frozenset()) -> None:
        """Restore a state written by :meth:`state_dict` of a tuner with the same name, dim, seed and options.

        Raises:
            InvalidState: the state is malformed or belongs to a differently configured tuner.
        """
        if not isinstance(state, Mapping):
            raise InvalidState(f"a tuner state must be a mapping, got {type(state).__name__}")
        if state.get("format") != STATE_FORMAT or state.get("version") != STATE_VERSION:
            raise InvalidState(
                f"not a tuner state (format={state.get('format')!r}, version={state.get('version')!r}; "
                f"expected {STATE_FORMAT!r}, {STATE_VERSION})"
            )
        validate(dict(state), STATE_SCHEMA, "tuner state")
        mismatch = [
            f"{key}: state has {state.get(key)!r}, this tuner {mine!r}"
            for key, mine in (("tuner", self.name), ("dim", self._dim), ("seed", self._seed))
            if state.get(key) != mine
        ]
        if not self.same_options(state.get("options"), ignore=ignore_options):
            mismatch.append(f"options: state has {state.get('options')!r}, this tuner {self._options!r}")
        if mismatch:
            raise InvalidState("the state belongs to another tuner: " + "; ".join(mismatch))
        rng = np.random.Generator(np.random.PCG64())
        try:
            rng.bit_generator.state = _rng_state_from_json(state["rng"])
        except (KeyError, TypeError, ValueError) as exc:
            raise InvalidState(f"malformed tuner state: rng: {type(exc).__name__}: {exc}") from None
        pending, best, history = state["pending"], state["best"], state["history"]
        evaluations = int(state["evaluations"])
        algorithm = state["algorithm"]
        batch = None if pending is None else floats_from_json(pending, what="pending", low=-1.0, high=1.0)
        best_x = (
            None
            if best["vector"] is None
            else floats_from_json(best["vector"], (self._dim,), "best", low=-1.0, high=1.0)
        )
        best_f = float_from_json(best["fitness"])
        pool = state.get("pool")
        if self._pool_size and not (isinstance(pool, dict) and isinstance(pool.get("done"), bool)):
            raise InvalidState(f"malformed tuner state: pool must be {{'done': true|false}}, got {pool!r}")
        pool_done = bool(pool["done"]) if self._pool_size and isinstance(pool, dict) else True
        if batch is not None and (batch.ndim != 2 or batch.shape[1] != self._dim or batch.shape[0] < 1):
            raise InvalidState(f"malformed tuner state: pending has shape {batch.shape}, expected (k, {self._dim})")
        if (best_x is None) != (evaluations == 0):
            raise InvalidState(f"malformed tuner state: {evaluations} evaluations but best vector {best['vector']!r}")
        backup = self._get_state()
        try:  # everything else is validated: the algorithm's part goes last, and is undone if it fails
            self._set_state(algorithm)
        except Exception as exc:
            self._set_state(backup)
            if isinstance(exc, InvalidState):
                raise
            raise InvalidState(f"malformed {self.name} state: {type(exc).__name__}: {exc}") from None
        self._rng = rng
        self._pending = batch
        self._best_x, self._best_f = best_x, best_f
        self._history = copy.deepcopy(history)
        self._evaluations = evaluations
        self._pool_done = pool_done

    @classmethod
    def from_state(cls, state: Mapping[str, Any]) -> Self:
        """A tuner rebuilt from :meth:`state_dict`.

        On ``Tuner`` itself the class is looked up by the state's ``tuner`` name (then by its ``class`` import
        path); on a subclass the state must be one of that class.

        Raises:
            InvalidState: malformed state, or a state of another class.
            UnknownName: ``Tuner.from_state`` of a tuner that is not registered or importable.
        """
        if not isinstance(state, Mapping):
            raise InvalidState(f"a tuner state must be a mapping, got {type(state).__name__}")
        klass: type[Tuner] = cls
        if inspect.isabstract(cls):
            resolver = Tuner._state_resolver
            if resolver is None:
                raise ProtocolError(
                    "Tuner.from_state needs the registry to find the state's class: use "
                    "tuners.registry.load_tuner(state) (or import tuners.registry first)"
                )
            klass = resolver(state)
        elif state.get("tuner") != cls.name:
            raise InvalidState(
                f"state of tuner {state.get('tuner')!r} cannot be loaded by {cls.__name__} ({cls.name!r})"
            )
        options = state.get("options")
        if not isinstance(options, dict):
            raise InvalidState("malformed tuner state: options must be a dict")
        try:
            tuner = klass(state.get("dim", 28), seed=state.get("seed", 0), **options)
        except TypeError as exc:  # options the class does not take
            raise InvalidState(f"the state's options do not fit {klass.__name__}: {exc}") from None
        tuner.load_state_dict(state)
        if not isinstance(tuner, cls):  # only reachable when a registry entry is not a subclass of cls
            raise InvalidState(f"state of {state.get('tuner')!r} is not a {cls.__name__}")
        return tuner

    def __repr__(self) -> str:
        opts = ", ".join(f"{k}={v!r}" for k, v in self._options.items() if not isinstance(v, list))
        return f"{type(self).__name__}(dim={self._dim}, seed={self._seed}{', ' if opts else ''}{opts})"

    # -- hooks for subclasses -----------------------------------------------------------------------------
    @abstractmethod
    def _ask(self) -> FloatArray:
        """The next batch ``(k, dim)`` in ``[-1, 1]`` (may use ``self._rng``)."""

    @abstractmethod
    def _tell(self, index: IntArray, fitness: FloatArray) -> None:
        """Learn from ``fitness[j]`` of asked row ``index[j]`` (a subset of the batch, in told order)."""

    @abstractmethod
    def _get_state(self) -> dict[str, Any]:
        """The algorithm's own state (JSON-safe)."""

    @abstractmethod
    def _set_state(self, state: Any) -> None:
        """Restore :meth:`_get_state` (validate it: it may come from a file)."""

    def _finished(self) -> bool:
        return False

    def same_options(self, saved: object, *, ignore: frozenset[str] = frozenset()) -> bool:
        """Whether ``saved`` (options of a state or checkpoint) are this tuner's, except those in ``ignore``.

        An option missing from ``saved`` counts as its constructor default, so a state written before an option
        existed matches a tuner that leaves the option at its default.
        """
        if not isinstance(saved, Mapping):
            return False
        saved = {k: v for k, v in saved.items() if k not in ignore}
        mine = {k: v for k, v in self._options.items() if k not in ignore}
        if saved == mine:
            return True
        defaults = {
            name: _json_safe(p.default, name)
            for name, p in inspect.signature(type(self).__init__).parameters.items()
            if p.default is not inspect.Parameter.empty and name not in ("self", "dim", "seed")
        }
        defaults = {k: v for k, v in defaults.items() if k not in ignore}
        return bool({**defaults, **saved} == {**defaults, **mine})

    # -- warm starts -----------------------------------------------------------------------------------------
    def _initial_points(self, x0: object, capacity: int) -> FloatArray | None:
        """``x0`` (one normalized vector or rows of them) as ``(k, dim)``, ``k <= capacity``; ``None`` for ``None``.

        Raises:
            InvalidOption: not numbers, the wrong width, non-finite, outside [-1, 1], or more rows than ``capacity``.
        """
        if x0 is None:
            return None
        try:
            X = np.array(x0, dtype=np.float64)
        except (TypeError, ValueError):
            raise InvalidOption(f"x0={x0!r}: expected one normalized vector or a list of them") from None
        if X.ndim == 1:
            X = X[None, :]
        if X.ndim != 2 or X.shape[1] != self._dim or X.shape[0] < 1:
            raise InvalidOption(f"x0: expected shape ({self._dim},) or (k, {self._dim}), got {X.shape}")
        if not np.all(np.isfinite(X)) or np.any(np.abs(X) > 1.0):
            raise InvalidOption("x0: every entry must be a finite normalized value in [-1, 1]")
        if X.shape[0] > capacity:
            raise InvalidOption(f"x0 has {X.shape[0]} points, more than the {capacity} of the first generation")
        return X + 0.0

    def _start_pool(self, size: int, keep: int) -> None:
        """Fly ``size`` uniform random candidates first; their best ``keep`` seed the first generation.

        A method that offers ``init_pool`` calls this from its constructor and implements :meth:`_seed_initial`.
        The pool's flights count in the budget; it is not a generation of the history.
        """
        if size:
            if size < keep:
                raise InvalidOption(f"init_pool={size}: expected at least the {keep} members it seeds (or 0)")
            self._pool_size, self._pool_keep, self._pool_done = size, keep, False

    def _seed_initial(self, rows: FloatArray) -> None:
        """Make ``rows (k, dim)`` the first ``k`` members of the first generation (warm starts, pools)."""
        raise TunerError(f"{type(self).__name__} takes no initial points")

    @classmethod
    def budget_options(cls, budget: int, options: Mapping[str, Any], dim: int = 28) -> dict[str, Any]:
        """Options a method sizes to a flight budget, given the options the user chose (default: none).

        ``make_tuner(name, budget=B, **options)`` puts these under the user's explicit ``options``, so one tuner
        name and budget mean one algorithm everywhere (``quadmpc tune``, the leaderboard, the paper protocol,
        the service). A method whose schedule depends on its generation limit (the GA's mutation scale) sizes
        it here; one whose generation limit only ends it (the swarms) sizes it to spend exactly the budget.
        """
        return {}

    def _set_options(self, **options: Any) -> None:
        """Record the constructor options explicitly (the first round's protocol; new tuners need not call it)."""
        self._options = copy.deepcopy(options)
        self._options_set = True

    def _record_options(self) -> None:
        """:attr:`options` from the constructor's signature and the attributes of the same names."""
        if self._options_set:
            return
        recorded: dict[str, Any] = {}
        for name, p in inspect.signature(type(self).__init__).parameters.items():
            if name in ("self", "dim", "seed") or p.kind in (p.VAR_POSITIONAL, p.VAR_KEYWORD):
                continue
            if name in self._DERIVED_OPTIONS:
                continue
            if not hasattr(self, name):
                raise TunerError(
                    f"{type(self).__name__} must store its option {name!r} as self.{name} (the validated value) "
                    "so that it is recorded for the state and resume, or list it in _DERIVED_OPTIONS"
                )
            recorded[name] = _json_safe(getattr(self, name), f"{type(self).__name__} option {name!r}")
        self._options = recorded

    def _record(self, **fields: Any) -> None:
        """Close a generation: append ``{generation, evaluations, best_fitness, **fields}`` to the history."""
        entry: dict[str, Any] = {
            "generation": len(self._history),
            "evaluations": self._evaluations,
            "best_fitness": json_float(self._best_f),
        }
        entry.update(fields)
        self._history.append(entry)


class StatelessTuner(Tuner, ABC):
    """A tuner whose only state is its generator and the base class's bookkeeping (random search, a fixed
    vector): every told batch closes a generation, and the algorithm's state is ``{}``."""

    def _tell(self, index: IntArray, fitness: FloatArray) -> None:
        self._record()

    def _get_state(self) -> dict[str, Any]:
        return {}

    def _set_state(self, state: Any) -> None:
        if state != {}:
            raise InvalidState(f"malformed {type(self).__name__} state: expected {{}}, got {state!r}")


def _json_safe(value: Any, what: str) -> Any:
    """An option value as JSON data: numpy scalars and arrays, tuples and lists become plain numbers and lists."""
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if isinstance(value, (tuple, list)):
        return [_json_safe(v, what) for v in value]
    if isinstance(value, dict):
        return {str(k): _json_safe(v, what) for k, v in value.items()}
    if isinstance(value, np.generic):
        value = value.item()
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    raise TunerError(f"{what}: {value!r} is not JSON-safe (options must be numbers, strings, lists or dicts)")


def _bits(A: FloatArray) -> IntArray:
    """The bit patterns of a float64 array (-0.0 is not 0.0, a NaN equals itself), as the byte lookup compares."""
    return np.ascontiguousarray(A, dtype=np.float64).view(np.int64)


def _match_rows(asked: FloatArray, told: FloatArray) -> tuple[IntArray, list[int]]:
    """Index of each told row in ``asked`` (exact equality, each asked row used once) and the unmatched rows."""
    m = len(told)
    if told.shape[1:] == asked.shape[1:] and m <= len(asked) and np.array_equal(_bits(asked[:m]), _bits(told)):
        return np.arange(m, dtype=np.int64), []  # the usual tell: the batch, or a prefix, as asked (bit for bit)
    slots: dict[bytes, list[int]] = {}
    for i in range(len(asked) - 1, -1, -1):  # reversed so pop() hands out the lowest index first
        slots.setdefault(asked[i].tobytes(), []).append(i)
    index = np.empty(len(told), dtype=np.int64)
    foreign: list[int] = []
    for j in range(len(told)):
        free = slots.get(told[j].tobytes())
        if free:
            index[j] = free.pop()
        else:
            foreign.append(j)
    return index, foreign


def _rng_state_to_json(rng: np.random.Generator) -> dict[str, Any]:
    state = rng.bit_generator.state
    return {
        "bit_generator": str(state["bit_generator"]),
        "state": {"state": int(state["state"]["state"]), "inc": int(state["state"]["inc"])},
        "has_uint32": int(state["has_uint32"]),
        "uinteger": int(state["uinteger"]),
    }


def _rng_state_from_json(data: Any) -> dict[str, Any]:
    if not isinstance(data, Mapping) or data.get("bit_generator") != "PCG64":
        raise InvalidState(f"malformed tuner state: rng must be a PCG64 state, got {data!r}")
    return {
        "bit_generator": "PCG64",
        "state": {"state": int(data["state"]["state"]), "inc": int(data["state"]["inc"])},
        "has_uint32": int(data["has_uint32"]),
        "uinteger": int(data["uinteger"]),
    }


__all__ = ["STATE_FORMAT", "STATE_VERSION", "StatelessTuner", "Tuner"]
