"""Whole simulated handovers with the VLM grounder against a scripted chat-completions server."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from executive.config import SessionConfig, VLMConfig
from executive.sim.session import run_simulated
from executive.sim.snapshot import observe_scene
from perception.grounding import OracleGrounder
from perception.visual_prompt import draw_visual_prompt
from tests.vlm_server import ScriptedVLMServer, reply

pytestmark = pytest.mark.integration

SECRET = "sk-session-test-key-never-written"
GARBAGE = "Sorry, as a language model I can not grasp things."


@pytest.fixture(scope="module")
def mug_reply() -> str:
    """What a good VLM would answer for the mug of seed 0: the cells the ground truth names."""
    obs = observe_scene("mug", 0, 0)
    cells = OracleGrounder().ground(draw_visual_prompt(obs.frame.rgb, obs.bbox, 5), obs)
    return f"```\nhuman: {list(cells.human)}, robot: {list(cells.robot)}\n```"


def _config(url: str) -> SessionConfig:
    return SessionConfig(object="mug", seed=0, grounder="vlm",
                         vlm=VLMConfig(base_url=url, timeout=2.0, attempts=3, http_retries=0))


def test_two_garbage_replies_then_a_good_one(mug_reply: str, tmp_path,
                                             monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("HANDOVER_VLM_API_KEY", SECRET)
    with ScriptedVLMServer([reply(GARBAGE), reply("human:[3, 4, 99], robot:[1]"),
                            reply(mug_reply)]) as srv:
        cfg = _config(srv.base_url)
        result = run_simulated(cfg, record=tmp_path / "session")
        assert srv.requests[0].headers.get("Authorization") == f"Bearer {SECRET}"
    assert result.outcome == "success", result.reason
    assert result.grounder == "vlm"
    assert [a.ok for a in result.grounding_attempts] == [False, False, True]
    assert "outside 1..25" in result.grounding_attempts[1].reason
    bound = cfg.vlm.attempts * cfg.vlm.timeout
    assert result.steps["Ground regions"].wall < bound
    # the session folder keeps the prompt and the attempts, never the key
    text = (tmp_path / "session" / "session.json").read_text()
    data = json.loads(text)
    assert data["grounder"] == "vlm" and len(data["grounding_attempts"]) == 3
    assert (tmp_path / "session" / "prompt.png").stat().st_size > 10_000
    assert SECRET not in text


def test_only_garbage_ends_on_the_geometric_grounder(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("HANDOVER_VLM_API_KEY", SECRET)
    with ScriptedVLMServer([reply(GARBAGE)]) as srv:
        cfg = _config(srv.base_url)
        result = run_simulated(cfg)
        assert len(srv.requests) == cfg.vlm.attempts
    assert result.grounder == "geometric"
    assert [a.grounder for a in result.grounding_attempts] == ["vlm"] * 3 + ["geometric"]
    assert result.steps["Ground regions"].wall < cfg.vlm.attempts * cfg.vlm.timeout
    assert result.outcome == "success", result.reason


def test_cli_geometric_grounder_succeeds_offline(tmp_path) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "executive.cli", "run", "--object", "mug", "--grounder",
         "geometric", "--record", str(tmp_path)],
        capture_output=True, text=True, timeout=600, env={"PATH": "/usr/bin:/bin"})
    assert proc.returncode == 0, proc.stderr
    data = json.loads((tmp_path / "session.json").read_text())
    assert data["outcome"] == "success" and data["grounder"] == "geometric"
    assert data["request"]["grounder"] == "geometric"
