"""The operator service's API: the token, starting one session at a time, abort and the
latching e-stop, the live tree and the camera frame (simulated sessions, run fast)."""

from __future__ import annotations

import json
import shutil
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient

from executive.config import SessionConfig, VLMConfig
from executive.service import create_app
from executive.service_frames import encode_frame
from executive.service_guard import MAX_BODY_BYTES
from executive.service_sessions import _shown_config
from executive.sim.object_library import CATEGORIES

TOKEN = "test-token-0123456789"
AUTH = {"Authorization": f"Bearer {TOKEN}"}
ORACLE = SessionConfig(grounder="oracle")
HANDOVER_NODES = ("Handover", "Handover/Deliver handover",
                  "Handover/Deliver handover/Fetch/Pick and carry/Serve/Pose and carry/Deliver")


def _client(pace: float = 0.0, sessions_dir: Path | None = None) -> TestClient:
    app = create_app(TOKEN, sessions_dir=sessions_dir, pace=pace, config_base=ORACLE)
    return TestClient(app, headers=AUTH)


@pytest.fixture
def client() -> Iterator[TestClient]:
    with _client() as c:  # leaving it aborts a session still running and waits for it
        yield c


def _wait(client: TestClient, session_id: str, until: Callable[[dict[str, Any]], bool],
          timeout: float = 60.0) -> dict[str, Any]:
    deadline = time.monotonic() + timeout
    while True:
        r = client.get(f"/sessions/{session_id}")
        assert r.status_code == 200, r.text
        state = r.json()
        if until(state):
            return state
        assert time.monotonic() < deadline, f"timed out; last state: {state}"
        time.sleep(0.02)


def _ended(state: dict[str, Any]) -> bool:
    return bool(state["status"] == "ended")


def _start(client: TestClient, **body: Any) -> str:
    r = client.post("/sessions", json={"object": "mug", "seed": 0, "instance": 0, **body})
    assert r.status_code == 201, r.text
    assert r.json()["status"] == "running"
    return str(r.json()["id"])


# --------------------------------------------------------------------------- no session needed

def test_every_endpoint_but_the_page_needs_the_token() -> None:
    app = create_app(TOKEN, pace=0.0, config_base=ORACLE)
    with TestClient(app) as bare:
        for method, path in [("GET", "/objects"), ("GET", "/tree"), ("GET", "/tree.svg"),
                             ("GET", "/frame.jpg"), ("GET", "/scene.jpg"), ("GET", "/live"),
                             ("GET", "/viewer"), ("GET", "/sessions/x/files/session.json"),
                             ("GET", "/sessions"),
                             ("GET", "/sessions/x"), ("POST", "/sessions"),
                             ("POST", "/sessions/x/abort"), ("POST", "/estop"),
                             ("POST", "/estop/reset")]:
            assert bare.request(method, path).status_code == 401, path
            assert bare.request(method, path, headers={"Authorization": "Bearer wrong"}
                                ).status_code == 401, path
            assert bare.request(method, path + "?token=wrong").status_code == 401, path
        assert bare.get("/objects", headers=AUTH).status_code == 200
        # a token in the URL opens nothing: only the page's own URL carries it
        assert bare.get(f"/objects?token={TOKEN}").status_code == 401
        assert bare.get("/objects", headers={"Authorization": f"bearer {TOKEN}"}
                        ).status_code == 200
        assert not app.state.manager.estopped  # the refused POST /estop did nothing
        # the page and its files are public; they hold no secret
        page = bare.get("/")
        assert page.status_code == 200 and "text/html" in page.headers["content-type"]
        assert 'id="stop"' in page.text and "/static/app.js" in page.text
        assert bare.get("/static/app.js").status_code == 200
        assert bare.get("/static/style.css").status_code == 200


def test_create_app_needs_a_token() -> None:
    with pytest.raises(ValueError, match="token"):
        create_app("")


@pytest.mark.parametrize("token", ["qz", "fifteen-chars-x", "x" * 15])
def test_a_token_under_16_characters_is_refused(token: str) -> None:
    with pytest.raises(ValueError, match="at least 16 characters") as info:
        create_app(token)
    assert token not in str(info.value)  # the token is never quoted


