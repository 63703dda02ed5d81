"""The compile helper: a second process compiling some of the flight kernel's callees during a cold start."""

from __future__ import annotations

import json
import multiprocessing
import os
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import pytest

from quadmpc_env import _compile_helper, _jit

_COLD_FLIGHT = """
import json
from numba.core import event
compiled = []

class Listener(event.Listener):
    def on_start(self, ev):
        compiled.append(ev.data["dispatcher"].py_func.__name__)

    def on_end(self, ev):
        pass

event.register("numba:compile", Listener())
import sys
import quadmpc_env as q
from quadmpc_env import _compile_helper
windy = None
if sys.argv[1] == "realistic-first":  # the realism kernel's compile starts the helper; then the ideal kernel's
    windy = q.fly(q.DEFAULT_PARAMS, "spiral", duration=2.0, scenario="windy").fitness
res = q.fly_batch([q.encode(q.DEFAULT_PARAMS), [0.3] * 28], "spiral", duration=2.0)
print(json.dumps({"compiled": compiled, "rows": [[float(v).hex() for v in r] for r in res.rows],
                  "started": _compile_helper.started(), "windy": windy}))
"""


def _cold_flight(cache: Path, helper: bool, first: str = "ideal") -> dict[str, Any]:
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache), **{_compile_helper.ENV: "1" if helper else "0"})
    cmd = [sys.executable, "-c", _COLD_FLIGHT, first]
    run = subprocess.run(cmd, env=env, capture_output=True, text=True, check=False)
    assert run.returncode == 0, run.stderr
    out: dict[str, Any] = json.loads(run.stdout.strip().splitlines()[-1])
    return out


@pytest.mark.skipif(_jit.DISABLE_JIT, reason="nothing is compiled without the JIT")
@pytest.mark.skipif((os.cpu_count() or 1) < 2, reason="the helper is used on machines with more than one core")
def test_a_cold_start_loads_the_helpers_kernels_and_flies_the_same_flights(tmp_path: Path) -> None:
    names = {name for name, _, _ in _compile_helper.jobs((None, None, None))}
    alone = _cold_flight(tmp_path / "alone", helper=False)
    assert not alone["started"] and "fly_flight" in alone["compiled"]
    assert names <= set(alone["compiled"])  # without the helper, this process compiles each of them
    helped = _cold_flight(tmp_path / "helped", helper=True)
    assert helped["started"] and "fly_flight" in helped["compiled"]
    # with it, none: every signature written in jobs() is the one the flight kernel asks for, and the flight's
    # process waited for the helper's word instead of compiling the kernel a second time
    assert not names & set(helped["compiled"]), helped["compiled"]
    assert helped["rows"] == alone["rows"]  # the same machine code, whichever process compiled it
    import quadmpc_env as q  # and the flights of this process's engine

    here = q.fly_batch([q.encode(q.DEFAULT_PARAMS), [0.3] * 28], "spiral", duration=2.0).rows
    assert helped["rows"] == [[float(v).hex() for v in r] for r in here]


@pytest.mark.skipif(_jit.DISABLE_JIT, reason="nothing is compiled without the JIT")
@pytest.mark.skipif((os.cpu_count() or 1) < 2, reason="the helper is used on machines with more than one core")
def test_a_realistic_first_flight_is_helped_too(tmp_path: Path) -> None:
    """The realism kernel's cold compile (a recording fly in wind) starts the helper; every kernel of jobs() is
    loaded, by it and by the ideal kernel compiled after it in the same process, never compiled here."""
    names = {name for name, _, _ in _compile_helper.jobs((None, None, None), realistic=True)}
    assert names > {name for name, _, _ in _compile_helper.jobs((None, None, None))}
    out = _cold_flight(tmp_path / "cache", helper=True, first="realistic-first")
    assert out["started"] and out["compiled"].count("fly_flight") == 2  # both kernels compiled in this process
    assert not names & set(out["compiled"]), out["compiled"]
    import quadmpc_env as q

    assert out["windy"] == q.fly(q.DEFAULT_PARAMS, "spiral", duration=2.0, scenario="windy").fitness


