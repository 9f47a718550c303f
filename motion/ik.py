"""Damped least-squares inverse kinematics on SE(3) for `RobotModel`.

The error is the SE(3) logarithm of the pose error, expressed in the frame itself; steps are taken
in the tangent space with `pin.integrate`, so continuous joints wrap as they should. Limited joints
are clamped after every step, and a null-space term pulls the redundant degree of freedom towards
`RobotModel.home`. When a start fails, seeded random restarts from in-limit configurations follow.

With ``free_axis`` the rotation about the target's z axis (the gripper's approach axis) is left
free: the task drops to five dimensions (position and the direction of z) and the redundancy
grows to two degrees of freedom, both pulled towards home by the same null-space term.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from motion.exceptions import IKError
from motion.robot import RobotModel
from perception.validation import as_pose

ROT_Z_PI = np.diag([-1.0, -1.0, 1.0, 1.0])
"""Half a turn about z: a parallel gripper grasps the same both ways round."""


@dataclass
class IKOptions:
    """Options of `solve_ik`.

    Attributes
    ----------
    max_iterations
        Iterations per start (the first start and each restart).
    damping
        Levenberg-Marquardt term added to ``J J^T`` (units of the squared error).
    step
        Fraction of the damped least-squares step taken each iteration.
    max_joint_step
        Largest change of any joint in one iteration [rad]; keeps far-off starts from flailing.
    tol_position
        Success threshold on the position error [m].
    tol_rotation
        Success threshold on the rotation error [rad]: the angle of the residual rotation, or
        with ``free_axis`` the angle between the frame's and the target's z axes.
    restarts
        Random restarts tried after the first start fails.
    seed
        Seed of the random generator used for restarts (deterministic results).
    posture_weight
        Gain of the null-space pull towards ``model.home`` (0 disables it). Applied on the
        random restarts, whose starts are arbitrary; near singularities it lets the arm drift
        along its self-motion, so the seeded first start goes without it unless
        ``posture_on_seed``.
    posture_on_seed
        Also apply the posture pull on the first (seeded) start.
    """

    max_iterations: int = 100
    damping: float = 1e-4
    step: float = 1.0
    max_joint_step: float = 0.5
    tol_position: float = 1e-4
    tol_rotation: float = 1e-3
    restarts: int = 20
    seed: int | None = 0
    posture_weight: float = 0.05
    posture_on_seed: bool = False


@dataclass
class IKResult:
    """Outcome of `solve_ik`.

    Attributes
    ----------
    q
        Best configuration found, shape (7,) [rad]; continuous joints in (-pi, pi].
    success
        True when both errors are within the tolerances.
    position_error
        Distance between the frame origin and the target [m].
    rotation_error
        Angle of the residual rotation [rad]; with ``free_axis``, the angle between the frame's
        and the target's z axes [rad].
    iterations
        Iterations used over all starts.
    restarts_used
        Random restarts used (0 when the first start succeeded).
    """

    q: np.ndarray
    success: bool
    position_error: float
    rotation_error: float
    iterations: int
    restarts_used: int


def validate_pose(T: np.ndarray, name: str = "T_world_target") -> np.ndarray:
    """Return ``T`` as a float (4, 4) array; raise ValueError if it is not a rigid transform."""
    if isinstance(T, pin.SE3):
        T = T.homogeneous
    return as_pose(T, name)


def pose_error(T_world_a: np.ndarray, T_world_b: np.ndarray) -> tuple[float, float]:
    """How far pose ``b`` is from pose ``a`` (both world frame): the distance between their
    origins [m] and the angle of the rotation between them [rad]."""
    a = pin.SE3(validate_pose(T_world_a, "T_world_a"))
    b = pin.SE3(validate_pose(T_world_b, "T_world_b"))
    return _pose_errors(a, b)


def _pose_errors(
    T_world_frame: pin.SE3, T_world_target: pin.SE3, free_axis: bool = False
) -> tuple[float, float]:
    dp = float(np.linalg.norm(T_world_frame.translation - T_world_target.translation))
    if free_axis:
        # arccos(clip(z_f . z_t)), as atan2 of the target's z in frame axes: arccos cannot
        # resolve angles below ~1e-8 rad, where its argument rounds to 1.
        u = T_world_frame.rotation.T @ T_world_target.rotation[:, 2]
        return dp, math.atan2(math.hypot(u[0], u[1]), u[2])
    dr = float(np.linalg.norm(pin.log3(T_world_frame.rotation.T @ T_world_target.rotation)))
    return dp, dr


def _untwist(T_frame_target: pin.SE3) -> pin.SE3:
    """``T_frame_target`` turned about the target's z axis until no twist about z is left.

    The result is the shortest rotation taking the frame's z axis onto the target's (a swing
    about an axis in the frame's xy plane), with the same translation. Its log has no z
    component, so dropping that row of the task loses nothing. The log of the raw target would
    also carry the free twist into the linear part of ``log6`` (and jump at a twist of pi):
    that converges too, but takes ~50 % more iterations on the benchmark.
    """
    u = T_frame_target.rotation[:, 2]  # target z in frame axes
    s = math.hypot(u[0], u[1])
    angle = math.atan2(s, u[2])
    # Axis e_z x u / |e_z x u|; any xy axis will do when the z axes are (anti)parallel.
    axis = np.array([-u[1], u[0], 0.0]) / s if s > 1e-12 else np.array([1.0, 0.0, 0.0])
    return pin.SE3(pin.exp3(angle * axis), T_frame_target.translation)


def _descend(
    model: RobotModel,
    fid: int,
    target: pin.SE3,
    qp: np.ndarray,
    qp_home: np.ndarray,
    posture_weight: float,
    opts: IKOptions,
    free_axis: bool = False,
) -> tuple[np.ndarray, float, float, int, bool]:
    """One damped least-squares descent from ``qp`` (Pinocchio layout).

    With ``free_axis`` the task is five-dimensional: the row of angular error about the frame's
    z axis is dropped (in LOCAL coordinates that is the axis left free).
    """
    m, d = model.pin_model, model.pin_data
    k = 5 if free_axis else 6  # task rows: (v, w) in LOCAL, less w_z when free
    lam = opts.damping * np.eye(k)
    tiny = 1e-10 * np.eye(k)
    best = (qp.copy(), np.inf, np.inf)
    best_cost = np.inf
    it = 0
    for it in range(1, opts.max_iterations + 1):
        # computeFrameJacobian leaves data.oMi / data.oMf stale; this sequence refreshes both.
        pin.computeJointJacobians(m, d, qp)
        T_world_frame = pin.updateFramePlacement(m, d, fid)
        J = pin.getFrameJacobian(m, d, fid, pin.LOCAL)
        dp, dr = _pose_errors(T_world_frame, target, free_axis)
        cost = dp + 0.1 * dr
        if cost < best_cost:
            best_cost = cost
            best = (qp.copy(), dp, dr)
        if dp <= opts.tol_position and dr <= opts.tol_rotation:
            return qp, dp, dr, it, True
        T_frame_target = T_world_frame.actInv(target)
        if free_axis:
            T_frame_target = _untwist(T_frame_target)
        err = pin.log6(T_frame_target).vector[:k]
        # Chain rule through log6 makes the step exact to first order even far from the target.
        Jt = (pin.Jlog6(T_frame_target) @ J)[:k]
        JJt = Jt @ Jt.T
        v = Jt.T @ np.linalg.solve(JJt + lam, err)
        if posture_weight > 0.0:
            # (Nearly) exact null-space projector: a damped one leaks the posture pull into the
            # task and stalls the error above the tolerance.
            z = posture_weight * pin.difference(m, qp, qp_home)
            v += z - Jt.T @ np.linalg.solve(JJt + tiny, Jt @ z)
        v *= opts.step
        peak = np.max(np.abs(v))
        if peak > opts.max_joint_step:
            v *= opts.max_joint_step / peak
        qp = np.clip(pin.integrate(m, qp, v), model.pin_lower, model.pin_upper)
    q_best, dp, dr = best
    return q_best, dp, dr, it, False


def _solve_single(
    model: RobotModel,
    T_world_target: np.ndarray,
    q_seed: np.ndarray,
    frame: str,
    opts: IKOptions,
    free_axis: bool = False,
) -> IKResult:
    fid = model.frame_id(frame)
    target = pin.SE3(T_world_target[:3, :3].copy(), T_world_target[:3, 3].copy())
    qp_home = model.to_pin(model.home)
    rng = np.random.default_rng(opts.seed)
    total = 0
    best: tuple[np.ndarray, float, float] | None = None
    best_cost = np.inf
    for attempt in range(opts.restarts + 1):
        q0 = q_seed if attempt == 0 else model.random_configuration(rng, margin=0.05)
        w = opts.posture_weight if attempt > 0 or opts.posture_on_seed else 0.0
        qp, dp, dr, its, ok = _descend(
            model, fid, target, model.to_pin(q0), qp_home, w, opts, free_axis
        )
        total += its
        if ok:
            return IKResult(model.from_pin(qp), True, dp, dr, total, attempt)
        cost = dp + 0.1 * dr
        if cost < best_cost:
            best_cost, best = cost, (qp, dp, dr)
    assert best is not None
    qp, dp, dr = best
    return IKResult(model.from_pin(qp), False, dp, dr, total, opts.restarts)


def solve_ik(
    model: RobotModel,
    T_world_target: np.ndarray,
    q_seed: np.ndarray | None = None,
    frame: str = "tool_frame",
    options: IKOptions | None = None,
    symmetric_about_z: bool = False,
    free_axis: bool = False,
) -> IKResult:
    """Solve for joint angles that put ``frame`` at ``T_world_target``.

    Parameters
    ----------
    model
        The robot.
    T_world_target
        Desired pose of ``frame`` in base_link, shape (4, 4) [m].
    q_seed
        Start configuration (7,) [rad]; defaults to ``model.home``.
    frame
        Frame to place.
    options
        Solver options; defaults to `IKOptions()`.
    symmetric_about_z
        Also try the target turned 180 deg about its own z axis (a parallel gripper grasps
        equally well both ways) and return the better solution: a successful one first, then
        the one nearer ``q_seed`` in joint space, else the smaller residual.
    free_axis
        Leave the rotation about the target's own z axis (the approach axis) free: success is
        the position within ``tol_position`` and the frame's z axis within ``tol_rotation`` of
        the target's. The frame's x axis ends up wherever the solver leaves it, so read the
        pose actually reached from ``model.fk(result.q, frame)``. Free rotation includes the
        180 deg twin, so ``symmetric_about_z`` is ignored then (one solve).

    Returns
    -------
    IKResult
        ``success`` is False when no start reached the tolerances; nothing is raised then.

    Raises
    ------
    ValueError
        If the target is not a finite rigid transform, the seed is malformed, or the frame is
        unknown.
    """
    opts = options or IKOptions()
    T = validate_pose(T_world_target)
    seed = model.home if q_seed is None else np.asarray(q_seed, dtype=float)
    if seed.shape != (7,) or not np.all(np.isfinite(seed)):
        raise ValueError(f"q_seed must be 7 finite joint angles, got {seed!r}")
    model.frame_id(frame)  # unknown frame -> ValueError before any work
    result = _solve_single(model, T, seed, frame, opts, free_axis)
    if free_axis or not symmetric_about_z:
        return result
    flipped = _solve_single(model, T @ ROT_Z_PI, seed, frame, opts)
    return _better(model, result, flipped, seed)


def _better(model: RobotModel, a: IKResult, b: IKResult, seed: np.ndarray) -> IKResult:
    if a.success != b.success:
        return a if a.success else b
    if a.success:
        def dist(r: IKResult) -> float:
            dq = r.q - seed
            dq[model.continuous] = np.angle(np.exp(1j * dq[model.continuous]))
            return float(np.linalg.norm(dq))

        return a if dist(a) <= dist(b) else b
    return a if a.position_error + 0.1 * a.rotation_error <= (
        b.position_error + 0.1 * b.rotation_error
    ) else b


def solve_ik_or_raise(
    model: RobotModel,
    T_world_target: np.ndarray,
    q_seed: np.ndarray | None = None,
    frame: str = "tool_frame",
    options: IKOptions | None = None,
    symmetric_about_z: bool = False,
    free_axis: bool = False,
) -> IKResult:
    """`solve_ik`, raising `IKError` (naming the frame and residuals) when it fails."""
    result = solve_ik(
        model, T_world_target, q_seed, frame, options, symmetric_about_z, free_axis=free_axis
    )
    if not result.success:
        p = validate_pose(T_world_target)[:3, 3]
        raise IKError(
            f"IK failed for frame {frame!r} at position {np.round(p, 4).tolist()} m: "
            f"residual {result.position_error:.2e} m, {result.rotation_error:.2e} rad after "
            f"{result.iterations} iterations and {result.restarts_used} restarts"
        )
    return result
