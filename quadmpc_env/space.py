"""A parameter space: names, bounds, scales and integer handling, and the one normalized <-> physical mapping.

Tuners and the environment work in the normalized box ``[-1, 1]^n``. A :class:`ParameterSpace` holds one
:class:`Bound` per parameter and maps a normalized vector to physical values and back. Per parameter, with
``u = (a + 1) / 2`` in [0, 1]:

* ``linear``: ``low + u (high - low)``;
* ``log``: ``low (high / low)^u`` (for parameters that span decades: weights, gains);
* ``int``: ``low + floor(u (high - low + 1))`` clipped to ``high``: every integer owns an equal share of
  [-1, 1], and :meth:`ParameterSpace.encode` returns the centre of that share.

``ordered`` pairs ``(a, b)`` are enforced by decoding (``a = min(a, b)``, the MPC's ``Nc <= Np``), never by
rejecting a vector. :meth:`ParameterSpace.with_bounds` gives the same space with some ranges replaced (validated),
which is how an experiment changes the parameter ranges without editing the package.

The MPC-PID stack's space is :data:`quadmpc_env.params.MPC_PID_SPACE`; the PID cascade's is
:data:`quadmpc_env.pid_cascade.CASCADE_SPACE`. The physical values of a space are instances of its
:class:`NamedParams` subclass (``ControllerParams``, ``CascadeParams``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any, ClassVar, NamedTuple, Self

import numpy as np

from quadmpc_env._types import FloatArray
from quadmpc_env.errors import InvalidParameters, unknown_name

SCALES: tuple[str, ...] = ("linear", "log", "int")


class Bound(NamedTuple):
    """One parameter's range: name, low, high, scale (``linear``, ``log`` or ``int``), unit, and why."""

    name: str
    low: float
    high: float
    scale: str
    unit: str
    why: str


class NamedParams:
    """Shared behaviour of physical parameter sets (:class:`~quadmpc_env.params.ControllerParams`, the cascade's).

    A subclass is a frozen dataclass whose fields are exactly ``NAMES`` (in order), and sets ``INTEGERS`` (fields
    that must be integers >= 1), ``NON_NEGATIVE`` (fields that may be zero; all others must be > 0) and
    ``LABEL`` (prefix of error messages, e.g. ``"cascade "``).
    """

    NAMES: ClassVar[tuple[str, ...]] = ()
    INTEGERS: ClassVar[frozenset[str]] = frozenset()
    NON_NEGATIVE: ClassVar[frozenset[str]] = frozenset()
    LABEL: ClassVar[str] = ""

    def __post_init__(self) -> None:
        problems = []
        for name in self.NAMES:
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
                problems.append(f"{name}={v!r} is not a number")
            elif not math.isfinite(float(v)):
                problems.append(f"{name}={v!r} is not finite")
            elif name in self.INTEGERS:
                if float(v) != int(v) or int(v) < 1:
                    problems.append(f"{name}={v!r} must be an integer >= 1")
            elif name in self.NON_NEGATIVE:
                if float(v) < 0:
                    problems.append(f"{name}={v!r} must be >= 0")
            elif float(v) <= 0:
                problems.append(f"{name}={v!r} must be > 0")
        if not problems:
            problems = self._relations()
        if problems:
            raise InvalidParameters(f"invalid {type(self).__name__}: " + "; ".join(problems))
        # normalize numeric types so equality and JSON are predictable
        for name in self.NAMES:
            v = getattr(self, name)
            object.__setattr__(self, name, int(v) if name in self.INTEGERS else float(v))

    def _relations(self) -> list[str]:
        """Problems between fields (checked once every field is valid on its own)."""
        return []

    def to_dict(self) -> dict[str, float | int]:
        """Name -> physical value, in ``NAMES`` order (the parameter-file format)."""
        return {n: getattr(self, n) for n in self.NAMES}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Self:
        """Build from a name -> value mapping; every one of ``NAMES`` is required, no others allowed.

        Raises:
            InvalidParameters: listing all missing and unknown names at once.
        """
        if not isinstance(d, dict):
            raise InvalidParameters(
                f"{cls.LABEL}parameters must be a mapping of the {len(cls.NAMES)} names, got {type(d).__name__}"
            )
        missing = [n for n in cls.NAMES if n not in d]
        unknown = sorted(str(k) for k in d if k not in cls.NAMES)
        if missing or unknown:
            parts = []
            if missing:
                parts.append(f"missing {missing}")
            if unknown:
                parts.append(f"unknown {unknown}")
            raise InvalidParameters(
                f"{cls.LABEL}parameter set: " + "; ".join(parts) + f" (expected exactly {list(cls.NAMES)})"
            )
        return cls(**{n: d[n] for n in cls.NAMES})

    def as_array(self) -> FloatArray:
        """The physical values as float64, in ``NAMES`` order (the layout the flight kernels take)."""
        return np.array([float(getattr(self, n)) for n in self.NAMES], dtype=np.float64)

    def replace(self, **changes: float) -> Self:
        """A copy with some values changed (unknown names raise :class:`InvalidParameters`)."""
        unknown = sorted(k for k in changes if k not in self.NAMES)
        if unknown:
            raise InvalidParameters(f"unknown {self.LABEL}parameter names {unknown} (known: {list(self.NAMES)})")
        return type(self)(**{**self.to_dict(), **changes})