@pytest.mark.parametrize("token", ["sixteen chars ok", "tab\tin-the-token-x", "ünïcode-token-long"])
def test_a_token_unfit_for_a_header_is_refused(token: str) -> None:
    with pytest.raises(ValueError, match="printable ASCII") as info:
        create_app(token)
    assert token not in str(info.value)


# --------------------------------------------------------------------------- cross-origin

STATE_CHANGING = [("POST", "/sessions"), ("POST", "/sessions/x/abort"), ("POST", "/estop"),
                  ("POST", "/estop/reset"), ("PUT", "/estop"), ("DELETE", "/sessions/x")]


def test_a_cross_origin_form_post_cannot_reset_the_estop(client: TestClient) -> None:
    client.post("/estop")
    form = {"Content-Type": "text/plain", "Origin": "http://evil.example"}
    # what a page elsewhere can send without a preflight: a form post, token in the URL
    bare = TestClient(client.app)
    r = bare.post(f"/estop/reset?token={TOKEN}", content="x", headers=form)
    assert r.status_code == 403 and "cross-origin" in r.json()["detail"]
    # no Origin (an old browser, a plain link): the URL's token still opens nothing
    r = bare.post(f"/estop/reset?token={TOKEN}", content="x",
                  headers={"Content-Type": "text/plain"})
    assert r.status_code == 401
    assert client.app.state.manager.estopped  # type: ignore[attr-defined]
    assert client.get("/sessions").json()["estop"] is True


@pytest.mark.parametrize(("method", "path"), STATE_CHANGING)
@pytest.mark.parametrize("headers", [
    {"Origin": "http://evil.example"}, {"Origin": "null"},
    {"Origin": "http://testserver.evil.example"}, {"Origin": "https://testserver"},
    {"Origin": "http://testserver:8080"}, {"Sec-Fetch-Site": "cross-site"},
    {"Sec-Fetch-Site": "same-site"}], ids=lambda h: "-".join(h.values()))
def test_state_changes_from_another_origin_are_403(client: TestClient, method: str, path: str,
                                                   headers: dict[str, str]) -> None:
    # with the right token too: the origin is checked first
    r = client.request(method, path, headers=headers, json={"object": "mug"})
    assert r.status_code == 403, r.text
    assert not client.app.state.manager.estopped  # type: ignore[attr-defined]
    assert client.get("/sessions").json()["sessions"] == []


def test_the_services_own_origin_may_change_its_state(client: TestClient) -> None:
    for origin in ("http://testserver", "HTTP://TestServer", "http://testserver:80",
                   "http://testserver/"):
        r = client.post("/estop", headers={"Origin": origin, "Sec-Fetch-Site": "same-origin"})
        assert r.status_code == 200, (origin, r.text)
    assert client.post("/estop/reset", headers={"Origin": "http://testserver"}
                       ).json() == {"estop": False}


def test_reads_from_another_origin_are_not_refused(client: TestClient) -> None:
    # no CORS headers are sent, so another site's script cannot read the reply anyway
    r = client.get("/sessions", headers={"Origin": "http://evil.example"})
    assert r.status_code == 200 and "access-control-allow-origin" not in r.headers


def test_the_page_takes_its_token_from_its_url_and_sends_a_header() -> None:
    app = create_app(TOKEN, pace=0.0, config_base=ORACLE)
    with TestClient(app) as bare:
        page = bare.get(f"/?token={TOKEN}")
        assert page.status_code == 200 and TOKEN not in page.text
        assert page.headers["referrer-policy"] == "no-referrer"
        js = bare.get("/static/app.js").text
    assert 'Authorization: "Bearer " + token' in js
    for in_a_url in ('token=" +', "token=${", "token=' +"):  # never put in a URL
        assert in_a_url not in js
    # the e-stop is a header-carrying POST from the page's own origin
    assert 'api("POST", "/estop")' in js and 'api("POST", "/estop/reset")' in js


# --------------------------------------------------------------------------- request bodies

def _unbuildable(config: SessionConfig) -> Any:
    raise AssertionError("a request that should have been refused reached the session")


@pytest.fixture
def no_session() -> Iterator[TestClient]:
    """A client whose sessions cannot be built: any request that passes validation is a 500."""
    app = create_app(TOKEN, pace=0.0, config_base=ORACLE, session_factory=_unbuildable)
    with TestClient(app, headers=AUTH, raise_server_exceptions=False) as c:
        yield c


