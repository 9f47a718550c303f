"""Which side a grasp approaches from, against the person's region.

The paper asks of a handover grasp that "its approach direction does not intrude into the
human workspace", and measures it (Sec. IV-A) as the share p of the person's region lying
beyond the plane through the grasp point whose normal is the approach direction: the gripper
then comes from the side away from the person's part. Its ranking (Eq. 2-4) does not look at
that side: far from G_human and at a large angle to its approach directions, a grasp may still
come down on top of a lying tool, with the handle level with the grasp (p near 0.5 or below).

`approach_side_first` moves the grasps whose p, computed on the grounded PC_human (never on
ground truth), is at most ``p_min`` behind the others, keeping the score's order within each
group, as `perception.release_exit.releasable_first` does for blocked exits.

`presentable_first` asks the same of the object as a whole, the way the handover pose serves
it: the pose search turns the direction from the robot's part to the person's (the regions'
centroids) towards the person (`perception.handover_pose`), so a grasp whose approach axis makes
more than 90 degrees with that direction is presented with the gripper facing back at the
robot and the wrist on the person's side of the object, which the arm seldom reaches. p can
pass while that direction does not: the person's part lies beyond the plane through the grasp
point, but the robot's part lies further along the approach still (a lying screwdriver taken
at its shaft by a steep approach leaning towards the handle, seed 5).
"""

from __future__ import annotations

import numpy as np

from perception.types import FloatArray, GraspRanking

P_MIN = 0.8  # the paper's success threshold
MAX_POINTS = 20_000
"""A larger PC_human is subsampled to this many points (uniformly without replacement, fixed
seed): p to within ~0.01 (3 sigma). Every k-th point is no substitute: in scan order the
sample aliases with the rows, which put p off by up to ~0.1."""
_BLOCK = 1 << 18  # (point, grasp) pairs evaluated at once


def approach_side_share(poses_world: FloatArray, pc_human: FloatArray) -> FloatArray:
    """For (K, 4, 4) grasp poses T_world_grasp and the (N, 3) world-frame PC_human (m), the
    (K,) share of PC_human with (x - T) . z > 0 (beyond the grasp along its approach z)."""
    poses = np.asarray(poses_world, dtype=float)
    pts = np.asarray(pc_human, dtype=float)
    if poses.ndim != 3 or poses.shape[1:] != (4, 4):
        raise ValueError(f"poses_world must have shape (K, 4, 4), got {poses.shape}")
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) == 0:
        raise ValueError(f"pc_human must have shape (N, 3) with N >= 1, got {pts.shape}")
    if len(pts) > MAX_POINTS:
        pts = pts[np.random.default_rng(0).choice(len(pts), MAX_POINTS, replace=False)]
    z, t = poses[:, :3, 2], poses[:, :3, 3]
    offset = np.einsum("kj,kj->k", t, z)
    beyond = np.zeros(len(poses), dtype=np.int64)
    step = max(1, _BLOCK // max(1, len(poses)))
    for start in range(0, len(pts), step):
        # (x - T) . z > 0 as x . z > T . z, block of (n, K)
        beyond += np.count_nonzero(pts[start:start + step] @ z.T > offset, axis=0)
    return beyond / len(pts)


def approach_side_first(ranking: GraspRanking, pc_human: FloatArray,
                        p_min: float = P_MIN) -> tuple[GraspRanking, int]:
    """The ranking with the grasps whose approach side share is at most ``p_min`` moved to
    the end (stable), and how many were moved."""
    if not ranking.grasps or len(pc_human) == 0:
        return ranking, 0
    share = approach_side_share(np.stack([g.T_world_grasp for g in ranking.grasps]), pc_human)
    behind = share <= p_min
    if not behind.any() or behind.all():
        return ranking, 0
    return ranking.moved_behind(behind), int(behind.sum())


def robot_to_person(pc_human: FloatArray, pc_robot: FloatArray) -> FloatArray | None:
    """The unit direction from PC_robot's centroid to PC_human's ((N, 3) world-frame clouds,
    m): the way a person pulls the object, and the way the handover pose turns it; None when
    either cloud is empty or the centroids coincide."""
    h = np.asarray(pc_human, dtype=float).reshape(-1, 3)
    r = np.asarray(pc_robot, dtype=float).reshape(-1, 3)
    if len(h) == 0 or len(r) == 0:
        return None
    v = h.mean(axis=0) - r.mean(axis=0)
    n = float(np.linalg.norm(v))
    if not np.isfinite(n) or n < 1e-6:
        return None
    return np.asarray(v / n, dtype=float)


def presentation_cosine(poses_world: FloatArray, pc_human: FloatArray,
                        pc_robot: FloatArray) -> FloatArray:
    """For (K, 4, 4) grasp poses T_world_grasp, the (K,) cosine between each approach axis
    and `robot_to_person`; zeros when that has no direction."""
    poses = np.asarray(poses_world, dtype=float)
    if poses.ndim != 3 or poses.shape[1:] != (4, 4):
        raise ValueError(f"poses_world must have shape (K, 4, 4), got {poses.shape}")
    v = robot_to_person(pc_human, pc_robot)
    if v is None:
        return np.zeros(len(poses))
    return np.asarray(poses[:, :3, 2] @ v, dtype=float)


def presentable_first(ranking: GraspRanking, pc_human: FloatArray,
                      pc_robot: FloatArray) -> tuple[GraspRanking, int]:
    """The ranking with the grasps whose approach axis points back against the robot-to-person
    direction of the object (`presentation_cosine` below 0) moved behind the others (stable),
    and how many were moved."""
    if not ranking.grasps:
        return ranking, 0
    cos = presentation_cosine(np.stack([g.T_world_grasp for g in ranking.grasps]),
                              pc_human, pc_robot)
    behind = cos < 0.0
    if not behind.any() or behind.all():
        return ranking, 0
    return ranking.moved_behind(behind), int(behind.sum())
