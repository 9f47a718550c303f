"""Plan grasp: IK, collision-checked paths and time-optimal trajectories for the best grasp
that can be planned.

One grasp is planned per job, on a worker thread (about 0.1-0.2 s with the collision and
speed checks), so a long ranking never blocks the tree; a grasp that cannot be planned is
recorded with why (the colliding pair, an unreachable pre-grasp) and the next in the ranking
is tried on the next tick.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from py_trees.common import Status

from behaviours.common import AsyncLeaf
from behaviours.records import GraspAttempt
from motion.exceptions import MotionError
from motion.grasp_plan import GraspPlan, GraspPlanOptions, plan_grasp
from perception.grasp_sampling import preshape_opening


class PlanGrasp(AsyncLeaf):
    """Plans the next ranked grasp (approach and lift), off the tick thread.

    A grasp that cannot be planned is recorded and the next one is tried.
    """

    reads = ("ranking", "observation")
    writes = ("grasp_plan", "grasp_cursor", "grasp_attempts")

    def step(self) -> Status:
        # after a failed try the arm may still be braking: plan from where it comes to rest
        if self._future is None and not self.platform.arm_still(0.02):
            self.feedback_message = "waiting for the arm to settle"
            return Status.RUNNING
        if self._future is None and self.bb.grasp_cursor >= len(self.bb.ranking.grasps):
            attempts = self.bb.grasp_attempts
            if attempts and attempts[-1].stage == "verify":  # the ranking was found stale
                return self.fail(f"the grasp closed on nothing: the object is not where it "
                                 f"was seen (grasps tried: {self._executed()})")
            return self.fail(f"none of the {len(self.bb.ranking.grasps)} ranked grasps could "
                             "be planned")
        return super().step()

    def _executed(self) -> int:
        return sum(1 for a in self.bb.grasp_attempts if a.executed)

    def job(self) -> Callable[[], GraspPlan]:
        cursor = self.bb.grasp_cursor
        self._cursor = cursor
        self.bb.grasp_cursor = cursor + 1
        grasp = self.bb.ranking.grasps[cursor]
        opts = GraspPlanOptions(velocity_scale=self.config.tree.speed_scale)
        robot, q0, scene, zone = self.robot, self.platform.joint_positions(), self.scene, self.zone
        self.feedback_message = f"planning grasp {cursor}"
        force = self.bb.ranking.grip_force(cursor)
        opening = preshape_opening(grasp.T_world_grasp, grasp.width,
                                   self.bb.observation.support_height)

        def work() -> GraspPlan:
            plan = plan_grasp(robot, q0, grasp.T_world_grasp, scene, opts, speed_limit=zone)
            plan.grip_force = force
            plan.open_width = opening
            return plan

        return work

    def done(self, result: Any) -> Status:
        self.bb.grasp_plan = result
        self.bb.grasp_attempts = (*self.bb.grasp_attempts,
                                  GraspAttempt("plan", "planned", rank=self._cursor))
        self.feedback_message = f"grasp {self._cursor} planned"
        return Status.SUCCESS

    def failed(self, exc: BaseException) -> Status:
        if not isinstance(exc, MotionError):
            return super().failed(exc)
        self.bb.grasp_attempts = (*self.bb.grasp_attempts,
                                  GraspAttempt("plan", str(exc), rank=self._cursor))
        self.feedback_message = f"grasp {self._cursor} rejected: {exc}"
        return Status.RUNNING
