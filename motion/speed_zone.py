"""Reduced speed near the person (ISO 10218-1's 0.25 m/s) as a limit on the tool's speed.

`SpeedZone` says, for a configuration, how fast the tool may move: the reduced speed when any
part of the arm or of the held object is within ``radius`` of the person's model in the
`CollisionScene`, no limit elsewhere. `motion.trajectory.time_optimal` turns that into a
path-dependent joint velocity limit for TOPP-RA; `retarget_within_zone` slows a ruckig
re-target until it keeps the limit.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from motion.collision import PERSON_HAND, PERSON_PARTS, CollisionScene
from motion.exceptions import PlanningError
from motion.retarget import RetargetOptions, plan_retarget_trajectory
from motion.robot import RobotModel
from motion.trajectory import JointTrajectory
from perception.types import FloatArray
from perception.validation import check_float

LIPSCHITZ = 1.5
"""Largest distance any point of the arm or a held object moves per radian of joint motion
[m/rad], summed over the joints: the Gen3 reaches 0.9 m, the tool frame sits 0.12 m beyond the
flange and held objects add at most about 0.4 m."""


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
        check_float("SpeedZoneOptions", "reduced_speed", self.reduced_speed, 0.0, low_open=True)
        for name in ("radius", "zone_margin", "min_separation"):
            check_float("SpeedZoneOptions", name, getattr(self, name), 0.0)
        check_float("SpeedZoneOptions", "planning_fraction", self.planning_fraction, 0.0, 1.0,
                    low_open=True)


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

    def speed_caps(self, qs: FloatArray) -> FloatArray:
        """`speed_cap` along a path of configurations (K, 7) [rad], in m/s.

        A point of the arm or the object moves at most ``LIPSCHITZ`` m per radian of total
        joint motion, so while the last distance computed is further than that bound from the
        zone's edge, the configurations in between are on the same side of it and are not
        computed: a path away from the edge costs a few distance queries, not one per sample.
        """
        Q = np.asarray(qs, float)
        o = self.options
        edge = o.radius + o.zone_margin
        caps = np.empty(len(Q))
        capped = o.reduced_speed * o.planning_fraction
        d_ref, q_ref = np.nan, Q[0] if len(Q) else None
        for i, q in enumerate(Q):
            moved = LIPSCHITZ * float(np.abs(q - q_ref).sum()) if q_ref is not None else np.inf
            if not np.isfinite(d_ref) or abs(d_ref - edge) <= moved:
                d_ref, q_ref = self.person_distance(q), q
                if not np.isfinite(d_ref):  # no person: no limit anywhere
                    caps[:] = np.inf
                    return caps
            caps[i] = capped if d_ref < edge else np.inf
        return caps

    def widened(self, extra: float) -> SpeedZone:
        """The same zone, planned as ``extra`` metres wider (the zone margin grown by it).

        Raises
        ------
        ValueError
            When ``extra`` is negative or not finite.
        """
        check_float("SpeedZone.widened", "extra", extra, 0.0)
        return SpeedZone(self.model, self.scene,
                         replace(self.options, zone_margin=self.options.zone_margin + extra),
                         self.frame)

    def tool_speed(self, q: FloatArray, qd: FloatArray) -> float:
        """Linear speed of the frame [m/s] for joint velocities ``qd`` [rad/s]."""
        J = self.model.frame_jacobian(q, self.frame)[:3]
        return float(np.linalg.norm(J @ np.asarray(qd, float)))


def held_reach(points_tool: FloatArray | None) -> float:
    """How far the held object reaches from the tool frame's origin [m] (0 without one).

    A person's push or lift can turn a held object in the fingers about the grasp; wherever it
    turned, every point of it stays within this distance of the tool, so a zone widened by it
    keeps the reduced speed whatever the object's pose in the gripper.

    Parameters
    ----------
    points_tool
        (N, 3) points of the held object in the tool frame [m], or None.
    """
    if points_tool is None or len(points_tool) == 0:
        return 0.0
    pts = np.asarray(points_tool, float)
    if pts.ndim != 2 or pts.shape[1] != 3 or not np.all(np.isfinite(pts)):
        raise ValueError(f"held_reach: expected finite (N, 3) points, got shape {pts.shape}")
    return float(np.linalg.norm(pts, axis=1).max())


def retarget_within_zone(
    zone: SpeedZone,
    q0: FloatArray,
    qd0: FloatArray,
    qdd0: FloatArray,
    q_goal: FloatArray,
    v_max: FloatArray,
    a_max: FloatArray,
    options: RetargetOptions,
    dt: float,
    iterations: int = 4,
) -> tuple[JointTrajectory, RetargetOptions]:
    """Ruckig's trajectory from a state to ``q_goal``, slowed until the tool keeps the zone's
    cap wherever the path is in the zone.

    Scaling velocity limits by k and accelerations by k^2 is an exact time scaling for a move
    from rest; from a moving start it is close to one, so the result is re-checked each time.

    Returns
    -------
    (trajectory, options)
        The trajectory and the options that produced it (stream with the same options).

    Raises
    ------
    PlanningError
        When ``iterations`` slow-downs still leave the tool over the cap.
    """
    opts = options
    worst = np.inf
    for _ in range(iterations):
        traj = plan_retarget_trajectory(q0, qd0, qdd0, q_goal, v_max, a_max, opts, dt)
        caps = zone.speed_caps(traj.positions)
        worst = 0.0
        for i in np.flatnonzero(np.isfinite(caps)):
            worst = max(worst, zone.tool_speed(traj.positions[i], traj.velocities[i]) / caps[i])
        if worst <= 1.0:
            return traj, opts
        k = 0.97 / worst
        opts = replace(opts, velocity_scale=opts.velocity_scale * k,
                       acceleration_scale=min(1.0, opts.acceleration_scale * k * k))
    raise PlanningError(f"the re-targeted move stays {worst:.2f}x over the reduced speed")
