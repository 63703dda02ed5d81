"""The one place that decides how numerical kernels are compiled.

Every kernel of the closed loop (plant, PID, MPC matrices, box-QP solver, the steps of a control period) is a
plain function over float64 arrays and scalars, decorated with :func:`kernel`. The compiled engine calls them
from inside one compiled loop (an :func:`entry_kernel`); the OSQP reference path calls the same kernels through
small entry kernels of its own. There is therefore exactly one implementation of each equation.

Kernels are compiled **without numba's runtime** (``_nrt=False``):

* a kernel cannot allocate (``np.empty``, lists, slice copies fail to compile), so "no allocation inside the
  step loop" is enforced by the compiler rather than by review: every buffer comes from the per-flight bundle
  (``work.FlightWork``), allocated by the caller;
* no reference counts are kept for the arrays a kernel touches. With the runtime, every array argument and
  every row view (``ref[k]``, ``work[2]``) costs an atomic increment and decrement; profiling the previous
  engine found those atomics in half of its time. Without it, a view is a few register moves.

The price is a rule: a kernel never returns an array and never stores one (it returns scalars or tuples of
scalars, and writes into arrays it was given). Nothing in the package needs more.

Compile time. A :func:`kernel` is compiled for compiled callers only (no Python entry point, no C entry point):
those wrappers were a third of a cold start, and the ones of kernels taking the 22-array bundle were the largest.
Calling a kernel from Python still works: the first such call compiles a twin with a Python entry point (not cached,
so the cache never holds two builds of one function; only tests, ``QuadrotorModel`` helpers and ``PID`` do this). An
:func:`entry_kernel` is a kernel meant to be called from Python (the engine's flight kernel), compiled with its
Python entry point and cached. An :func:`inline_kernel` (the small steps of a control period) is inlined into its
compiled callers by numba itself, so it costs no compilation of its own. A :func:`late_inline_kernel` is compiled on
its own, as a :func:`kernel` is, and then inlined by LLVM when a caller's module is optimized (numba's
``forceinline``: LLVM's ``alwaysinline``): a step that a cold start compiles in a second process
(``closed_loop.end_period``, ``realism.scenario_plant_step``) and that costs no call at run time. An
:func:`announced_entry_kernel` (the flight kernels) says on stderr, once per process, when its first call has to
compile instead of loading from the cache; while that first call runs, Python's cyclic garbage collector is paused
(its passes over the compiler's short-lived objects were about 15 % of a cold compile). With ``helped=True`` (the
compiled engine's flight kernels) that compile hands some of the kernels it calls to a second process on the
machine's other core (:mod:`quadmpc_env._compile_helper`).

No ``fastmath``: results must be bit-identical across call sites, thread counts and both engines. Division
follows IEEE (``error_model="numpy"``: x / 0 is inf or nan, not ``ZeroDivisionError``): every divisor of the
kernels is positive by construction or by validation, so no result changes, and the checks (a branch per
division) are gone; a non-finite value, should one ever appear, ends the flight as divergent.
``cache=True`` writes the machine code next to the sources (``__pycache__``) or under ``NUMBA_CACHE_DIR``, so
a second process loads instead of compiling.

**Cache validity.** numba checks a cached kernel against its own source file only, while a flight kernel has
every kernel it calls compiled into it: after an edit of ``boxqp.py`` the flight kernel of ``numba_engine.py``
would load from the cache with the old solver in it, silently (an edited checkout, or an installed package
patched in place). So every kernel of this package is cached under a stamp of the whole package's sources
(:func:`package_stamp`, with numba's own stamp of the kernel's file): any change of a ``quadmpc_env`` source
recompiles on the next use. A release's files do not change, so its cache stays valid.

``QUADMPC_DISABLE_JIT=1`` turns every kernel into plain Python (useful for debugging and coverage).
"""

from __future__ import annotations

import contextlib
import functools
import gc
import hashlib
import os
import sys
import threading
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, TypeVar, cast

F = TypeVar("F", bound=Callable[..., Any])

#: Seconds after which a first call of an announced entry kernel is taken to be compiling (a cache load is faster).
COMPILE_NOTICE_AFTER = 1.0
#: A kernel's cold compile for the notice when its kernel gives none (``quadmpc bench`` measures the flight's).
COMPILE_ESTIMATE_S = 8
_announced: set[str] = set()
_announce_lock = threading.Lock()


