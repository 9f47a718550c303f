"""Retreat: back off along the tool axis, then return to the observation pose."""

from __future__ import annotations

from typing import Any

import numpy as np
from py_trees.common import Status

from behaviours.common import HandoverLeaf
from behaviours.records import RetreatOutcome
from motion.collision import GRIPPER, HELD, PERSON_HAND
from motion.exceptions import MotionError, PlanningError
from motion.grasp_plan import plan_carry
from motion.trajectory import TrajectoryOptions, cartesian_line, time_optimal

# the receiving hand and its forearm may still be at the object: moving away from them is safe
_AWAY = (("*", PERSON_HAND), (HELD, "person forearm"), *((f, "person forearm") for f in GRIPPER))
_BACK_OFF_IGNORE = (*_AWAY, *((f, "*") for f in GRIPPER))


class Retreat(HandoverLeaf):
    """Moves the arm away, leaving the gripper as it is (closed on a kept object), and back to
    the observation pose (also before a fresh look at the table).

    When no collision-free way home can be planned, or a move does not finish in time
    (blocked, or an arm lagging its trajectory), the arm stops and stays where it is, still,
    with whatever it holds: that is the safe state, so the step succeeds and says so (the
    ``retreat`` key and the feedback).
    """

    writes = ("retreat",)

    def __init__(self, name: str, back_off: float = 0.08) -> None:
        super().__init__(name)
        self.back_off = back_off

    def initialise(self) -> None:
        # already at the observation pose (a first look): nothing to do, not even backing off
        at_home = self._platform is not None and self._at_home(self.platform.joint_positions())
        self._moves: list[str] = [] if at_home else ["back", "home"]
        self._tried: set[str] = set()
        self._home_error = ""
        self._active = False

    def step(self) -> Status:
        while self._moves:
            if not self._active:
                try:
                    traj = self._plan(self._moves[0])
                except MotionError as exc:
                    self.platform.stop()
                    self.bb.retreat = RetreatOutcome(False, str(exc))
                    self.feedback_message = f"staying where it is: {exc}"
                    return Status.SUCCESS
                if traj is None:
                    self._moves.pop(0)
                    continue
                self.platform.execute(traj)
                self._active = True
                self._deadline = self.platform.motion_time() + traj.duration + \
                    self.config.tree.tracking_margin
            if not self.platform.trajectory_done():
                if self.platform.motion_time() > self._deadline:
                    # blocked or lagging: pushing on is no safer than stopping where it is
                    self.platform.stop()
                    reason = (f"the arm did not finish the {self._moves[0]} move in time "
                              "(blocked or lagging): stopped where it is")
                    self.bb.retreat = RetreatOutcome(False, reason)
                    self.feedback_message = reason
                    return Status.SUCCESS
                self.feedback_message = f"retreating ({self._moves[0]})"
                return Status.RUNNING
            self._moves.pop(0)
            self._active = False
        self.bb.retreat = RetreatOutcome(True)
        self.feedback_message = "retreated"
        return Status.SUCCESS

    def _plan(self, move: str) -> Any:
        q = self.platform.joint_positions()
        if move == "back":
            T = self.robot.fk(q, "tool_frame")
            T_back = T.copy()
            T_back[:3, 3] -= self.back_off * T[:3, 2]
            try:
                path = cartesian_line(self.robot, q, T, T_back, 6)
                # the fingers leave the person's hand (or the object they let go of)
                self.scene.check_path(path, "the back-off", ignore=_BACK_OFF_IGNORE, escape=True)
            except MotionError:
                return None  # no straight way back: go home directly
            return time_optimal(path, self.robot.v_max, self.robot.a_max,
                                TrajectoryOptions(velocity_scale=0.3), speed_limit=self.zone)
        if move == "up":
            T = self.robot.fk(q, "tool_frame")
            T_up = T.copy()
            T_up[2, 3] += 0.10
            try:
                path = cartesian_line(self.robot, q, T, T_up, 6)
                self.scene.check_path(path, "the rise", ignore=_AWAY, escape=True)
            except MotionError as exc:
                raise MotionError(f"no collision-free way home ({self._home_error}); "
                                  f"rising first: {exc}") from None
            return time_optimal(path, self.robot.v_max, self.robot.a_max,
                                TrajectoryOptions(velocity_scale=0.3), speed_limit=self.zone)
        if self._at_home(q):
            return None
        try:
            return self._home(q)
        except PlanningError as exc:
            if "up" in self._tried:
                raise
            self._home_error = str(exc)
            # blocked straight home (low over the table): rise first, then go home
            self._tried.add("up")
            self._moves.insert(0, "up")
            return self._plan("up")

    def _at_home(self, q: np.ndarray) -> bool:
        return bool(np.abs(q - self.robot.observe).max() < 0.02)

    def _home(self, q: np.ndarray) -> Any:
        # straight in joint space if free, else through a raised via pose
        return plan_carry(self.robot, q, self.robot.observe, self.scene,
                          self.config.tree.speed_scale, speed_limit=self.zone, ignore=_AWAY,
                          what="return to the observation pose", escape=True)