@pytest.mark.parametrize(("body", "where"), [
    ('{"object": "mug", "seed": 1e400}', "seed"),
    ('{"object": "mug", "seed": -1e400}', "seed"),
    ('{"object": "mug", "seed": NaN}', "seed"),
    ('{"object": "mug", "seed": Infinity}', "seed"),
    ('{"object": "mug", "instance": NaN}', "instance"),
    ('{"object": "mug", "seed": -1}', "seed"),
    ('{"object": "mug", "seed": 2147483648}', "seed"),
    ('{"object": "mug", "seed": 1.0}', "seed"),
    ('{"object": "mug", "seed": 0.5}', "seed"),
    ('{"object": "mug", "seed": "3"}', "seed"),
    ('{"object": "mug", "seed": true}', "seed"),
    ('{"object": "mug", "seed": null}', "seed"),
    ('{"object": "mug", "instance": -1}', "instance"),
    ('{"object": "mug", "colour": "red"}', "colour"),
    ('{"object": 7}', "object"),
    ('{"object": ""}', "object"),
    ('{"object": "mug; rm -rf /"}', "object"),
    ('{"seed": 0}', "object"),
    ("[1, 2]", "body"),
    ('"mug"', "body"),
    ('{"object": "mug",', "body"),
])
def test_bad_bodies_are_a_short_422(no_session: TestClient, caplog: pytest.LogCaptureFixture,
                                    body: str, where: str) -> None:
    r = no_session.post("/sessions", content=body, headers={"Content-Type": "application/json"})
    assert r.status_code == 422, r.text
    detail = r.json()["detail"]
    assert isinstance(detail, str) and detail.startswith(where) and len(detail) < 300, detail
    assert '"input"' not in r.text and "Traceback" not in caplog.text
    assert no_session.get("/sessions").json()["sessions"] == []


def test_a_body_not_sent_as_json_is_a_422_without_an_echo(no_session: TestClient) -> None:
    body = '{"object": "mug", "seed": 99999999999}'
    r = no_session.post("/sessions", content=body, headers={"Content-Type": "text/plain"})
    assert r.status_code == 422 and "99999999999" not in r.text


def test_a_long_value_is_not_echoed(no_session: TestClient) -> None:
    r = no_session.post("/sessions", json={"object": "m" * 60_000})
    assert r.status_code == 422 and len(r.content) < 300 and "mmmm" not in r.text


@pytest.mark.parametrize("size", [MAX_BODY_BYTES + 1, 5 * 1024 * 1024])
def test_a_large_body_is_413(no_session: TestClient, size: int) -> None:
    body = b'{"object": "' + b"m" * (size - 14) + b'"}'
    assert len(body) == size
    r = no_session.post("/sessions", content=body, headers={"Content-Type": "application/json"})
    assert r.status_code == 413 and len(r.content) < 200
    assert f"{MAX_BODY_BYTES} bytes" in r.json()["detail"]


def test_a_large_body_without_a_length_is_413(no_session: TestClient) -> None:
    def chunks() -> Iterator[bytes]:  # chunked transfer: no Content-Length
        yield b'{"object": "'
        for _ in range(100):
            yield b"m" * 65536
        yield b'"}'

    r = no_session.post("/sessions", content=chunks(), headers={"Content-Type": "application/json"})
    assert r.status_code == 413 and len(r.content) < 200


def test_a_body_at_the_cap_is_read(no_session: TestClient) -> None:
    body = b'{"object": "mug"}' + b" " * (MAX_BODY_BYTES - 17)
    r = no_session.post("/sessions", content=body, headers={"Content-Type": "application/json"})
    assert r.status_code == 500  # it passed every check and reached the (unbuildable) session
    assert "could not start the session" in r.json()["detail"]


def test_a_bad_content_length_is_refused(no_session: TestClient) -> None:
    r = no_session.post("/estop", headers={"Content-Length": "-5"})
    assert r.status_code == 413


def test_session_folders_get_the_vlm_url_without_credentials() -> None:
    config = SessionConfig(grounder="oracle", vlm=VLMConfig(base_url="http://u:sk-9@host/v1"))
    shown = _shown_config(config)
    assert shown.vlm.base_url == "http://***@host/v1" and "sk-9" not in shown.model_dump_json()
    assert config.vlm.base_url == "http://u:sk-9@host/v1"  # the session still uses the real one
    assert _shown_config(ORACLE) is ORACLE


