from __future__ import annotations

import sys

import pytest

from tuners.cli import SUBCOMMANDS, build_parser, main


def test_help_lists_every_subcommand(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        main(["--help"])
    out = capsys.readouterr().out
    for name in (*SUBCOMMANDS, "worker"):
        assert name in out


def test_cli_works_without_optional_extras(monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    """A base install (no 'service' extra) must still run `quadmpc tune`/`fly`; `serve` explains what is missing."""
    for mod in [
        m for m in sys.modules if m == "fastapi" or m.startswith(("fastapi.", "tuners.service", "tuners.service.cli"))
    ]:
        monkeypatch.delitem(sys.modules, mod)
    monkeypatch.setitem(sys.modules, "fastapi", None)  # import fastapi -> ImportError
    parser = build_parser()
    assert "tune" in parser._subparsers._group_actions[0].choices  # type: ignore[union-attr]
    assert main(["serve"]) == 2
    assert "service" in capsys.readouterr().err


def test_the_version_comes_from_the_installed_metadata_everywhere() -> None:
    import subprocess
    import sys
    import tomllib
    from importlib.metadata import version
    from pathlib import Path

    import quadmpc_env

    declared = tomllib.loads((Path(__file__).resolve().parents[3] / "pyproject.toml").read_text())["project"]
    assert "version" in declared and quadmpc_env.__version__ == version("quadmpc") == declared["version"]
    out = subprocess.run([sys.executable, "-m", "tuners.cli", "--version"], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == f"quadmpc {declared['version']}"
    cff = (Path(__file__).resolve().parents[3] / "CITATION.cff").read_text()
    assert f'version: "{declared["version"]}"' in cff or f"version: {declared['version']}" in cff
