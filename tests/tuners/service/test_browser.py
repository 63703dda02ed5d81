"""The dashboard in headless Chromium (Debian's ``chromium``, driven by Playwright): open the page, enter the
token, submit a small job from the form, watch it progress and finish with its convergence and 3-D plots, and
download its flights; and the API docs page, which loads nothing from outside the server."""

from __future__ import annotations

import shutil
import time
from pathlib import Path
from typing import Any

import httpx
import pandas as pd
import pytest

from quadmpc_env import DEFAULT_PARAMS
from quadmpc_env.params import encode
from tests.tuners.service.conftest import TOKEN

sync_api = pytest.importorskip("playwright.sync_api", reason="playwright is not installed (pip install playwright)")

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
    "--disable-quic",
]
pytestmark = pytest.mark.skipif(
    not Path(CHROMIUM).exists(), reason="Debian's chromium is not installed (apt-get install chromium)"
)


def test_submit_watch_and_plot_from_the_dashboard(server_factory: Any, tmp_path: Path) -> None:
    srv = server_factory("--workers", "1", "--lease", "3")
    with sync_api.sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        try:
            page = browser.new_page(viewport={"width": 1300, "height": 1100})
            errors: list[str] = []
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.on("requestfailed", lambda r: errors.append(f"request failed: {r.url}"))
            api_calls: list[float] = []  # when the page called the API (event streams aside)
            page.on(
                "request",
                lambda r: api_calls.append(time.monotonic()) if "/v1/" in r.url and "/events" not in r.url else None,
            )
            page.goto(srv.url + "/")
            page.fill("#token", TOKEN)
            page.click("#save-token")
            page.wait_for_function("document.querySelectorAll('#tuner option').length > 0")
            page.select_option("#tuner", "coop-pso")
            page.select_option("#trajectory", "spiral")
            page.fill("#budget", "2000")
            page.fill("#seed", "2")
            page.fill("#duration", "20")
            page.fill("#options", '{"swarm_size": 10}')
            page.select_option("#init", "default")  # a warm start from the hand-tuned parameters
            page.click("#submit")
            t_submit = time.monotonic()
            row = page.locator("#jobs tbody tr").first
            row.wait_for()
            # live progress: the row shows running with flights done before the job ends (the job is sized to
            # take seconds even on an idle machine, so the intermediate state is always observable)
            page.wait_for_function(
                "(() => { const e = document.querySelector('#jobs tbody tr .evals');"
                " return e && /^[1-9][0-9]*\\/2000$/.test(e.textContent) && e.textContent !== '2000/2000'; })()",
                timeout=60_000,
            )
            page.wait_for_selector("#jobs tbody tr[data-status='succeeded']", timeout=120_000)
            # following a running job, the page stays far inside the owner's request budget (600 a minute by
            # default; a page refreshing on every progress event, up to five a second with 2-3 requests each, spent
            # it within a minute on a slow machine): at most one refresh per 1.5 s while it runs (<= 2 requests a
            # second) beside a fixed dozen at the submit and the end (a rate alone failed once the job got fast)
            following = time.monotonic() - t_submit
            calls = sum(1 for t in api_calls if t >= t_submit)
            assert calls <= 12 + 2.0 * following, (calls, following)
            assert row.locator(".evals").inner_text() == "2000/2000"
            # the detail view: convergence per swarm (3 traces for COOP-PSO) and the 3-D path (2 traces)
            page.wait_for_selector("#detail-status.succeeded", timeout=30_000)
            page.wait_for_function(
                "document.querySelector('#convergence').data && document.querySelector('#convergence').data.length === 3"
                " && document.querySelector('#convergence').data[0].x.length >= 19",
                timeout=30_000,
            )
            page.wait_for_function(
                "document.querySelector('#path3d').data && document.querySelector('#path3d').data.length === 2",
                timeout=30_000,
            )
            names = page.evaluate("document.querySelector('#convergence').data.map(t => t.name)")
            assert names == ["best", "MPC swarm (P1)", "PID swarm (P2)"]
            assert page.locator("#params tbody tr").count() == 28
            # every flight of the job, downloaded from the detail view's link (fetched with the token)
            with page.expect_download() as download:
                page.click("#flights-csv")
            assert download.value.suggested_filename.endswith(".flights.csv")
            flights = pd.read_csv(download.value.path())
            assert flights["evaluation"].tolist() == list(range(2000)) and len(flights.columns) > 60
            jobs = httpx.get(srv.url + "/v1/jobs", headers={"Authorization": f"Bearer {TOKEN}"}, timeout=10).json()
            assert jobs["jobs"][0]["options"]["x0"] == [[float(v) for v in encode(DEFAULT_PARAMS)]]
            page.wait_for_function("document.querySelectorAll('#leaderboard tbody tr').length >= 1", timeout=30_000)
            page.screenshot(path=str(tmp_path / "dashboard.png"), full_page=True)
            assert not errors, errors
        finally:
            browser.close()


def test_the_api_docs_page_renders_from_the_server_alone(server_factory: Any) -> None:
    """``/docs`` in Chromium: the Swagger UI renders every operation of the schema, and every request the page
    makes goes to the server itself (none to a CDN or the online validator)."""
    srv = server_factory("--workers", "0")
    schema = httpx.get(srv.url + "/v1/openapi.json", timeout=10).json()
    operations = sum(len(ops) for ops in schema["paths"].values())
    with sync_api.sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        try:
            page = browser.new_page()
            requests: list[str] = []
            errors: list[str] = []
            page.on("request", lambda r: requests.append(r.url))
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.on("requestfailed", lambda r: errors.append(f"request failed: {r.url}"))
            api_calls: list[float] = []  # when the page called the API (event streams aside)
            page.on(
                "request",
                lambda r: api_calls.append(time.monotonic()) if "/v1/" in r.url and "/events" not in r.url else None,
            )
            page.goto(srv.url + "/docs")
            page.wait_for_function(f"document.querySelectorAll('.opblock').length === {operations}", timeout=30_000)
            assert page.locator(".swagger-ui .info .title").inner_text().startswith("quadmpc tuning service")
        finally:
            browser.close()
    assert not errors, errors
    outside = [u for u in requests if not u.startswith(srv.url + "/")]
    assert not outside, outside
    assert srv.url + "/static/docs/swagger-ui-bundle.js" in requests and srv.url + "/v1/openapi.json" in requests
