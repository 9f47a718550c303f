"""The operator page in headless Chromium: start a handover, watch the tree run, press STOP.

Needs Debian's ``chromium`` and ``chromium-driver`` packages (/usr/bin/chromium,
/usr/bin/chromedriver; CI installs them with apt). Selenium is given both paths, so it never
downloads a browser; without them the test is skipped.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import socket
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, TypeVar

import pytest

from executive.config import SessionConfig
from executive.service import create_app

pytestmark = pytest.mark.integration

T = TypeVar("T")
TOKEN = "page-test-token-0123"  # 16 characters or more


def _find(env: str, *candidates: str) -> str | None:
    for c in (os.environ.get(env), *candidates):
        if c and Path(c).is_file() and os.access(c, os.X_OK):
            return c
    return None


CHROMIUM = _find("CHROMIUM_BINARY", "/usr/bin/chromium", "/usr/bin/chromium-browser",
                 shutil.which("chromium") or "")
CHROMEDRIVER = _find("CHROMEDRIVER", "/usr/bin/chromedriver", shutil.which("chromedriver") or "")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@contextlib.contextmanager
def _serving(rerun_viewer: Any = None) -> Iterator[tuple[str, Any]]:
    """The service on a free loopback port, in real time (pace 1), on a uvicorn thread."""
    import uvicorn

    app = create_app(TOKEN, pace=1.0, config_base=SessionConfig(grounder="oracle"),
                     rerun_viewer=rerun_viewer)
    port = _free_port()
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port,
                                           log_level="warning", access_log=False))
    thread = threading.Thread(target=server.run, name="uvicorn", daemon=True)
    thread.start()
    deadline = time.monotonic() + 15
    while not server.started:
        assert thread.is_alive() and time.monotonic() < deadline, "uvicorn did not start"
        time.sleep(0.05)
    try:
        yield f"http://127.0.0.1:{port}", app
    finally:
        server.should_exit = True  # the app's lifespan aborts a running session
        thread.join(30)


@pytest.fixture
def service() -> Iterator[tuple[str, Any]]:
    with _serving() as served:
        yield served


@contextlib.contextmanager
def _chromium(*extra: str) -> Iterator[Any]:
    if CHROMIUM is None or CHROMEDRIVER is None:
        pytest.skip("needs Chromium and its driver (apt-get install chromium chromium-driver); "
                    f"found browser={CHROMIUM}, driver={CHROMEDRIVER}")
    webdriver = pytest.importorskip("selenium.webdriver")
    from selenium.webdriver.chrome.service import Service

    options = webdriver.ChromeOptions()
    options.binary_location = CHROMIUM
    for arg in ("--headless=new", "--no-sandbox", "--disable-dev-shm-usage",
                "--window-size=1400,900", "--no-first-run", "--disable-extensions",
                "--hide-scrollbars", "--force-device-scale-factor=1", *extra):
        options.add_argument(arg)
    driver = webdriver.Chrome(service=Service(CHROMEDRIVER), options=options)
    driver.set_page_load_timeout(30)
    try:
        yield driver
    finally:
        driver.quit()


@pytest.fixture
def browser() -> Iterator[Any]:
    with _chromium("--disable-gpu") as driver:
        yield driver


def _until(what: str, check: Callable[[], T | None], timeout: float) -> T:
    deadline = time.monotonic() + timeout
    while True:
        value = check()
        if value:
            return value
        assert time.monotonic() < deadline, f"timed out after {timeout} s waiting for {what}"
        time.sleep(0.1)


STATUSES_JS = """
return Array.from(document.querySelectorAll('#tree li[data-path]'))
    .map(li => [li.getAttribute('data-path'), li.getAttribute('data-status')]);
"""
STOPPED_JS = """
const li = document.querySelector('#tree li[data-stopped="true"]');
return li ? [li.getAttribute('data-path'), li.getAttribute('data-status'),
             li.querySelector(':scope > .line > .msg').textContent] : null;