def test_objects(client: TestClient) -> None:
    r = client.get("/objects")
    assert r.status_code == 200
    assert r.json()["objects"] == list(CATEGORIES)
    assert r.json()["instances"]["mug"] >= 1


def test_bad_requests(client: TestClient) -> None:
    r = client.post("/sessions", json={"object": "teapot"})
    assert r.status_code == 422
    assert "unknown object 'teapot'" in r.json()["detail"] and "mug" in r.json()["detail"]
    r = client.post("/sessions", json={"object": "mug", "instance": 99})
    assert r.status_code == 422 and "instances" in r.json()["detail"]
    assert client.post("/sessions", json={"object": "mug", "seed": -1}).status_code == 422
    assert client.post("/sessions", json={}).status_code == 422
    assert client.get("/sessions/nope").status_code == 404
    assert client.post("/sessions/nope/abort").status_code == 404
    assert client.get("/sessions").json()["current"] is None


def test_tree_and_frame_before_any_session(client: TestClient) -> None:
    tree = client.get("/tree").json()
    assert tree["session"] is None
    paths = [e["path"] for e in tree["structure"]]
    assert set(HANDOVER_NODES) <= set(paths)
    assert set(tree["statuses"].values()) == {"INVALID"}
    assert client.get("/frame.jpg").status_code == 404
    assert "Handover" in client.get("/tree.txt").text


def test_estop_latches_without_a_session(client: TestClient) -> None:
    assert client.post("/estop").json() == {"estop": True, "session": None}
    r = client.post("/sessions", json={"object": "mug"})
    assert r.status_code == 409 and "reset" in r.json()["detail"]
    assert client.get("/sessions").json()["estop"] is True
    assert client.post("/estop/reset").json() == {"estop": False}
    assert client.get("/sessions").json()["estop"] is False


def test_encode_frame_blends_the_regions() -> None:
    import cv2
    import numpy as np

    rgb = np.full((48, 64, 3), 200, np.uint8)
    human = np.zeros((48, 64), bool)
    human[:, :32] = True

    class Regions:
        mask_human = human
        mask_robot = ~human

    img = cv2.imdecode(np.frombuffer(encode_frame(rgb, Regions()), np.uint8), cv2.IMREAD_COLOR)
    assert img is not None
    b_left, _, r_left = img[24, 10].astype(int)
    b_right, _, r_right = img[24, 54].astype(int)
    assert r_left > b_left + 40  # orange: the person's part
    assert b_right > r_right + 40  # blue: the robot's
    wrong = type("R", (), {"mask_human": np.ones((2, 2), bool), "mask_robot": None})()
    assert encode_frame(rgb, wrong)[:2] == b"\xff\xd8"  # a mask of another size is left out


# --------------------------------------------------------------------------- sessions

@pytest.mark.integration
def test_a_session_runs_to_success(tmp_path: Path) -> None:
    with _client(sessions_dir=tmp_path) as client:
        sid = _start(client)
        r = client.post("/sessions", json={"object": "mug", "seed": 3})
        assert r.status_code == 409
        assert r.json() == {"detail": f"a session is running: {sid}"}
        assert client.get("/sessions").json()["current"] == sid
        state = _wait(client, sid, _ended)
        assert state["outcome"] == "success", state
        assert state["reason"] == "the person took the object"
        assert state["sim_time"] > 5.0 and state["wall_time"] > 0
        assert state["steps"]["Release on pull"]["status"] == "SUCCESS"
        assert state["object"] == "mug" and state["seed"] == 0
        # the session's folder
        folder = tmp_path / sid
        assert state["folder"] == str(folder)
        saved = json.loads((folder / "session.json").read_text())
        assert saved["outcome"] == "success" and saved["session_id"] == sid
        assert (folder / "transitions.jsonl").stat().st_size > 0
        assert (folder / "tree.json").is_file()
        # the last session's final tree
        tree = client.get("/tree").json()
        assert tree["session"] == sid
        assert tree["statuses"]["Handover/Deliver handover"] == "SUCCESS"
        assert tree["statuses"]["Handover/Deliver handover/Release on pull"] == "SUCCESS"
        assert set(tree["statuses"]) == {e["path"] for e in tree["structure"]}
        assert set(tree["messages"]) == set(tree["statuses"])
        frame = client.get("/frame.jpg")
        assert frame.status_code == 200 and frame.headers["content-type"] == "image/jpeg"
        assert frame.content[:2] == b"\xff\xd8"
        if shutil.which("dot") is not None:
            svg = client.get("/tree.svg")
            assert svg.status_code == 200 and svg.headers["content-type"] == "image/svg+xml"
            assert "<svg" in svg.text and "#b7e1a1" in svg.text  # SUCCESS nodes are green
        assert client.post(f"/sessions/{sid}/abort").status_code == 409  # it has ended
        # one at a time, but one after another
        sid2 = _start(client, seed=1)
        assert sid2 != sid
        client.post(f"/sessions/{sid2}/abort")
        assert _wait(client, sid2, _ended, 30.0)["outcome"] == "aborted"
        ids = [s["id"] for s in client.get("/sessions").json()["sessions"]]
        assert ids == [sid, sid2]