def _announce(what: str, estimate_s: float = COMPILE_ESTIMATE_S) -> None:
    with _announce_lock:
        if what in _announced:
            return
        _announced.add(what)
    sys.stderr.write(f"quadmpc: compiling {what} once, about {estimate_s:g} s; later runs load it from the cache\n")
    sys.stderr.flush()


DISABLE_JIT = os.environ.get("QUADMPC_DISABLE_JIT", "") not in ("", "0")
_PACKAGE = Path(__file__).resolve().parent
#: The package directory as imported (a kernel's ``co_filename`` comes from the same ``sys.path`` entry, symlinks
#: unresolved) and resolved: a file is the package's when it lies under either.
_ROOTS = tuple({os.path.normcase(os.path.abspath(os.path.dirname(__file__))), os.path.normcase(str(_PACKAGE))})


def _in_package(py_file: str) -> bool:
    paths = {os.path.normcase(os.path.abspath(py_file)), os.path.normcase(os.path.realpath(py_file))}
    return any(p.startswith(root + os.sep) for p in paths for root in _ROOTS)


@functools.cache
def package_stamp() -> str:
    """A digest of every source file of the package (names and contents): part of every cached kernel's stamp."""
    digest = hashlib.sha256()
    for path in sorted(_PACKAGE.rglob("*.py")):
        rel = path.relative_to(_PACKAGE)
        if any(part.startswith(".") for part in rel.parts):  # editor lock files (.#model.py), hidden checkouts
            continue
        try:
            data = path.read_bytes()
        except OSError as exc:  # a dangling symlink or an unreadable file: stamped by its error, never fatal
            data = f"<{type(exc).__name__}>".encode()
        digest.update(rel.as_posix().encode() + b"\0" + data + b"\0")
    return digest.hexdigest()


def _stamp_package_caches() -> bool:
    """Put the package's kernels under cache locators whose source stamp includes :func:`package_stamp` (module
    docstring): subclasses of numba's locators for source files (a user cache directory, the source tree's
    ``__pycache__``, the user-wide cache), tried first, for this package's files only. Returns whether numba's
    locator list was found (a numba without it keeps its own file-only check)."""
    from numba.core import caching

    classes = getattr(getattr(caching, "CacheImpl", None), "_locator_classes", None)
    mixin = getattr(caching, "_SourceFileBackedLocatorMixin", None)
    if not isinstance(classes, list) or mixin is None:
        return False
    if any(getattr(c, "_quadmpc_stamped", False) for c in classes):
        return True

    def stamped(base: type) -> type:
        class PackageStamped(base):  # type: ignore[valid-type, misc]
            _quadmpc_stamped = True

            def get_source_stamp(self) -> Any:
                return (super().get_source_stamp(), package_stamp())

            @classmethod
            def from_function(cls, py_func: Any, py_file: str) -> Any:
                if not _in_package(py_file):
                    return None
                return super().from_function(py_func, py_file)

        PackageStamped.__name__ = PackageStamped.__qualname__ = f"PackageStamped{base.__name__.lstrip('_')}"
        return PackageStamped

    classes[:0] = [stamped(c) for c in list(classes) if issubclass(c, mixin)]
    return True


if DISABLE_JIT:

    def kernel(func: F) -> F:
        return func

    def late_inline_kernel(func: F) -> F:
        return func

    def entry_kernel(func: F) -> F:
        return func

    def inline_kernel(func: F) -> F:
        return func

    def announced_entry_kernel(
        what: str, helped: bool = False, estimate_s: float = COMPILE_ESTIMATE_S, alone_s: float | None = None
    ) -> Callable[[F], F]:
        return lambda func: func

