"""A second process that compiles part of the flight engine while the first flight's own process compiles the rest.

A cold start (the first flight with an empty cache) is one process compiling the flight kernel: its front end, then,
while numba types it, every kernel it calls, one after the other, then its own lowering and LLVM's work on the whole
module. Only the callees can be compiled elsewhere, and a machine with a second core leaves it idle. So, when the
first call of a flight kernel is going to compile (its cache has no index file yet, or numba's ``numba:compile``
event for it fires after a cache miss), :func:`helping` starts one Python process that compiles the kernels of
:func:`jobs` into the same disk cache, in the order the flight kernel needs them, and says on its standard output
when each is written: the box-QP solver's active-set loop, the attitude PID step, the end of a flight (which takes
the flight's work bundle, whose numba type the call gives), the plant's state derivative and the end of a control
period (``closed_loop.end_period``: the plant step, the measurement and the recording, a kernel of its own for this;
for the realism kernel also the PID and prediction-matrix set-up and the scenario's plant step). Meanwhile this
process goes on with the front end and the callees it meets first; when its typing reaches a kernel of :func:`jobs`,
it waits for the helper's word and then loads the kernel from the cache instead of compiling it (numba looks in its
cache before compiling any new signature). On the 2-core machine of ``quadmpc bench`` (2026-12-25) this took the
cold first flight, imports included, from about 10.8 s alone to about 7.2 s; what the helper cannot take (the
solver's own body, the per-flight set-up, the flight loop's own typing, lowering and LLVM's optimization of the
whole module, about 5 s) stays in this process.

Nothing depends on the helper: if it cannot start, fails or is late (:data:`WAIT_LIMIT_S` after its start, once
for all its kernels), or if a kernel's signature here no longer matches the one the flight kernel asks for, this
process compiles the kernel itself, as it would without a helper; a cached kernel is the same machine code
whichever process wrote it. When the first flight's compile ends, a helper still running is stopped. The
signatures are written out (:func:`jobs`); a test compiles the flight kernel cold with the helper and checks that
this process compiled none of them and flies the same flights. (The realism kernel's compile has the helper
compile the two kernels only the ideal flight's calls last, for the process's later ideal flights.)

The helper is used only for a process's first compile, with more than one core this process may run on, in a
process that is not itself a worker of this project's executors (``multiprocessing`` pools and Ray tasks switch
it off: their workers already share the cores), not in a frozen application, and not with
``QUADMPC_COMPILE_HELPER=0``.
"""

from __future__ import annotations

import atexit
import base64
import contextlib
import gc
import multiprocessing
import os
import pickle
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

#: Environment switch: ``0`` compiles in the flight's own process only.
ENV = "QUADMPC_COMPILE_HELPER"
#: Seconds, from the helper's start, after which this process stops waiting for it and compiles what it still needs
#: itself (the helper is then stopped). Its work takes about 4 s on the 2-core machine of ``quadmpc bench``.
WAIT_LIMIT_S = 60.0

_started = False
_start_lock = threading.Lock()
_helper: _Helper | None = None


def jobs(flight_args: tuple[Any, ...], realistic: bool = False) -> list[tuple[str, Any, tuple[Any, ...]]]:
    """``(name, kernel, numba argument types)`` of each kernel the helper compiles, in the order it compiles them
    (a name is the kernel's function name; the helper reports each by it). ``flight_args`` are the numba types of
    the flight kernel's arguments ``(w, record, out)``, as its compile event gives them (None in each place gives
    the names, with None for the types that depend on them).

    The order is the one the flight kernels need them in: the box-QP solver's active-set loop (the flight kernel's
    process compiles the solver's own body meanwhile, which calls it), the attitude PID step and the end of a
    flight, which the realism kernel needs too, then the plant's state derivative and the end of a control period
    (``closed_loop.end_period``), which only the ideal flight's kernel calls. For the ``realistic`` kernel's compile
    the PID and prediction-matrix set-up come first (its longer front end gives the helper time to have them when
    its typing needs them; the ideal kernel's own process needs them sooner, and compiles them itself) and the
    scenario's plant step (``realism.scenario_plant_step``) after the PID step."""
    from numba.core import types

    from quadmpc_env import boxqp, closed_loop, model, mpc, pid, realism
    from quadmpc_env.work import FlightWork

    f8, i8 = types.float64, types.int64
    a1, a2, a3, ia1 = f8[::1], f8[:, ::1], f8[:, :, ::1], i8[::1]
    trig = types.UniTuple(f8, 6)  # type: ignore[no-untyped-call]  # model.euler_trig's
    work, record, out = flight_args
    field = {} if work is None else dict(zip(FlightWork._fields, work.types, strict=True))  # the bundle's arrays
    ref_row = None if work is None else field["ref"].copy(ndim=1)  # ref[k + 1]
    plant_args = (*(field.get(f) for f in ("x", "u", "ua", "plant", "ctrl", "scn", "wind", "rk")), f8, i8, i8)
    set_up = [
        ("pid_coefficients", pid.pid_coefficients, (f8, f8, f8, f8, f8, a1)),
        ("prediction_matrices", mpc.prediction_matrices, (i8, i8, f8, f8, f8, f8, f8, a2, a2, a2)),
    ]
    scenario_plant = [("scenario_plant_step", realism.scenario_plant_step, plant_args)]
    return [
        *(set_up if realistic else []),
        ("active_set", boxqp.active_set, (a2, a1, a1, a1, a1, a2, a3, ia1)),
        ("pid_step", pid.pid_step, (a1, a1, f8)),
        *(scenario_plant if realistic else []),
        ("finalize", closed_loop.finalize, (work, i8, i8, out)),
        ("state_derivative", model.state_derivative, (a1, trig, a1, f8, a1, a1)),
        ("end_period", closed_loop.end_period, (work, i8, trig, ref_row, record, i8)),
    ]