def test_tree_svg_is_the_live_tree(client: TestClient) -> None:
    if shutil.which("dot") is None:
        pytest.skip("Graphviz's dot is not installed (apt-get install graphviz)")
    svg = client.get("/tree.svg")
    assert svg.status_code == 200 and svg.text.lstrip().startswith("<?xml")
    assert "Deliver handover" in svg.text


@pytest.mark.integration
def test_abort_while_running() -> None:
    with _client(pace=8.0) as client:
        sid = _start(client)
        _wait(client, sid, lambda s: s["sim_time"] > 1.0, 30.0)
        running = client.get("/tree").json()
        assert running["session"] == sid and "RUNNING" in running["statuses"].values()
        t0 = time.monotonic()
        r = client.post(f"/sessions/{sid}/abort")
        assert r.status_code == 202 and r.json()["id"] == sid
        state = _wait(client, sid, _ended, 10.0)
        assert time.monotonic() - t0 < 5.0
        assert state["outcome"] == "aborted"
        assert "operator" in state["reason"]
        tree = client.get("/tree").json()
        # the tree as it was when the abort came, the node then running marked
        for path in HANDOVER_NODES[:2]:
            assert tree["statuses"][path] == "RUNNING", path
        assert tree["stop"] == "aborted"
        stopped = tree["stopped_at"]
        assert tree["statuses"][stopped] == "RUNNING"
        assert all(not p.startswith(stopped + "/") or s != "RUNNING"
                   for p, s in tree["statuses"].items())  # the deepest one
        assert tree["messages"][stopped].startswith("abort here")
        assert client.get("/sessions").json()["current"] is None


@pytest.mark.integration
def test_estop_while_running_latches_until_reset() -> None:
    with _client(pace=8.0) as client:
        sid = _start(client)
        _wait(client, sid, lambda s: s["sim_time"] > 1.0, 30.0)
        t0 = time.monotonic()
        r = client.post("/estop")
        assert r.status_code == 200 and r.json() == {"estop": True, "session": sid}
        state = _wait(client, sid, _ended, 10.0)
        assert time.monotonic() - t0 < 5.0
        assert state["outcome"] == "estopped"
        tree = client.get("/tree").json()
        assert tree["stop"] == "estopped" and tree["statuses"]["Handover"] == "RUNNING"
        assert tree["messages"][tree["stopped_at"]].startswith("e-stop here")
        assert client.get(f"/sessions/{sid}").json()["step"]  # the step as it was
        for _ in range(2):  # stays refused
            r = client.post("/sessions", json={"object": "mug"})
            assert r.status_code == 409
            assert "emergency stop" in r.json()["detail"] and "reset" in r.json()["detail"]
        assert client.post("/estop/reset").status_code == 200
        sid2 = _start(client)
        assert sid2 != sid
        _wait(client, sid2, lambda s: s["sim_time"] > 0.2, 30.0)  # it moves again
        client.post(f"/sessions/{sid2}/abort")
        assert _wait(client, sid2, _ended, 10.0)["outcome"] == "aborted"


@pytest.mark.integration
def test_pace_keeps_sim_time_behind_wall_time() -> None:
    with _client(pace=1.0) as client:
        t0 = time.monotonic()
        sid = _start(client)
        # the first tick does the perception and planning: seconds on a busy machine
        _wait(client, sid, lambda s: s["sim_time"] > 0.0, 30.0)
        time.sleep(1.5)
        state = client.get(f"/sessions/{sid}").json()
        wall = time.monotonic() - t0
        assert state["status"] == "running"
        assert 0.0 < state["sim_time"] <= wall * 1.0 + 0.1
        client.post(f"/sessions/{sid}/abort")
        assert _wait(client, sid, _ended, 10.0)["outcome"] == "aborted"


