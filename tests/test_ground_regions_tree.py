"""The grounding subtree against a scripted chat-completions server: retries, timeouts,
cancellation, fallback, the recorded reasons, and that the API key never leaks."""

from __future__ import annotations

import json
import logging
import time
from typing import Any

import numpy as np
import py_trees
import pytest
from py_trees.common import Status

from behaviours.context import NAMESPACE, LeafContext
from behaviours.workers import LeafWorkers
from executive.config import SessionConfig, VLMConfig
from perception.grounding import OracleGrounder
from perception.pointcloud import observe_object
from perception.types import LABEL_HUMAN, LABEL_ROBOT, CameraIntrinsics, RGBDFrame
from perception.visual_prompt import draw_visual_prompt
from tests.vlm_server import ScriptedVLMServer, drop, rate_limited, reply, slow, status
from trees.handover import ground_regions

SECRET = "sk-test-0123456789-do-not-leak"
K = CameraIntrinsics(fx=615.0, fy=615.0, cx=320.0, cy=240.0, width=640, height=480)


def _observation() -> Any:
    """A knife-like object seen from above: handle (person's part) left, blade right."""
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])
    T[:3, 3] = [0.0, 0.0, 0.5]
    depth = np.full((480, 640), 0.5, np.float32)
    rgb = np.full((480, 640, 3), 90, np.uint8)
    mask = np.zeros((480, 640), bool)
    labels = np.zeros((480, 640), np.uint8)
    mask[232:248, 180:300] = True  # handle
    labels[232:248, 180:300] = LABEL_HUMAN
    mask[220:260, 300:460] = True  # blade
    labels[220:260, 300:460] = LABEL_ROBOT
    depth[mask] = 0.48
    rgb[mask] = (200, 60, 40)
    frame = RGBDFrame(rgb=rgb, depth=depth, intrinsics=K, T_world_camera=T, stamp=0.0,
                      part_labels=labels)
    return observe_object(frame, mask, "knife")


OBS = _observation()
PROMPT = draw_visual_prompt(OBS.frame.rgb, OBS.bbox, 5)
TRUE = OracleGrounder().ground(PROMPT, OBS)
EMPTY = [c for c in range(1, 26) if not (PROMPT.cells_mask((c,)) & OBS.mask).any()]
GOOD = f"human:{list(TRUE.human)}, robot:{list(TRUE.robot)}"
GARBAGE = "I am sorry, I cannot see the object clearly."


def _config(server: ScriptedVLMServer, **vlm: Any) -> SessionConfig:
    options: dict[str, Any] = dict(base_url=server.base_url, model="test-vlm", timeout=1.0,
                                   attempts=3, http_retries=1, backoff_base=0.02,
                                   backoff_max=0.05, retry_after_max=2.0)
    options.update(vlm)
    return SessionConfig(object="knife", grounder="vlm", vlm=VLMConfig(**options))


class _Harness:
    """The grounding subtree alone, with an observation on the blackboard."""

    def __init__(self, config: SessionConfig) -> None:
        py_trees.blackboard.Blackboard.clear()
        writer = py_trees.blackboard.Client(name="test", namespace=NAMESPACE)
        for key in ("observation", "object_name"):
            writer.register_key(key, access=py_trees.common.Access.WRITE)
        writer.observation = OBS
        writer.object_name = "knife"
        self.root = ground_regions(config)
        self.workers = LeafWorkers()
        # a stand-in platform: these leaves never touch it
        context = LeafContext(platform=object(), config=config,  # type: ignore[arg-type]
                              workers=self.workers)
        for node in self.root.iterate():
            node.setup(context=context)

    def run(self, lockstep: bool, bound: float, period: float = 0.01) -> Status:
        t0 = time.monotonic()
        while True:
            self.root.tick_once()
            if self.root.status != Status.RUNNING:
                return self.root.status
            if lockstep:
                assert self.workers.wait(timeout=30.0)
            else:
                time.sleep(period)
            assert time.monotonic() - t0 < bound, "grounding overran its time bound"

    @staticmethod
    def value(key: str) -> Any:
        return py_trees.blackboard.Blackboard.get(f"{NAMESPACE}/{key}")


@pytest.fixture
def secret_key(monkeypatch: pytest.MonkeyPatch) -> str:
    monkeypatch.setenv("HANDOVER_VLM_API_KEY", SECRET)
    return SECRET


@pytest.mark.parametrize("lockstep", [True, False])
def test_two_garbage_replies_then_a_good_one_uses_the_vlm(secret_key: str,
                                                          lockstep: bool) -> None:
    with ScriptedVLMServer([reply(GARBAGE), reply("human: [], robot: [3]"), reply(GOOD)]) as srv:
        h = _Harness(_config(srv))
        assert h.run(lockstep, bound=10.0) == Status.SUCCESS
        regions = h.value("regions")
        assert regions.cells.grounder == "vlm"
        assert (regions.cells.human, regions.cells.robot) == (TRUE.human, TRUE.robot)
        attempts = h.value("grounding_attempts")
        assert [a.grounder for a in attempts] == ["vlm"] * 3
        assert [a.ok for a in attempts] == [False, False, True]
        assert "RegionReplyError" in attempts[0].reason
        assert attempts[0].reply == GARBAGE
        assert "RegionReplyError" in attempts[1].reason
        assert len(srv.requests) == 3
        body = srv.requests[0].body
        assert body["model"] == "test-vlm"
        assert "knife" in json.dumps(body["messages"])