def _usable_cores() -> int:
    try:
        return len(os.sched_getaffinity(0))  # the cores this process may run on (taskset, cgroups' cpusets)
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def enabled() -> bool:
    """Whether a compile may start the helper (see the module docstring): not switched off, more than one usable
    core, not a ``multiprocessing`` worker, and an interpreter that can run ``-c`` (not a frozen application)."""
    return (
        os.environ.get(ENV, "1") != "0"
        and _usable_cores() > 1
        and multiprocessing.parent_process() is None
        and bool(sys.executable)
        and not getattr(sys, "frozen", False)
    )


def started() -> bool:
    """Whether this process started a helper (its first compile did)."""
    return _helper is not None


class _Helper:
    """The helper process, seen from the compiling one.

    Each job's dispatcher gets a ``compile`` that, the first time it is asked for a signature it does not hold,
    waits for the helper's word on its kernel (or the helper's end, or the deadline) and then calls numba's own
    ``compile``, which finds the kernel in the cache. numba asks once per call site and typing pass, so the wait
    happens at most once per kernel; at the deadline every wait ends, the helper is stopped, and the dispatchers get
    numba's own method back (so do they when the helper ends, and in a forked child, which has no reader).
    """

    def __init__(self, proc: subprocess.Popen[str], names_and_dispatchers: list[tuple[str, Any]]) -> None:
        self.proc = proc
        self.pid = os.getpid()
        self.deadline = time.monotonic() + WAIT_LIMIT_S
        self.ready = {name: threading.Event() for name, _ in names_and_dispatchers}
        self.dispatchers = [d for _, d in names_and_dispatchers]
        self._released = threading.Lock()
        threading.Thread(target=self._read, name="quadmpc-compile-helper", daemon=True).start()
        for name, d in names_and_dispatchers:
            d.compile = self._waiting(self.ready[name], d)

    def _waiting(self, ready: threading.Event, dispatcher: Any) -> Any:
        own = type(dispatcher).compile.__get__(dispatcher)

        def compile(sig: Any) -> Any:
            wait = not ready.is_set() and os.getpid() == self.pid and not _holds(dispatcher, sig)
            if wait and not ready.wait(max(0.0, self.deadline - time.monotonic())):
                self.stop()  # late: this process compiles the rest itself
            return own(sig)

        return compile

    def _read(self) -> None:
        out = self.proc.stdout
        try:
            assert out is not None
            for line in out:
                event = self.ready.get(line.strip())
                if event is not None:
                    event.set()
        except (OSError, ValueError):
            pass
        finally:
            self._release()
            if out is not None:
                out.close()
            self.proc.wait()

    def _release(self) -> None:
        """End every wait and give the dispatchers numba's own ``compile`` back (idempotent)."""
        with self._released:
            for event in self.ready.values():
                event.set()
            for d in self.dispatchers:
                d.__dict__.pop("compile", None)

    def stop(self) -> None:
        """End the waits and stop the helper if it still runs (its files are written whole or not at all: numba
        writes a cache file under a temporary name and renames it). The reader reaps it."""
        self._release()
        if self.proc.poll() is None:
            with contextlib.suppress(OSError):
                self.proc.kill()


