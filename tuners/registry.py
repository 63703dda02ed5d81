"""Tuner names -> classes: built-ins, outside classes by import path, and the ``quadmpc.tuners`` entry points.

* ``@register("name")`` adds a class (a second class under the same name raises
  :class:`~tuners.errors.RegistrationError`).
* ``make_tuner(name, dim=28, seed=0, **options)`` builds one. ``name`` is a registered name, an import path
  ``"package.module:Class"`` or the name of an entry point in the group ``quadmpc.tuners`` (declared in a
  package's ``pyproject.toml`` as ``[project.entry-points."quadmpc.tuners"] my-tuner = "pkg.mod:Class"``).
* An unknown name raises :class:`~tuners.errors.UnknownName` (a ``KeyError``) that suggests the closest
  name and, for a known optional backend, the extra to install.

Built-in modules are imported on first use. Optional backends (modules that import an extra) are listed in
``_OPTIONAL_MODULES`` and imported inside ``try/except ImportError``, so a missing extra hides them instead of
breaking the import.
"""

from __future__ import annotations

import importlib
import importlib.metadata
import inspect
import os
import sys
from collections.abc import Callable, Mapping
from typing import Any, TypeVar

from tuners._checks import check_int
from tuners.base import Tuner
from tuners.errors import InvalidTuner, RegistrationError, UnknownName, UnknownOption, unknown_name

ENTRY_POINT_GROUP = "quadmpc.tuners"

T = TypeVar("T", bound=type[Tuner])

_REGISTRY: dict[str, type[Tuner]] = {}
_BUILTIN_MODULES: tuple[str, ...] = (
    "tuners.methods.coop_pso",
    "tuners.methods.pso",
    "tuners.methods.ga",
    "tuners.methods.random_search",
    "tuners.methods.fixed",
)
#: (module, extra) of backends that need an optional dependency.
_OPTIONAL_MODULES: tuple[tuple[str, str], ...] = (
    ("tuners.rl.ppo", "rl"),
    ("tuners.rl.sac", "rl"),
    ("tuners.adapters.optuna", "optuna"),
)
#: Names docs/design.md reserves for optional backends -> the extra that provides them (for the error hint).
_INSTALL_HINTS: dict[str, str] = {
    "optuna-tpe": "optuna",
    "optuna-cmaes": "optuna",
    "optuna-nsga2": "optuna",
    "ppo": "rl",
    "sac": "rl",
}
#: Name prefixes of families of tuners -> (module, extra): ``"ng:NGOpt"`` is ``module.tuner_class("NGOpt")``.
_PREFIX_MODULES: dict[str, tuple[str, str]] = {"ng": ("tuners.adapters.nevergrad", "nevergrad")}
_loaded = False


def register(name: str) -> Callable[[T], T]:
    """Class decorator: register a :class:`Tuner` subclass under ``name`` and set its ``name`` attribute.

    Raises:
        RegistrationError: ``name`` is taken (by another class) or not a non-empty string without ``:``.
        InvalidTuner: the decorated object is not a ``Tuner`` subclass.
    """
    if not isinstance(name, str) or not name or ":" in name or name != name.strip():
        raise RegistrationError(f"tuner name {name!r}: expected a non-empty string without ':' or spaces")

    def deco(cls: T) -> T:
        if not (inspect.isclass(cls) and issubclass(cls, Tuner)):
            raise InvalidTuner(f"@register({name!r}) expects a Tuner subclass, got {cls!r}")
        other = _REGISTRY.get(name)
        if other is not None and other is not cls:
            raise RegistrationError(
                f"tuner name {name!r} is already registered to {other.__module__}.{other.__qualname__}"
            )
        cls.name = name
        _REGISTRY[name] = cls
        return cls

    return deco


def _load_builtins() -> None:
    global _loaded
    if _loaded:
        return
    _loaded = True
    for module in _BUILTIN_MODULES:
        importlib.import_module(module)
    for module, _extra in _OPTIONAL_MODULES:
        try:
            importlib.import_module(module)
        except ImportError:  # the extra is not installed: the backend stays hidden
            continue


def _entry_points() -> dict[str, importlib.metadata.EntryPoint]:
    return {ep.name: ep for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP)}


def available() -> list[str]:
    """Every name :func:`make_tuner` accepts (registered and entry points), sorted."""
    _load_builtins()
    return sorted(set(_REGISTRY) | set(_entry_points()))


def _import_module(module: str) -> Any:
    """Import a user's module the way ``python -m`` would: from the current directory too.

    A console script (``quadmpc ...``) does not put the working directory on ``sys.path``, so
    ``--tuners examples.custom_tuner:MyTuner`` from a project's root would not find ``examples``; it is added
    (as uvicorn does for ``app:module`` paths) only when the module is not importable otherwise.
    """
    try:
        return importlib.import_module(module)
    except ModuleNotFoundError as exc:
        cwd = os.getcwd()
        top = module.partition(".")[0]
        if exc.name not in (module, top) and not (exc.name or "").startswith(top + "."):
            raise
        if cwd in sys.path or "" in sys.path:
            raise
        sys.path.insert(0, cwd)
        try:
            return importlib.import_module(module)
        except ImportError:
            sys.path.remove(cwd)
            raise exc from None


