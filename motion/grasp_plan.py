"""Plan one grasp: pre-grasp, straight approach along the grasp's approach axis, vertical lift."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from motion.clearance import LINK_RADIUS, min_link_height
from motion.exceptions import IKError, PlanningError
from motion.ik import IKOptions, solve_ik
from motion.robot import RobotModel
from motion.trajectory import JointTrajectory, TrajectoryOptions, cartesian_line, time_optimal
from perception.types import FloatArray

_FLIP_Z = np.diag([-1.0, -1.0, 1.0, 1.0])  # a parallel gripper is symmetric about its approach


@dataclass(frozen=True)
class GraspPlanOptions:
    """Distances in metres."""

    pre_grasp_distance: float = 0.10
    lift_height: float = 0.12
    line_steps: int = 10
    velocity_scale: float = 0.6
    approach_velocity_scale: float = 0.25

    def __post_init__(self) -> None:
        if self.pre_grasp_distance <= 0 or self.lift_height <= 0 or self.line_steps < 1:
            raise ValueError("pre_grasp_distance and lift_height must be > 0, line_steps >= 1")


@dataclass
class GraspPlan:
    """``T_world_grasp`` is the tool pose used (possibly the grasp turned about its z)."""

    T_world_grasp: FloatArray
    q_pre: FloatArray
    q_grasp: FloatArray
    q_lift: FloatArray
    to_pre: JointTrajectory
    approach: JointTrajectory
    lift: JointTrajectory


def _pre_pose(T_world_grasp: FloatArray, distance: float) -> FloatArray:
    T = T_world_grasp.copy()
    T[:3, 3] -= distance * T_world_grasp[:3, 2]
    return T


def _lift_pose(T_world_grasp: FloatArray, height: float) -> FloatArray:
    T = T_world_grasp.copy()
    T[2, 3] += height
    return T


def plan_grasp(
    model: RobotModel,
    q_start: FloatArray,
    T_world_grasp: FloatArray,
    options: GraspPlanOptions | None = None,
    ik_options: IKOptions | None = None,
) -> GraspPlan:
    """Plan the pre-grasp move, the straight approach and the lift for one grasp.

    Tries the grasp and its 180-degree twin about the approach axis and keeps the one whose
    pre-grasp needs the least joint motion from ``q_start``.

    Raises
    ------
    PlanningError
        When neither variant has IK solutions and continuous straight-line paths.
    """
    opts = options or GraspPlanOptions()
    ik_opts = ik_options or IKOptions()
    errors: list[str] = []
    best: GraspPlan | None = None
    best_cost = np.inf
    for T in (T_world_grasp, T_world_grasp @ _FLIP_Z):
        try:
            plan = _plan_variant(model, q_start, T, opts, ik_opts)
        except (IKError, PlanningError) as exc:
            errors.append(str(exc))
            continue
        cost = float(np.abs(plan.q_pre - q_start).sum())
        if cost < best_cost:
            best, best_cost = plan, cost
    if best is None:
        raise PlanningError("no variant of the grasp can be planned: " + "; ".join(errors))
    return best


def _plan_variant(
    model: RobotModel,
    q_start: FloatArray,
    T_grasp: FloatArray,
    opts: GraspPlanOptions,
    ik_opts: IKOptions,
) -> GraspPlan:
    T_pre = _pre_pose(T_grasp, opts.pre_grasp_distance)
    pre = solve_ik(model, T_pre, q_seed=q_start, options=ik_opts)
    if not pre.success:
        raise IKError(
            f"pre-grasp unreachable (residual {pre.position_error * 1000:.1f} mm, "
            f"{pre.rotation_error:.3f} rad)"
        )
    fast = TrajectoryOptions(velocity_scale=opts.velocity_scale)
    slow = TrajectoryOptions(velocity_scale=opts.approach_velocity_scale)
    to_pre = time_optimal(np.vstack([q_start, pre.q]), model.v_max, model.a_max, fast)
    # IK wraps continuous joints to (-pi, pi] but the move to them is unwrapped: chain each
    # segment from where the previous one really ends, or the next would start 2 pi away
    q_pre = to_pre.positions[-1].copy()
    approach = cartesian_line(model, q_pre, T_pre, T_grasp, opts.line_steps)
    lift = cartesian_line(model, approach[-1], T_grasp, _lift_pose(T_grasp, opts.lift_height),
                          opts.line_steps)
    return GraspPlan(
        T_world_grasp=T_grasp,
        q_pre=q_pre,
        q_grasp=approach[-1],
        q_lift=lift[-1],
        to_pre=to_pre,
        approach=time_optimal(approach, model.v_max, model.a_max, slow),
        lift=time_optimal(lift, model.v_max, model.a_max, slow),
    )


def plan_lift(
    model: RobotModel, q_now: FloatArray, options: GraspPlanOptions | None = None
) -> JointTrajectory:
    """A vertical lift of ``options.lift_height`` (m) from where the arm is now.

    Used when the arm ends its approach off the planned configuration (the fingers met the
    object or the table), so the planned lift would not start at the arm.
    """
    opts = options or GraspPlanOptions()
    T_now = model.fk(q_now)
    path = cartesian_line(model, q_now, T_now, _lift_pose(T_now, opts.lift_height),
                          opts.line_steps)
    return time_optimal(path, model.v_max, model.a_max,
                        TrajectoryOptions(velocity_scale=opts.approach_velocity_scale))


def plan_joint_move(
    model: RobotModel, q_start: FloatArray, q_goal: FloatArray, velocity_scale: float = 0.6
) -> JointTrajectory:
    """Time-optimal straight joint-space move between two configurations."""
    return time_optimal(np.vstack([q_start, q_goal]), model.v_max, model.a_max,
                        TrajectoryOptions(velocity_scale=velocity_scale))


def lowest_point_along(
    model: RobotModel, path: FloatArray, points_tool: FloatArray, stride: int = 4
) -> float:
    """Lowest world z (m) along a joint path of the held points (tool frame) and of the arm's
    joint origins less their link radius."""
    low = np.inf
    for q in (*path[::stride], path[-1]):
        T = model.fk(q, "tool_frame")
        low = min(low, float((points_tool @ T[:3, :3].T)[:, 2].min() + T[2, 3]),
                  min_link_height(model, q) - LINK_RADIUS)
    return low


def plan_carry(
    model: RobotModel,
    q_start: FloatArray,
    q_goal: FloatArray,
    points_tool: FloatArray,
    floor_z: float,
    velocity_scale: float = 0.6,
    rises: tuple[float, ...] = (0.10, 0.20, 0.30),
) -> JointTrajectory:
    """A time-optimal move carrying an object whose points (tool frame, m) stay above
    ``floor_z`` (world, m): straight in joint space if that clears, else through a raised
    via pose half-way between the start and goal tool poses.

    Raises
    ------
    PlanningError
        When no tried path keeps the object above the floor.
    """
    from scipy.spatial.transform import Rotation, Slerp

    opts = TrajectoryOptions(velocity_scale=velocity_scale)
    pts = np.asarray(points_tool, float)
    if len(pts) > 300:
        pts = pts[np.linspace(0, len(pts) - 1, 300).astype(int)]
    direct = time_optimal(np.vstack([q_start, q_goal]), model.v_max, model.a_max, opts)
    low = lowest_point_along(model, direct.positions, pts)
    if low >= floor_z:
        return direct
    T_s, T_g = model.fk(q_start), model.fk(q_goal)
    mid = Slerp([0.0, 1.0], Rotation.from_matrix([T_s[:3, :3], T_g[:3, :3]]))(0.5)
    lows = [low]
    for rise in rises:
        T_via = np.eye(4)
        T_via[:3, :3] = mid.as_matrix()
        T_via[:3, 3] = (T_s[:3, 3] + T_g[:3, 3]) / 2
        T_via[2, 3] = max(T_s[2, 3], T_g[2, 3]) + rise
        ik = solve_ik(model, T_via, q_seed=(q_start + q_goal) / 2)
        if not ik.success:
            continue
        traj = time_optimal(np.vstack([q_start, ik.q, q_goal]), model.v_max, model.a_max, opts)
        low = lowest_point_along(model, traj.positions, pts)
        if low >= floor_z:
            return traj
        lows.append(low)
    raise PlanningError(
        f"every carry path takes the object down to z = {max(lows):.3f} m "
        f"(floor {floor_z:.3f} m)"
    )