@pytest.mark.parametrize("lockstep", [True, False])
def test_only_garbage_ends_on_the_geometric_grounder(secret_key: str, lockstep: bool) -> None:
    cfg = _config(srv := ScriptedVLMServer([reply(GARBAGE)]))
    with srv:
        h = _Harness(cfg)
        t0 = time.monotonic()
        assert h.run(lockstep, bound=cfg.vlm.attempts * cfg.vlm.timeout + 5.0) == Status.SUCCESS
        assert time.monotonic() - t0 < cfg.vlm.attempts * cfg.vlm.timeout + 2.0
        assert h.value("regions").cells.grounder == "geometric"
        attempts = h.value("grounding_attempts")
        assert [a.grounder for a in attempts] == ["vlm", "vlm", "vlm", "geometric"]
        assert [a.ok for a in attempts] == [False, False, False, True]
        assert len(srv.requests) == 3


def test_cells_off_the_object_are_rejected_and_retried(secret_key: str) -> None:
    # cells beside the slender handle hold no object points: an empty region is a failed try
    assert len(EMPTY) >= 2
    bad = f"human:[{EMPTY[0]}], robot:[{EMPTY[1]}]"
    with ScriptedVLMServer([reply(bad), reply(GOOD)]) as srv:
        h = _Harness(_config(srv))
        assert h.run(True, bound=10.0) == Status.SUCCESS
        first = h.value("grounding_attempts")[0]
        assert not first.ok and "EmptyRegionError" in first.reason
        assert first.human == (EMPTY[0],)
        assert h.value("regions").cells.human == TRUE.human


def test_a_reply_slower_than_the_timeout_is_cut_off_and_cancelled(secret_key: str) -> None:
    """Ticking in real time, the Timeout decorator halts the leaf and the request is cancelled."""
    with ScriptedVLMServer([slow(30.0, GOOD)]) as srv:
        cfg = _config(srv, timeout=0.4, attempts=2)
        h = _Harness(cfg)
        t0 = time.monotonic()
        assert h.run(False, bound=5.0) == Status.SUCCESS
        elapsed = time.monotonic() - t0
        assert 0.8 <= elapsed < 2.0
        attempts = h.value("grounding_attempts")
        assert [a.grounder for a in attempts] == ["vlm", "vlm", "geometric"]
        for a in attempts[:2]:
            assert not a.ok
            assert "timeout" in a.reason.lower() or "halted" in a.reason
        assert h.workers.wait(timeout=1.0), "a cancelled request is still in flight"


def test_lockstep_slow_reply_ends_by_the_clients_deadline(secret_key: str) -> None:
    with ScriptedVLMServer([slow(30.0, GOOD)]) as srv:
        cfg = _config(srv, timeout=0.4, attempts=2)
        h = _Harness(cfg)
        t0 = time.monotonic()
        assert h.run(True, bound=5.0) == Status.SUCCESS
        assert time.monotonic() - t0 < 2.0
        assert h.value("regions").cells.grounder == "geometric"


def test_abort_cancels_the_request_in_flight(secret_key: str) -> None:
    with ScriptedVLMServer([slow(30.0, GOOD)]) as srv:
        h = _Harness(_config(srv, timeout=20.0))
        h.root.tick_once()
        deadline = time.monotonic() + 5.0
        while not srv.requests and time.monotonic() < deadline:
            time.sleep(0.01)
        assert srv.requests, "the request never reached the server"
        t0 = time.monotonic()
        h.root.stop(Status.INVALID)
        assert h.workers.wait(timeout=1.0)
        assert time.monotonic() - t0 < 0.5
        attempts = h.value("grounding_attempts")
        assert attempts[-1].grounder == "vlm" and "halted" in attempts[-1].reason


def test_http_failures_are_retried_with_backoff_and_recorded(secret_key: str) -> None:
    # 500 then 429 with Retry-After: 1 then a dropped connection, then a good reply
    with ScriptedVLMServer([status(500), rate_limited("1"), drop(), reply(GOOD)]) as srv:
        h = _Harness(_config(srv, http_retries=1, timeout=5.0))
        assert h.run(True, bound=15.0) == Status.SUCCESS
        attempts = h.value("grounding_attempts")
        assert [a.ok for a in attempts] == [False, True]
        assert [x.status for x in attempts[0].http] == [500, 429]
        assert attempts[1].http[0].status is None  # the drop, then the reply
        assert attempts[1].http[-1].status == 200
        gaps = np.diff([r.time for r in srv.requests])
        assert 0.02 * 0.5 <= gaps[0] <= 0.2  # backoff_base with jitter (plus latency)
        assert len(srv.requests) == 4


def test_the_key_is_sent_but_never_logged_recorded_or_shown(
        secret_key: str, caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.DEBUG)
    with ScriptedVLMServer([status(500), status(401, f"bad key {SECRET}"), reply(GARBAGE)]) as srv:
        h = _Harness(_config(srv, http_retries=1))
        assert h.run(True, bound=15.0) == Status.SUCCESS
        assert srv.requests[0].headers.get("Authorization") == f"Bearer {SECRET}"
        attempts = h.value("grounding_attempts")
    dumped = json.dumps([a.to_json() for a in attempts], default=str)
    assert SECRET not in dumped
    assert SECRET not in caplog.text
    assert "HANDOVER_VLM_API_KEY" not in dumped or SECRET not in dumped
    for node in h.root.iterate():
        assert SECRET not in node.feedback_message
        assert SECRET not in repr(node.__dict__)