@pytest.mark.integration
def test_leaving_the_app_stops_its_session() -> None:
    client = _client(pace=1.0)
    with client:
        sid = _start(client)
        manager = client.app.state.manager  # type: ignore[attr-defined]
    assert manager.wait(sid, 0.0)  # the lifespan's end aborted it and waited
    assert manager.get(sid)["outcome"] == "aborted"


def test_a_session_that_cannot_be_built_is_a_500_and_frees_the_service() -> None:
    def broken(config: SessionConfig) -> Any:
        raise RuntimeError("no physics today")

    app = create_app(TOKEN, pace=0.0, config_base=ORACLE, session_factory=broken)
    with TestClient(app, headers=AUTH) as client:
        for _ in range(2):  # nothing is left half started
            r = client.post("/sessions", json={"object": "mug"})
            assert r.status_code == 500
            assert r.json()["detail"] == ("could not start the session: "
                                          "RuntimeError: no physics today")
        assert client.get("/sessions").json() == {
            "current": None, "estop": False, "frame_version": 0, "scene_version": 0,
            "tree_version": 0, "sessions": []}


def test_serve_makes_and_prints_a_token(monkeypatch: pytest.MonkeyPatch) -> None:
    import uvicorn

    from executive import service

    ran: dict[str, Any] = {}
    monkeypatch.setattr(uvicorn, "run", lambda app, **kw: ran.update(app=app, **kw))
    lines: list[str] = []
    service.serve(port=9001, pace=0.0, echo=lines.append)
    token = ran["app"].state.token
    assert len(token) >= 24 and ran["host"] == "127.0.0.1" and ran["port"] == 9001
    assert ran["access_log"] is False  # the page's image URLs carry the token
    assert f"http://127.0.0.1:9001/?token={token}" in lines[0] and token in lines[1]
    lines.clear()
    service.serve(host="0.0.0.0", token="given-token-of-16", echo=lines.append)
    assert ran["app"].state.token == "given-token-of-16" and ran["host"] == "0.0.0.0"
    assert lines[0].startswith("warning: listening on 0.0.0.0")
    ran.clear()
    with pytest.raises(ValueError, match="at least 16 characters"):
        service.serve(token="a", echo=lines.append)
    assert ran == {}  # refused before it listens


