"""The docs site builds strictly, offline, and says what the code says."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_the_action_table_of_the_docs_is_the_one_the_code_generates() -> None:
    from quadmpc_env.envs import action_table_markdown

    shown = (ROOT / "docs/_snippets/action_table.md").read_text().strip()
    assert shown == action_table_markdown().strip(), (
        "docs/_snippets/action_table.md is stale: regenerate it with "
        "python -c 'from quadmpc_env.envs import action_table_markdown as t; print(t())' > docs/_snippets/action_table.md"
    )


def test_every_page_of_the_nav_exists_and_every_page_is_in_the_nav() -> None:
    text = (ROOT / "mkdocs.yml").read_text()
    nav = set(re.findall(r":\s*([\w/.-]+\.md)\s*$", text, flags=re.M))
    pages = {str(p.relative_to(ROOT / "docs")) for p in (ROOT / "docs").rglob("*.md") if "_snippets" not in p.parts}
    assert nav - pages == set(), f"nav pages missing from docs/: {sorted(nav - pages)}"
    assert pages - nav == set(), f"pages not in the nav: {sorted(pages - nav)}"


def test_mkdocs_build_strict_passes_and_loads_nothing_from_a_cdn(tmp_path: Path) -> None:
    pytest.importorskip("mkdocs")  # the docs extra ([all] installs it; CI runs this test)
    out = tmp_path / "site"
    proc = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(out)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
        env={**os.environ, "NO_MKDOCS_2_WARNING": "1"},  # Material's end-of-life banner is not a docs warning
    )
    assert proc.returncode == 0, proc.stderr[-4000:]
    assert not re.search(r"^WARNING", proc.stderr, flags=re.M), proc.stderr[-4000:]
    remote = re.compile(r"""(?:src|href)=["'](?:https?:)?//(?!github\.com|doi\.org)[^"']+\.(?:js|css|woff2?)""")
    offenders = [
        f"{p.relative_to(out)}: {m.group(0)}"
        for p in out.rglob("*.html")
        for m in remote.finditer(p.read_text(errors="replace"))
    ]
    assert not offenders, offenders[:10]
    api = (out / "api/quadmpc_env/index.html").read_text()
    assert "fly_batch" in api and "FlightConfig" in api  # the reference is generated from the docstrings