def as_real_array(values: object, what: str) -> FloatArray:
    """``values`` as float64, refusing what would only cast silently: bool, complex, strings and objects.

    Raises:
        InvalidParameters: the values are not real numbers (the dtype found is named).
    """
    try:
        raw = np.asarray(values)
    except (TypeError, ValueError) as exc:
        raise InvalidParameters(f"{what} must be real numbers, got {type(values).__name__} ({exc})") from None
    if raw.dtype.kind not in "fiu":
        kind = {"b": "bool", "c": "complex"}.get(raw.dtype.kind, "non-numeric")
        raise InvalidParameters(
            f"{what} must be real numbers (float or int), got dtype {raw.dtype} ({kind} values are refused rather "
            "than cast)"
        )
    return np.asarray(raw, dtype=np.float64)


def _check_bound(b: Bound) -> list[str]:
    problems = []
    if b.scale not in SCALES:
        problems.append(f"{b.name}: scale {b.scale!r} is not one of {SCALES}")
    ok = all(not isinstance(v, bool) and isinstance(v, (int, float)) and math.isfinite(v) for v in (b.low, b.high))
    if not ok or not b.low < b.high:
        problems.append(f"{b.name}: bounds ({b.low!r}, {b.high!r}) must be finite numbers with low < high")
    elif b.scale == "log" and b.low <= 0:
        problems.append(f"{b.name}: a log-scale range needs low > 0, got {b.low!r}")
    elif b.scale == "int" and (float(b.low) != int(b.low) or float(b.high) != int(b.high) or b.low < 1):
        problems.append(f"{b.name}: an integer range needs integer bounds >= 1, got ({b.low!r}, {b.high!r})")
    return problems