def _import_path(path: str) -> type[Tuner]:
    module, _, qualname = path.partition(":")
    try:
        obj: Any = _import_module(module)
    except ImportError as exc:
        raise UnknownName(f"tuner {path!r}: cannot import module {module!r} ({exc})") from None
    for part in qualname.split("."):
        if not hasattr(obj, part):
            raise UnknownName(f"tuner {path!r}: module {module!r} has no attribute {qualname!r}")
        obj = getattr(obj, part)
    if not (inspect.isclass(obj) and issubclass(obj, Tuner)):
        raise InvalidTuner(f"tuner {path!r} is {obj!r}, not a Tuner subclass")
    return obj


def get_tuner_class(name: str) -> type[Tuner]:
    """The class behind ``name`` (registered name, ``"package.module:Class"`` or entry point).

    Raises:
        UnknownName: no such tuner (the message suggests the closest name and any install hint).
        InvalidTuner: the import path or entry point does not name a Tuner subclass.
    """
    if not isinstance(name, str):
        raise UnknownName(f"tuner name must be a string, got {name!r}")
    _load_builtins()
    if name in _REGISTRY:
        return _REGISTRY[name]
    prefix, sep, rest = name.partition(":")
    if sep and prefix in _PREFIX_MODULES:
        module, extra = _PREFIX_MODULES[prefix]
        try:
            family = importlib.import_module(module)
        except ImportError:
            raise UnknownName(f"tuner {name!r} is an optional backend: pip install 'quadmpc[{extra}]'") from None
        cls: type[Tuner] = family.tuner_class(rest)  # UnknownName suggests the closest optimizer name
        return cls
    if ":" in name:
        return _import_path(name)
    eps = _entry_points()
    if name in eps:
        try:
            obj = eps[name].load()
        except Exception as exc:  # a broken plug-in must not look like a missing one
            raise InvalidTuner(f"entry point {name!r} ({eps[name].value}) failed to load: {exc}") from exc
        if not (inspect.isclass(obj) and issubclass(obj, Tuner)):
            raise InvalidTuner(f"entry point {name!r} ({eps[name].value}) is {obj!r}, not a Tuner subclass")
        _REGISTRY[name] = obj
        return obj
    hint = ""
    if name in _INSTALL_HINTS:
        hint = f"{name!r} is an optional backend: pip install 'quadmpc[{_INSTALL_HINTS[name]}]'"
    else:
        hint = "outside tuners load as 'package.module:Class' or through the 'quadmpc.tuners' entry points"
    raise unknown_name("tuner", name, available(), hint=hint)


def tuner_options(cls: type[Tuner]) -> dict[str, Any]:
    """The keyword options of ``cls`` (besides ``dim`` and ``seed``) and their defaults."""
    params = inspect.signature(cls.__init__).parameters
    return {
        p.name: (None if p.default is inspect.Parameter.empty else p.default)
        for p in params.values()
        if p.name not in ("self", "dim", "seed") and p.kind in (p.KEYWORD_ONLY, p.POSITIONAL_OR_KEYWORD)
    }


def make_tuner(name: str, dim: int = 28, *, seed: int | None = 0, budget: int | None = None, **options: Any) -> Tuner:
    """Build the tuner called ``name`` with its keyword ``options``.

    With ``budget`` (flights) the method's budget-sized options (:meth:`Tuner.budget_options`, e.g. the GA's
    schedule) are filled in under the explicit ``options``: one name and budget give one algorithm everywhere.

    Raises:
        UnknownName: unknown tuner name (with the closest suggestion).
        UnknownOption: an option the tuner does not have (a ``TypeError`` naming the closest and all accepted).
        InvalidOption: an option value outside what the tuner accepts (a ``ValueError``).
    """
    import difflib

    cls = get_tuner_class(name)
    params = inspect.signature(cls.__init__).parameters
    takes_any = any(p.kind is p.VAR_KEYWORD for p in params.values())
    accepted = tuner_options(cls)
    unknown = [k for k in options if k not in accepted]
    if unknown and not takes_any:
        parts = []
        for k in unknown:
            close = difflib.get_close_matches(k, list(accepted), n=1)
            parts.append(f"{k!r}" + (f" (did you mean {close[0]!r}?)" if close else ""))
        raise UnknownOption(
            f"tuner {name!r} has no option {', '.join(parts)}; accepted: {', '.join(accepted) or '(none)'}"
        )
    if budget is not None:
        options = {**cls.budget_options(check_int("budget", budget, 1), options, dim), **options}
    return cls(dim, seed=seed, **options)


def load_tuner(state: Mapping[str, Any]) -> Tuner:
    """The tuner a :meth:`~tuners.base.Tuner.state_dict` belongs to, restored (its class found by name or path).

    Raises:
        InvalidState: a malformed state. UnknownName: a tuner that is not registered or importable.
    """
    return resolve_state_class(state).from_state(state)


def resolve_state_class(state: Mapping[str, Any]) -> type[Tuner]:
    """The class that wrote a state: by its registered name, else by its ``class`` import path."""
    name = state.get("tuner")
    _load_builtins()
    if isinstance(name, str) and name in _REGISTRY:
        return _REGISTRY[name]
    path = state.get("class")
    if isinstance(path, str) and ":" in path:
        return _import_path(path)
    if isinstance(name, str):
        return get_tuner_class(name)
    raise UnknownName(f"tuner state names no tuner (tuner={name!r}, class={path!r})")


Tuner._state_resolver = resolve_state_class  # Tuner.from_state on the base class finds classes here

__all__ = [
    "ENTRY_POINT_GROUP",
    "available",
    "get_tuner_class",
    "load_tuner",
    "make_tuner",
    "register",
    "resolve_state_class",
    "tuner_options",
]
