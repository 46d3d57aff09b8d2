"""The instructor dashboard in a real browser: headless Chromium (Debian's, driven by Playwright)
on the co-pilot's page while ``copilot pilot`` flies a novice through the service and the
simulator; then the page behind a Bearer token, and a dropped stream.

``DASHBOARD_PNG=docs/dashboard.png pytest tests/test_dashboard.py -k flight`` flies longer and
also writes the README's screenshot there.
"""

import contextlib
import json
import os
import re
import shutil
import socket
import subprocess
import sys
from pathlib import Path
from urllib.parse import urlsplit

import httpx
import pytest
from browsers import launch, needs_chromium
from bundles import trained_on_the_tasks
from test_api import TOKEN, ServerThread, bundle, stepped  # noqa: F401 (bundle: its fixture)
from test_copilot_e2e import CopilotThread, options
from websockets.sync.client import connect

from copilot.api import CopilotState
from copilot.conventions import SCORE_THRESHOLDS
from copilot.dashboard import PAGES
from copilot.proxy import ProxyConfig

@pytest.fixture(scope="module")
def browser(tmp_path_factory):
    from playwright.sync_api import sync_playwright

    with sync_playwright() as playwright:
        browser = launch(playwright, tmp_path_factory.mktemp("chromium"))
        yield browser
        browser.close()


def open_page(browser, url: str, console: bool = True, streams: list | None = None):
    """A 1280x800 page at ``url`` in a fresh context; returns it and the list its uncaught errors
    (and with ``console`` its console errors, failed requests included) go to. With ``streams``
    each WebSocket the page opens runs through a Playwright route to the server, appended there."""
    page, errors = browser.new_page(viewport={"width": 1280, "height": 800}), []
    if streams is not None:
        page.route_web_socket(re.compile(r"/stream(\?|$)"), lambda route: (route.connect_to_server(), streams.append(route)))
    if console:
        page.on("console", lambda message: message.type == "error" and errors.append(message.text))
    page.on("pageerror", lambda error: errors.append(str(error)))
    page.goto(url)
    return page, errors


@contextlib.contextmanager
def flying(service, profile: str, log: Path):
    """``copilot pilot`` flying task C through ``service``; it starts the session's clock (``--copilot-api``)."""
    with log.open("w") as out, subprocess.Popen(
            [sys.executable, "-m", "copilot.cli", "pilot", "--profile", profile, "--task", "C", "--seed", "1",
             "--connect", f"udpout:127.0.0.1:{service.port('pilot0')}", "--copilot-api", service.api,
             "--timeout", "120"], stdout=out, stderr=subprocess.STDOUT) as pilot:
        try:
            yield pilot
        finally:
            pilot.terminate()


@contextlib.contextmanager
def page_of_a_flight(browser, path: str, log: Path):
    """A page of the service at ``path``, its stream live, while novice-2 flies task C (md-sc, in real
    time, as a trainee watches it: a sped-up flight doubles the pilot's, the co-pilot's and the
    vehicle's work while headless Chromium draws in software on the same two cores, and the
    vehicle's offboard failsafe fired); yields (service, page, its errors)."""
    from playwright.sync_api import expect

    config = ProxyConfig(pilots=["udpin:127.0.0.1:0"], stats_every_s=0)
    with CopilotThread(config, options(mode="md-sc"), builtin_vehicle=True) as service, \
            flying(service, "novice-2", log):
        page, errors = open_page(browser, service.api + path)
        expect(page.locator("#connection")).to_have_text("live")
        yield service, page, errors


def text(page, selector: str) -> str:
    return page.locator(selector).text_content()


def timeline_colours(page) -> int:
    """Distinct colours on the score chart's canvas: the sub-skill bands and the line draw several."""
    return page.evaluate("""() => {
        const canvas = document.querySelector('#timeline canvas');
        const pixels = canvas.getContext('2d').getImageData(0, 0, canvas.width, canvas.height).data;
        const colours = new Set();
        for (let i = 0; i < pixels.length; i += 4 * 7) colours.add(pixels.slice(i, i + 3).join());
        return colours.size;
    }""")