"""


def test_stop_on_the_page_estops_the_running_handover(
        service: tuple[str, Any], browser: Any) -> None:
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import Select

    base, app = service
    browser.get(f"{base}/?token={TOKEN}")
    stop = browser.find_element(By.ID, "stop")
    assert stop.is_displayed() and stop.value_of_css_property("position") == "fixed"
    # the objects come from the service; the tree is drawn before any session
    select = Select(_until("the object list",
                           lambda: browser.find_element(By.ID, "object")
                           if browser.find_elements(By.CSS_SELECTOR, "#object option")
                           else None, 15))
    select.select_by_value("mug")
    _until("the idle tree", lambda: browser.execute_script(STATUSES_JS), 15)

    browser.find_element(By.ID, "handover").click()
    running = _until("a RUNNING node in the page's tree",
                     lambda: [p for p, s in browser.execute_script(STATUSES_JS)
                              if s == "RUNNING"], 20)
    assert "Handover" in running
    manager = app.state.manager
    current = manager.overview()["current"]
    assert current is not None and manager.get(current)["status"] == "running"

    t0 = time.monotonic()
    browser.find_element(By.ID, "stop").click()
    _until("the outcome 'estopped' on the page",
           lambda: browser.find_element(By.ID, "outcome").text == "estopped", 5)
    assert time.monotonic() - t0 < 5
    assert "emergency stop" in browser.find_element(By.ID, "reason").text
    # the tree as it was at the stop, the node then running marked
    stopped = _until("the node running at the stop, marked",
                     lambda: browser.execute_script(STOPPED_JS), 5)
    path, status, message = stopped
    assert status == "RUNNING" and message.startswith("e-stop here")
    statuses = dict(browser.execute_script(STATUSES_JS))
    assert statuses["Handover"] == "RUNNING" and statuses[path] == "RUNNING"
    assert not any(p.startswith(path + "/") and s == "RUNNING" for p, s in statuses.items())
    assert browser.find_element(By.ID, "step").text not in ("", "-")
    assert manager.get(current)["outcome"] == "estopped"
    # latched: the banner shows, Hand over is refused until the reset
    assert browser.find_element(By.ID, "estop-banner").is_displayed()
    assert not browser.find_element(By.ID, "handover").is_enabled()
    browser.find_element(By.ID, "reset-estop").click()
    _until("the e-stop reset", lambda: not manager.estopped and
           browser.find_element(By.ID, "handover").is_enabled(), 5)
    assert not browser.find_element(By.ID, "estop-banner").is_displayed()


def test_the_page_without_a_token_says_so(service: tuple[str, Any], browser: Any) -> None:
    from selenium.webdriver.common.by import By

    base, _ = service
    browser.get(f"{base}/")
    text = _until("the notice", lambda: browser.find_element(By.ID, "notice").text, 10)
    assert "token" in text


RECT_JS = """
const r = document.getElementById(arguments[0]).getBoundingClientRect();
return [r.left, r.top, r.right, r.bottom];
"""


def _png(data: bytes) -> Any:
    import cv2
    import numpy as np

    image = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    assert image is not None
    return image.astype(np.float32)


def test_camera_cell_and_tree_drawn_side_by_side_and_changing(
        service: tuple[str, Any], browser: Any, tmp_path: Path) -> None:
    """Screenshots of the camera, the cell and the tree at three moments of a session: each
    drawn (not blank), each changing between moments, all three in view at 1400 x 900."""
    import numpy as np
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import Select

    base, app = service
    # the page's own size, whatever the window's frame takes
    browser.execute_cdp_cmd("Emulation.setDeviceMetricsOverride", {
        "width": 1400, "height": 900, "deviceScaleFactor": 1, "mobile": False})
    browser.get(f"{base}/?token={TOKEN}")
    assert browser.execute_script("return [innerWidth, innerHeight]") == [1400, 900]
    _until("the object list", lambda: browser.find_elements(By.CSS_SELECTOR, "#object option"),
           15)
    Select(browser.find_element(By.ID, "object")).select_by_value("mug")
    Select(browser.find_element(By.ID, "pace")).select_by_value("2")
    assert "Esc is STOP" in browser.find_element(By.ID, "stop-hint").text
    browser.find_element(By.ID, "handover").click()
    manager = app.state.manager
    sid = _until("the session", lambda: manager.overview()["current"], 20)

    def sim_time() -> float:
        return float(manager.get(sid)["sim_time"])

    ids = ("camera", "scene-view", "tree-view")
    shots: list[dict[str, Any]] = []
    for i, at in enumerate((1.0, 7.5, 18.0)):  # grasping, delivering, releasing
        _until(f"sim time {at} s", lambda at=at: sim_time() >= at or
               manager.get(sid)["status"] == "ended", 120)
        _until("both images", lambda: browser.execute_script(
            "return !document.getElementById('frame').hidden && "
            "!document.getElementById('scene').hidden && "
            "document.getElementById('frame').complete && "
            "document.getElementById('scene').complete"), 15)
        time.sleep(0.5)  # the images of this moment
        shot = {}
        for name in ids:
            png = browser.find_element(By.ID, name).screenshot_as_png
            (tmp_path / f"{i}-{name}.png").write_bytes(png)
            shot[name] = _png(png)
        full = browser.get_screenshot_as_png()
        (tmp_path / f"{i}-page.png").write_bytes(full)
        shots.append(shot)
        # side by side, all in view without scrolling
        rects = [browser.execute_script(RECT_JS, name) for name in ids]
        assert browser.execute_script("return window.scrollY") == 0
        assert rects[0][2] <= rects[1][0] + 1 and rects[1][2] <= rects[2][0] + 1, rects
        assert max(r[1] for r in rects) - min(r[1] for r in rects) < 5, rects  # one row
        for name, (_, top, _, bottom) in zip(ids, rects, strict=True):
            assert top < 900 and min(bottom, 900) - top > 250, (name, top, bottom)
        assert browser.execute_script(RECT_JS, "frame")[3] <= 900  # the whole image
    out = os.environ.get("HANDOVER_PAGE_SHOTS")
    if out:  # for a person to look at
        import shutil as sh

        sh.copytree(tmp_path, out, dirs_exist_ok=True)
    for shot in shots:
        for name, image in shot.items():
            assert float(np.std(image)) > 12.0, f"{name} looks blank"
    for a, b in zip(shots, shots[1:], strict=False):
        for name in ids:  # a share of the pixels changed clearly (the tree: its text, colours)
            changed = float(np.mean(np.max(np.abs(a[name] - b[name]), axis=2) > 40))
            assert changed > 0.002, f"{name} did not change ({changed:.4f} of its pixels)"
    # the tree shows how often each node ran and for how long; the step table fills in
    ran = browser.execute_script(
        "return Array.from(document.querySelectorAll('#tree .ran')).map(e => e.textContent)")
    assert ran and all(r.startswith("×") and r.endswith(" s") for r in ran)
    leaves = browser.execute_script(
        "return Array.from(document.querySelectorAll('#leaves tbody tr'))"
        ".map(tr => tr.getAttribute('data-leaf'))")
    assert "Execute grasp" in leaves and "Go to observe" in leaves
    assert "SUCCESS" in browser.find_element(By.ID, "tree-legend").text
    browser.find_element(By.ID, "stop").click()
    _until("the stop", lambda: manager.get(sid)["status"] == "ended", 10)


def _shot_of_a_busy_renderer(browser: Any, element_id: str, timeout: float = 120.0) -> bytes:
    """The element's screenshot, asked of Chromium's DevTools directly.

    The viewer draws every frame in software; on a loaded 2-core machine the renderer can take
    longer than chromedriver's fixed 10 s to answer a screenshot (it did, five times running, in
    CI). A second DevTools client on the same page waits as long as ``timeout`` instead.
    """
    import base64
    import json
    import urllib.request

    import websocket  # websocket-client, which selenium depends on

    address = browser.capabilities["goog:chromeOptions"]["debuggerAddress"]
    with urllib.request.urlopen(f"http://{address}/json/list", timeout=10) as r:
        pages = [t for t in json.load(r) if t.get("type") == "page"]
    handle = browser.current_window_handle
    page = next((t for t in pages if handle.endswith(t["id"])), pages[0])
    ws = websocket.create_connection(page["webSocketDebuggerUrl"], timeout=timeout,
                                     suppress_origin=True)
    counter = iter(range(1, 1 << 30))

    def call(method: str, **params: Any) -> Any:
        ident = next(counter)
        ws.send(json.dumps({"id": ident, "method": method, "params": params}))
        while True:  # skip events; an answer carries our id
            message = json.loads(ws.recv())
            if message.get("id") == ident:
                assert "error" not in message, (method, message["error"])
                return message["result"]

    try:
        # in view first, as chromedriver's own element screenshot does (a clip outside the
        # viewport comes back blank); the clip is in page coordinates
        rect = call("Runtime.evaluate", returnByValue=True, expression=(
            f"(() => {{ const e = document.getElementById({element_id!r});"
            " e.scrollIntoView({block: 'center', behavior: 'instant'});"
            " const r = e.getBoundingClientRect(); return [r.left, r.top, r.width, r.height]; })()"
        ))["result"]["value"]
        page_view = call("Page.getLayoutMetrics")["cssVisualViewport"]
        x, y, w, h = (float(v) for v in rect)
        shot = call("Page.captureScreenshot", format="png", clip={
            "x": x + page_view["pageX"], "y": y + page_view["pageY"], "width": w, "height": h,
            "scale": 1})
    finally:
        ws.close()
    return base64.b64decode(shot["data"])


def test_rerun_viewer_on_the_page_draws_the_running_session(tmp_path: Path) -> None:
    """`serve --rerun-viewer`: the page embeds Rerun's own web viewer (bundled with the SDK),
    connected to the running session's recording; drawn in software (SwiftShader's WebGL, no
    GPU), and changing as the session runs."""
    import numpy as np
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import Select

    from executive.service_viewer import start_rerun_viewer

    viewer = start_rerun_viewer(_free_port(), _free_port())
    with _serving(viewer) as (base, app), \
            _chromium("--use-angle=swiftshader", "--enable-unsafe-swiftshader") as browser:
        browser.execute_cdp_cmd("Emulation.setDeviceMetricsOverride", {
            "width": 1400, "height": 900, "deviceScaleFactor": 1, "mobile": False})
        browser.get(f"{base}/?token={TOKEN}")
        _until("the object list",
               lambda: browser.find_elements(By.CSS_SELECTOR, "#object option"), 15)
        Select(browser.find_element(By.ID, "object")).select_by_value("mug")
        browser.find_element(By.ID, "handover").click()
        manager = app.state.manager
        sid = _until("the session", lambda: manager.overview()["current"], 20)
        _until("the embedded viewer", lambda: browser.execute_script(
            "return !document.getElementById('rerun-view').hidden && "
            "document.getElementById('rerun').src"), 20)
        assert browser.find_element(By.ID, "rerun").get_attribute("src") == viewer.url
        shots = []
        for i, at in enumerate((3.0, 12.0)):
            _until(f"sim time {at} s", lambda at=at: manager.get(sid)["sim_time"] >= at or
                   manager.get(sid)["status"] == "ended", 120)
            time.sleep(3.0)  # the viewer streams what the session logged meanwhile
            deadline = time.monotonic() + 60.0
            while True:  # the viewer's first frames are its loading screen
                png = _shot_of_a_busy_renderer(browser, "rerun")
                if float(np.std(_png(png))) > 12.0 or time.monotonic() > deadline:
                    break
                time.sleep(2.0)
            (tmp_path / f"rerun-{i}.png").write_bytes(png)
            shots.append(_png(png))
        browser.find_element(By.ID, "stop").click()
        _until("the stop", lambda: manager.get(sid)["status"] == "ended", 10)
    out = os.environ.get("HANDOVER_PAGE_SHOTS")
    if out:
        import shutil as sh

        sh.copytree(tmp_path, out, dirs_exist_ok=True)
    for image in shots:
        assert image.shape[0] > 300 and image.shape[1] > 600, image.shape
        assert float(np.std(image)) > 12.0, "the viewer looks blank"
    # its plots and 3D views move on with the session (a welcome screen would stand still)
    changed = float(np.mean(np.max(np.abs(shots[0] - shots[1]), axis=2) > 40))
    assert changed > 0.01, f"the viewer did not change ({changed:.4f} of its pixels)"
