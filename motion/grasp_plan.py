"""Plan one grasp (pre-grasp, straight approach along the grasp's approach axis, vertical lift)
and the carry of a held object, every path checked against a `CollisionScene`.

What each check leaves out, and why:

- the approach and the lift do not check the fingers against the object being grasped (they
  close on it) nor against the table (the grasp generators keep the fingertips above the
  support at the grasp pose, and both moves keep the fingers at or above that height);
- the lift does not check the held object against the table it rests on at the start;
- the carry does not check the person's receiving hand, which comes to the object, nor the
  held object against the forearm behind that hand.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from motion.collision import (
    FINGERS,
    HELD,
    PERSON_HAND,
    TABLE,
    CollisionError,
    CollisionScene,
    Ignore,
)
from motion.exceptions import IKError, PlanningError
from motion.ik import ROT_Z_PI, IKOptions, solve_ik
from motion.planning_scene import TARGET
from motion.robot import RobotModel
from motion.trajectory import (
    JointTrajectory,
    ToolSpeedLimit,
    TrajectoryOptions,
    cartesian_line,
    time_optimal,
)
from perception.types import FloatArray

_APPROACH_IGNORE = tuple((f, TARGET) for f in FINGERS) + tuple((f, TABLE) for f in FINGERS)
_LIFT_IGNORE = ((HELD, TABLE), *((f, TABLE) for f in FINGERS))
# the receiving hand, and the forearm behind it, come to the held object
CARRY_IGNORE = (("*", PERSON_HAND), (HELD, "person forearm"))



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
    grip_force: float | None = None  # pad force to close with, N; None: the gripper's default
    # how far to open before the approach, m; None: fully
    # (`perception.grasp_sampling.preshape_opening`)
    open_width: float | None = None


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
    scene: CollisionScene,
    options: GraspPlanOptions | None = None,
    ik_options: IKOptions | None = None,
    speed_limit: ToolSpeedLimit | None = None,
) -> GraspPlan:
    """Plan the pre-grasp move, the straight approach and the lift for one grasp.

    Tries the grasp and its 180-degree twin about the approach axis and keeps the one whose
    pre-grasp needs the least joint motion from ``q_start``. The scene must hold the object
    as the point cloud named `TARGET`; the lift is checked with it in the gripper.

    Raises
    ------
    CollisionError
        When the best variant's paths collide (the message names the pair).
    PlanningError
        When neither variant has IK solutions, continuous straight-line paths and
        collision-free moves.
    """
    opts = options or GraspPlanOptions()
    ik_opts = ik_options or IKOptions()
    errors: list[str] = []
    best: GraspPlan | None = None
    best_cost = np.inf
    for T in (T_world_grasp, T_world_grasp @ ROT_Z_PI):
        try:
            plan = _plan_variant(model, q_start, T, scene, opts, ik_opts, speed_limit)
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
    scene: CollisionScene,
    opts: GraspPlanOptions,
    ik_opts: IKOptions,
    speed_limit: ToolSpeedLimit | None,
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
    to_pre = time_optimal(np.vstack([q_start, pre.q]), model.v_max, model.a_max, fast,
                          speed_limit=speed_limit)
    scene.check_trajectory(to_pre, "the move to the pre-grasp")
    # IK wraps continuous joints to (-pi, pi] but the move to them is unwrapped: chain each
    # segment from where the previous one really ends, or the next would start 2 pi away
    q_pre = to_pre.positions[-1].copy()
    approach = cartesian_line(model, q_pre, T_pre, T_grasp, opts.line_steps)
    scene.check_path(approach, "the approach", ignore=_APPROACH_IGNORE)
    lift = cartesian_line(model, approach[-1], T_grasp, _lift_pose(T_grasp, opts.lift_height),
                          opts.line_steps)
    with scene.carrying(TARGET, T_grasp):
        scene.check_path(lift, "the lift", ignore=_LIFT_IGNORE)
    return GraspPlan(
        T_world_grasp=T_grasp,
        q_pre=q_pre,
        q_grasp=approach[-1],
        q_lift=lift[-1],
        to_pre=to_pre,
        approach=time_optimal(approach, model.v_max, model.a_max, slow,
                              speed_limit=speed_limit),
        lift=time_optimal(lift, model.v_max, model.a_max, slow, speed_limit=speed_limit),
    )


def plan_lift(
    model: RobotModel,
    q_now: FloatArray,
    scene: CollisionScene,
    options: GraspPlanOptions | None = None,
    speed_limit: ToolSpeedLimit | None = None,
) -> JointTrajectory:
    """A vertical lift of ``options.lift_height`` (m) from where the arm is now.

    Used when the arm ends its approach off the planned configuration (the fingers met the
    object or the table), so the planned lift would not start at the arm. Checked with the
    scene's `TARGET` in the gripper at the tool's pose now.
    """
    opts = options or GraspPlanOptions()
    T_now = model.fk(q_now)
    return _line_holding(model, q_now, T_now, _lift_pose(T_now, opts.lift_height), scene,
                         opts, speed_limit, "the lift")


def _line_holding(model: RobotModel, q_now: FloatArray, T_now: FloatArray,
                  T_goal: FloatArray, scene: CollisionScene, opts: GraspPlanOptions,
                  speed_limit: ToolSpeedLimit | None, what: str) -> JointTrajectory:
    """A straight tool line from ``T_now`` (the tool at ``q_now``) to ``T_goal`` (world
    frame) at the approach's speed, checked as a lift is: with the scene's `TARGET` in the
    gripper at ``T_now``, the held object and the fingers against the table left out."""
    path = cartesian_line(model, q_now, T_now, np.asarray(T_goal, float), opts.line_steps)
    if TARGET in scene.obstacles:
        with scene.carrying(TARGET, T_now):
            scene.check_path(path, what, ignore=_LIFT_IGNORE)
    else:
        scene.check_path(path, what, ignore=_LIFT_IGNORE)
    return _approach_timed(model, path, opts, speed_limit)


def _approach_timed(model: RobotModel, path: FloatArray, opts: GraspPlanOptions,
                    speed_limit: ToolSpeedLimit | None) -> JointTrajectory:
    return time_optimal(path, model.v_max, model.a_max,
                        TrajectoryOptions(velocity_scale=opts.approach_velocity_scale),
                        speed_limit=speed_limit)


def plan_backout(
    model: RobotModel,
    q_now: FloatArray,
    scene: CollisionScene,
    options: GraspPlanOptions | None = None,
    speed_limit: ToolSpeedLimit | None = None,
    fractions: tuple[float, ...] = (1.0, 0.5, 0.25),
) -> JointTrajectory:
    """A straight move back along the tool's approach axis from where the arm is now, by
    ``options.pre_grasp_distance`` (m) or, where that cannot be followed, by each of the
    shorter ``fractions`` of it in turn.

    Used when an approach was blocked short of the grasp (a finger on the table or the
    object): the arm is left touching something, so a plan from there would collide at its
    first configuration; backing out the way it came frees it. Checked as the approach is,
    the fingers against the object and the table left out (they start touching one).

    Raises
    ------
    PlanningError
        When no distance can be followed in a straight line.
    CollisionError
        When the back-out collides (the message names the pair).
    """
    opts = options or GraspPlanOptions()
    T_now = model.fk(q_now)
    errors: list[str] = []
    for fraction in fractions:
        try:
            path = cartesian_line(model, q_now, T_now,
                                  _pre_pose(T_now, fraction * opts.pre_grasp_distance),
                                  opts.line_steps)
        except PlanningError as exc:
            errors.append(f"{fraction * opts.pre_grasp_distance:.3f} m: {exc}")
            continue
        scene.check_path(path, "the back-out", ignore=_APPROACH_IGNORE)
        return _approach_timed(model, path, opts, speed_limit)
    raise PlanningError("no straight back-out: " + "; ".join(errors))


def plan_setdown(
    model: RobotModel,
    q_now: FloatArray,
    T_world_grasp: FloatArray,
    scene: CollisionScene,
    options: GraspPlanOptions | None = None,
    speed_limit: ToolSpeedLimit | None = None,
) -> JointTrajectory:
    """A straight move from where the arm is now down to the grasp pose ``T_world_grasp``
    (world frame), at the approach's speed: a lift that did not finish leaves the object in
    the fingers somewhere above where it was taken, and this puts it back there, resting on
    the table, before the fingers may open. Checked as the lift is, with the scene's `TARGET`
    in the gripper.

    Raises
    ------
    PlanningError
        When the line cannot be followed.
    CollisionError
        When it collides (the message names the pair).
    """
    return _line_holding(model, q_now, model.fk(q_now), T_world_grasp, scene,
                         options or GraspPlanOptions(), speed_limit, "the set-down")


def plan_carry(
    model: RobotModel,
    q_start: FloatArray,
    q_goal: FloatArray,
    scene: CollisionScene,
    velocity_scale: float = 0.6,
    rises: tuple[float, ...] = (0.10, 0.20, 0.30),
    speed_limit: ToolSpeedLimit | None = None,
    ignore: Ignore = CARRY_IGNORE,
    what: str = "carry",
    escape: bool = False,
) -> JointTrajectory:
    """A time-optimal, collision-free move carrying the held object: straight in joint space
    if that is free, else, for each rise in turn, through a raised via pose half-way between
    the start and goal tool poses, or straight up from the start, across and down to the goal.

    Raises
    ------
    PlanningError
        When no tried path is free; the message names each path's offending pair.
    """
    from scipy.spatial.transform import Rotation, Slerp


    opts = TrajectoryOptions(velocity_scale=velocity_scale)
    reasons: list[str] = []
    direct = time_optimal(np.vstack([q_start, q_goal]), model.v_max, model.a_max, opts,
                          speed_limit=speed_limit)
    try:
        scene.check_trajectory(direct, f"the direct {what}", ignore=ignore, escape=escape)
        return direct
    except CollisionError as exc:
        reasons.append(str(exc))
    T_s, T_g = model.fk(q_start), model.fk(q_goal)
    mid = Slerp([0.0, 1.0], Rotation.from_matrix([T_s[:3, :3], T_g[:3, :3]]))(0.5).as_matrix()

    def raised(position: FloatArray, rotations: tuple[FloatArray, ...],
               seed: FloatArray) -> FloatArray | None:
        # the half-way orientation can point the tool somewhere the arm cannot follow: the
        # start's and the goal's are tried too, each free to turn about its approach axis
        for R in rotations:
            T_via = np.eye(4)
            T_via[:3, :3] = R
            T_via[:3, 3] = position
            ik = solve_ik(model, T_via, q_seed=seed, free_axis=True)
            if ik.success:
                return ik.q
        return None

    for rise in rises:
        top = max(T_s[2, 3], T_g[2, 3]) + rise
        half = (T_s[:3, 3] + T_g[:3, 3]) / 2
        above_start = np.array([*T_s[:2, 3], top])
        above_goal = np.array([*T_g[:2, 3], top])
        candidates = {
            "over the middle": [raised(np.array([*half[:2], top]),
                                       (mid, T_s[:3, :3], T_g[:3, :3]), (q_start + q_goal) / 2)],
            # straight up first, then across and down: clears what lies around the start
            "up, across and down": [raised(above_start, (T_s[:3, :3], mid), q_start),
                                    raised(above_goal, (T_g[:3, :3], mid), q_goal)],
        }
        for name, maybe in candidates.items():
            vias = [v for v in maybe if v is not None]
            if len(vias) < len(maybe):
                reasons.append(f"{name} {rise:.2f} m up is unreachable")
                continue
            traj = time_optimal(np.vstack([q_start, *vias, q_goal]), model.v_max, model.a_max,
                                opts, speed_limit=speed_limit)
            try:
                scene.check_trajectory(traj, f"the {what} {name} {rise:.2f} m up",
                                       ignore=ignore, escape=escape)
                return traj
            except CollisionError as exc:
                reasons.append(str(exc))
    raise PlanningError(f"no collision-free {what}: " + "; ".join(reasons))
