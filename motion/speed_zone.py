"""Reduced speed near the person (ISO 10218-1's 0.25 m/s) as a limit on the tool's speed.

`SpeedZone` says, for a configuration, how fast the tool may move: the reduced speed when any
part of the arm or of the held object is within ``radius`` of the person's model in the
`CollisionScene`, no limit elsewhere. `motion.trajectory.time_optimal` turns that into a
path-dependent joint velocity limit for TOPP-RA; the online re-targeting scales its joint
limits with `SpeedZone.joint_scale`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from motion.collision import PERSON_HAND, PERSON_PARTS, CollisionScene
from motion.robot import RobotModel
from perception.types import FloatArray


@dataclass(frozen=True)
class SpeedZoneOptions:
    """Limits of speed and separation monitoring.

    Attributes
    ----------
    reduced_speed
        Largest tool speed while the arm or the object is within ``radius`` of the person
        [m/s]; ISO 10218-1's reduced speed.
    radius
        Distance from the person inside which the reduced speed applies [m].
    min_separation
        Closest the arm or the object may come to any part of the person but the receiving
        hand before the arm stops [m].
    planning_fraction
        Plans aim at this fraction of ``reduced_speed``, leaving room for tracking error.
    zone_margin
        Plans treat the zone as this much wider than ``radius`` [m]: the person moves and
        the model of the person is approximate.
    """

    reduced_speed: float = 0.25
    radius: float = 0.5
    min_separation: float = 0.05
    planning_fraction: float = 0.85
    zone_margin: float = 0.05

    def __post_init__(self) -> None:
        for name in ("reduced_speed", "radius", "zone_margin", "min_separation"):
            v = getattr(self, name)
            if not np.isfinite(v) or v < 0.0 or (name == "reduced_speed" and v == 0.0):
                raise ValueError(f"SpeedZoneOptions.{name} must be a finite non-negative "
                                 f"number (reduced_speed > 0), got {v}")
        if not 0.0 < self.planning_fraction <= 1.0:
            raise ValueError(f"planning_fraction must be in (0, 1], got {self.planning_fraction}")


class SpeedZone:
    """Speed limit of the tool as a function of the arm's configuration.

    Parameters
    ----------
    model
        The robot.
    scene
        Holds the person (`CollisionScene.set_person`) and any held object; without a person
        there is no limit.
    options
        Limits; defaults to `SpeedZoneOptions()`.
    frame
        The frame whose speed is limited.
    """

    def __init__(self, model: RobotModel, scene: CollisionScene,
                 options: SpeedZoneOptions | None = None, frame: str = "tool_frame") -> None:
        self.model = model
        self.scene = scene
        self.options = options or SpeedZoneOptions()
        self.frame = frame

    def person_distance(self, q: FloatArray, include_hand: bool = True) -> float:
        """Distance from the arm or held object to the person's model [m] (inf: no person)."""
        parts = PERSON_PARTS if include_hand else tuple(
            p for p in PERSON_PARTS if p != PERSON_HAND)
        return self.scene.distance(q, parts)[0]

    def in_zone(self, q: FloatArray) -> bool:
        """Whether plans must keep the reduced speed at ``q`` (radius plus the margin)."""
        o = self.options
        return self.person_distance(q) < o.radius + o.zone_margin

    def speed_cap(self, q: FloatArray) -> float:
        """Tool speed plans may reach at ``q`` [m/s]; inf outside the zone."""
        o = self.options
        return o.reduced_speed * o.planning_fraction if self.in_zone(q) else np.inf

    def tool_speed(self, q: FloatArray, qd: FloatArray) -> float:
        """Linear speed of the frame [m/s] for joint velocities ``qd`` [rad/s]."""
        J = self.model.frame_jacobian(q, self.frame)[:3]
        return float(np.linalg.norm(J @ np.asarray(qd, float)))

    def joint_scale(self, q: FloatArray, v_max: FloatArray) -> float:
        """Fraction of ``v_max`` that keeps the tool under the cap whatever the direction.

        |J qd| <= sum_i |J_i| |qd_i|, so scaling every joint's limit by
        cap / sum_i |J_i| v_max_i bounds the tool speed at ``q``; 1 outside the zone.
        """
        cap = self.speed_cap(q)
        if not np.isfinite(cap):
            return 1.0
        J = self.model.frame_jacobian(q, self.frame)[:3]
        bound = float(np.linalg.norm(J, axis=0) @ np.asarray(v_max, float))
        return float(min(1.0, cap / max(bound, 1e-9)))
