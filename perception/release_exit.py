"""Whether a person can pull the object out of the open gripper.

At release the person pulls the object along (roughly) the direction from the robot's region
to their own. Open parallel fingers leave that way free along the approach axis (out past the
fingertips) and across the fingers' width, but not along the closing axis, where one finger
stands in the way, nor back into the palm. A grasp whose closing axis lies along the
robot-to-person direction holds, say, a hammer's head with one finger between the head and the
handle: pulled by the handle, the head jams against that finger, and the tug is passed on to
the arm. The paper's score does not look at this; `releasable_first` moves such grasps behind
the others and keeps the score's order within each group.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from perception.approach_side import robot_to_person
from perception.types import FloatArray, GraspRanking

MAX_COS = float(np.cos(np.radians(50.0)))
"""A grasp is blocked when the pull makes less than 50 degrees with its closing axis, or with
the direction into the palm."""


def exit_blocked(poses_world: FloatArray, pc_human: FloatArray, pc_robot: FloatArray,
                 max_cos: float = MAX_COS) -> NDArray[np.bool_]:
    """For grasp poses (K, 4, 4) in the world frame, whether a pull from the robot's region
    towards the person's region (centroids of the (N, 3) world-frame clouds, m) runs into a
    finger or the palm. All False when either cloud is empty or they coincide."""
    poses = np.asarray(poses_world, float).reshape(-1, 4, 4)
    v = robot_to_person(pc_human, pc_robot)
    if v is None:
        return np.zeros(len(poses), dtype=bool)
    along_closing = np.abs(poses[:, :3, 0] @ v)
    into_palm = -(poses[:, :3, 2] @ v)
    return (along_closing > max_cos) | (into_palm > max_cos)


def releasable_first(ranking: GraspRanking, pc_human: FloatArray,
                     pc_robot: FloatArray) -> tuple[GraspRanking, int]:
    """The ranking with the grasps whose exit is blocked moved to the end (stable), and how
    many were moved."""
    if not ranking.grasps:
        return ranking, 0
    poses = np.stack([g.T_world_grasp for g in ranking.grasps])
    blocked = exit_blocked(poses, pc_human, pc_robot)
    if not blocked.any():
        return ranking, 0
    return ranking.moved_behind(blocked), int(blocked.sum())
