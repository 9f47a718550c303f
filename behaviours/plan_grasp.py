"""Plan grasp: IK and time-optimal trajectories for the best grasp that can be planned.

One grasp is tried per tick so a long ranking never blocks the tree; a grasp that cannot be
planned is recorded and the next in the ranking is tried.
"""

from __future__ import annotations

from typing import Any

from py_trees.common import Status

from behaviours.common import HandoverLeaf
from motion.exceptions import MotionError
from motion.grasp_plan import GraspPlanOptions, plan_grasp
from motion.robot import RobotModel


class PlanGrasp(HandoverLeaf):
    reads = ("ranking",)
    writes = ("grasp_plan", "grasp_cursor", "grasp_attempts")

    def setup(self, **kwargs: Any) -> None:
        super().setup(**kwargs)
        self.robot: RobotModel = kwargs["robot"]

    def step(self) -> Status:
        # after a failed try the arm may still be braking: plan from where it comes to rest
        if not self.platform.arm_still(0.02):
            self.feedback_message = "waiting for the arm to settle"
            return Status.RUNNING
        ranking = self.bb.ranking
        cursor = self.bb.grasp_cursor
        if cursor >= len(ranking.grasps):
            return self.fail(f"none of the {len(ranking.grasps)} ranked grasps could be planned")
        grasp = ranking.grasps[cursor]
        self.bb.grasp_cursor = cursor + 1
        opts = GraspPlanOptions(velocity_scale=self.config.tree.speed_scale)
        try:
            plan = plan_grasp(self.robot, self.platform.joint_positions(), grasp.T_world_grasp,
                              self.scene, opts, speed_limit=self.zone)
        except MotionError as exc:
            self.bb.grasp_attempts.append({"rank": cursor, "stage": "plan", "reason": str(exc)})
            self.feedback_message = f"grasp {cursor} rejected: {exc}"
            return Status.RUNNING
        self.bb.grasp_plan = plan
        self.bb.grasp_attempts.append({"rank": cursor, "stage": "plan", "reason": "planned"})
        self.feedback_message = f"grasp {cursor} planned"
        return Status.SUCCESS
