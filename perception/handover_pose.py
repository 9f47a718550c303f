"""The handover pose: the paper's ergonomic position, the object's orientation and the tool pose.

Position: the cheapest posture of the person's arm (``perception.ergonomics``) whose hand point
the robot can serve. Orientation: the held object is turned so that the direction from the centre
of PC_robot to the centre of PC_human points towards the person, and among the rotations about
that direction we prefer the one whose approach axis (gripper towards object) points most towards
the person too, i.e. the gripper stays on the robot's side of the object and leaves the person's
hand room, as far as reachability allows.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from perception.ergonomics import ArmModelOptions, best_feasible_posture, evaluate_postures
from perception.exceptions import NoFeasibleHandoverError
from perception.types import FloatArray, HandoverTarget, HumanKeypoints


@dataclass(frozen=True)
class HandoverPoseOptions:
    """Distances in metres."""

    n_rolls: int = 12  # rotations about the handover direction tried, evenly spaced
    table_clearance: float = 0.05  # the held object's lowest point stays this far above the table
    body_clearance: float = 0.20  # ... and this far in front of the shoulder, along the plane
    max_checks: int = 300
    arm: ArmModelOptions = ArmModelOptions()

    def __post_init__(self) -> None:
        if self.n_rolls < 1 or self.max_checks < 1:
            raise ValueError("n_rolls and max_checks must be >= 1")


def _unit(v: FloatArray, what: str) -> FloatArray:
    n = float(np.linalg.norm(v))
    if not np.isfinite(n) or n < 1e-6:
        raise ValueError(f"{what} is degenerate (norm {n:.2e})")
    return v / n


def handover_direction(keypoints: HumanKeypoints, hand_point: FloatArray) -> FloatArray:
    """Horizontal unit direction from the hand point towards the person's shoulder."""
    d = keypoints.shoulder - hand_point
    d = np.array([d[0], d[1], 0.0])
    return _unit(d, "direction from the hand point to the shoulder")


def tool_orientations(
    v_tool: FloatArray, direction: FloatArray, n_rolls: int
) -> list[FloatArray]:
    """Rotations R_world_tool that map ``v_tool`` (tool frame) onto ``direction`` (world),
    ordered by how far their approach axis points along ``direction`` (best first)."""
    v = _unit(v_tool, "object direction in the tool frame")
    d = _unit(direction, "handover direction")
    base, _ = Rotation.align_vectors(d[None, :], v[None, :])
    out = []
    for k in range(n_rolls):
        roll = Rotation.from_rotvec(d * (2 * np.pi * k / n_rolls))
        out.append((roll * base).as_matrix())
    out.sort(key=lambda R: -float(R[:, 2] @ d))
    return out


def tool_pose(R_world_tool: FloatArray, c_human_tool: FloatArray, hand_point: FloatArray
              ) -> FloatArray:
    """Tool pose that puts the person's region centre (given in the tool frame) at the hand."""
    T = np.eye(4)
    T[:3, :3] = R_world_tool
    T[:3, 3] = hand_point - R_world_tool @ c_human_tool
    return T


def compute_handover_target(
    keypoints: HumanKeypoints,
    robot_base: FloatArray,
    c_human_tool: FloatArray,
    c_robot_tool: FloatArray,
    reach: Callable[[FloatArray], FloatArray | None],
    table_top: float,
    object_points_tool: FloatArray | None = None,
    options: HandoverPoseOptions | None = None,
) -> HandoverTarget:
    """Search the person's postures by cost and return the first the robot can serve.

    Parameters
    ----------
    keypoints : the person's shoulder, elbow and wrist, world frame.
    robot_base : (3,) the robot's base point, world frame, m.
    c_human_tool, c_robot_tool : (3,) centres of PC_human and PC_robot in the tool frame of the
        grasp that holds the object, m.
    reach : IK of a tool pose; returns the joint vector or None when unreachable.
    table_top : world z of the table surface, m.
    object_points_tool : (N, 3) the held object's cloud in the tool frame, m; without it the
        object is taken as the two region centres only.

    Raises
    ------
    NoFeasibleHandoverError
        When no posture within the budget gives a reachable, clear hand point.
    """
    opts = options or HandoverPoseOptions()
    grid = evaluate_postures(keypoints, np.asarray(robot_base, float), opts.arm)
    v_tool = np.asarray(c_human_tool, float) - np.asarray(c_robot_tool, float)
    found: dict[str, object] = {}
    shoulder = keypoints.shoulder
    if object_points_tool is None:
        pts = np.vstack([c_human_tool, c_robot_tool]).astype(float)
    else:
        pts = np.asarray(object_points_tool, float)
    floor = table_top + opts.table_clearance

    def feasible(hand: FloatArray) -> bool:
        if hand[2] < floor or float((hand - shoulder) @ grid.u) < opts.body_clearance:
            return False
        d = handover_direction(keypoints, hand)
        for R in tool_orientations(v_tool, d, opts.n_rolls):
            T = tool_pose(R, c_human_tool, hand)
            if float((pts @ R.T)[:, 2].min()) + T[2, 3] < floor:
                continue
            q = reach(T)
            if q is not None:
                found.update(T=T, q=q, alignment=float(R[:, 2] @ d))
                return True
        return False

    idx = best_feasible_posture(grid, feasible, max_checks=opts.max_checks)
    if "T" not in found:  # pragma: no cover - best_feasible_posture raises first
        raise NoFeasibleHandoverError("no feasible posture")
    return HandoverTarget(
        hand_point=grid.hand_points[idx].copy(),
        T_world_tool=np.asarray(found["T"]),
        q_robot=np.asarray(found["q"]),
        posture=(float(grid.theta1[idx]), float(grid.theta2[idx])),
        cost=float(grid.cost[idx]),
        details={
            "approach_alignment": float(found["alignment"]),  # type: ignore[arg-type]
            "unconstrained_cost": float(grid.cost.min()),
        },
    )
