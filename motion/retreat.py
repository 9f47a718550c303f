"""The retreat after a handover (or a safe abort): which moves take the arm home, and how.

A retreat is a back-off along the tool's approach axis (so the fingers leave the person's hand,
or the object they let go of), then a move to the observation pose. When the way home is
blocked (low over the table), a straight rise comes first and home is planned again from there.
Every path is collision-checked; the person's hand and forearm may still be at the object, so
moving away from them counts as free. Poses are in the world frame, m.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from motion.collision import GRIPPER, HELD, PERSON_HAND, CollisionScene, Ignore
from motion.exceptions import MotionError, PlanningError
from motion.grasp_plan import plan_carry
from motion.robot import RobotModel
from motion.trajectory import (
    JointTrajectory,
    ToolSpeedLimit,
    TrajectoryOptions,
    cartesian_line,
    time_optimal,
)
from perception.types import FloatArray

__all__ = ["RetreatOptions", "RetreatPlanner"]

# the receiving hand and its forearm may still be at the object: moving away from them is safe
AWAY = (("*", PERSON_HAND), (HELD, "person forearm"), *((f, "person forearm") for f in GRIPPER))
BACK_OFF_IGNORE = (*AWAY, *((f, "*") for f in GRIPPER))


@dataclass(frozen=True)
class RetreatOptions:
    """Options of `RetreatPlanner`.

    Parameters
    ----------
    back_off
        How far the tool backs off along its approach axis first, m.
    escape
        How far a move away from a contact goes, m (across the open fingers' width, or up).
    rise
        How far it rises when the way home is blocked, m.
    line_steps
        Waypoints of each straight Cartesian move.
    line_velocity_scale
        Fraction of the joint velocity limits for the straight moves.
    home_velocity_scale
        Fraction of the joint velocity limits for the move home.
    home_tolerance
        The arm is at home when every joint is within this of the observation pose, rad.
    """

    back_off: float = 0.08
    escape: float = 0.04
    rise: float = 0.10
    line_steps: int = 6
    line_velocity_scale: float = 0.3
    home_velocity_scale: float = 0.6
    home_tolerance: float = 0.02

    def __post_init__(self) -> None:
        for name in ("back_off", "escape", "rise", "line_velocity_scale", "home_velocity_scale",
                     "home_tolerance"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"RetreatOptions.{name} must be finite and > 0, got {value!r}")
        if self.line_steps < 2:
            raise ValueError(f"RetreatOptions.line_steps must be >= 2, got {self.line_steps}")


class RetreatPlanner:
    """Plans the retreat's moves one at a time, from wherever the arm is.

    Parameters
    ----------
    robot
        The arm's model (its ``observe`` configuration is home).
    scene
        Obstacles every path is checked against.
    options
        See `RetreatOptions`.
    speed_limit
        The reduced-speed zone near the person.
    """

    def __init__(self, robot: RobotModel, scene: CollisionScene,
                 options: RetreatOptions | None = None,
                 speed_limit: ToolSpeedLimit | None = None) -> None:
        self.robot = robot
        self.scene = scene
        self.options = options or RetreatOptions()
        self.speed_limit = speed_limit
        self._rose = False  # the one rise a retreat may take has been planned
        self._home_error = ""

    def at_home(self, q: FloatArray) -> bool:
        return bool(np.abs(np.asarray(q, float) - self.robot.observe).max()
                    < self.options.home_tolerance)

    def back_off(self, q: FloatArray) -> JointTrajectory | None:
        """Straight back along the tool's z axis; None when no straight way back is free."""
        T = self.robot.fk(q, "tool_frame")
        try:
            # the fingers leave the person's hand (or the object they let go of)
            path = self._line(q, -self.options.back_off * T[:3, 2], "the back-off",
                              BACK_OFF_IGNORE)
        except MotionError:
            return None
        return self._timed(path)

    def escape(self, q: FloatArray, push_world: FloatArray) -> JointTrajectory:
        """A short straight move off a contact the arm felt pushing it along ``push_world``
        (world frame): across the open fingers' width either way, or straight up, whichever
        eases the push most (along it, never against it) and is free. Open parallel fingers
        leave an object free to pass across their width; back along the approach is the way
        that met the contact. MotionError when none is free."""
        T = self.robot.fk(q, "tool_frame")
        push = np.asarray(push_world, float).reshape(3)
        n = float(np.linalg.norm(push))
        if not (np.isfinite(n) and n > 0.0):
            raise ValueError(f"escape: the push must be a finite non-zero vector, got {push}")
        push = push / n
        ways = [("across the fingers", T[:3, 1]), ("across the fingers", -T[:3, 1]),
                ("up", np.array([0.0, 0.0, 1.0]))]
        ways.sort(key=lambda way: -float(way[1] @ push))
        tried: list[str] = []
        for what, d in ways:
            if float(d @ push) < 0.0:  # against the push: pressing harder on what it met
                tried.append(f"{what} presses on the contact")
                continue
            try:
                path = self._line(q, self.options.escape * d, "the move off a contact",
                                  BACK_OFF_IGNORE)
            except MotionError as exc:
                tried.append(f"{what}: {exc}")
                continue
            return self._timed(path)
        raise MotionError("no free move off the contact (" + "; ".join(tried) + ")")

    def rise(self, q: FloatArray) -> JointTrajectory:
        """Straight up by ``options.rise``; MotionError when that is blocked too."""
        try:
            path = self._line(q, np.array([0.0, 0.0, self.options.rise]), "the rise", AWAY)
        except MotionError as exc:
            raise MotionError(f"no collision-free way home ({self._home_error}); "
                              f"rising first: {exc}") from None
        return self._timed(path)

    def home(self, q: FloatArray) -> tuple[str, JointTrajectory | None]:
        """The next move towards home: ``("home", path)``, ``("home", None)`` when already
        there, or ``("up", path)`` when home is blocked from here and a rise comes first (once
        per retreat). Raises PlanningError / MotionError when neither is possible."""
        if self.at_home(q):
            return "home", None
        try:
            # straight in joint space if free, else through a raised via pose
            return "home", plan_carry(self.robot, q, self.robot.observe, self.scene,
                                      self.options.home_velocity_scale,
                                      speed_limit=self.speed_limit, ignore=AWAY,
                                      what="return to the observation pose", escape=True)
        except PlanningError as exc:
            if self._rose:
                raise
            self._home_error = str(exc)
            self._rose = True
            return "up", self.rise(q)

    def _line(self, q: FloatArray, offset_world: FloatArray, what: str,
              ignore: Ignore) -> FloatArray:
        """Joint waypoints of the tool's straight move by ``offset_world`` (m) from ``q``,
        checked as a move out of a tight spot; MotionError when it is not free."""
        T = self.robot.fk(q, "tool_frame")
        T_to = T.copy()
        T_to[:3, 3] += offset_world
        path = cartesian_line(self.robot, q, T, T_to, self.options.line_steps)
        self.scene.check_path(path, what, ignore=ignore, escape=True)
        return path

    def _timed(self, path: FloatArray) -> JointTrajectory:
        return time_optimal(path, self.robot.v_max, self.robot.a_max,
                            TrajectoryOptions(velocity_scale=self.options.line_velocity_scale),
                            speed_limit=self.speed_limit)