def raw_get(port: int, target: str) -> int:
    """The status of ``GET target`` sent as is (httpx would normalise ``..`` away)."""
    with socket.create_connection(("127.0.0.1", port), timeout=5) as s:
        s.sendall(f"GET {target} HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n\r\n".encode())
        return int(s.recv(65536).split()[1])


def test_behind_a_token_the_pages_need_none_and_the_data_still_does(bundle):
    """A browser opens a page, and the scripts it loads, with no way to add the token."""
    with ServerThread(CopilotState(stepped(bundle, 5)), token=TOKEN) as server:
        page = httpx.get(server.url + "/")
        assert page.status_code == 200 and 'src="/static/live.js"' in page.text
        assert "frame-ancestors 'none'" in page.headers["content-security-policy"]
        assert "script-src" not in page.headers["content-security-policy"]  # default-src 'self' covers scripts
        assert httpx.get(server.url + "/static/vendor/uPlot.iife.min.js").status_code == 200
        assert httpx.get(server.url + "/conventions.json").json()["score_thresholds"] == list(SCORE_THRESHOLDS)
        for path in ("/health", "/skills", "/static", "//static/style.css", "/docs"):  # data, and near misses
            assert httpx.get(server.url + path).status_code == 401, path
        assert httpx.post(server.url + "/").status_code == 401  # a public path is public to GET only
        for target in ("/static/../skills", "/static/%2e%2e/api.py", "/static/../../api.py"):
            assert raw_get(server.server.port, target) == 404, target  # never past the static folder
        with connect(f"ws://127.0.0.1:{server.server.port}/stream?access_token={TOKEN}") as ws:  # as the page does
            assert json.loads(ws.recv(timeout=2))["mode"] == "fixed:0.5"
        for route in PAGES:  # one header for all: every page, its own link current, the token form
            text = httpx.get(server.url + route).text
            assert re.findall(r'<a href="([^"]+)"( aria-current="page")?>', text) == [
                (path, ' aria-current="page"' if path == route else "") for path in PAGES], route
            assert 'id="token-form"' in text and "copilot.dashboard.HEADER" not in text, route


@needs_chromium
@trained_on_the_tasks
def test_the_dashboard_follows_a_live_flight_and_its_mode_buttons_reach_the_co_pilot(browser, tmp_path):
    from playwright.sync_api import expect

    readme_png = os.environ.get("DASHBOARD_PNG")
    with page_of_a_flight(browser, "/", tmp_path / "pilot.log") as (service, page, errors):
        expect(page.locator("#session-state")).to_have_text("active", timeout=60_000)
        expect(page.locator("#trainee")).to_have_text("novice-2")
        expect(page.locator("#assistance")).to_have_text(re.compile(r"^(50|90)%$"), timeout=20_000)  # a novice
        for name in ("#elapsed", "#scores"):  # live values
            expect(page.locator(name)).not_to_have_text(text(page, name), timeout=10_000)
        assert text(page, "#subskill") in {"hover", "turn", "strafe", "ascend/descend", "slow stop"}
        expect(page.locator("#health")).to_have_text("ok")
        expect(page.locator("#links tr")).to_have_count(2)  # vehicle and pilot0, frames per second
        expect(page.locator("#links tr").first.locator("td").nth(1)).to_have_text(re.compile(r"^[1-9]\d*$"))
        if readme_png:  # the README's picture: a fuller timeline
            expect(page.locator("#elapsed")).to_have_text(re.compile(r"^1:1\d of"), timeout=90_000)
        assert timeline_colours(page) > 6
        page.screenshot(path=tmp_path / "dashboard.png")
        if readme_png:
            shutil.copy(tmp_path / "dashboard.png", readme_png)

        page.get_by_role("button", name="sd-sc").click()
        expect(page.get_by_role("button", name="sd-sc")).to_have_attribute("aria-pressed", "true")
        assert service.copilot.core.mode == "sd-sc"  # the page's PUT /mode reached the decision core
        expect(page.locator("#mode")).to_have_text("sd-sc")
        page.get_by_role("button", name="nsc").click()
        expect(page.locator("#assistance")).to_have_text("0%")  # nsc: no assistance, the stream says so
        assert service.copilot.core.mode == "nsc"
        assert not errors, errors
    expect(page.locator("#connection")).to_have_text("disconnected")  # the service stopped: the stream dropped


