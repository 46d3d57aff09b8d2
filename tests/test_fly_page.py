"""The trainee's page, /fly: what the API adds for it (the vehicle in /skills and /stream, a task's
path), then the page itself in headless Chromium, on a vehicle waiting with no task and during a
real flight of ``copilot pilot`` through the service and the simulator. (``bench/fly_page.py``
measures the page's update rate in such a flight and makes the docs' screenshot.)
"""

import io
import json
import re
from types import SimpleNamespace

import httpx
import numpy as np
import pytest
from bundles import trained_on_the_tasks
from mavlink_helpers import sender
from test_api import TOKEN, ServerThread, bundle, stepped  # noqa: F401 (bundle: its fixture)
from test_copilot_e2e import CopilotThread, options
from test_dashboard import browser, needs_chromium, open_page, page_of_a_flight, text  # noqa: F401 (browser: its fixture)

from copilot.api import ApiError, CopilotState
from copilot.conventions import DT
from copilot.mavlink.core import ProxyCore
from copilot.proxy import ProxyConfig
from copilot.skills.decision import DecisionConfig, DecisionCore

SUBSKILL_NAMES = {"hover", "turn", "strafe", "ascend/descend", "slow stop"}


def test_the_vehicle_in_skills_is_the_proxys_telemetry_from_where_it_armed(bundle):
    core = stepped(bundle)
    proxy = ProxyCore(["pilot"], "vehicle", max_thrust=30.0)
    state = CopilotState(core, SimpleNamespace(core=proxy))
    assert state.skills()["vehicle"] is None  # no telemetry yet
    mav = sender(2, 1, 1)
    telemetry = mav.local_position_ned_encode(0, 3.0, -2.0, -10.5, 1.0, 0.5, -0.25).pack(mav) + \
        mav.attitude_encode(0, 0.1, -0.2, 1.5, 0, 0, 0).pack(mav)
    proxy.receive("vehicle", telemetry, 1.0)
    core.sessions.home = np.array([1.0, 1.0])  # where it last armed
    vehicle = state.skills()["vehicle"]
    assert vehicle["position"] == [2.0, -3.0, -10.5] and vehicle["velocity"] == [1.0, 0.5, -0.25]
    assert vehicle["attitude"] == pytest.approx([0.1, -0.2, 1.5], abs=1e-4)
    assert CopilotState(core).skills()["vehicle"] is None  # no proxy: no vehicle
    json.dumps(state.skills(), allow_nan=False)


def test_a_tasks_path_is_its_reference_per_tick_and_other_tasks_are_refused(bundle):
    with ServerThread(CopilotState(stepped(bundle))) as server:
        path = httpx.get(server.url + "/tasks/C/path")
        assert path.status_code == 200 and path.headers["content-type"] == "application/json"
        path = path.json()
        reference = server.state.core.references["C"]
        assert path["task"] == "C" and path["tick_s"] == DT and len(path["position"]) == len(path["yaw"]) == len(reference)
        assert np.allclose(path["position"], reference[:, :3], atol=0.005)
        assert np.allclose(path["yaw"], reference[:, 6], atol=0.0005)
        unknown = httpx.get(server.url + "/tasks/Q/path")
        assert unknown.status_code == 422 and "'C'" in unknown.text  # the schema names the tasks
        with connect_stream(server) as ws:
            assert json.loads(ws.recv(timeout=2))["vehicle"] is None  # no proxy here
    with pytest.raises(ApiError) as refused:  # a task the bundle lacks: here no bundle at all
        CopilotState(DecisionCore(None, DecisionConfig(mode="nsc"))).task_path("C")
    assert refused.value.status == 404 and "no task 'C'" in refused.value.reason


def connect_stream(server):
    from websockets.sync.client import connect

    return connect(f"ws://127.0.0.1:{server.server.port}/stream")


def test_behind_a_token_the_page_is_public_and_the_path_is_not(bundle):
    with ServerThread(CopilotState(stepped(bundle, 5)), token=TOKEN) as server:
        page = httpx.get(server.url + "/fly")
        assert page.status_code == 200 and 'src="/static/fly.js"' in page.text
        assert "frame-ancestors 'none'" in page.headers["content-security-policy"]
        for script in ("fly.js", "chase.js", "format.js", "vendor/three.module.js", "vendor/three.core.js"):
            assert httpx.get(f"{server.url}/static/{script}").status_code == 200, script
        assert httpx.get(server.url + "/tasks/C/path").status_code == 401
        assert httpx.get(server.url + "/tasks/C/path", headers={"Authorization": f"Bearer {TOKEN}"}).status_code == 200


