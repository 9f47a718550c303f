"""Joint trajectories: time-optimal parametrisation with toppra, and straight Cartesian lines.

`time_optimal` fits a cubic spline through joint waypoints over a normalised chord-length path
parameter and lets TOPP-RA find the fastest timing under per-joint velocity and acceleration
limits. `cartesian_line` turns a straight tool motion into joint waypoints by chained IK.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
import toppra
import toppra.algorithm
import toppra.constraint
from scipy.spatial.transform import Rotation, Slerp

from motion.exceptions import PlanningError
from motion.ik import IKOptions, solve_ik, validate_pose
from motion.robot import RobotModel

GEN3_CONTINUOUS: np.ndarray = np.array([True, False, True, False, True, False, True])
"""Continuous-joint mask of the Gen3 (joints 1, 3, 5, 7), the default of `time_optimal`."""

# Waypoints closer than this (joint-space norm, rad) are treated as the same point.
_SAME_POINT = 1e-9


@dataclass
class JointTrajectory:
    """A sampled joint trajectory.

    Attributes
    ----------
    times
        Sample times, shape (K,) [s], starting at 0 and non-decreasing.
    positions
        Joint positions, shape (K, n) [rad]. Continuous joints are unwrapped (continuous in
        time), so they may leave (-pi, pi].
    velocities
        Joint velocities, shape (K, n) [rad/s].
    accelerations
        Joint accelerations, shape (K, n) [rad/s^2].
    """

    times: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    accelerations: np.ndarray

    def __post_init__(self) -> None:
        self.times = np.asarray(self.times, dtype=float)
        self.positions = np.asarray(self.positions, dtype=float)
        self.velocities = np.asarray(self.velocities, dtype=float)
        self.accelerations = np.asarray(self.accelerations, dtype=float)
        k = self.times.shape[0]
        if self.times.ndim != 1 or k == 0:
            raise ValueError(f"times must be a non-empty 1-D array, got shape {self.times.shape}")
        for name in ("positions", "velocities", "accelerations"):
            arr = getattr(self, name)
            if arr.ndim != 2 or arr.shape[0] != k:
                raise ValueError(f"{name} must have shape ({k}, n), got {arr.shape}")
        if np.any(np.diff(self.times) < 0.0):
            raise ValueError("times must be non-decreasing")

    @property
    def duration(self) -> float:
        """Time of the last sample [s]."""
        return float(self.times[-1] - self.times[0])

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Position [rad] and velocity [rad/s] at time ``t`` [s].

        Linear interpolation between samples; clamped to the first / last sample outside
        the time range.
        """
        ts = self.times
        if t <= ts[0] or ts.shape[0] == 1:
            return self.positions[0].copy(), self.velocities[0].copy()
        if t >= ts[-1]:
            return self.positions[-1].copy(), self.velocities[-1].copy()
        i = int(np.searchsorted(ts, t, side="right")) - 1
        dt = ts[i + 1] - ts[i]
        w = 0.0 if dt <= 0.0 else (t - ts[i]) / dt
        q = (1.0 - w) * self.positions[i] + w * self.positions[i + 1]
        qd = (1.0 - w) * self.velocities[i] + w * self.velocities[i + 1]
        return q, qd

    def sample_state(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position, velocity and acceleration at ``t`` [s] (interpolated as `sample`; at
        rest outside the time range)."""
        ts = self.times
        q, qd = self.sample(t)
        if t <= ts[0] or t >= ts[-1] or ts.shape[0] == 1:
            return q, np.zeros_like(qd) if t >= ts[-1] else qd, np.zeros_like(qd)
        i = int(np.searchsorted(ts, t, side="right")) - 1
        dt = ts[i + 1] - ts[i]
        w = 0.0 if dt <= 0.0 else (t - ts[i]) / dt
        qdd = (1.0 - w) * self.accelerations[i] + w * self.accelerations[i + 1]
        return q, qd, qdd


@dataclass
class TrajectoryOptions:
    """Options of `time_optimal`.

    Attributes
    ----------
    grid_points
        Number of TOPP-RA grid points over the path; None lets toppra choose them from the
        spline's curvature.
    velocity_scale
        Factor (0, 1] applied to ``v_max``.
    acceleration_scale
        Factor (0, 1] applied to ``a_max``.
    sample_dt
        Sampling period of the returned trajectory [s] (default: the 240 Hz pybullet step).
    """

    grid_points: int | None = None
    velocity_scale: float = 1.0
    acceleration_scale: float = 1.0
    sample_dt: float = 1.0 / 240.0


class ToolSpeedLimit(Protocol):
    """A configuration-dependent limit on the tool's speed (e.g. `motion.speed_zone.SpeedZone`).

    An implementation may add ``speed_caps(qs) -> caps`` for a whole path at once."""

    def speed_cap(self, q: np.ndarray) -> float:
        """Largest tool speed allowed at ``q`` [m/s]; inf for none."""
        ...

    def tool_speed(self, q: np.ndarray, qd: np.ndarray) -> float:
        """Tool speed [m/s] at ``q`` moving with joint velocities ``qd`` [rad/s]."""
        ...


def unwrap_continuous(waypoints: np.ndarray, continuous: np.ndarray) -> np.ndarray:
    """Shift continuous joints by multiples of 2 pi so each step takes the short way round."""
    wp = np.array(waypoints, dtype=float)
    for i in range(1, wp.shape[0]):
        d = wp[i, continuous] - wp[i - 1, continuous]
        wp[i, continuous] = wp[i - 1, continuous] + np.angle(np.exp(1j * d))
    return wp


def _hold(q: np.ndarray) -> JointTrajectory:
    z = np.zeros((1, q.shape[0]))
    return JointTrajectory(np.zeros(1), q[None, :].copy(), z, z.copy())


def time_optimal(
    waypoints: np.ndarray,
    v_max: np.ndarray,
    a_max: np.ndarray,
    options: TrajectoryOptions | None = None,
    continuous: np.ndarray | None = None,
    speed_limit: ToolSpeedLimit | None = None,
) -> JointTrajectory:
    """Fastest trajectory through ``waypoints`` that starts and ends at rest.

    Parameters
    ----------
    waypoints
        Joint waypoints, shape (M, n) [rad]; consecutive duplicates are dropped.
    v_max
        Velocity limits, shape (n,) [rad/s].
    a_max
        Acceleration limits, shape (n,) [rad/s^2].
    options
        Defaults to `TrajectoryOptions()`.
    continuous
        Mask (n,) of continuous joints, unwrapped between consecutive waypoints so that e.g.
        3.1 -> -3.1 moves 0.08 rad, not 6.2 rad. Defaults to `GEN3_CONTINUOUS` when n = 7,
        else no joint.
    speed_limit
        Optional limit on the tool's speed along the path (the reduced speed near a person).
        TOPP-RA sees it as a path-dependent joint velocity limit: at path parameter s with
        tangent q'(s), the tool moves |J q'(s)| per unit of s-dot, so s-dot <= cap / |J q'|,
        which the per-joint bounds |q'_i| * cap / |J q'| express exactly.

    Returns
    -------
    JointTrajectory
        Sampled every ``sample_dt`` plus the final instant; duration 0 (one sample) when all
        waypoints coincide. The sampled velocities and accelerations are within the (scaled)
        limits: the constraints bind only at the TOPP-RA grid points, so the solution may
        overshoot slightly between them (~1e-4 relative); time is then stretched uniformly
        by the smallest factor that brings every sample back within limits.

    Raises
    ------
    PlanningError
        On NaN / inf input or when toppra finds no feasible parametrisation.
    ValueError
        On inconsistent shapes or non-positive limits / options.
    """
    opts = options or TrajectoryOptions()
    wp = np.array(waypoints, dtype=float)
    if wp.ndim == 1:
        wp = wp[None, :]
    if wp.ndim != 2 or wp.shape[0] == 0:
        raise ValueError(f"waypoints must have shape (M, n), got {np.shape(waypoints)}")
    n = wp.shape[1]
    v = np.asarray(v_max, dtype=float) * opts.velocity_scale
    a = np.asarray(a_max, dtype=float) * opts.acceleration_scale
    if v.shape != (n,) or a.shape != (n,):
        raise ValueError(f"v_max and a_max must have shape ({n},), got {v.shape}, {a.shape}")
    if not (np.all(np.isfinite(wp)) and np.all(np.isfinite(v)) and np.all(np.isfinite(a))):
        raise PlanningError("time_optimal: waypoints or limits contain NaN or inf")
    if np.any(v <= 0.0) or np.any(a <= 0.0):
        raise ValueError("velocity and acceleration limits (after scaling) must be positive")
    if opts.sample_dt <= 0.0:
        raise ValueError(f"sample_dt must be positive, got {opts.sample_dt}")
    if continuous is None:
        mask = GEN3_CONTINUOUS if n == 7 else np.zeros(n, dtype=bool)
    else:
        mask = np.asarray(continuous, dtype=bool)
    if mask.shape != (n,):
        raise ValueError(f"continuous must have shape ({n},), got {mask.shape}")

    wp = unwrap_continuous(wp, mask)
    keep = np.concatenate([[True], np.linalg.norm(np.diff(wp, axis=0), axis=1) > _SAME_POINT])
    wp = wp[keep]
    if wp.shape[0] == 1:
        return _hold(wp[0])

    chord = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(wp, axis=0), axis=1))])
    ss = chord / chord[-1]
    gridpoints = None if opts.grid_points is None else np.linspace(0.0, 1.0, opts.grid_points)
    try:
        path = toppra.SplineInterpolator(ss, wp)
        constraints = [
            toppra.constraint.JointVelocityConstraint(np.column_stack([-v, v])),
            toppra.constraint.JointAccelerationConstraint(np.column_stack([-a, a])),
        ]
        if speed_limit is not None:
            constraints.append(toppra.constraint.JointVelocityConstraintVarying(
                _tool_speed_bounds(path, v, speed_limit)))
        # ParametrizeConstAccel: the default spline parametrizer overshoots a_max by ~8 %.
        instance = toppra.algorithm.TOPPRA(
            constraints, path, gridpoints=gridpoints, parametrizer="ParametrizeConstAccel"
        )
        traj = instance.compute_trajectory(0.0, 0.0)
    except Exception as exc:  # toppra raises assorted errors from its solvers
        raise PlanningError(f"toppra failed on {wp.shape[0]} waypoints: {exc}") from exc
    if traj is None:
        raise PlanningError(f"toppra found no feasible parametrisation of {wp.shape[0]} waypoints")

    # Uniform time scaling t -> r t divides velocities by r and accelerations by r^2; it is
    # applied (and the result resampled on the sample_dt grid) until every sample is in limits.
    base = float(traj.duration)
    r = 1.0
    for _ in range(5):
        times = np.arange(0.0, base * r, opts.sample_dt)
        if base * r - times[-1] > 1e-9:
            times = np.append(times, base * r)
        s = np.minimum(times / r, base)
        q = np.asarray(traj(s), dtype=float)
        qd = np.asarray(traj(s, 1), dtype=float) / r
        qdd = np.asarray(traj(s, 2), dtype=float) / r**2
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(qd)) and np.all(np.isfinite(qdd))):
            raise PlanningError("toppra returned a trajectory with NaN samples")
        excess = max(float(np.max(np.abs(qd) / v)), float(np.sqrt(np.max(np.abs(qdd) / a))))
        if speed_limit is not None:
            excess = max(excess, _tool_speed_excess(q, qd, speed_limit))
        # a relative 1e-6 over is resampling noise, not a limit broken
        if excess <= 1.0 + 1e-6:
            break
        # a little beyond the bare ratio: resampling on the new grid can add a hair of excess
        r *= excess * (1.0 + 1e-4)
    else:
        raise PlanningError(f"time_optimal: samples exceed the limits by {excess:.6f}x")
    q[0], q[-1] = wp[0], wp[-1]
    qd[0], qd[-1] = 0.0, 0.0
    return JointTrajectory(times, q, qd, qdd)


def _caps_along(limit: ToolSpeedLimit, q: np.ndarray) -> np.ndarray:
    batch = getattr(limit, "speed_caps", None)
    return batch(q) if batch is not None else np.array([limit.speed_cap(qi) for qi in q])


def _tool_speed_bounds(path: toppra.SplineInterpolator, v: np.ndarray,
                       limit: ToolSpeedLimit):  # type: ignore[no-untyped-def]
    # the cap depends on where the arm is, not how fast it goes: tabulate it once on a fine
    # grid of s and take the lower of the two neighbours (the zone's edge may lie between)
    grid = np.linspace(0.0, 1.0, 401)
    caps = _caps_along(limit, np.asarray(path(grid), dtype=float))
    lower = np.minimum(caps[:-1], caps[1:])

    def bounds(s: float) -> np.ndarray:
        q = np.asarray(path(s), dtype=float)
        dq = np.asarray(path(s, 1), dtype=float)
        lim = v.copy()
        cap = lower[min(int(s * (len(grid) - 1)), len(lower) - 1)]
        if np.isfinite(cap):
            per_sdot = limit.tool_speed(q, dq)
            if per_sdot > 1e-12:
                lim = np.minimum(v, np.maximum(np.abs(dq) * (cap / per_sdot), 1e-12))
        return np.column_stack([-lim, lim])

    return bounds


def _tool_speed_excess(q: np.ndarray, qd: np.ndarray, limit: ToolSpeedLimit) -> float:
    """Largest tool speed over its cap among the samples, as a ratio (0 when none is capped)."""
    caps = _caps_along(limit, q)
    worst = 0.0
    # every third sample (12.5 ms at 240 Hz): the speed changes little in between, and the
    # plans keep a margin under the limit for the arm's tracking error
    capped = np.flatnonzero(np.isfinite(caps))
    for i in (*capped[::3], *capped[-1:]):
        worst = max(worst, limit.tool_speed(q[i], qd[i]) / caps[i])
    return worst


def cartesian_line(
    model: RobotModel,
    q_start: np.ndarray,
    T_world_start: np.ndarray,
    T_world_goal: np.ndarray,
    n_steps: int,
    frame: str = "tool_frame",
    max_joint_step: float = 0.25,
    ik_options: IKOptions | None = None,
) -> np.ndarray:
    """Joint waypoints that move ``frame`` along a straight line from start to goal pose.

    Position is interpolated linearly and rotation by slerp; each pose is solved by IK seeded
    with the previous solution (no random restarts, so the arm does not change branch).

    Parameters
    ----------
    model
        The robot.
    q_start
        Configuration at the start pose, shape (7,) [rad].
    T_world_start, T_world_goal
        Start and goal poses of ``frame`` in base_link, shape (4, 4) [m].
    n_steps
        Number of segments (>= 1).
    frame
        Frame moved along the line.
    max_joint_step
        Largest allowed change of any joint between consecutive waypoints [rad].
    ik_options
        IK options; defaults to no restarts and 0.5 mm / 5 mrad per step.

    Returns
    -------
    np.ndarray
        Shape (n_steps + 1, 7) [rad]; row 0 is ``q_start``. Continuous joints are unwrapped
        relative to the previous row, so rows are continuous (and may leave (-pi, pi]).

    Raises
    ------
    PlanningError
        If ``q_start`` is not at ``T_world_start`` (1 mm / 0.01 rad), an IK step fails, or
        consecutive waypoints differ by more than ``max_joint_step`` on any joint.
    ValueError
        On malformed poses, ``q_start`` or ``n_steps``.
    """
    T0 = validate_pose(T_world_start, "T_world_start")
    T1 = validate_pose(T_world_goal, "T_world_goal")
    q0 = np.asarray(q_start, dtype=float)
    if q0.shape != (7,) or not np.all(np.isfinite(q0)):
        raise ValueError(f"q_start must be 7 finite joint angles, got {q_start!r}")
    if n_steps < 1:
        raise ValueError(f"n_steps must be >= 1, got {n_steps}")
    # 0.5 mm per step is precise enough for a path, and spares near-singular steps that
    # converge slowly from failing at 0.1 mm
    opts = ik_options or IKOptions(restarts=0, tol_position=5e-4, tol_rotation=5e-3)

    T_actual = model.fk(q0, frame)
    dp = np.linalg.norm(T_actual[:3, 3] - T0[:3, 3])
    dr = np.linalg.norm(Rotation.from_matrix(T_actual[:3, :3].T @ T0[:3, :3]).as_rotvec())
    if dp > 1e-3 or dr > 1e-2:
        raise PlanningError(
            f"cartesian_line: q_start puts {frame!r} {dp:.2e} m / {dr:.2e} rad from T_world_start"
        )

    s = np.linspace(0.0, 1.0, n_steps + 1)
    slerp = Slerp([0.0, 1.0], Rotation.from_matrix(np.stack([T0[:3, :3], T1[:3, :3]])))
    rotations = slerp(s).as_matrix()
    positions = (1.0 - s)[:, None] * T0[:3, 3] + s[:, None] * T1[:3, 3]

    path = np.empty((n_steps + 1, 7))
    path[0] = q0
    for i in range(1, n_steps + 1):
        T = np.eye(4)
        T[:3, :3] = rotations[i]
        T[:3, 3] = positions[i]
        result = solve_ik(model, T, q_seed=path[i - 1], frame=frame, options=opts)
        if not result.success:
            raise PlanningError(
                f"cartesian_line: IK failed at step {i}/{n_steps} (s = {s[i]:.3f}) for "
                f"{frame!r}: residual {result.position_error:.2e} m, "
                f"{result.rotation_error:.2e} rad"
            )
        q = result.q.copy()
        d = q - path[i - 1]
        d[model.continuous] = np.angle(np.exp(1j * d[model.continuous]))
        jump = np.abs(d)
        if np.max(jump) > max_joint_step:
            j = int(np.argmax(jump))
            raise PlanningError(
                f"cartesian_line: joint_{j + 1} jumps {jump[j]:.3f} rad at step {i}/{n_steps} "
                f"(limit {max_joint_step} rad); the line crosses a singularity or a joint limit"
            )
        path[i] = path[i - 1] + d
    return path
