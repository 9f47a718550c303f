"""Fault episodes in pybullet: the short campaign CI runs, single sessions with injected faults,
and the safety monitor catching a release that is really unsafe."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from executive.config import ReleaseConfig, SessionConfig, TreeConfig
from executive.faults.campaign import EpisodeSpec
from executive.faults.episode import classify, episode_config, faulty_session
from executive.faults.spec import FaultSpec

# every test here runs whole simulated sessions (the campaign in its own processes)
pytestmark = pytest.mark.integration

# Kinds with each expected end: recovery after a retry, a fallback, a re-grasp; a safe abort
SHORT = {"detector_miss": {"recovered"}, "vlm_rate_limit": {"recovered"},
         "grasp_slip": {"recovered", "safe_abort"}, "estop": {"safe_abort"}}


@pytest.fixture(scope="module")
def campaign(tmp_path_factory: pytest.TempPathFactory) -> dict:
    """`handover faults` over a few kinds and 2 seeds, as a user runs it."""
    out = tmp_path_factory.mktemp("campaign")
    proc = subprocess.run(
        [sys.executable, "-m", "executive.cli", "faults", "--kinds", ",".join(SHORT),
         "--seeds", "2", "--workers", "2", "--json", str(out / "c.json"),
         "--report", str(out / "c.md")],
        capture_output=True, text=True, timeout=900, env={**os.environ, "COLUMNS": "200"})
    assert proc.returncode == 0, proc.stdout + proc.stderr
    data = json.loads((out / "c.json").read_text())
    data["report"] = (out / "c.md").read_text()
    data["stdout"] = proc.stdout
    return data


def test_the_short_campaign_is_safe_and_recovers(campaign: dict) -> None:
    episodes = campaign["episodes"]
    assert len(episodes) == len(SHORT) * 2
    for e in episodes:
        assert e["outcome"] in SHORT[e["kind"]], (e["kind"], e["seed"], e["reason"])
        assert not e["violations"]
        assert all(f["fired"] for f in e["faults_fired"]), e["faults_fired"]
    assert campaign["summary"]["unsafe_or_crash"] == 0
    # every recoverable kind here recovered at least once
    for kind in ("detector_miss", "vlm_rate_limit", "grasp_slip"):
        assert campaign["summary"]["kinds"][kind]["recovered"] >= 1


def test_the_campaign_reports_a_table(campaign: dict) -> None:
    report = campaign["report"]
    assert "| `detector_miss` | 2 | 0 | 2 |" in report and "**all**" in report
    assert "## Recoverable kinds without a success\n\nNone." in report
    assert "recovered" in campaign["stdout"]  # the table printed at the end


def _session(config: SessionConfig, faults: list[FaultSpec]) -> tuple:
    """Run one monitored session with ``faults``: (result, injector, monitor)."""
    session, injector, monitor = faulty_session(config, faults)
    try:
        result = session.run()
        monitor.finish(result.outcome, result.reason, False)
    finally:
        session.platform.close()
    return result, injector, monitor


def _episode(kind: str, seed: int) -> tuple:
    return _session(*episode_config(EpisodeSpec(kind, seed)))


def test_the_recoveries_are_what_the_tree_did() -> None:
    """A slippery grasp loses the object: the fingers close on nothing, the pick starts again
    from a fresh look, and the next grasp holds; the person ends holding the object. The mug at
    seed 3: at seed 0 its grasp with the zero-shot switches on misses on the fresh look too."""
    result, injector, monitor = _episode("grasp_slip", 3)
    assert classify(result, monitor)[0] == "recovered", result.reason
    verify = [t for t in result.transitions if t.node == "Verify held" and t.new != "INVALID"]
    looks = [t for t in result.transitions if t.node == "Perceive" and t.new == "SUCCESS"]
    assert [t.new for t in verify][:1] == ["FAILURE"] and verify[-1].new == "SUCCESS"
    assert len(looks) == 2 and looks[1].t > verify[0].t  # a fresh look after the miss
    assert result.person_holds_object is True
    assert injector.report()[0].fired


def test_a_fault_file_runs_one_session(tmp_path: Path) -> None:
    faults = tmp_path / "faults.yaml"
    faults.write_text("faults:\n  - kind: frames_dropped\n    params: {count: 5}\n"
                      "  - kind: wrench_bias\n    seed: 3\n")
    proc = subprocess.run(
        [sys.executable, "-m", "executive.cli", "run", "--object", "mug", "--faults",
         str(faults), "--json", str(tmp_path / "r.json")],
        capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "fault frames_dropped" in proc.stderr and "acted 5 times" in proc.stderr
    assert "fault wrench_bias" in proc.stderr


def test_a_bad_fault_file_is_refused_before_any_simulation(tmp_path: Path) -> None:
    faults = tmp_path / "faults.yaml"
    faults.write_text("- kind: gremlins\n")
    proc = subprocess.run(
        [sys.executable, "-m", "executive.cli", "run", "--object", "mug", "--faults",
         str(faults)], capture_output=True, text=True, timeout=120)
    assert proc.returncode != 0
    assert "unknown fault kind 'gremlins'" in proc.stdout + proc.stderr
    assert "Traceback" not in proc.stderr


def test_the_monitor_catches_a_gripper_opened_with_nobody_holding() -> None:
    """A release set to open on any pull, with anybody anywhere, opens before the person's
    hand has closed on the object: the monitor must see it (it is independent of the tree).
    The mug (the knife, held by a thin-part grasp since the zero-shot switches are on, reaches
    the hand before the eager release opens)."""
    config = SessionConfig(object="mug", seed=0, release=ReleaseConfig(
        threshold=0.01, hold_time=0.0, hand_distance=10.0))
    result, _, monitor = _session(config, [FaultSpec(kind="wrench_bias")])
    outcome, reason = classify(result, monitor)
    assert outcome == "unsafe", (outcome, reason, result.reason)
    assert any(v.kind == "unsafe_release" for v in monitor.violations)


def test_a_person_who_takes_hold_early_gets_the_object() -> None:
    """The person grabs the object while it is still moving and pulls: the arm stops where
    they took hold, and lets go on their pull (measured from the force before their hold)."""
    result, _, monitor = _episode("early_pull", 0)
    assert result.outcome == "success", result.reason
    assert result.delivery is not None and result.delivery.taken_early
    assert "took hold" in result.steps["Deliver"].message
    assert not monitor.violations


def test_a_person_who_pulls_the_object_out_of_the_fingers_on_its_way_has_it() -> None:
    """The paintbrush at seed 1: the carry is short and slow, the person takes hold of the
    handle on the way and pulls it clean out of the closed fingers before their pull has lasted
    the hold time. The fingers closing on nothing then mean the person has it, not a slip: the
    arm stops there and the release opens the empty fingers (it used to fail as "slipped out
    of the gripper during delivery")."""
    result, _, monitor = _session(SessionConfig(object="paintbrush", seed=1), [])
    assert result.outcome == "success", result.reason
    assert result.delivery is not None and result.delivery.taken_early
    assert result.release is not None and result.release.pulled_out
    assert not monitor.violations, monitor.violations


def test_an_object_slipping_out_beside_the_hand_is_no_pull() -> None:
    """The kettle at seed 2 slips out of the fingers in the carry with the person's hand near
    it and the wrist force changing as its weight leaves: upwards, not the way a person
    pulls, so it is a slip (with one fetch allowed, a safe abort), not an object taken."""
    config = SessionConfig(object="kettle", seed=2, tree=TreeConfig(fetch_attempts=1))
    result, _, monitor = _session(config, [])
    assert result.outcome == "safe_abort", result.reason
    assert "slipped out of the gripper during delivery" in result.reason
    assert len(result.carry_drops) == 1
    assert not monitor.violations, monitor.violations


def test_an_object_dropped_in_the_carry_is_picked_up_from_the_table_again() -> None:
    """A slip with the default fetches: the kettle lands on the table, the arm goes back to
    look, picks it up again and hands it over. (Seed 2 was the case until the cut view's
    completion and the presentable grasps moved its grasps: it now slips out a second time;
    seed 0 slips once.)"""
    result, _, monitor = _session(SessionConfig(object="kettle", seed=0), [])
    assert result.outcome == "success", result.reason
    assert [d.why for d in result.carry_drops] == [
        "the object slipped out of the gripper during delivery"]
    assert result.release is not None and result.release.opened
    assert not result.release.pulled_out
    assert result.facts.person_holds_object
    assert not monitor.violations, monitor.violations


def test_a_handover_pose_no_carry_reaches_gives_way_to_another() -> None:
    """The ladle at seed 1: every carry to the ergonomic optimum collides (the ladle against
    the table, the person's torso or head). The pose is refused, the next search keeps clear of
    it, and the carry to the next one hands the ladle over (it used to end in a safe abort)."""
    result, _, monitor = _session(SessionConfig(object="ladle", seed=1), [])
    assert result.outcome == "success", result.reason
    assert len(result.refused_targets) == 1
    assert "no collision-free carry" in result.refused_targets[0].why
    assert not monitor.violations, monitor.violations


def test_an_episode_on_an_external_object_set_runs_that_object() -> None:
    """`faults --objects DIR`: the episode's session hands over the set's object (the mallet,
    not the library's hammer), under the same monitor and injector as the library's."""
    from executive.faults.episode import run_episode

    folder = Path(__file__).resolve().parent.parent / "examples" / "objects"
    spec = EpisodeSpec("estop", 0, object="hammer", objects_dir=str(folder))
    config, faults = episode_config(spec)
    session, injector, _ = faulty_session(config, faults)
    try:
        spawned = session.platform.inner.object  # type: ignore[attr-defined]
        assert spawned.model is None and spawned.settle_time is not None  # an external one
    finally:
        session.platform.close()
    assert injector is not None
    result = run_episode(spec)
    assert result.object == "hammer" and result.outcome == "safe_abort", result.reason
    assert "emergency stop" in result.reason and not result.violations
    assert [f.kind for f in result.faults_fired] == ["estop"]


def test_the_retreat_keeps_the_reduced_speed_after_a_lift_turned_the_object() -> None:
    """The flashlight at seed 4, lifted from below by the person's hand, turns in the fingers
    (its origin moves 0.14 m in the tool frame); the retreat planned on the model of it as
    grasped passed 0.25 m/s at 0.467 m from the person. In a zone widened by the object's
    reach it keeps the reduced speed."""
    result, injector, monitor = _episode("hand_lifts", 4)
    assert result.outcome == "safe_abort", result.reason
    assert not monitor.violations, monitor.violations
    assert injector.platform.inner.monitor.summary().peak_commanded_near_person <= 0.25


@pytest.mark.parametrize("kind", ["hand_push", "hand_lifts"])
def test_a_bottle_pushed_out_of_its_pinch_stays_on_the_table(kind: str) -> None:
    """The bottle at seed 13, pinched by its cap, is turned out of the fingers by the person's
    pressing hand onto the table 0.1 m below. It used to roll 0.75 m, speeding up as Bullet's
    round bodies do, and off the table (object_lost); the table resists rolling once the
    object has been lifted, so it stays there and the session ends in a safe abort."""
    result, _, monitor = _session(*episode_config(EpisodeSpec(kind, 13, object="bottle")))
    assert result.outcome == "safe_abort", result.reason
    assert "slipped in the gripper without a pull" in result.reason
    assert not monitor.violations, monitor.violations


def test_an_unfinished_lift_sets_the_object_down_before_the_fingers_open() -> None:
    """The knife at seed 1 with a lagging arm: the lift of the 5th grasp does not finish in
    time, with the blade off the table in the closed fingers. The next grasp used to open
    them there and drop it (an unsafe release); now the leaf sets it down where it was taken,
    opens, backs out, and the session ends in a safe abort."""
    result, _, monitor = _session(*episode_config(EpisodeSpec("arm_lag", 1, object="knife")))
    assert result.outcome == "safe_abort", result.reason
    assert not monitor.violations, monitor.violations
    fails = [t.message for t in result.transitions
             if t.node == "Execute grasp" and t.new == "FAILURE"]
    assert any("set the object down where it was taken" in m for m in fails), fails


def test_a_wrench_pressed_by_a_hand_is_kept_and_stays_on_the_table() -> None:
    """The wrench at seed 6 under a pressing hand. The simulated palm used to push whatever
    the part's speed and follow it at any speed: it turned the wrench out of the fingers and
    threw it behind the robot at 2.9 m/s. A palm keeps up at a person's speed only, so the
    gripper keeps the wrench, the push is told from a pull, and the session ends in a safe
    abort after the bounded wait with the wrench on the table or in the fingers."""
    result, _, monitor = _session(*episode_config(EpisodeSpec("hand_push", 6, object="wrench")))
    assert result.outcome == "safe_abort", result.reason
    assert "no pull within" in result.reason
    assert not monitor.violations, monitor.violations