class _Dispatcher:
    """Stands in for a numba dispatcher: records when its compile ran."""

    def __init__(self) -> None:
        self.calls: list[tuple[Any, float]] = []
        self.overloads: dict[Any, Any] = {}

    def compile(self, sig: Any) -> str:
        self.calls.append((sig, time.perf_counter()))
        return "entry point"


def _released(helper: Any, dispatchers: list[_Dispatcher]) -> bool:
    """Wait for the helper's end; whether every dispatcher has its own compile method again."""
    helper.proc.wait(10)
    deadline = time.perf_counter() + 10
    while any("compile" in d.__dict__ for d in dispatchers) and time.perf_counter() < deadline:
        time.sleep(0.01)
    return not any("compile" in d.__dict__ for d in dispatchers)


def _helper_process(code: str, stdin: int = subprocess.DEVNULL) -> subprocess.Popen[str]:
    return subprocess.Popen([sys.executable, "-c", code], stdin=stdin, stdout=subprocess.PIPE, text=True)


def test_a_compile_waits_for_the_helpers_word_on_its_kernel_only() -> None:
    code = "import sys; print('a', flush=True); sys.stdin.readline(); print('b', flush=True)"
    proc = _helper_process(code, stdin=subprocess.PIPE)
    a, b = _Dispatcher(), _Dispatcher()
    helper = _compile_helper._Helper(proc, [("a", a), ("b", b)])
    assert a.compile("sig") == "entry point"  # the helper said "a"
    waiting = threading.Thread(target=b.compile, args=("sig",))
    waiting.start()
    waiting.join(0.5)
    assert waiting.is_alive() and not b.calls  # "b" not said yet: its compile waits
    assert proc.stdin is not None
    proc.stdin.write("go\n")
    proc.stdin.close()
    waiting.join(10)
    assert not waiting.is_alive() and len(b.calls) == 1
    assert _released(helper, [a, b])  # the dispatchers' own method again
    assert a.compile("again") == "entry point" and len(a.calls) == 2


def test_a_helper_that_dies_or_says_nothing_holds_nothing_up() -> None:
    proc = _helper_process("import sys; sys.exit(3)")
    d = _Dispatcher()
    helper = _compile_helper._Helper(proc, [("never said", d)])
    t = time.perf_counter()
    d.compile("sig")  # the helper's end counts as its word on everything: this process compiles
    assert time.perf_counter() - t < 5.0 and len(d.calls) == 1
    assert _released(helper, [d]) and helper.proc.returncode == 3


