"""Protective stop for the person: the arm halts, whatever the tree is doing, while the
person's body is closer than the minimum separation to the arm or the object it holds, and
goes on once they have stepped back.

It runs in the session on every tick, apart from the leaves, on its own collision model of
the arm and the person (the receiving hand and its forearm are left out: they come to the
object by design). A stop ramps the platform's speed override to zero (`Platform.pause`);
motion deadlines count motion time, so a pause does not fail the step that was moving.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from executive.platform import Platform
from motion.collision import MIN_HELD_POINTS, PERSON_BODY, CollisionOptions, CollisionScene
from motion.robot import RobotModel
from perception.types import FloatArray


@dataclass(frozen=True)
class GuardOptions:
    """Distances in metres, times in seconds."""

    min_separation: float = 0.05
    resume_margin: float = 0.03  # resume once this much further than the minimum ...
    resume_after: float = 0.5  # ... for this long


@dataclass(frozen=True)
class GuardEvent:
    """A protective stop or the resumption after it.

    Parameters
    ----------
    t
        Simulated (or platform) time, s.
    event
        ``"protective stop"`` or ``"resumed"``.
    distance_m
        The person's distance to the arm or the held object then, m.
    between
        The two bodies that came closest (stops only).
    """

    t: float
    event: str
    distance_m: float
    between: str | None = None

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {"t": self.t, "event": self.event, "distance_m": self.distance_m}
        if self.between is not None:
            out["between"] = self.between
        return out


@dataclass
class SeparationGuard:
    """Pauses and resumes the platform by the person's distance to the arm."""

    robot: RobotModel
    options: GuardOptions = field(default_factory=GuardOptions)
    events: list[GuardEvent] = field(default_factory=list)

    def __post_init__(self) -> None:
        self._scene = CollisionScene(self.robot, CollisionOptions())
        self._held: FloatArray | None = None
        self._clear_since: float | None = None
        self._stopped_at: float | None = None  # when the current protective stop began

    def stopped_for(self, now: float) -> float:
        """How long the current protective stop has held the arm, s (0 when none)."""
        return 0.0 if self._stopped_at is None else now - self._stopped_at

    def step(self, platform: Platform, held_points_tool: FloatArray | None) -> float:
        """One check; returns the distance measured [m] (inf without a person)."""
        self._sync_held(held_points_tool)
        people = platform.people()
        if not people:
            self._scene.remove_person()
            d, part, body = np.inf, "", ""
        else:
            self._scene.set_person(people[0])
            d, part, body = self._scene.distance(platform.joint_positions(), PERSON_BODY)
        now = platform.now()
        o = self.options
        if d < o.min_separation and not platform.paused:
            platform.pause()
            self._clear_since = None
            self._stopped_at = now
            self.events.append(GuardEvent(now, "protective stop", float(d), f"{part} and {body}"))
        elif platform.paused:
            if d > o.min_separation + o.resume_margin:
                self._clear_since = now if self._clear_since is None else self._clear_since
                if now - self._clear_since >= o.resume_after:
                    platform.resume()
                    self._stopped_at = None
                    self.events.append(GuardEvent(now, "resumed", float(d)))
            else:
                self._clear_since = None
        return float(d)

    def _sync_held(self, points: FloatArray | None) -> None:
        if points is None or len(points) < MIN_HELD_POINTS:  # nothing to model a held object by
            if self._held is not None:
                self._scene.detach()
                self._held = None
        elif self._held is None or self._held.shape != points.shape or not np.array_equal(
                self._held, points):
            self._scene.attach(points)
            self._held = points.copy()
