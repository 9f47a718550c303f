"""What `handover run` prints: every leaf that ran, with simulated and wall time, and the
safety figures worded as the monitor found them (no simulation: built from transitions)."""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any

import numpy as np

from behaviours.records import GroundingAttempt
from executive.monitor import MotionStates, SafetySummary, Violation
from executive.run_summary import LeafClock, leaf_rows, plural, region_cells, safety_report
from executive.transitions import Transition
from executive.tree_outline import outline_structure
from executive.tree_view import node_activity
from motion.speed_zone import SpeedZoneOptions
from trees.handover import STEPS

P = "Handover/Deliver handover"
F = f"{P}/Fetch/Pick and carry"
PICK = f"{F}/Pick/Look and pick"
TRY = f"{PICK}/Grasp and lift/Try grasp"


def tr(tick: int, path: str, old: str, new: str, message: str = "") -> Transition:
    return Transition(tick, tick / 10.0, path, path.rsplit("/", 1)[-1], "X", old, new, message)


def test_node_activity_counts_runs_halts_and_time_running() -> None:
    log = [
        tr(1, "a", "INVALID", "SUCCESS"),  # ran within one tick: a run, no time
        tr(1, "b", "INVALID", "RUNNING"),
        tr(4, "b", "RUNNING", "FAILURE"),
        tr(5, "b", "FAILURE", "RUNNING"),  # retried
        tr(7, "b", "RUNNING", "SUCCESS"),
        tr(8, "b", "SUCCESS", "INVALID"),  # reset by its parent: keeps its result
        tr(8, "c", "INVALID", "RUNNING"),
        tr(9, "c", "RUNNING", "INVALID"),  # halted (an e-stop)
        tr(9, "d", "INVALID", "RUNNING"),
    ]
    act = node_activity(log, t_end=1.5)
    assert (act["a"].runs, act["a"].sim_s, act["a"].outcome) == (1, 0.0, "SUCCESS")
    b = act["b"]
    assert (b.runs, b.successes, b.failures, b.outcome, b.status) == (2, 1, 1, "SUCCESS",
                                                                      "INVALID")
    assert np.isclose(b.sim_s, 0.3 + 0.2) and b.first_start == 0.1
    assert (act["c"].halts, act["c"].outcome) == (1, "HALTED")
    assert np.isclose(act["c"].sim_s, 0.1)
    assert act["d"].outcome == "RUNNING" and np.isclose(act["d"].sim_s, 0.6)


def _session_log() -> list[Transition]:
    """The leaves of a handover in order, each RUNNING for a while, Plan grasp twice."""
    leaves = [f"{PICK}/Go to observe", f"{PICK}/Find object/Look/Perceive",
              f"{PICK}/Ground regions/Make prompt",
              f"{PICK}/Ground regions/Name regions/Geometric grounder", f"{PICK}/Select grasp",
              f"{TRY}/Plan grasp", f"{TRY}/Execute grasp", f"{TRY}/Verify held",
              f"{F}/Track human", f"{F}/Serve/Pose and carry/Compute handover pose",
              f"{F}/Serve/Pose and carry/Deliver",
              f"{P}/Release on pull", f"{P}/Retreat"]
    log, tick = [], 0
    for leaf in leaves:
        if leaf.endswith("Make prompt"):
            log.append(tr(tick, f"{PICK}/Ground regions", "INVALID", "RUNNING"))
        if leaf.endswith("Select grasp"):
            log.append(tr(tick, f"{PICK}/Ground regions", "RUNNING", "SUCCESS"))
        for _ in range(2 if leaf.endswith("Plan grasp") else 1):
            log.append(tr(tick, leaf, "INVALID", "RUNNING"))
            tick += 3
            log.append(tr(tick, leaf, "RUNNING", "SUCCESS", f"{leaf} done"))
            tick += 1
            log.append(tr(tick, leaf, "SUCCESS", "INVALID"))
    return log


