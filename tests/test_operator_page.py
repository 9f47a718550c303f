"""The operator page in headless Chromium: start a handover, watch the tree run, press STOP.

Needs Debian's ``chromium`` and ``chromium-driver`` packages (/usr/bin/chromium,
/usr/bin/chromedriver; CI installs them with apt). Selenium is given both paths, so it never
downloads a browser; without them the test is skipped.
"""

from __future__ import annotations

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
TOKEN = "page-test-token"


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


@pytest.fixture
def service() -> Iterator[tuple[str, Any]]:
    """The service on a free loopback port, in real time (pace 1), on a uvicorn thread."""
    import uvicorn

    app = create_app(TOKEN, pace=1.0, config_base=SessionConfig(grounder="oracle"))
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
def browser() -> Iterator[Any]:
    if CHROMIUM is None or CHROMEDRIVER is None:
        pytest.skip("needs Chromium and its driver (apt-get install chromium chromium-driver); "
                    f"found browser={CHROMIUM}, driver={CHROMEDRIVER}")
    webdriver = pytest.importorskip("selenium.webdriver")
    from selenium.webdriver.chrome.service import Service

    options = webdriver.ChromeOptions()
    options.binary_location = CHROMIUM
    for arg in ("--headless=new", "--no-sandbox", "--disable-dev-shm-usage", "--disable-gpu",
                "--window-size=1400,1000", "--no-first-run", "--disable-extensions"):
        options.add_argument(arg)
    driver = webdriver.Chrome(service=Service(CHROMEDRIVER), options=options)
    driver.set_page_load_timeout(30)
    try:
        yield driver
    finally:
        driver.quit()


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
    statuses = _until("the halted tree",
                      lambda: (lambda st: st if st and all(s != "RUNNING" for _, s in st)
                               else None)(browser.execute_script(STATUSES_JS)), 5)
    assert dict(statuses)["Handover"] == "INVALID"
    assert dict(statuses)["Handover/Deliver handover"] == "INVALID"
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
