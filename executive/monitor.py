"""Speed and separation monitoring: what the arm actually did near the person.

The platform feeds `SpeedSeparationMonitor.observe` on every control step with measured
figures (in simulation: pybullet's own link velocities and closest points, not the planner's
model). The monitor keeps the worst figures, every violation, and the per-step states, so a
session reports them and tests check them after the fact.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from motion.speed_zone import SpeedZoneOptions
from perception.types import FloatArray


@dataclass(frozen=True)
class Violation:
    t: float
    # "speed": the commanded motion was over the limit (a planning fault); "pushed": the
    # measured speed was over it while the command was not (external forces moved the arm);
    # "separation"; "contact"
    kind: str
    value: float
    detail: str

    def to_json(self) -> dict[str, Any]:
        return {"t": self.t, "kind": self.kind, "value": self.value, "detail": self.detail}


@dataclass(frozen=True)
class SafetySummary:
    """What the monitor saw over a session: the limits, the worst figures and every
    violation. Speeds m/s, distances m; a distance is None when no person was there.

    Parameters
    ----------
    limits
        The limits checked.
    peak_tool_speed_near_person, peak_commanded_near_person
        The highest measured and commanded tool speeds within the zone radius.
    peak_tool_speed
        The highest measured tool speed anywhere.
    min_person_distance, min_body_distance
        The closest approach to the person, and to their body but the receiving hand and
        forearm.
    control_steps
        Control steps observed.
    violations
        In the order they began.
    """

    limits: SpeedZoneOptions
    peak_tool_speed_near_person: float
    peak_commanded_near_person: float
    peak_tool_speed: float
    min_person_distance: float | None
    min_body_distance: float | None
    control_steps: int
    violations: tuple[Violation, ...] = ()

    def to_json(self) -> dict[str, Any]:
        return {
            "limits": {"reduced_speed_m_s": self.limits.reduced_speed,
                       "radius_m": self.limits.radius,
                       "min_separation_m": self.limits.min_separation},
            "peak_tool_speed_near_person_m_s": self.peak_tool_speed_near_person,
            "peak_commanded_speed_near_person_m_s": self.peak_commanded_near_person,
            "peak_tool_speed_m_s": self.peak_tool_speed,
            "min_person_distance_m": self.min_person_distance,
            "min_body_distance_m": self.min_body_distance,
            "control_steps": self.control_steps,
            "violations": [v.to_json() for v in self.violations],
        }


@dataclass(frozen=True)
class MotionStates:
    """What the monitor logged at each of K control steps (world frame, SI units).

    Attributes
    ----------
    t
        (K,) platform time [s].
    q
        (K, 7) arm joint positions [rad].
    tool_speed, commanded_speed
        (K,) measured and commanded tool speed [m/s].
    person_distance, body_distance
        (K,) tool to the person's nearest hand point, and closest robot point to the body [m].
    """

    t: FloatArray
    q: FloatArray
    tool_speed: FloatArray
    person_distance: FloatArray
    body_distance: FloatArray
    commanded_speed: FloatArray


@dataclass
class SpeedSeparationMonitor:
    """Worst tool speed near the person, closest approach, violations and the state log.

    Parameters
    ----------
    limits
        The limits checked (those the plans keep: reduced speed, zone radius, minimum
        separation).
    log_states
        Keep every step's state (time, joints, tool speed, distances) for later checks.
    """

    limits: SpeedZoneOptions = field(default_factory=SpeedZoneOptions)
    log_states: bool = True
    peak_speed_near_person: float = 0.0
    peak_commanded_near_person: float = 0.0
    peak_speed: float = 0.0
    min_person_distance: float = np.inf
    min_body_distance: float = np.inf
    steps: int = 0
    violations: list[Violation] = field(default_factory=list)
    _rows: list[tuple[float, ...]] = field(default_factory=list, repr=False)
    _speeding: bool = field(default=False, repr=False)
    _close: bool = field(default=False, repr=False)

    def observe(self, t: float, q: FloatArray, tool_speed: float, person_distance: float,
                body_distance: float, commanded_speed: float | None = None) -> None:
        """One control step.

        Parameters
        ----------
        t
            Time [s].
        q
            Arm joint angles [rad].
        tool_speed
            Linear speed of the tool frame [m/s].
        person_distance
            Closest distance from the arm or the object it holds to any part of the person
            [m]; inf without a person.
        body_distance
            The same to the person but the receiving hand and its forearm [m].
        commanded_speed
            Tool speed of the motion being commanded [m/s], when the platform knows it; tells
            a planning fault from the arm being pushed.
        """
        lim = self.limits
        self.steps += 1
        self.peak_speed = max(self.peak_speed, tool_speed)
        self.min_person_distance = min(self.min_person_distance, person_distance)
        self.min_body_distance = min(self.min_body_distance, body_distance)
        near = person_distance < lim.radius
        commanded = tool_speed if commanded_speed is None else commanded_speed
        if near:
            self.peak_speed_near_person = max(self.peak_speed_near_person, tool_speed)
            self.peak_commanded_near_person = max(self.peak_commanded_near_person, commanded)
        speeding = near and tool_speed > lim.reduced_speed
        if speeding and not self._speeding:  # one record per episode of speeding
            kind = "speed" if commanded > lim.reduced_speed else "pushed"
            self.violations.append(Violation(
                t, kind, tool_speed, f"{tool_speed:.3f} m/s (commanded {commanded:.3f} m/s) "
                                     f"at {person_distance:.3f} m"))
        self._speeding = speeding
        close = body_distance < lim.min_separation
        if close and not self._close:
            self.violations.append(Violation(t, "separation", body_distance,
                                             f"{body_distance:.3f} m from the person's body"))
        self._close = close
        if self.log_states:
            self._rows.append((t, *np.asarray(q, float), tool_speed, person_distance,
                               body_distance, commanded))

    def contact(self, t: float, detail: str) -> None:
        """An unplanned contact (the arm or the held object touching the table or person)."""
        if not any(v.kind == "contact" and v.detail == detail for v in self.violations):
            self.violations.append(Violation(t, "contact", 0.0, detail))

    def states(self) -> MotionStates:
        """The states logged at every control step so far."""
        a = np.array(self._rows, dtype=float).reshape(-1, 12)
        return MotionStates(t=a[:, 0], q=a[:, 1:8], tool_speed=a[:, 8],
                            person_distance=a[:, 9], body_distance=a[:, 10],
                            commanded_speed=a[:, 11])

    def summary(self) -> SafetySummary:
        """The figures so far, as a record."""
        def finite(x: float) -> float | None:
            return float(x) if np.isfinite(x) else None

        return SafetySummary(
            limits=self.limits,
            peak_tool_speed_near_person=self.peak_speed_near_person,
            peak_commanded_near_person=self.peak_commanded_near_person,
            peak_tool_speed=self.peak_speed,
            min_person_distance=finite(self.min_person_distance),
            min_body_distance=finite(self.min_body_distance),
            control_steps=self.steps,
            violations=tuple(self.violations),
        )