def test_leaf_rows_list_every_leaf_that_ran_in_order() -> None:
    structure = outline_structure()
    walls = {f"{TRY}/Execute grasp": 2.5, f"{PICK}/Ground regions/Make prompt": 0.25,
             f"{PICK}/Ground regions/Name regions/Geometric grounder": 0.5}
    rows = leaf_rows(structure, _session_log(), walls, STEPS)
    names = [r.name for r in rows]
    assert names == ["Go to observe", "Perceive", "Ground regions", "Make prompt",
                     "Geometric grounder", "Select grasp", "Plan grasp", "Execute grasp",
                     "Verify held", "Track human", "Compute handover pose", "Deliver",
                     "Release on pull", "Retreat"]
    by = {r.name: r for r in rows}
    assert by["Plan grasp"].runs == 2 and np.isclose(by["Plan grasp"].sim_s, 0.6)
    assert by["Execute grasp"].wall_s == 2.5 and np.isclose(by["Execute grasp"].sim_s, 0.3)
    assert by["Ground regions"].wall_s == 0.75  # its leaves' time
    assert by["Make prompt"].depth == 1 and by["Perceive"].depth == 0
    assert all(r.status == "SUCCESS" for r in rows)  # reset to INVALID, still shown as ended


def test_leaf_clock_charges_ticks_and_waits() -> None:
    import py_trees

    clock = iter([0.0, 1.0, 1.5, 4.0, 4.25, 5.0, 5.5])
    leaf = py_trees.behaviours.Running(name="Leaf")
    root = py_trees.composites.Sequence("Root", memory=True, children=[leaf])
    tree = py_trees.trees.BehaviourTree(root)
    session = SimpleNamespace(tree=tree, root=root)
    lc = LeafClock(clock=lambda: next(clock))
    lc.attach(session)
    tree.tick()  # initialise 0.0, Leaf 1.0, Root 1.5
    lc.after_tick(session)  # the wait after the tick, 4.0: the tip, Leaf
    tree.tick()  # initialise 4.25 (the time between ticks: Leaf), Leaf 5.0, Root 5.5
    assert lc.walls["Root/Leaf"] == 1.0 + 2.5 + 0.25 + 0.75
    assert lc.walls["Root"] == 0.5 + 0.5


def test_region_cells_and_plurals() -> None:
    attempts = [GroundingAttempt("vlm", 1, False, "timeout", 0.5),
                GroundingAttempt("geometric", 1, True, "", 0.01, human=(3, 4), robot=(9,))]
    assert region_cells(attempts) == "geometric: person's cells 3, 4; robot's 9"
    assert region_cells([]) == ""
    assert plural(1, "violation") == "1 violation"
    assert plural(0, "violation") == "0 violations"
    assert plural(2, "worker") == "2 workers"


def _result(violations: list[dict[str, Any]], peak: float, commanded: float,
            states: MotionStates | None, stops: int = 0) -> Any:
    safety = SafetySummary(
        limits=SpeedZoneOptions(reduced_speed=0.25, radius=0.5, min_separation=0.05),
        peak_tool_speed_near_person=peak, peak_commanded_near_person=commanded,
        peak_tool_speed=peak, min_person_distance=0.04, min_body_distance=0.04,
        control_steps=10, violations=tuple(Violation(**v) for v in violations))
    return SimpleNamespace(safety=safety, protective_stops=[{}] * stops, motion_states=states)


def test_safety_report_words_a_push_and_gives_each_episodes_peak() -> None:
    t = np.arange(10) / 10.0
    speed = np.array([0.1, 0.26, 0.31, 0.28, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1])
    states = MotionStates(t=t, q=np.zeros((10, 7)), tool_speed=speed,
                          person_distance=np.full(10, 0.3), commanded_speed=np.full(10, 0.2),
                          body_distance=np.full(10, 0.2))
    violations = [{"t": 0.1, "kind": "pushed", "value": 0.26, "detail": "0.260 m/s"},
                  {"t": 0.5, "kind": "separation", "value": 0.04, "detail": "0.040 m from "
                                                                           "the person's body"}]
    lines, findings = safety_report(_result(violations, 0.31, 0.2, states, stops=1))
    text = "\n".join(lines)
    assert "pushed by contact" in text and "commanded over" not in text
    assert "peak tool speed 0.310 m/s measured" in text
    assert "0.310 m/s peak (commanded 0.200 m/s)" in text  # the episode's peak, not its start
    assert "2 violations, 1 protective stop" in text
    assert findings == 3


def test_safety_report_names_a_commanded_violation() -> None:
    v = [{"t": 1.0, "kind": "speed", "value": 0.3, "detail": ""}]
    lines, findings = safety_report(_result(v, 0.3, 0.3, None))
    text = "\n".join(lines)
    assert "commanded over the limit: 0.300 m/s peak" in text and "pushed" not in text
    assert "1 violation," in text and findings == 1
    lines, findings = safety_report(_result([], 0.2, 0.2, None))
    assert findings == 0 and "0 violations, 0 protective stops" in "\n".join(lines)
