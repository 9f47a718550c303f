"""A move of the wrist camera to a given pose: IK of the camera frame, then a checked path.

Used for a second look at an object the first view cut (`perception.framing`). The gripper is
empty and open; the move is planned like any free move over the table (`plan_carry`: straight
in joint space when free, else through a raised via pose), from the measured configuration.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from motion.collision import CollisionScene
from motion.exceptions import PlanningError
from motion.grasp_plan import plan_carry
from motion.ik import solve_ik
from motion.robot import RobotModel
from motion.trajectory import JointTrajectory, ToolSpeedLimit
from perception.types import FloatArray
from perception.validation import as_pose

CAMERA_FRAME = "camera_color_frame"


def plan_camera_view(robot: RobotModel, scene: CollisionScene, q: FloatArray,
                     poses: Sequence[FloatArray], velocity_scale: float = 0.6,
                     speed_limit: ToolSpeedLimit | None = None) -> JointTrajectory:
    """A collision-free, time-optimal move from ``q`` (rad) that puts the camera's optical
    frame at the first of ``poses`` (T_world_camera, world frame) the arm can reach and get to.

    Raises
    ------
    PlanningError
        When every pose is out of the arm's reach or has no free path to it (the message
        says why for each).
    """
    q = np.asarray(q, dtype=float)
    reasons = []
    for i, pose in enumerate(poses):
        T = as_pose(pose, f"poses[{i}]")
        result = solve_ik(robot, T, q_seed=q, frame=CAMERA_FRAME)
        if not result.success:
            reasons.append(f"the camera at {np.round(T[:3, 3], 3).tolist()} m is out of reach")
            continue
        try:
            return plan_carry(robot, q, result.q, scene, velocity_scale,
                              speed_limit=speed_limit, what="move to the second look")
        except PlanningError as exc:
            reasons.append(str(exc))
    if not reasons:
        raise PlanningError("no camera pose to move to")
    raise PlanningError("; ".join(reasons))
