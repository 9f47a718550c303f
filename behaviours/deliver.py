"""Deliver: carry the held object to the handover pose; stop if the person leaves."""

from __future__ import annotations

from typing import Any

from py_trees.common import Status

from behaviours.common import HandoverLeaf, held_points_tool
from behaviours.execute_grasp import VerifyHeld
from motion.grasp_plan import plan_carry
from motion.robot import RobotModel

LOST_PERSON_TIMEOUT = 1.0  # s without the person before delivery stops
TABLE_CLEARANCE = 0.02  # m between the held object and the table along the carry path


class Deliver(HandoverLeaf):
    reads = ("target", "observation", "grasp_plan")

    def setup(self, **kwargs: Any) -> None:
        super().setup(**kwargs)
        self.robot: RobotModel = kwargs["robot"]
        self.table_top: float = float(kwargs.get("table_top", 0.0))

    def initialise(self) -> None:
        self._started = False
        self._last_seen = 0.0

    def step(self) -> Status:
        now = self.platform.now()
        if not self._started:
            traj = plan_carry(self.robot, self.platform.joint_positions(),
                              self.bb.target.q_robot,
                              held_points_tool(self.bb.observation, self.bb.grasp_plan),
                              self.bb.observation.support_height + TABLE_CLEARANCE,
                              self.config.tree.speed_scale)
            self.platform.execute(traj)
            self._started = True
            self._last_seen = now
            self._deadline = now + traj.duration + self.config.tree.tracking_margin
        if self.platform.people():
            self._last_seen = now
        elif now - self._last_seen > LOST_PERSON_TIMEOUT:
            self.platform.stop()
            return self.fail("the person left during delivery")
        if self.platform.gripper_state().width < VerifyHeld.min_width:
            self.platform.stop()
            return self.fail("the object slipped out of the gripper during delivery")
        if self.platform.trajectory_done():
            self.feedback_message = "at the handover pose"
            return Status.SUCCESS
        if now > self._deadline:
            self.platform.stop()
            return self.fail("the arm did not reach the handover pose in time")
        self.feedback_message = "moving to the handover pose"
        return Status.RUNNING

    def terminate(self, new_status: Status) -> None:
        if new_status == Status.INVALID and self._platform is not None:
            self.platform.stop()