else:
    import numba
    from numba.core import types
    from numba.extending import typeof_impl

    _stamp_package_caches()

    # ``_nrt`` is numba's switch for its runtime (reference counting and allocation), see the module docstring.
    _OPTIONS: dict[str, Any] = {"cache": True, "nogil": True, "_nrt": False, "error_model": "numpy"}
    _CALLEE_ONLY: dict[str, Any] = {"no_cpython_wrapper": True, "no_cfunc_wrapper": True}

    class Kernel:
        """A kernel: compiled into compiled callers; callable from Python through a lazily compiled twin."""

        def __init__(self, func: Callable[..., Any], inline: bool = False, late_inline: bool = False) -> None:
            self.py_func = func
            options: dict[str, Any] = {**_OPTIONS, **_CALLEE_ONLY, **({"inline": "always"} if inline else {})}
            if late_inline:
                options["forceinline"] = True  # LLVM's alwaysinline: inlined when a caller's module is optimized
            self.dispatcher = numba.njit(**options)(func)
            self.targetoptions = self.dispatcher.targetoptions  # numba's inliner looks for these
            self._twin: Any = None
            self._lock = threading.Lock()
            functools.update_wrapper(self, func)

        def __call__(self, *args: Any) -> Any:
            if self._twin is None:
                with self._lock:
                    if self._twin is None:
                        self._twin = numba.njit(**{**_OPTIONS, "cache": False})(self.py_func)
            return self._twin(*args)

        def __repr__(self) -> str:
            return f"<kernel {self.py_func.__module__}.{self.py_func.__qualname__}>"

    @typeof_impl.register(Kernel)
    def _typeof_kernel(val: Kernel, c: Any) -> Any:
        return types.Dispatcher(val.dispatcher)

    def kernel(func: F) -> F:
        return cast(F, Kernel(func))

    def late_inline_kernel(func: F) -> F:
        return cast(F, Kernel(func, late_inline=True))

    def inline_kernel(func: F) -> F:
        return cast(F, Kernel(func, inline=True))

    _ENTRY: dict[str, Any] = {**_OPTIONS, "no_cfunc_wrapper": True}  # called from Python only, never from C

    def entry_kernel(func: F) -> F:
        return cast(F, numba.njit(**_ENTRY)(func))

    class AnnouncedKernel:
        """An entry kernel whose first call says on stderr, once, when it has to compile rather than load."""

        def __init__(
            self, func: Callable[..., Any], what: str, helped: bool, estimate_s: float, alone_s: float | None
        ) -> None:
            self.dispatcher = numba.njit(**_ENTRY)(func)
            self.py_func = func
            self.what = what
            self.helped = helped
            self.estimate_s = estimate_s
            self.alone_s = estimate_s if alone_s is None else alone_s
            self._first = True
            functools.update_wrapper(self, func)

        def __call__(self, *args: Any) -> Any:
            if not self._first:
                return self.dispatcher(*args)
            # Loading from the cache takes a fraction of a second; a first call still running after
            # COMPILE_NOTICE_AFTER seconds is compiling.
            timer = threading.Timer(COMPILE_NOTICE_AFTER, self._notice)
            timer.daemon = True
            timer.start()
            try:
                with _collector_paused(), self._helper(args):
                    return self.dispatcher(*args)
            finally:
                timer.cancel()
                self._first = False

        def _notice(self) -> None:
            estimate = self.estimate_s
            if self.helped:
                from quadmpc_env._compile_helper import started

                estimate = self.estimate_s if started() else self.alone_s
            _announce(self.what, estimate)

        def _helper(self, args: tuple[Any, ...]) -> contextlib.AbstractContextManager[None]:
            if not self.helped:
                return contextlib.nullcontext()
            from quadmpc_env._compile_helper import helping

            return helping(self.dispatcher, args)

    _gc_lock = threading.Lock()
    _gc_pausers = [0, False]  # first calls in progress; whether the collector was enabled before the first

    @contextlib.contextmanager
    def _collector_paused() -> Iterator[None]:
        """Python's cyclic garbage collector off while a first call compiles (or loads) the kernel.

        numba's compiler creates hundreds of thousands of short-lived objects; the collector's repeated passes
        over them were about 15 % of a cold compile's CPU (about 60 MB more at its peak without them). Nested and
        concurrent first calls share one pause; the collector is switched back on only if it was on before.
        """
        with _gc_lock:
            if _gc_pausers[0] == 0:
                _gc_pausers[1] = gc.isenabled()
                gc.disable()
            _gc_pausers[0] += 1
        try:
            yield
        finally:
            with _gc_lock:
                _gc_pausers[0] -= 1
                if _gc_pausers[0] == 0 and _gc_pausers[1]:
                    gc.enable()

    def announced_entry_kernel(
        what: str, helped: bool = False, estimate_s: float = COMPILE_ESTIMATE_S, alone_s: float | None = None
    ) -> Callable[[F], F]:
        """An :class:`AnnouncedKernel`; ``estimate_s`` for its notice, ``alone_s`` instead when it is ``helped``
        but no compile helper runs (switched off, one core, a pool's worker)."""

        def wrap(func: F) -> F:
            return cast(F, AnnouncedKernel(func, what, helped, estimate_s, alone_s))

        return wrap


__all__ = [
    "COMPILE_NOTICE_AFTER",
    "DISABLE_JIT",
    "announced_entry_kernel",
    "entry_kernel",
    "inline_kernel",
    "kernel",
    "late_inline_kernel",
]
