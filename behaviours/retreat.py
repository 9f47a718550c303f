"""Retreat: back off along the tool axis, then return to the observation pose."""

from __future__ import annotations

from typing import Any

import numpy as np
from py_trees.common import Status

from behaviours.common import HandoverLeaf
from motion.exceptions import MotionError
from motion.grasp_plan import plan_joint_move
from motion.robot import RobotModel
from motion.trajectory import TrajectoryOptions, cartesian_line, time_optimal


class Retreat(HandoverLeaf):
    """Moves the arm away; ``keep_object`` leaves the gripper as it is (closed on the object)."""

    def __init__(self, name: str, back_off: float = 0.08) -> None:
        super().__init__(name)
        self.back_off = back_off

    def setup(self, **kwargs: Any) -> None:
        super().setup(**kwargs)
        self.robot: RobotModel = kwargs["robot"]

    def initialise(self) -> None:
        self._moves: list[str] = ["back", "home"]
        self._active = False

    def step(self) -> Status:
        while self._moves:
            if not self._active:
                traj = self._plan(self._moves[0])
                if traj is None:
                    self._moves.pop(0)
                    continue
                self.platform.execute(traj)
                self._active = True
                self._deadline = self.platform.now() + traj.duration + \
                    self.config.tree.tracking_margin
            if not self.platform.trajectory_done():
                if self.platform.now() > self._deadline:
                    self.platform.stop()
                    return self.fail(f"the arm is blocked retreating ({self._moves[0]})")
                self.feedback_message = f"retreating ({self._moves[0]})"
                return Status.RUNNING
            self._moves.pop(0)
            self._active = False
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
            except MotionError:
                return None  # no straight way back: go home directly
            return time_optimal(path, self.robot.v_max, self.robot.a_max,
                                TrajectoryOptions(velocity_scale=0.3))
        if np.abs(q - self.robot.observe).max() < 0.02:
            return None
        return plan_joint_move(self.robot, q, self.robot.observe, self.config.tree.speed_scale)
