"""The README's commands are true: the two set-up commands, every ``quadmpc`` flag it shows, its Python snippet."""

from __future__ import annotations

import re
import shlex
import subprocess
import sys
from functools import cache
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()


def _blocks(lang: str) -> list[str]:
    return re.findall(rf"^```{lang}\n(.*?)^```", README, flags=re.M | re.S)


def _quadmpc_lines() -> list[str]:
    lines = []
    for block in _blocks("bash"):
        for line in block.replace("\\\n", " ").splitlines():
            line = line.split("  #")[0].strip()
            m = re.search(r"(?:^|&& |\.venv/bin/)quadmpc (.*)$", line)
            if m:
                lines.append("quadmpc " + m.group(1).split(" && ")[0])
    return lines


@cache
def _help(sub: tuple[str, ...]) -> str:
    proc = subprocess.run(
        [sys.executable, "-m", "tuners.cli", *sub, "--help"], cwd=ROOT, capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 0, f"quadmpc {' '.join(sub)} --help failed: {proc.stderr[-2000:]}"
    return proc.stdout


def test_the_readme_opens_with_the_main_job_then_the_test_command_and_ci_runs_the_latter() -> None:
    first, second = _blocks("bash")[:2]
    assert "quadmpc tune" in first and "pip install" in first
    assert second.strip().endswith("python -m pytest")
    assert second.strip() in (ROOT / ".ci/run").read_text()


SUBCOMMANDS = {"tune", "fly", "leaderboard", "reproduce", "study", "serve", "worker", "bench", "amortize"}


@pytest.mark.parametrize("line", _quadmpc_lines())
def test_every_flag_the_readme_shows_is_one_the_command_takes(line: str) -> None:
    words = shlex.split(line.replace("...", "").replace("|", " "), posix=True)[1:]
    sub = [w for w in words[:2] if not w.startswith("-")]
    sub = sub[:2] if sub and sub[0] == "amortize" else sub[:1]
    assert sub and sub[0] in SUBCOMMANDS, f"unknown subcommand in README line: {line}"
    shown = {w.split("=")[0] for w in words if w.startswith("--")}
    help_text = _help(tuple(sub))
    unknown = sorted(f for f in shown if f not in help_text)
    assert not unknown, f"'{line}' uses {unknown}, which 'quadmpc {' '.join(sub)} --help' does not list"


def test_the_python_snippet_of_using_the_environment_runs(capsys: pytest.CaptureFixture[str]) -> None:
    snippet = next(b for b in _blocks("python") if "gym.make" in b)
    exec(compile(snippet, "README.md", "exec"), {})
    fitness, rmse, crashed = capsys.readouterr().out.split()[:3]
    assert float(fitness) > 0 and float(rmse) > 0 and crashed == "False"


def test_the_python_snippet_of_realistic_conditions_runs(capsys: pytest.CaptureFixture[str]) -> None:
    snippet = next(b for b in _blocks("python") if "scenarios.get" in b)
    exec(compile(snippet, "README.md", "exec"), {})
    fitness, roll_tv, torque_tv = (float(v) for v in capsys.readouterr().out.split()[:3])
    assert fitness > 0 and roll_tv > 0 and torque_tv > 0