def test_the_serve_command(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from executive import service
    from executive.cli import app

    calls: list[dict[str, Any]] = []
    monkeypatch.setattr(service, "serve", lambda **kw: calls.append(kw))
    runner = CliRunner()
    r = runner.invoke(app, ["serve", "--sessions", str(tmp_path / "s"), "--pace", "2",
                            "--token", "serve-token-0123456", "--port", "9002"])
    assert r.exit_code == 0, r.output
    assert calls[0]["host"] == "127.0.0.1" and calls[0]["port"] == 9002
    assert calls[0]["token"] == "serve-token-0123456" and calls[0]["pace"] == 2.0
    assert calls[0]["sessions_dir"] == tmp_path / "s" and (tmp_path / "s").is_dir()
    assert runner.invoke(app, ["serve", "--pace", "-1"]).exit_code != 0
    assert runner.invoke(app, ["serve", "--token", " "]).exit_code != 0
    (tmp_path / "f").write_text("")
    assert runner.invoke(app, ["serve", "--sessions", str(tmp_path / "f")]).exit_code != 0


# --------------------------------------------------------------------------- the live page's data

@pytest.mark.integration
def test_a_session_with_its_folder_images_tables_and_downloads(tmp_path: Path) -> None:
    with _client(sessions_dir=tmp_path) as client:
        assert client.get("/frame.jpg?after=0").status_code == 204  # nothing newer
        sid = _start(client, person="cooperative", pace=0.0)
        steps_seen = set()
        while True:
            state = client.get(f"/sessions/{sid}").json()
            if state["status"] == "ended":
                break
            if state["sim_time"] > 0.2:
                assert state["step"], state  # never blank, between the steps too
                steps_seen.add(state["step"])
            time.sleep(0.02)
        assert state["outcome"] == "success", state
        assert state["person"] == "cooperative" and state["pace"] == 0.0
        # the leaf table, with simulated and wall seconds, and the safety figures
        leaves = {row["name"]: row for row in state["leaves"]}
        for leaf in ("Go to observe", "Execute grasp", "Verify held", "Retreat"):
            assert leaves[leaf]["status"] == "SUCCESS" and leaves[leaf]["runs"] == 1, leaf
        assert leaves["Execute grasp"]["sim_s"] > 1.0 and leaves["Execute grasp"]["wall_s"] > 0
        assert state["safety"]["violations"] == [] and "protective_stops" in state["safety"]
        # the folder as `handover run --record` writes it, and its files for download
        folder = tmp_path / sid
        assert (folder / "recording.rrd").stat().st_size > 10_000
        assert {"session.json", "recording.rrd", "transitions.jsonl"} <= set(state["files"])
        rrd = client.get(f"/sessions/{sid}/files/recording.rrd")
        assert rrd.status_code == 200 and rrd.content == (folder / "recording.rrd").read_bytes()
        assert "attachment" in rrd.headers["content-disposition"]
        saved = client.get(f"/sessions/{sid}/files/session.json").json()
        assert saved["session_id"] == sid and saved["outcome"] == "success"
        assert client.get(f"/sessions/{sid}/files/..%2Fsecret").status_code == 404
        assert client.get(f"/sessions/{sid}/files/notes.txt").status_code == 404
        # the images: a camera frame and a scene render, versioned
        live = client.get("/live").json()
        assert live["frame_version"] > 1 and live["scene_version"] > 1
        for path in ("/frame.jpg", "/scene.jpg"):
            image = client.get(path)
            assert image.status_code == 200 and image.content[:2] == b"\xff\xd8"
            version = int(image.headers["x-image-version"])
            assert client.get(f"{path}?after={version}").status_code == 204
        # how often each node ran, and for how long, in the tree
        tree = client.get("/tree").json()
        execute = tree["activity"]["Handover/Deliver handover/Fetch/Pick and carry/Pick/"
                                   "Look and pick/"
                                   "Grasp and lift/Try grasp/Execute grasp"]
        assert execute["runs"] == 1 and execute["sim_s"] > 1.0
        assert tree["stopped_at"] is None
        assert client.get("/viewer").json()["url"] is None


@pytest.mark.integration
def test_the_persons_behaviour_and_the_pace_are_checked() -> None:
    with _client() as client:
        for body in ('{"object": "mug", "person": "ghost"}', '{"object": "mug", "pace": -1}',
                     '{"object": "mug", "pace": 1e400}', '{"object": "mug", "pace": "1"}',
                     '{"object": "mug", "pace": 21}'):
            r = client.post("/sessions", content=body,
                            headers={"Content-Type": "application/json"})
            assert r.status_code == 422, body
        sid = _start(client, person="never_pull", pace=2)
        state = client.get(f"/sessions/{sid}").json()
        assert state["person"] == "never_pull" and state["pace"] == 2.0
        client.post(f"/sessions/{sid}/abort")
        assert _wait(client, sid, _ended, 10.0)["outcome"] == "aborted"


@pytest.mark.integration
def test_rerun_viewer_serves_the_running_session() -> None:
    import socket
    import urllib.request

    from executive.service_viewer import start_rerun_viewer

    def free_port() -> int:
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            return int(s.getsockname()[1])

    viewer = start_rerun_viewer(free_port(), free_port())
    app = create_app(TOKEN, pace=1.0, config_base=ORACLE, rerun_viewer=viewer)
    with TestClient(app, headers=AUTH) as client:
        url = client.get("/viewer").json()["url"]
        assert url.startswith(f"http://127.0.0.1:{viewer.web_port}/?url=rerun%2Bhttp")
        page = urllib.request.urlopen(f"http://127.0.0.1:{viewer.web_port}/", timeout=10)
        assert b"Rerun" in page.read()  # the SDK's bundled viewer: no download
        sid = _start(client)
        _wait(client, sid, lambda s: s["sim_time"] > 0.0, 60.0)
        # the running session's recording, on the loopback
        socket.create_connection(("127.0.0.1", viewer.grpc_port), timeout=5).close()
        client.post(f"/sessions/{sid}/abort")
        assert _wait(client, sid, _ended, 10.0)["outcome"] == "aborted"