def test_a_silent_helper_is_waited_for_once_until_its_deadline_then_stopped(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(_compile_helper, "WAIT_LIMIT_S", 0.3)
    proc = _helper_process("import time; time.sleep(120)")  # alive, says nothing
    a, b = _Dispatcher(), _Dispatcher()
    helper = _compile_helper._Helper(proc, [("a", a), ("b", b)])
    t = time.perf_counter()
    a.compile("sig")
    assert 0.2 < time.perf_counter() - t < 5.0
    t = time.perf_counter()
    for _ in range(40):  # numba asks once per call site and typing pass: none of these waits again
        a.compile("sig")
        b.compile("sig")
    assert time.perf_counter() - t < 1.0 and len(a.calls) == 41 and len(b.calls) == 40
    assert _released(helper, [a, b]) and proc.returncode is not None  # stopped, and reaped by the reader


def test_no_wait_for_a_kernel_held_already_or_in_a_forked_child() -> None:
    from numba.core import types

    proc = _helper_process("import time; time.sleep(120)")
    held, other = _Dispatcher(), _Dispatcher()
    held.overloads[(types.float64,)] = "compiled"
    helper = _compile_helper._Helper(proc, [("held", held), ("other", other)])
    try:
        t = time.perf_counter()
        held.compile((types.float64,))  # numba returns the overload it holds: nothing to wait for
        helper.pid = -1  # as in a child forked from this process: no reader there, so never a wait
        other.compile("sig")
        assert time.perf_counter() - t < 1.0 and len(held.calls) == len(other.calls) == 1
    finally:
        helper.stop()
    assert _released(helper, [held, other])


def test_a_helper_that_cannot_be_set_up_is_stopped_and_the_compile_goes_on(monkeypatch: pytest.MonkeyPatch) -> None:
    procs: list[subprocess.Popen[str]] = []
    real_popen = subprocess.Popen

    def popen(cmd: list[str], **kw: Any) -> subprocess.Popen[str]:
        procs.append(real_popen([sys.executable, "-c", "import time; time.sleep(120)"], **kw))
        return procs[-1]

    def broken(*args: Any) -> None:
        raise RuntimeError("can't start new thread")

    monkeypatch.setattr(_compile_helper, "_started", False)
    monkeypatch.setattr(_compile_helper, "_helper", None)
    monkeypatch.setattr(_compile_helper, "enabled", lambda: True)
    monkeypatch.setattr(_compile_helper, "jobs", lambda args, realistic=False: [])
    monkeypatch.setattr(subprocess, "Popen", popen)
    monkeypatch.setattr(_compile_helper, "_Helper", broken)
    _compile_helper._start((1, 2, 3))  # returns: without a helper this process compiles everything
    assert not _compile_helper.started()
    assert len(procs) == 1 and procs[0].returncode is not None  # killed and reaped
    assert procs[0].stdout is not None and procs[0].stdout.closed


def test_the_helper_is_off_when_switched_off_and_in_pool_workers(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(_compile_helper.ENV, "0")
    assert not _compile_helper.enabled()
    monkeypatch.setenv(_compile_helper.ENV, "1")
    monkeypatch.setattr(_compile_helper, "_usable_cores", lambda: 1)
    assert not _compile_helper.enabled()
    monkeypatch.undo()
    monkeypatch.setenv(_compile_helper.ENV, "1")
    monkeypatch.setattr(sys, "frozen", True, raising=False)  # a frozen application: sys.executable is the app
    assert not _compile_helper.enabled()
    monkeypatch.undo()
    with multiprocessing.get_context("spawn").Pool(1) as pool:
        assert pool.apply(_compile_helper.enabled) is False  # a multiprocessing worker compiles alone


def test_only_the_first_compile_of_a_process_starts_a_helper(monkeypatch: pytest.MonkeyPatch) -> None:
    started: list[Any] = []
    monkeypatch.setattr(_compile_helper, "_started", False)
    monkeypatch.setattr(_compile_helper, "_helper", None)
    monkeypatch.setattr(_compile_helper, "enabled", lambda: True)
    monkeypatch.setattr(_compile_helper, "jobs", lambda args, realistic=False: [])
    monkeypatch.setattr(subprocess, "Popen", lambda cmd, **kw: started.append(cmd))
    monkeypatch.setattr(_compile_helper, "_Helper", lambda proc, todo: None)
    threads = [threading.Thread(target=_compile_helper._start, args=((1, 2, 3),)) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(started) == 1 and started[0][0] == sys.executable


def test_a_kernel_with_no_cache_index_starts_the_helper_before_numba_looks_in_the_cache(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    from types import SimpleNamespace

    starts: list[tuple[Any, ...]] = []
    monkeypatch.setattr(_compile_helper, "_started", False)
    monkeypatch.setattr(_compile_helper, "_start", lambda types, realistic: starts.append(types))
    index = tmp_path / "fly_flight.nbi"
    d = SimpleNamespace(
        _cache=SimpleNamespace(_cache_file=SimpleNamespace(_index_path=str(index))),
        typeof_pyval=lambda a: f"type of {a!r}",
    )
    with _compile_helper.helping(d, (1.5, True)):
        assert starts == [("type of 1.5", "type of True")]  # at once, before the body (the call) runs
    index.write_bytes(b"")  # an index: the call may load from the cache, so only a compile event starts it
    with _compile_helper.helping(d, (1.5, True)):
        pass
    monkeypatch.setattr(_compile_helper, "_started", True)  # a process's second compile: never
    index.unlink()
    with _compile_helper.helping(d, (1.5, True)):
        pass
    assert len(starts) == 1
