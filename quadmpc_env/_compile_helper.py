"""A second process that compiles part of the flight engine while the first flight's own process compiles the rest.

A cold start (the first flight with an empty cache) is one process compiling the flight kernel: its front end,
then, while numba types it, every kernel it calls, one after the other, then its own lowering and LLVM's work on
the whole module. Only the callees can be compiled elsewhere, and a machine with a second core leaves it idle.
So, when the first call of a flight kernel has to compile (numba's ``numba:compile`` event for it, fired only
after a cache miss), :func:`helping` starts one Python process that compiles the kernels of :func:`jobs` into
the same disk cache, in the order the flight kernel needs them, and says on its standard output when each is
written: the PID and prediction-matrix set-up, the box-QP solver's active-set loop with the factorization it
calls, the attitude PID step, the plant's state derivative and the end of a flight (which takes the flight's work
bundle, whose numba type the compile event gives). Meanwhile this process goes on with the front end and the
callees it meets first; when its typing reaches a kernel of :func:`jobs`, it waits for the helper's word and
then loads the kernel from the cache instead of compiling it (numba looks in its cache before compiling any new
signature). On the 2-core machine of ``quadmpc bench`` this took the cold first flight from about 7.2 s to 5.8 s
with imports; the kernels the helper cannot take (the flight loop's own lowering and LLVM's optimization of the
whole module, about 2.5 s, and the solver's own body) stay in this process.

Nothing depends on the helper: if it cannot start, fails or is late (:data:`WAIT_LIMIT_S`), or if a kernel's
signature here no longer matches the one the flight kernel asks for, this process compiles the kernel itself,
as it would without a helper; a cached kernel is the same machine code whichever process wrote it. The signatures
are written out (:func:`jobs`); a test compiles the flight kernel cold with the helper and checks that this
process compiled none of them and flies the same flights.

The helper is used only for a process's first compile, on a machine with more than one core, in a process that
is not itself a ``multiprocessing`` worker (a pool's workers already share the cores), and not with
``QUADMPC_COMPILE_HELPER=0``.
"""

from __future__ import annotations

import base64
import gc
import multiprocessing
import os
import pickle
import subprocess
import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

#: Environment switch: ``0`` compiles in the flight's own process only.
ENV = "QUADMPC_COMPILE_HELPER"
#: Seconds this process waits for the helper's word on one kernel before compiling it itself.
WAIT_LIMIT_S = 60.0

_started = False
_start_lock = threading.Lock()


def jobs(flight_args: tuple[Any, ...]) -> list[tuple[str, Any, tuple[Any, ...]]]:
    """``(name, kernel, numba argument types)`` of each kernel the helper compiles, in the order the flight kernel
    types them (a name is the kernel's function name; the helper reports each by it). ``flight_args`` are the
    numba types of the flight kernel's arguments ``(w, record, out)``, as its compile event gives them."""
    from numba.core import types

    from quadmpc_env import boxqp, closed_loop, model, mpc, pid

    a1, a2, a3 = types.float64[::1], types.float64[:, ::1], types.float64[:, :, ::1]
    f8, i8 = types.float64, types.int64
    work, _, out = flight_args
    return [
        ("pid_coefficients", pid.pid_coefficients, (f8, f8, f8, f8, f8, a1)),
        ("prediction_matrices", mpc.prediction_matrices, (i8, i8, f8, f8, f8, f8, f8, a2, a2, a2)),
        ("cholesky", boxqp.cholesky, (a2, types.int64, a2)),
        ("active_set", boxqp.active_set, (a2, a1, a1, a1, a1, a2, a3, types.int64[::1])),
        ("pid_step", pid.pid_step, (a1, a1, types.float64)),
        ("state_derivative", model.state_derivative, (a1, a1, types.float64, a1, a1)),
        ("finalize", closed_loop.finalize, (work, types.int64, types.int64, out)),
    ]


def enabled() -> bool:
    """Whether a compile may start the helper (see the module docstring)."""
    return (
        os.environ.get(ENV, "1") != "0"
        and (os.cpu_count() or 1) > 1
        and multiprocessing.parent_process() is None
        and bool(sys.executable)
    )


class _Helper:
    """The helper process, seen from the compiling one: ``compile`` of each job's dispatcher waits for the
    helper's word on it (or its end) before numba's own ``compile`` runs, which then finds it in the cache."""

    def __init__(self, proc: subprocess.Popen[str], names_and_dispatchers: list[tuple[str, Any]]) -> None:
        self.proc = proc
        self.ready = {name: threading.Event() for name, _ in names_and_dispatchers}
        self.dispatchers = [d for _, d in names_and_dispatchers]
        for name, d in names_and_dispatchers:
            d.compile = self._waiting(self.ready[name], d.compile)
        threading.Thread(target=self._read, name="quadmpc-compile-helper", daemon=True).start()

    @staticmethod
    def _waiting(ready: threading.Event, compile_: Any) -> Any:
        def compile(sig: Any) -> Any:
            ready.wait(WAIT_LIMIT_S)
            return compile_(sig)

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
            for event in self.ready.values():
                event.set()
            for d in self.dispatchers:
                d.__dict__.pop("compile", None)  # numba's own method again
            if out is not None:
                out.close()
            self.proc.wait()


def _start(flight_args: tuple[Any, ...]) -> None:
    global _started
    with _start_lock:
        if _started or not enabled():
            return
        _started = True
    root = str(Path(__file__).resolve().parent.parent)  # the package this process imported, not another one
    code = f"import sys; sys.path.insert(0, {root!r}); from quadmpc_env._compile_helper import child; child()"
    try:
        todo = jobs(flight_args)
        data = base64.b64encode(pickle.dumps(tuple(flight_args))).decode()
        proc = subprocess.Popen(
            [sys.executable, "-c", code, data],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            text=True,
        )
    except (OSError, ValueError, pickle.PicklingError):
        return  # no helper: this process compiles everything
    _Helper(proc, [(name, kernel.dispatcher) for name, kernel, _ in todo])


@contextmanager
def helping(dispatcher: Any) -> Iterator[None]:
    """While the body runs (a flight kernel's first call), a compile of ``dispatcher`` starts the helper."""
    from numba.core import event

    class Listener(event.Listener):  # type: ignore[misc]
        def on_start(self, ev: Any) -> None:
            if ev.data.get("dispatcher") is dispatcher:
                _start(tuple(ev.data["args"]))

        def on_end(self, ev: Any) -> None:
            pass

    with event.install_listener("numba:compile", Listener()):
        yield


def child() -> None:
    """The helper process: compile each job into the cache and say its name on stdout when done."""
    gc.disable()  # short-lived compiler objects only; the process ends right after (see _jit._collector_paused)
    flight_args = pickle.loads(base64.b64decode(sys.argv[1]))
    for name, kernel, sig in jobs(flight_args):
        kernel.dispatcher.compile(sig)
        print(name, flush=True)


__all__ = ["ENV", "WAIT_LIMIT_S", "enabled", "helping", "jobs"]