@dataclass(frozen=True, eq=True)
class ParameterSpace:
    """The parameters of one controller: their bounds and the normalized <-> physical mapping.

    Args:
        bounds: one :class:`Bound` per parameter, in vector order.
        params_cls: the :class:`NamedParams` dataclass :meth:`decode` returns (``None``: decode to dicts only).
        ordered: pairs ``(a, b)`` of names that decoding keeps ordered, ``a <= b`` (``("Nc", "Np")``).
        label: prefix of error messages (``"cascade "``).

    Raises:
        InvalidParameters: bad bounds (low >= high, non-finite, log range through zero, non-integer int range),
            duplicate names, or ``ordered`` names that are not parameters.
    """

    bounds: tuple[Bound, ...]
    params_cls: type[NamedParams] | None = field(default=None, compare=False)
    ordered: tuple[tuple[str, str], ...] = ()
    label: str = field(default="", compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "bounds", tuple(Bound(*b) for b in self.bounds))
        problems = [p for b in self.bounds for p in _check_bound(b)]
        names = [b.name for b in self.bounds]
        if len(set(names)) != len(names):
            problems.append(f"duplicate parameter names {sorted({n for n in names if names.count(n) > 1})}")
        for a, b in self.ordered:
            if a not in names or b not in names:
                problems.append(f"ordered pair ({a!r}, {b!r}) names a parameter the space does not have")
        if self.params_cls is not None and tuple(self.params_cls.NAMES) != tuple(names):
            problems.append(f"{self.params_cls.__name__}.NAMES differ from the bounds' names")
        if problems:
            raise InvalidParameters(f"invalid {self.label}parameter space: " + "; ".join(problems))

    # -- description ---------------------------------------------------------------------------------------
    @cached_property
    def names(self) -> tuple[str, ...]:
        return tuple(b.name for b in self.bounds)

    @property
    def dim(self) -> int:
        return len(self.bounds)

    def __len__(self) -> int:
        return len(self.bounds)

    @cached_property
    def low(self) -> FloatArray:
        return np.array([b.low for b in self.bounds], dtype=np.float64)

    @cached_property
    def high(self) -> FloatArray:
        return np.array([b.high for b in self.bounds], dtype=np.float64)

    @cached_property
    def is_log(self) -> np.ndarray[Any, np.dtype[np.bool_]]:
        return np.array([b.scale == "log" for b in self.bounds])

    @cached_property
    def is_int(self) -> np.ndarray[Any, np.dtype[np.bool_]]:
        return np.array([b.scale == "int" for b in self.bounds])

    @cached_property
    def integers(self) -> tuple[str, ...]:
        """Names of the integer parameters."""
        return tuple(b.name for b in self.bounds if b.scale == "int")

    def index(self, name: str) -> int:
        """Position of ``name`` in the vector.

        Raises:
            UnknownName: not a parameter of this space (the closest name is suggested).
        """
        try:
            return self.names.index(name)
        except ValueError:
            raise unknown_name(f"{self.label}parameter", str(name), self.names) from None

    def bound(self, name: str) -> Bound:
        return self.bounds[self.index(name)]

    def table(self) -> list[dict[str, Any]]:
        """The bounds as a list of dicts (for docs, the service and the CLI)."""
        return [b._asdict() for b in self.bounds]

    def ranges(self) -> dict[str, list[float]]:
        """``name -> [low, high]`` (what :meth:`with_bounds` takes back)."""
        return {b.name: [b.low, b.high] for b in self.bounds}

    # -- changing the ranges -------------------------------------------------------------------------------
    def with_bounds(self, overrides: Mapping[str, Any] | None = None, **ranges: Any) -> ParameterSpace:
        """The same space with some ranges replaced: ``space.with_bounds(Np=(5, 20), U2B=(0.05, 2.0))``.

        Scales, units and the ``ordered`` pairs stay; each override is a ``(low, high)`` pair, validated like the
        table (an integer parameter keeps integer bounds >= 1, a log one a positive low).

        Raises:
            InvalidParameters: an unknown name (with the closest one) or a bad range, all listed at once.
        """
        changes = {**dict(overrides or {}), **ranges}
        problems: list[str] = []
        new = list(self.bounds)
        for name, pair in changes.items():
            if name not in self.names:
                problems.append(str(unknown_name(f"{self.label}parameter", str(name), self.names)))
                continue
            try:
                low, high = pair
            except (TypeError, ValueError):
                problems.append(f"{name}: expected a (low, high) pair, got {pair!r}")
                continue
            i = self.names.index(name)
            b = new[i]._replace(low=low, high=high, why=f"{new[i].why} (range overridden)")
            bad = _check_bound(b)
            if bad:
                problems += bad
                continue
            if b.scale == "int":
                b = b._replace(low=int(b.low), high=int(b.high))
            new[i] = b
        if problems:
            raise InvalidParameters(f"invalid {self.label}parameter bounds: " + "; ".join(problems))
        return ParameterSpace(tuple(new), self.params_cls, self.ordered, self.label)

    # -- the mapping ---------------------------------------------------------------------------------------
    def validate(
        self, action: object, *, clip: bool = False, what: str = "a normalized parameter vector"
    ) -> tuple[FloatArray, list[str]]:
        """Check a normalized vector: shape ``(n,)``, real, finite. Returns (vector, names outside [-1, 1]).

        With ``clip=True`` finite values outside [-1, 1] are clipped (and reported); otherwise they raise.

        Raises:
            InvalidParameters: wrong shape or type, NaN/inf (naming the parameters), or out of range.
        """
        names = self.names
        a = as_real_array(action, what)
        if a.shape != (len(names),):
            raise InvalidParameters(f"{what} must have shape ({len(names)},), got {a.shape}")
        bad = ~np.isfinite(a)
        if bad.any():
            listed = [f"{names[i]}={a[i]}" for i in np.flatnonzero(bad)]
            raise InvalidParameters(f"non-finite normalized parameters: {', '.join(listed)}")
        out = (a < -1.0) | (a > 1.0)
        outside = [names[i] for i in np.flatnonzero(out)]
        if outside and not clip:
            vals = ", ".join(f"{names[i]}={a[i]:.4g}" for i in np.flatnonzero(out))
            raise InvalidParameters(f"normalized parameters must lie in [-1, 1]; got {vals}")
        return np.clip(a, -1.0, 1.0), outside

    def decode_array(self, action: FloatArray) -> FloatArray:
        """Normalized ``(n,)`` or ``(m, n)`` in [-1, 1] -> physical float64 values (vectorized, no validation)."""
        low, high = self.low, self.high
        a = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
        u = (a + 1.0) * 0.5
        lin = low + u * (high - low)
        logv = np.exp(np.log(low) + u * (np.log(high) - np.log(low)))
        if self.is_int.any():
            ints = np.minimum(low + np.floor(u * (high - low + 1.0)), high)
            out = np.where(self.is_int, ints, np.where(self.is_log, logv, lin))
        else:
            out = np.where(self.is_log, logv, lin)
        for a_name, b_name in self.ordered:
            i, j = self.names.index(a_name), self.names.index(b_name)
            out[..., i] = np.minimum(out[..., i], out[..., j])
        return np.asarray(out, dtype=np.float64)

    def decode(self, action: object) -> NamedParams:
        """A normalized vector -> the space's physical parameter set (``params_cls``).

        Raises:
            InvalidParameters: as :meth:`validate`.
        """
        if self.params_cls is None:
            raise InvalidParameters(f"the {self.label}parameter space has no parameter class to decode into")
        a, _ = self.validate(action)
        v = self.decode_array(a)
        values = {n: (int(v[i]) if self.is_int[i] else float(v[i])) for i, n in enumerate(self.names)}
        return self.params_cls(**values)

    def encode_array(self, values: FloatArray) -> FloatArray:
        """Physical values ``(n,)`` -> normalized; values outside the bounds are clipped to the box first."""
        low, high = self.low, self.high
        vc = np.clip(np.asarray(values, dtype=np.float64), low, high)
        u_lin = (vc - low) / (high - low)
        with np.errstate(divide="ignore", invalid="ignore"):
            u_log = (np.log(vc) - np.log(low)) / (np.log(high) - np.log(low))
        u_int = (np.rint(vc) - low + 0.5) / (high - low + 1.0)
        u = np.where(self.is_int, u_int, np.where(self.is_log, u_log, u_lin))
        return np.asarray(np.clip(2.0 * u - 1.0, -1.0, 1.0), dtype=np.float64)

    def encode(self, params: NamedParams) -> FloatArray:
        """The space's physical parameter set -> normalized, the inverse of :meth:`decode` inside the bounds.

        Raises:
            InvalidParameters: ``params`` is not an instance of ``params_cls``.
        """
        if self.params_cls is None or not isinstance(params, self.params_cls):
            want = self.params_cls.__name__ if self.params_cls is not None else "a parameter set"
            raise InvalidParameters(f"encode expects {want}, got {type(params).__name__}")
        return self.encode_array(params.as_array())

    def physical(self, vector: object) -> dict[str, float | int]:
        """A normalized vector -> name -> physical value (what results report as ``best_params``)."""
        return self.decode(vector).to_dict()

    def physical_array(self, A: object) -> tuple[FloatArray, list[bool]]:
        """Rows of normalized vectors ``(m, n)`` -> ``(V, as_int)``: their physical values ``(m, n)`` float64 (what
        :meth:`physical_rows` lists) and, per name, whether :meth:`physical` gives it as an ``int``."""
        V = self.decode_array(np.asarray(A, dtype=np.float64).reshape(-1, len(self.names)))
        ints = getattr(self.params_cls, "INTEGERS", None)
        return V, [(n in ints) if ints is not None else bool(self.is_int[i]) for i, n in enumerate(self.names)]

    def physical_rows(self, A: object) -> list[list[float | int | None]]:
        """Rows of normalized vectors ``(m, n)`` (flown ones: finite, in [-1, 1]) -> their physical values in
        ``names`` order, each exactly :meth:`physical`'s (integers as ``int``), decoded in one vectorized pass
        (a per-flight log of thousands of rows would otherwise build and validate a parameter set per row)."""
        return physical_values(*self.physical_array(A))


def physical_values(V: FloatArray, as_int: Sequence[bool]) -> list[list[float | int | None]]:
    """The rows of :meth:`ParameterSpace.physical_array`'s ``(V, as_int)`` as value lists: the flagged columns as
    ``int`` (None in a row that cannot be flown: non-finite), the others as floats."""
    cols = [[int(v) if np.isfinite(v) else None for v in V[:, i]] if as_int[i] else V[:, i].tolist()
            for i in range(V.shape[1])]  # fmt: skip
    return [list(r) for r in zip(*cols, strict=True)] if cols else [[] for _ in range(V.shape[0])]


__all__ = ["SCALES", "Bound", "NamedParams", "ParameterSpace", "as_real_array", "physical_values"]