def shot(page) -> np.ndarray:
    """The chase view's pixels, as the screen shows them (the WebGL canvas, composited)."""
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(page.locator("#view").screenshot())).convert("RGB"), dtype=float)


def scene_colours(pixels: np.ndarray) -> int:
    """Distinct colours in the view's lower middle, where no panel lies: the ground, its grid and its fog."""
    h, w, _ = pixels.shape
    return len(np.unique(pixels[int(0.45 * h):int(0.9 * h), int(0.3 * w):int(0.7 * w)].reshape(-1, 3), axis=0))


MOVED = """([vehicle, target]) => {  // the vehicle 0.5 m on, and the marker on along the path
    const view = document.getElementById('view'), now = JSON.parse(view.dataset.vehicle);
    return Math.hypot(...now.map((x, i) => x - vehicle[i])) > 0.5 && view.dataset.target !== JSON.stringify(target);
}"""


def dataset(page, name: str):
    return json.loads(page.locator("#view").get_attribute(f"data-{name}"))


@needs_chromium
def test_without_a_task_the_page_shows_the_vehicle_and_says_no_task_is_armed(browser):
    from playwright.sync_api import expect

    config = ProxyConfig(pilots=["udpin:127.0.0.1:0"], stats_every_s=0)
    with CopilotThread(config, options(), builtin_vehicle=True) as service:
        page, errors = open_page(browser, service.api + "/fly")
        expect(page.locator("#connection")).to_have_text("live")
        expect(page.locator("#banner")).to_have_text(re.compile(r"^No task armed"))
        expect(page.locator("#task")).to_have_text("no task")
        expect(page.locator("#altitude")).to_have_text("0.0 m")  # on the ground, telemetry shown
        page.wait_for_function("() => Number(document.getElementById('view').dataset.frames) >= 1")
        assert dataset(page, "vehicle") == pytest.approx([0, 0, 0], abs=0.05) and dataset(page, "target") is None
        page.wait_for_timeout(1500)  # past the first frames, and a change of resolution after them
        assert scene_colours(shot(page)) > 10  # a scene drawn, not a blank canvas
        assert not errors, errors


@needs_chromium
@trained_on_the_tasks
def test_during_a_flight_the_page_follows_the_vehicle_along_the_path(browser, tmp_path):
    from playwright.sync_api import expect

    with page_of_a_flight(browser, "/fly", tmp_path / "pilot.log") as (_, page, errors):
        expect(page.locator("#task")).to_have_text("task C", timeout=30_000)  # the pilot armed the session
        expect(page.locator("#elapsed")).to_have_text(re.compile(r"^0:0\d of 1:2\d$"), timeout=60_000)  # started
        expect(page.locator("#banner")).to_be_hidden()
        expect(page.locator("#assistance")).to_have_text(re.compile(r"^(50|90)%$"), timeout=20_000)  # a novice
        before = {"vehicle": dataset(page, "vehicle"), "target": dataset(page, "target"), "pixels": shot(page),
                  "subskill": text(page, "#subskill"), "elapsed": text(page, "#elapsed")}
        expect(page.locator("#elapsed")).not_to_have_text(before["elapsed"], timeout=10_000)
        page.wait_for_function(MOVED, arg=[before["vehicle"], before["target"]], timeout=30_000)  # a hover ends
        after = shot(page)
        assert np.abs(after - before["pixels"]).mean() > 1 and scene_colours(after) > 10  # and the view with them
        assert text(page, "#subskill") in SUBSKILL_NAMES
        expect(page.locator("#subskill")).not_to_have_text(before["subskill"], timeout=30_000)  # a new sub-skill
        assert text(page, "#assistance") != "-" and re.fullmatch(r"\d+\.\d m", text(page, "#offset"))
        assert not errors, errors
    expect(page.locator("#connection")).to_have_text("disconnected")