def _holds(dispatcher: Any, sig: Any) -> bool:
    """Whether ``dispatcher`` has an overload for ``sig`` in memory already (numba's compile returns it at once)."""
    try:
        from numba.core import sigutils

        args, _ = sigutils.normalize_signature(sig)  # type: ignore[no-untyped-call]
        return tuple(args) in dispatcher.overloads
    except Exception:  # a signature numba's compile will refuse itself, or a stand-in dispatcher
        return False


def _start(flight_args: tuple[Any, ...], realistic: bool = False) -> None:
    """Start the helper for a flight kernel (the ``realistic`` one or not) compiled for ``flight_args`` (once per
    process; never raises: without a helper this process compiles everything, as it would anyway)."""
    global _started, _helper
    with _start_lock:
        if _started or not enabled():
            return
        _started = True
    proc: subprocess.Popen[str] | None = None
    try:
        import numba

        todo = jobs(flight_args, realistic)
        data = base64.b64encode(pickle.dumps((tuple(flight_args), realistic))).decode()
        # the package this process imported (its path as imported: numba names cache directories by it), and the
        # cache directory numba took at import (os.environ may have changed since)
        root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
        env = dict(os.environ)
        cache_dir = getattr(numba.config, "CACHE_DIR", "")
        if cache_dir:
            env["NUMBA_CACHE_DIR"] = cache_dir
        else:
            env.pop("NUMBA_CACHE_DIR", None)
        # this interpreter's flags (-E, -s, -I, ...) for the helper too, as multiprocessing passes them to its workers
        flags: list[str] = getattr(subprocess, "_args_from_interpreter_flags", list)()
        code = f"import sys; sys.path.insert(0, {root!r}); from quadmpc_env._compile_helper import child; child()"
        proc = subprocess.Popen(
            [sys.executable, *flags, "-c", code, data],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            env=env,
            text=True,
        )
        _helper = _Helper(proc, [(name, kernel.dispatcher) for name, kernel, _ in todo])
        atexit.register(_helper.stop)
    except Exception:  # no helper (and none left running): this process compiles everything
        if proc is not None:
            with contextlib.suppress(OSError):
                proc.kill()
            with contextlib.suppress(OSError, ValueError):
                if proc.stdout is not None:
                    proc.stdout.close()
                proc.wait()
        _helper = None


def _no_cache_index(dispatcher: Any) -> bool:
    """Whether ``dispatcher``'s disk cache has no index file: its first call compiles, whatever its arguments."""
    path = getattr(getattr(getattr(dispatcher, "_cache", None), "_cache_file", None), "_index_path", None)
    return isinstance(path, str) and not os.path.exists(path)


def _is_realism_kernel(dispatcher: Any) -> bool:
    from quadmpc_env import numba_engine

    return dispatcher is getattr(numba_engine.fly_flight_realistic, "dispatcher", None)


@contextmanager
def helping(dispatcher: Any, args: tuple[Any, ...] | None = None) -> Iterator[None]:
    """While the body runs (a flight kernel's first call, with ``args``), a compile of ``dispatcher`` starts the
    helper. When the kernel's cache has no index file, the call will compile: the helper starts at once, before
    numba looks in the cache (its first look loads numba's typing and lowering registries, about 0.4 s)."""
    from numba.core import event

    realistic = _is_realism_kernel(dispatcher)
    if args is not None and not _started and _no_cache_index(dispatcher):
        with contextlib.suppress(Exception):  # the compile event starts it instead
            _start(tuple(dispatcher.typeof_pyval(a) for a in args), realistic)

    class Listener(event.Listener):  # type: ignore[misc]
        def on_start(self, ev: Any) -> None:
            if ev.data.get("dispatcher") is dispatcher:
                _start(tuple(ev.data["args"]), realistic)

        def on_end(self, ev: Any) -> None:
            pass

    try:
        with event.install_listener("numba:compile", Listener()):
            yield
    finally:
        if _helper is not None:
            _helper.stop()  # the compile is over: nothing is waited for any more (the helper was done, normally)


def child() -> None:
    """The helper process: compile each job into the cache and say its name on stdout when done."""
    gc.disable()  # short-lived compiler objects only; the process ends right after (see _jit._collector_paused)
    flight_args, realistic = pickle.loads(base64.b64decode(sys.argv[1]))
    for name, kernel, sig in jobs(flight_args, realistic):
        kernel.dispatcher.compile(sig)
        print(name, flush=True)


__all__ = ["ENV", "WAIT_LIMIT_S", "enabled", "helping", "jobs", "started"]