@needs_chromium
def test_behind_a_token_the_page_asks_for_it_and_a_dropped_stream_reconnects(browser, bundle):
    from playwright.sync_api import expect

    with ServerThread(CopilotState(stepped(bundle)), token=TOKEN) as server:
        page, errors = open_page(browser, server.url + "/", console=False)  # the refused requests log errors
        expect(page.locator("#token-form")).to_be_visible()
        expect(page.locator("#connection")).to_have_text("disconnected")
        page.get_by_label("API token").fill(TOKEN)
        page.get_by_role("button", name="Connect").click()
        expect(page.locator("#connection")).to_have_text("live")
        expect(page.locator("#token-form")).to_be_hidden()
        expect(page.locator("#health")).to_have_text("no telemetry")  # /health answered: no proxy here

        streams = []  # the instructor's link, its stream through Playwright's WebSocket route, to drop it
        linked, linked_errors = open_page(browser, server.url + f"/#token={TOKEN}", streams=streams)
        expect(linked.locator("#connection")).to_have_text("live")
        assert linked.url == server.url + "/"  # the token left the address bar
        linked.evaluate("""() => {  // the badge's states from here on
            const badge = document.getElementById('connection');
            window.states = [];
            new MutationObserver(() => states.push(badge.textContent)).observe(badge, {childList: true});
        }""")
        streams[-1].close()
        linked.wait_for_function("() => states.includes('live')")
        assert linked.evaluate("states") == ["disconnected", "live"] and len(streams) == 2  # reopened
        linked.get_by_role("button", name="sd-sc").click()
        expect(linked.get_by_role("button", name="sd-sc")).to_have_attribute("aria-pressed", "true")
        assert server.state.core.mode == "sd-sc"
    assert not errors and not linked_errors, (errors, linked_errors)


@needs_chromium
@pytest.mark.parametrize("token", [None, TOKEN], ids=["open", "behind-a-token"])
def test_the_api_docs_render_with_the_network_off(browser, bundle, token):
    """/docs in a browser that can reach nothing but 127.0.0.1: Swagger UI comes from the package;
    behind a token the page opened with it fetches the schema with it."""
    from playwright.sync_api import expect

    query = "" if token is None else f"?access_token={token}"
    with ServerThread(CopilotState(stepped(bundle, 5)), token=token) as server:
        context, requested = browser.new_context(), []
        context.on("request", lambda request: requested.append(request.url))
        context.route(lambda url: urlsplit(url).hostname != "127.0.0.1", lambda route: route.abort("internetdisconnected"))
        page = context.new_page()
        page.goto(server.url + "/docs" + query)
        expect(page.locator(".opblock-summary-path[data-path='/skills']")).to_have_count(1)
        expect(page.locator(".opblock-summary-path")).to_have_count(len(page.evaluate(
            f"async () => Object.values((await (await fetch('/openapi.json{query}')).json()).paths).flatMap(Object.keys)")))
        context.close()
    away = [url for url in requested if not url.startswith("data:") and urlsplit(url).hostname != "127.0.0.1"]
    assert away == [] and any(url.endswith("/static/vendor/swagger-ui-bundle.js") for url in requested)
