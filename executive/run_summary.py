"""What ``handover run`` prints after a session: every leaf that ran, with its simulated and
wall-clock time, the regions' cells, and the safety figures worded as the monitor found them.

The session's step records cover the eight handover steps only; the leaves around them (Go to
observe, Execute grasp, Verify held, Retreat) are taken from the transitions log (runs and
simulated time, `executive.tree_view.node_activity`) and from `LeafClock`, which times each
leaf's ticks on the wall clock while the session runs.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import py_trees

from behaviours.records import GroundingAttempt
from executive.tree_shape import TreeShape, node_path
from executive.tree_view import NodeActivity, node_activity
from executive.wording import plural

if TYPE_CHECKING:
    from executive.monitor import MotionStates, Violation


class LeafClock(py_trees.visitors.VisitorBase):
    """Wall-clock time per node, added to a session's tree before its first tick.

    A node is charged the time of its own tick (between the visits py_trees makes as each
    node is ticked); what happens between ticks (waiting for the leaves' jobs, the platform's
    step, the separation guard) is charged to the tree's tip, the leaf that is running.
    """

    def __init__(self, clock: Callable[[], float] = time.perf_counter) -> None:
        super().__init__(full=False)
        self.clock = clock
        self.walls: dict[str, float] = {}
        self._mark: float | None = None
        self._tip: str | None = None
        self._attached = False

    def attach(self, session: Any) -> Any:
        """Add the clock to ``session``'s tree; returns the session (for a builder)."""
        if not self._attached:
            session.tree.visitors.append(self)
            self._attached = True
        return session

    def _charge(self, path: str | None) -> None:
        now = self.clock()
        if self._mark is not None and path is not None:
            self.walls[path] = self.walls.get(path, 0.0) + now - self._mark
        self._mark = now

    def initialise(self) -> None:  # before each tick: the time since the last one
        self._charge(self._tip)

    def run(self, behaviour: py_trees.behaviour.Behaviour) -> None:
        self._charge(node_path(behaviour))

    def after_tick(self, session: Any) -> None:
        """Call after every tick (the session's ``on_tick``)."""
        self.attach(session)  # a session built elsewhere: from its second tick on
        tip = session.root.tip()
        self._tip = None if tip is None else node_path(tip)
        self._charge(self._tip)


@dataclass
class LeafRow:
    path: str
    name: str
    depth: int  # 1 for a leaf inside a step that is a subtree
    runs: int
    status: str  # how its last run ended (SUCCESS, FAILURE, HALTED; RUNNING)
    start: float | None  # platform time of its first start, s
    sim_s: float
    wall_s: float | None
    message: str


def leaf_rows(shape: TreeShape, transitions: list[Any],
              walls: dict[str, float] | None, steps: tuple[str, ...] = ()) -> list[LeafRow]:
    """Every leaf that ran, and every step (named in ``steps``) that is a subtree with its
    leaves under it, in the order they first started."""
    activity = node_activity(transitions)
    order = {p: i for i, p in enumerate(shape.paths)}

    def step_of(path: str) -> str | None:
        node = shape.get(shape.node(path).parent)
        while node is not None:
            if node.name in steps:
                return node.path
            node = shape.get(node.parent)
        return None

    def row(path: str, depth: int) -> LeafRow:
        a = activity.get(path) or NodeActivity()
        wall = None
        if walls is not None:
            wall = sum(w for p, w in walls.items() if p == path or p.startswith(path + "/"))
        return LeafRow(path, shape.node(path).name, depth, a.runs, a.outcome, a.first_start,
                       a.sim_s, wall, a.message)

    ran = [p for p, a in activity.items() if p in shape and a.runs]
    leaves = sorted((p for p in ran if shape.node(p).is_leaf),
                    key=lambda p: (activity[p].first_start or 0.0, order[p]))
    rows: list[LeafRow] = []
    shown_steps: set[str] = set()
    for path in leaves:
        step = step_of(path)
        if step is not None and step not in shown_steps:
            shown_steps.add(step)
            rows.append(row(step, 0))
        rows.append(row(path, 0 if step is None else 1))
    return rows


def region_cells(grounding_attempts: Sequence[GroundingAttempt]) -> str:
    """The cells of the grounder whose answer was used: ``"oracle: person 18, 19; robot 7"``."""
    for attempt in reversed(grounding_attempts):
        if attempt.ok:
            human = ", ".join(str(c) for c in attempt.human or ()) or "none"
            robot = ", ".join(str(c) for c in attempt.robot or ()) or "none"
            return f"{attempt.grounder}: person's cells {human}; robot's {robot}"
    return ""


# --------------------------------------------------------------------------- safety

VIOLATION_WORDS = {
    "speed": "commanded over the limit",
    "pushed": "pushed by contact",
    "separation": "too close to the body",
    "contact": "unplanned contact",
}


def _episode_peaks(violation: Violation, states: MotionStates | None,
                   limit: float, radius: float) -> tuple[float, float | None]:
    """(measured, commanded) peak tool speed over the speeding episode a violation opened:
    the control steps from it on while the tool is near the person and over the limit."""
    if states is None or len(states.t) == 0:
        return violation.value, None
    t = states.t
    i = int(np.searchsorted(t, violation.t - 1e-9))
    j = i
    while j < len(t) and states.person_distance[j] < radius and \
            states.tool_speed[j] > limit:
        j += 1
    if j == i:
        return violation.value, None
    return (float(np.max(states.tool_speed[i:j])),
            float(np.max(states.commanded_speed[i:j])))


def safety_report(result: Any) -> tuple[list[str], int]:
    """Lines about speed and separation near the person, and the number of findings
    (violations and protective stops) for ``--strict``. Each speed violation is given with
    the peak of its episode, so the peak printed is the largest of those listed."""
    s = result.safety
    stops = list(result.protective_stops or [])
    if s is None:
        lines = [f"  no speed and separation monitor on this platform; "
                 f"{plural(len(stops), 'protective stop')}"]
        return lines, len(stops)
    limit, radius = s.limits.reduced_speed, s.limits.radius
    violations = list(s.violations)
    measured, commanded = s.peak_tool_speed_near_person, s.peak_commanded_near_person
    near = s.min_body_distance
    lines = [f"  within {radius:.2f} m of the person: speed limit {limit:.2f} m/s, separation "
             f"{s.limits.min_separation:.3f} m"]
    kinds = {v.kind for v in violations}
    why = ""
    if measured > limit:
        why = (" (the commanded speed was over the limit)" if "speed" in kinds
               else " (pushed by contact: the commanded speed kept the limit)")
    lines.append(f"    peak tool speed {measured:.3f} m/s measured, {commanded:.3f} m/s "
                 f"commanded{why}")
    lines.append(f"    closest to the body {'-' if near is None else f'{near:.3f} m'}")
    lines.append(f"    {plural(len(violations), 'violation')}, "
                 f"{plural(len(stops), 'protective stop')}" + (":" if violations else ""))
    states = getattr(result, "motion_states", None)
    for v in violations:
        words = VIOLATION_WORDS.get(v.kind, v.kind)
        if v.kind in ("speed", "pushed"):
            peak, cmd = _episode_peaks(v, states, limit, radius)
            detail = f"{peak:.3f} m/s peak" + ("" if cmd is None else
                                               f" (commanded {cmd:.3f} m/s)")
        else:
            detail = v.detail
        lines.append(f"      t = {v.t:7.2f} s  {words}: {detail}")
    return lines, len(violations) + len(stops)
