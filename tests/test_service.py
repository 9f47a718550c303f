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

from executive.config import SessionConfig
from executive.service import create_app, encode_frame
from executive.sim.objects import CATEGORIES

TOKEN = "test-token"
AUTH = {"Authorization": f"Bearer {TOKEN}"}
ORACLE = SessionConfig(grounder="oracle")
HANDOVER_NODES = ("Handover", "Handover/Deliver handover", "Handover/Deliver handover/Deliver")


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
                             ("GET", "/frame.jpg"), ("GET", "/sessions"),
                             ("GET", "/sessions/x"), ("POST", "/sessions"),
                             ("POST", "/sessions/x/abort"), ("POST", "/estop"),
                             ("POST", "/estop/reset")]:
            assert bare.request(method, path).status_code == 401, path
            assert bare.request(method, path, headers={"Authorization": "Bearer wrong"}
                                ).status_code == 401, path
            assert bare.request(method, path + "?token=wrong").status_code == 401, path
        assert bare.get("/objects", headers=AUTH).status_code == 200
        assert bare.get(f"/objects?token={TOKEN}").status_code == 200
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
        for path in HANDOVER_NODES:
            assert tree["statuses"][path] == "INVALID", path
        assert "RUNNING" not in tree["statuses"].values()
        assert client.get("/sessions").json()["current"] is None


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
        assert "RUNNING" not in tree["statuses"].values()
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


def test_pace_keeps_sim_time_behind_wall_time() -> None:
    with _client(pace=1.0) as client:
        t0 = time.monotonic()
        sid = _start(client)
        time.sleep(1.5)
        state = client.get(f"/sessions/{sid}").json()
        wall = time.monotonic() - t0
        assert state["status"] == "running"
        assert 0.0 < state["sim_time"] <= wall * 1.0 + 0.1
        client.post(f"/sessions/{sid}/abort")
        assert _wait(client, sid, _ended, 10.0)["outcome"] == "aborted"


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
            "current": None, "estop": False, "frame_version": 0, "tree_version": 0,
            "sessions": []}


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
    service.serve(host="0.0.0.0", token="given", echo=lines.append)
    assert ran["app"].state.token == "given" and ran["host"] == "0.0.0.0"
    assert lines[0].startswith("warning: listening on 0.0.0.0")


def test_the_serve_command(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from executive import service
    from executive.cli import app

    calls: list[dict[str, Any]] = []
    monkeypatch.setattr(service, "serve", lambda **kw: calls.append(kw))
    runner = CliRunner()
    r = runner.invoke(app, ["serve", "--sessions", str(tmp_path / "s"), "--pace", "2",
                            "--token", "T", "--port", "9002"])
    assert r.exit_code == 0, r.output
    assert calls[0]["host"] == "127.0.0.1" and calls[0]["port"] == 9002
    assert calls[0]["token"] == "T" and calls[0]["pace"] == 2.0
    assert calls[0]["sessions_dir"] == tmp_path / "s" and (tmp_path / "s").is_dir()
    assert runner.invoke(app, ["serve", "--pace", "-1"]).exit_code != 0
    assert runner.invoke(app, ["serve", "--token", " "]).exit_code != 0
    (tmp_path / "f").write_text("")
    assert runner.invoke(app, ["serve", "--sessions", str(tmp_path / "f")]).exit_code != 0
