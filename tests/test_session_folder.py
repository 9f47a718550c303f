"""A recorded simulated session: its folder, the transition log against the run, the Rerun
recording read back, and the terminal replay."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from executive.config import SessionConfig
from executive.session_result import SessionResult
from executive.sim.session import run_simulated
from executive.transitions import read_transitions
from trees.handover import STEPS

pytestmark = pytest.mark.integration


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, SessionResult]:
    folder = tmp_path_factory.mktemp("session")
    result = run_simulated(SessionConfig(object="mug", seed=0, grounder="oracle"), record=folder)
    return folder, result


def test_the_folder_holds_the_session(recorded: tuple[Path, SessionResult]) -> None:
    folder, result = recorded
    assert result.outcome == "success", result.reason
    for name in ("session.json", "transitions.jsonl", "tree.json", "prompt.png",
                 "recording.rrd"):
        assert (folder / name).is_file(), name
    payload = json.loads((folder / "session.json").read_text())
    assert payload["session_id"] == result.session_id and result.session_id
    assert payload["request"]["object"] == "mug"
    assert payload["outcome"] == "success"
    assert set(payload["steps"]) == set(STEPS)
    for key in ("safety", "delivery", "grasp_attempts", "grounding_attempts", "handover_pose",
                "T_world_grasp", "protective_stops"):
        assert key in payload, key


def test_transitions_match_the_run(recorded: tuple[Path, SessionResult]) -> None:
    folder, result = recorded
    log = read_transitions(folder / "transitions.jsonl")
    assert log == result.transitions
    paths = {d["path"] for d in json.loads((folder / "tree.json").read_text())}
    assert {tr.path for tr in log} <= paths
    # every step's first and last transitions bracket what the session reports for it
    for name in STEPS:
        mine = [tr for tr in log if tr.node == name]
        assert mine, name
        assert mine[-1].new == result.steps[name].status
        assert mine[0].t == pytest.approx(result.steps[name].start, abs=1e-9)
    # transitions are consistent: each node's old status is its previous new one
    last: dict[str, str] = {}
    for tr in log:
        assert tr.old == last.get(tr.path, "INVALID")
        last[tr.path] = tr.new
    # ticks and times never go back
    assert all(a.tick <= b.tick and a.t <= b.t for a, b in zip(log, log[1:], strict=False))
    assert log[-1].path == "Handover" and log[-1].new == "SUCCESS"


def test_replay_shows_the_tree_at_a_time(recorded: tuple[Path, SessionResult]) -> None:
    folder, result = recorded
    t_deliver = result.steps["Deliver"].start
    proc = subprocess.run([sys.executable, "-m", "executive.cli", "replay", str(folder),
                           "--at", f"{t_deliver + 0.05:.3f}"], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    deliver = next(line for line in lines if "Deliver (Deliver)" in line)
    assert "RUNNING" in deliver or "*" in deliver
    perceive = next(line for line in lines if "Perceive" in line)
    assert "SUCCESS" in perceive or "✓" in perceive
    # wide enough that rich does not wrap the message with the temporary folder's long path
    bad = subprocess.run([sys.executable, "-m", "executive.cli", "replay", str(folder / "x")],
                         capture_output=True, text=True, timeout=120,
                         env={**os.environ, "COLUMNS": "400"})
    assert bad.returncode != 0 and "not a session folder" in bad.stderr


def test_the_recording_holds_scene_and_tree(recorded: tuple[Path, SessionResult]) -> None:
    import rerun

    folder, result = recorded
    assert result.recording_error is None
    schema = rerun.chunk.RrdReader(folder / "recording.rrd").store().schema()
    entities = {str(e).strip("/") for e in schema.entity_paths()}
    for wanted in ("tree", "world/camera/rgb", "prompt", "world/regions/human",
                   "world/grasps/chosen", "world/plans/carry", "world/person/keypoints",
                   "wrench/force/z"):
        assert wanted in entities, (wanted, sorted(entities))
    assert any(e.startswith("world/arm") for e in entities)
    assert any(e.startswith("world/executed") for e in entities)
    assert any("sim_time" in str(c) for c in schema.index_columns())
