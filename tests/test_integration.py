"""Full simulated handovers in pybullet, end to end on the behaviour tree."""

import importlib.util
import json
import subprocess
import sys

import pytest

from executive.config import PersonConfig, SessionConfig, SimConfig
from executive.sim.session import run_simulated

pytestmark = pytest.mark.integration

# categories that succeed with seed 0 (the closing notes keep the full table)
CATEGORIES = ["mug", "knife", "hammer", "spatula", "toothbrush"]
# the handover pose's weight check (perception/handover_pose.py) dips the hammer, picked by its
# handle with the oracle's regions, 30 deg for its estimated weight: it slips out in the carry,
# lands on the table and is fetched again (docs/benchmarks.md)
CASES = [(c, g) for c in CATEGORIES for g in ("oracle", "geometric")]
FETCHED_AGAIN = {("hammer", "oracle")}


@pytest.mark.parametrize(("category", "grounder"), CASES)
def test_full_handover_succeeds(category: str, grounder: str) -> None:
    result = run_simulated(SessionConfig(object=category, seed=0,
                                         grounder=grounder))  # type: ignore[arg-type]
    assert result.outcome == "success", result.reason
    assert result.grounder == grounder
    assert result.person_holds_object is True
    assert result.facts.object_in_gripper is False
    assert result.T_world_grasp is not None and result.handover_pose is not None
    assert len(result.carry_drops) == ((category, grounder) in FETCHED_AGAIN)
    for name, rec in result.steps.items():
        assert rec.status == "SUCCESS", (name, rec.message)
        assert rec.duration is not None and rec.duration >= 0.0


def test_person_who_never_pulls_ends_safely_with_the_object_held() -> None:
    cfg = SessionConfig(object="mug", seed=0, grounder="oracle",
                        sim=SimConfig(person=PersonConfig(behaviour="never_pull")))
    result = run_simulated(cfg)
    assert result.outcome == "safe_abort"
    assert "no pull" in result.reason
    assert result.facts.object_in_gripper is True
    assert result.facts.object_on_table is False
    assert result.person_holds_object is False


def test_absent_person_aborts_with_the_object_held() -> None:
    cfg = SessionConfig(object="knife", seed=0, grounder="oracle",
                        sim=SimConfig(person=PersonConfig(behaviour="absent")))
    result = run_simulated(cfg)
    assert result.outcome == "safe_abort"
    assert "no person" in result.reason
    assert result.facts.object_in_gripper is True


def test_cli_run_writes_json(tmp_path) -> None:
    out = tmp_path / "out.json"
    proc = subprocess.run(
        [sys.executable, "-m", "executive.cli", "run", "--object", "mug", "--seed", "0",
         "--grounder", "oracle", "--json", str(out)],
        capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    data = json.loads(out.read_text())
    assert data["outcome"] == "success"
    assert data["person_holds_object"] is True
    assert len(data["T_world_grasp"]) == 4
    assert set(data["steps"]) >= {"Perceive", "Deliver", "Release on pull"}
    assert data["steps"]["Perceive"]["duration_s"] is not None


@pytest.mark.skipif(importlib.util.find_spec("cgn_pytorch") is None,
                    reason="the cgn extra is not installed")
def test_contact_graspnet_handover_succeeds() -> None:
    result = run_simulated(SessionConfig(object="mug", seed=0, grasps="cgn"))
    assert result.outcome == "success", result.reason
    assert result.grasp_source is not None and result.grasp_source.backend == "cgn"


def test_an_object_that_fell_out_of_view_is_looked_for_where_it_fell() -> None:
    # the bottle at seed 2 slips out in the carry and rolls to (0.64, 0.42) m, which the
    # observation pose does not see: the camera looks below the drop, finds it and picks it
    # up again (it then slips out a second time: the grip, not the look)
    result = run_simulated(SessionConfig(object="bottle", seed=2))
    assert result.carry_drops, result.reason
    looks = [t for t in result.transitions if t.path.endswith("/Look where it fell")
             and t.new in ("SUCCESS", "FAILURE")]
    assert looks and looks[0].new == "SUCCESS", looks
    assert looks[0].message.startswith("found where it fell"), looks[0].message
    held = [t for t in result.transitions if t.path.endswith("/Verify held")
            and t.new == "SUCCESS" and t.t > looks[0].t]
    assert held, "the object found where it fell was not picked up again"
    assert result.outcome in ("success", "safe_abort"), result.reason


def test_a_handle_the_view_cut_is_kept_from_the_persons_body() -> None:
    # the hammer at seed 8 runs out of the image: its handle's end was missing from the held
    # object's model, and the true handle came within 0.015 m of the torso while the guard's
    # model stayed 0.084 m away. The second look's points complete the model
    result = run_simulated(SessionConfig(object="hammer", seed=8))
    assert result.outcome == "success", result.reason
    assert not [v for v in result.safety.violations if v.kind == "separation"]
    assert result.safety.min_body_distance is not None
    assert result.safety.min_body_distance > 0.05
