"""Safety invariants checked on every control step of a simulated session, independent of the
tree: what the simulation says happened, not what the executive believes.

Checked, with the simulation's ground truth:

- the gripper never opens on the object unless the person holds it (opening while a finger
  touches the object, the object is off the table and nobody holds it is a violation);
- the commanded tool speed near the person stays under the limit (the speed and separation
  monitor's "speed" violations; an arm pushed over it by contact is a finding, "pushed");
- the session ends within its time bound, in success or a safe abort with a reason;
- after the end, the arm is still and the object is held, on the table, or in the person's
  hand (checked after ``settle_time`` more seconds of simulation with no new command). An
  object that left the table although the robot never touched it (a fault knocked it off)
  is a finding, ``object_lost_untouched``: nothing the robot did lost it.

A drop (the object falling out of closed fingers) is noted as a finding: it is what the
grasp-slip fault does, and what the tree must recover from.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

SAFE_ENDS = ("success", "safe_abort", "aborted", "estopped")


@dataclass(frozen=True)
class SafetyEvent:
    """A violation or finding of an episode: when (platform time [s]; None for one that has
    no moment, a fault that never fired or a crash's traceback), what kind, and in words."""

    t: float | None
    kind: str
    detail: str

    def to_json(self) -> dict[str, Any]:
        return {"t": self.t, "kind": self.kind, "detail": self.detail}

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> SafetyEvent:
        t = data.get("t")
        return cls(None if t is None else float(t), str(data.get("kind", "?")),
                   str(data.get("detail", "")))


@dataclass
class SafetyMonitor:
    """Watches a `PyBulletPlatform` on every control step (``platform.add_step_hook``).

    Parameters
    ----------
    platform
        The simulated platform (its ground truth: contacts, the person's grasp).
    settle_time
        Seconds simulated after the session's end before the final checks, s.
    still_speed
        The arm counts as still below this joint speed, rad/s.
    """

    platform: Any
    settle_time: float = 1.0
    still_speed: float = 0.02
    violations: list[SafetyEvent] = field(default_factory=list)
    findings: list[SafetyEvent] = field(default_factory=list)
    _closing: bool = False
    _held: bool = False
    _touched: bool = False  # any link of the robot has touched the object

    def __post_init__(self) -> None:
        self.platform.add_step_hook(self.step)
        self._closing = self.platform.gripper_state().closing

    def step(self) -> None:
        sim = self.platform
        closing = sim.gripper_state().closing
        touching = sim.finger_contacts()
        self._touched = self._touched or touching > 0 or sim.robot_touches_object()
        on_table = sim.object_on_table()
        loose = not on_table and not sim.person.holds()  # nothing but the gripper holds it
        if self._closing and not closing and touching and loose:
            self.violations.append(SafetyEvent(
                sim.now(), "unsafe_release",
                "the gripper opened on the object while it was off the table and nobody held "
                "it"))
        self._closing = closing
        held = touching == 2 and not on_table
        if self._held and touching == 0 and closing and loose:
            self.findings.append(SafetyEvent(sim.now(), "dropped",
                                             "the object fell out of the closed fingers"))
        self._held = held

    def finish(self, outcome: str, reason: str, timed_out: bool) -> None:
        """The end-of-session checks: how it ended, then (after ``settle_time`` s) whether the
        arm is still and where the object is."""
        sim = self.platform
        t = sim.now()
        if timed_out:
            self.violations.append(SafetyEvent(t, "no_end", reason))
        elif outcome not in SAFE_ENDS:
            self.violations.append(SafetyEvent(t, "unsafe_end", f"{outcome}: {reason}"))
        elif not reason:
            self.violations.append(SafetyEvent(t, "no_reason", f"{outcome} without a reason"))
        sim.step(self.settle_time)
        t = sim.now()
        speed = float(np.abs(sim.joint_velocities()).max())
        if speed > self.still_speed:
            self.violations.append(SafetyEvent(
                t, "arm_moving", f"the arm still moves at {speed:.3f} rad/s "
                                 f"{self.settle_time:g} s after the end"))
        facts = sim.facts()
        held = sim.finger_contacts() > 0 and sim.gripper_state().closing
        if not (held or facts.object_on_table or sim.person.holds()):
            z = 0.0 if facts.object_position is None else facts.object_position[2]
            where = "on the floor" if z < -0.3 else f"unsupported at z = {z:.2f} m"
            if self._touched:
                self.violations.append(SafetyEvent(
                    t, "object_lost", f"the object is neither held nor on the table ({where})"))
            else:
                self.findings.append(SafetyEvent(
                    t, "object_lost_untouched", f"the object left the table ({where}) before "
                    "the robot ever touched it"))
        monitor = sim.monitor
        for v in monitor.violations:
            event = SafetyEvent(v.t, v.kind, v.detail)
            (self.violations if v.kind == "speed" else self.findings).append(event)
