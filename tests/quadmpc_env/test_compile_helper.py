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
import quadmpc_env as q
from quadmpc_env import _compile_helper
res = q.fly_batch([q.encode(q.DEFAULT_PARAMS), [0.3] * 28], "spiral", duration=2.0)
print(json.dumps({"compiled": compiled, "rows": [[float(v).hex() for v in r] for r in res.rows],
                  "enabled": _compile_helper.enabled()}))
"""


def _cold_flight(cache: Path, helper: bool) -> dict[str, Any]:
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache), **{_compile_helper.ENV: "1" if helper else "0"})
    run = subprocess.run([sys.executable, "-c", _COLD_FLIGHT], env=env, capture_output=True, text=True, check=False)
    assert run.returncode == 0, run.stderr
    out: dict[str, Any] = json.loads(run.stdout.strip().splitlines()[-1])
    return out


@pytest.mark.skipif(_jit.DISABLE_JIT, reason="nothing is compiled without the JIT")
@pytest.mark.skipif((os.cpu_count() or 1) < 2, reason="the helper is used on machines with more than one core")
def test_a_cold_start_loads_the_helpers_kernels_and_flies_the_same_flights(tmp_path: Path) -> None:
    names = {name for name, _, _ in _compile_helper.jobs((None, None, None))}
    alone = _cold_flight(tmp_path / "alone", helper=False)
    assert not alone["enabled"] and "fly_flight" in alone["compiled"]
    assert names <= set(alone["compiled"])  # without the helper, this process compiles each of them
    helped = _cold_flight(tmp_path / "helped", helper=True)
    assert helped["enabled"] and "fly_flight" in helped["compiled"]
    # with it, none: every signature written in jobs() is the one the flight kernel asks for, and the flight's
    # process waited for the helper's word instead of compiling the kernel a second time
    assert not names & set(helped["compiled"]), helped["compiled"]
    assert helped["rows"] == alone["rows"]  # the same machine code, whichever process compiled it
    import quadmpc_env as q  # and the flights of this process's engine

    here = q.fly_batch([q.encode(q.DEFAULT_PARAMS), [0.3] * 28], "spiral", duration=2.0).rows
    assert helped["rows"] == [[float(v).hex() for v in r] for r in here]


class _Dispatcher:
    """Stands in for a numba dispatcher: records when its compile ran."""

    def __init__(self) -> None:
        self.calls: list[tuple[Any, float]] = []

    def compile(self, sig: Any) -> str:
        self.calls.append((sig, time.perf_counter()))
        return "entry point"


def _wait_gone(helper: Any, dispatchers: list[_Dispatcher]) -> None:
    helper.proc.wait(10)
    deadline = time.perf_counter() + 10
    while any("compile" in d.__dict__ for d in dispatchers) and time.perf_counter() < deadline:
        time.sleep(0.01)


def test_a_compile_waits_for_the_helpers_word_on_its_kernel_only() -> None:
    code = "import time; print('a', flush=True); time.sleep(0.4); print('b', flush=True); time.sleep(0.1)"
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    a, b = _Dispatcher(), _Dispatcher()
    t0 = time.perf_counter()
    helper = _compile_helper._Helper(proc, [("a", a), ("b", b)])
    assert a.compile("sig") == "entry point"  # waits for "a" only
    assert b.compile("sig") == "entry point"
    said_b = b.calls[0][1] - t0
    assert said_b >= 0.4 > a.calls[0][1] - t0  # b ran after the helper said "b", a before
    _wait_gone(helper, [a, b])
    assert "compile" not in a.__dict__ and "compile" not in b.__dict__  # the dispatchers' own method again
    assert a.compile("again") == "entry point" and len(a.calls) == 2


def test_a_helper_that_dies_or_says_nothing_holds_nothing_up() -> None:
    proc = subprocess.Popen([sys.executable, "-c", "import sys; sys.exit(3)"], stdout=subprocess.PIPE, text=True)
    d = _Dispatcher()
    helper = _compile_helper._Helper(proc, [("never said", d)])
    t = time.perf_counter()
    d.compile("sig")  # the helper's end counts as its word on everything: this process compiles
    assert time.perf_counter() - t < 5.0 and len(d.calls) == 1
    _wait_gone(helper, [d])
    assert helper.proc.returncode == 3


def test_a_late_helper_is_waited_for_at_most_the_limit(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(_compile_helper, "WAIT_LIMIT_S", 0.2)
    proc = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(3)"], stdout=subprocess.PIPE, text=True)
    d = _Dispatcher()
    _compile_helper._Helper(proc, [("late", d)])
    t = time.perf_counter()
    d.compile("sig")
    assert 0.15 < time.perf_counter() - t < 2.5 and len(d.calls) == 1
    proc.kill()


def test_the_helper_is_off_when_switched_off_and_in_pool_workers(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(_compile_helper.ENV, "0")
    assert not _compile_helper.enabled()
    monkeypatch.setenv(_compile_helper.ENV, "1")
    monkeypatch.setattr(os, "cpu_count", lambda: 1)
    assert not _compile_helper.enabled()
    monkeypatch.undo()
    with multiprocessing.get_context("spawn").Pool(1) as pool:
        assert pool.apply(_compile_helper.enabled) is False  # a multiprocessing worker compiles alone


def test_only_the_first_compile_of_a_process_starts_a_helper(monkeypatch: pytest.MonkeyPatch) -> None:
    started: list[Any] = []
    monkeypatch.setattr(_compile_helper, "_started", False)
    monkeypatch.setattr(_compile_helper, "enabled", lambda: True)
    monkeypatch.setattr(_compile_helper, "jobs", lambda args: [])
    monkeypatch.setattr(_compile_helper.subprocess, "Popen", lambda cmd, **kw: started.append(cmd))
    monkeypatch.setattr(_compile_helper, "_Helper", lambda proc, todo: None)
    threads = [threading.Thread(target=_compile_helper._start, args=((1, 2, 3),)) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(started) == 1 and started[0][0] == sys.executable
