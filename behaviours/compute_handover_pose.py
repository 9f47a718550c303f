"""Compute handover pose: the paper's ergonomic hand position, served with the object held."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from py_trees.common import Status

from behaviours.common import AsyncLeaf, held_points_tool
from motion.grasp_plan import CARRY_IGNORE
from motion.ik import IKOptions, solve_ik
from perception.grasp_load import estimate_load
from perception.handover_pose import clear_of, compute_handover_target
from perception.types import FloatArray, HandoverTarget

# m: a tool pose this near a refused one (no carry reached it) is not offered again; the
# postures' hand points lie ~2 cm apart, so the next try moves on from the refused neighbourhood
REFUSED_CLEARANCE = 0.05


class ComputeHandoverPose(AsyncLeaf):
    """Finds the ergonomic handover pose for the person, off the tick thread."""

    reads = ("person", "regions", "grasp_plan", "observation", "refused_targets")
    writes = ("target",)

    def job(self) -> Callable[[], Any]:
        person = self.bb.person
        regions = self.bb.regions
        plan = self.bb.grasp_plan
        q_seed = plan.q_lift.copy()
        T_grasp_world = np.linalg.inv(plan.T_world_grasp)
        c_h = T_grasp_world[:3, :3] @ regions.pc_human.mean(axis=0) + T_grasp_world[:3, 3]
        c_r = T_grasp_world[:3, :3] @ regions.pc_robot.mean(axis=0) + T_grasp_world[:3, 3]
        points = held_points_tool(self.bb.observation, plan)
        observation = self.bb.observation
        floor = observation.support_height
        robot = self.robot
        ik_opts = IKOptions(restarts=2)
        scene = self.scene
        refused = np.array([np.asarray(r.T_world_tool, float)[:3, 3]
                            for r in self.recorded("refused_targets")]).reshape(-1, 3)

        def reach(T: FloatArray) -> FloatArray | None:
            if not clear_of(T, refused, REFUSED_CLEARANCE):
                return None
            if not robot.may_reach(T):  # out of the arm's reach: no IK to try (and fail)
                return None
            res = solve_ik(robot, T, q_seed=q_seed, options=ik_opts)
            if not res.success or scene.first_contact(res.q, CARRY_IGNORE) is not None:
                return None
            return res.q

        def work() -> HandoverTarget:
            base = robot.fk(q_seed, "base_link")[:3, 3]
            mass = estimate_load(observation).mass
            return compute_handover_target(person, base, c_h, c_r, reach, floor, points,
                                           mass=mass)

        return work

    def done(self, result: Any) -> Status:
        target: HandoverTarget = result
        self.bb.target = target
        t1, t2 = np.degrees(target.posture)
        self.feedback_message = (
            f"hand at {np.round(target.hand_point, 3).tolist()}, posture ({t1:.0f}, {t2:.0f}) deg,"
            f" cost {target.cost:.3f}"
        )
        dip = target.details.get("dip_deg", 0.0)
        if dip:
            self.feedback_message += f"; far end dipped {dip:.0f} deg for its weight"
        if not target.details.get("twist_limited", True):
            self.feedback_message += "; the weight's twist in the fingers not limited"
        relaxed = target.details.get("relaxed", "none")
        if relaxed != "none":
            self.feedback_message += f"; relaxed: {relaxed}"
            nearer = float(target.details.get("nearer_m", 0.0))
            if nearer:
                self.feedback_message += f" ({nearer:.2f} m nearer the robot)"
        return Status.SUCCESS
