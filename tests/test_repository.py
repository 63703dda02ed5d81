"""Checks on the repository itself: committed results are portable, documents that code points to exist."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: Absolute paths of the machines results are made on (Linux, macOS, CI runners).
MACHINE_PATH = re.compile(r"(?<![\w.])/(?:work|home|root|tmp|Users|runner|var/folders)/")


def _text_files(folder: Path) -> list[Path]:
    return [p for p in folder.rglob("*") if p.is_file() and p.suffix in {".md", ".json", ".csv", ".txt", ".toml"}]


def test_no_committed_result_names_an_absolute_path_of_the_machine_it_ran_on() -> None:
    offenders = []
    for p in _text_files(ROOT / "results"):
        for n, line in enumerate(p.read_text(errors="replace").splitlines(), 1):
            if MACHINE_PATH.search(line):
                offenders.append(f"{p.relative_to(ROOT)}:{n}: {line.strip()[:120]}")
    assert not offenders, "\n".join(offenders)


def test_documents_the_code_points_to_exist() -> None:
    refs = set()
    for pkg in ("quadmpc_env", "tuners", "baselines", "examples"):
        for p in (ROOT / pkg).rglob("*.py"):
            refs |= {(p, m) for m in re.findall(r"\b((?:docs|results)/[\w./-]+\.md)\b", p.read_text())}
    assert refs, "expected docstrings to point to docs/design.md"
    missing = [f"{p.relative_to(ROOT)} -> {m}" for p, m in refs if not (ROOT / m).exists()]
    assert not missing, missing


def test_the_licence_file_matches_the_project_metadata() -> None:
    import tomllib

    meta = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    licence = meta["license"]
    name = licence if isinstance(licence, str) else licence.get("text")
    assert name == "MIT"
    assert (ROOT / "LICENSE").read_text().startswith("MIT License")


@pytest.mark.parametrize(
    ("argv", "shown"),
    [
        (
            ["reproduce", "--runs", "20", "--out", "/work/runs/repro_full"],
            "quadmpc reproduce --runs 20 --out repro_full",
        ),
        (["leaderboard", "--out=/tmp/x/lb"], "quadmpc leaderboard --out=lb"),
        (["tune", "--out", "runs/r.json"], "quadmpc tune --out runs/r.json"),
    ],
)
def test_recorded_commands_are_portable(argv: list[str], shown: str, tmp_path: Path, monkeypatch) -> None:
    from tuners.experiments.protocol import portable_command

    monkeypatch.chdir(tmp_path)
    assert portable_command(argv) == shown
    assert portable_command(["x", "--out", str(tmp_path / "sub" / "d")]) == "quadmpc x --out sub/d"


#: What each package may import from this project (docs/architecture.md, "What each folder may import").
ALLOWED_IMPORTS: dict[str, set[str]] = {
    "quadmpc_env": set(),
    "baselines": {"quadmpc_env"},
    "tuners": {"quadmpc_env", "tuners.methods"},  # the core; the registry names the built-in methods
    "tuners.methods": {"quadmpc_env", "tuners"},
    "tuners.adapters": {"quadmpc_env", "tuners"},
    "tuners.rl": {"quadmpc_env", "tuners", "tuners.adapters"},
    "tuners.experiments": {"quadmpc_env", "tuners", "baselines"},
    "tuners.service": {"quadmpc_env", "tuners"},
    "tuners.cli": {"quadmpc_env", "tuners", "tuners.experiments", "tuners.service", "tuners.rl"},
}
FAMILIES = ("methods", "adapters", "rl", "experiments", "service", "cli")


def _group(parts: tuple[str, ...]) -> str:
    if parts[0] == "tuners" and len(parts) > 1 and parts[1] in FAMILIES:
        return f"tuners.{parts[1]}"
    return parts[0]


def test_each_package_imports_only_what_the_architecture_allows() -> None:
    import ast

    offenders = []
    for package in ("quadmpc_env", "tuners", "baselines"):
        for path in (ROOT / package).rglob("*.py"):
            rel = path.relative_to(ROOT)
            here = _group(rel.parts)
            for node in ast.walk(ast.parse(path.read_text())):
                names = [a.name for a in node.names] if isinstance(node, ast.Import) else []
                if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                    names = [node.module]
                for name in names:
                    parts = tuple(name.split("."))
                    if parts[0] not in ("quadmpc_env", "tuners", "baselines", "examples"):
                        continue
                    there = _group(parts)
                    if there != here and there not in ALLOWED_IMPORTS[here]:
                        offenders.append(f"{rel}: imports {name} ({here} may import {sorted(ALLOWED_IMPORTS[here])})")
    assert not offenders, "\n".join(offenders)
