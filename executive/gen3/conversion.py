"""Pure conversions between the project's units and what Kortex sends and reports.

Everything here is plain numpy, testable without ``kortex_api``:

- `trajectory_to_precomputed`: a `JointTrajectory` (rad, s, any sampling) to the 1 ms elements
  of a ``PreComputedJointTrajectory`` (deg, deg/s, deg/s^2), checked against the joint limits
  and Kinova's documented limits before anything is sent;
- `degrees_to_radians_measured`: actuator positions as the arm reports them ([0, 360) deg) to
  the model's radians, continuous joints unwrapped near a reference;
- gripper opening (m) to and from Kortex's relative position (0 open .. 1 closed);
- the tool wrench to world axes, and the joint speed command of the streaming loop;
- `remaining_path`: the waypoints left of a trajectory stopped part way (for `resume`).

One module over 500 lines: plain, tested conversions between our units and frames and
Kortex's (degrees, 0..360 wrapping, 1 ms trajectory elements, gripper 0..1, wrench axes), kept
together so that every unit change of the Gen3 seam is in one file.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from executive.platform import PlatformError
from motion.robot import RobotModel, wrap_angle
from motion.trajectory import GEN3_CONTINUOUS, JointTrajectory
from perception.types import FloatArray

KINOVA_TRAJECTORY_PERIOD = 0.001
"""The only element spacing PlayPreComputedJointTrajectory accepts, s (Kinova's docs)."""
KINOVA_MAX_TRAJECTORY_DURATION = 30.0
"""Longest precomputed trajectory the arm plays, s."""
KINOVA_MAX_TRAJECTORY_ELEMENTS = 30000
"""Most elements in one precomputed trajectory (30 s at 1 ms)."""
GRIPPER_STROKE = 0.085
"""Robotiq 2F-85 opening between the pads when fully open, m."""
START_TOLERANCE = 0.05
"""Largest distance of a trajectory's first point from the measured configuration, rad."""
REST_SPEED = 1e-3
"""A trajectory must start and end slower than this on every joint, rad/s."""

_REL = 1e-6  # relative slack on every limit: samples sit exactly on them
_ABS = 1e-9
_LEAD_MIN = 0.02  # s: shortest lead-in from the measured point to the planned start ...
_LEAD_SHARE = 0.1  # ... which uses at most this fraction of the speed and acceleration limits
_MINJERK_V = 1.875  # peak slope of the min-jerk blend 10 x^3 - 15 x^4 + 6 x^5 on [0, 1]
_MINJERK_A = 10.0 / np.sqrt(3.0)  # and its peak curvature


class ConversionError(PlatformError):
    """A value cannot be sent to (or read from) the arm; the message names what and where."""


@dataclass(frozen=True)
class JointLimits:
    """Limits checked before a trajectory is sent.

    Attributes
    ----------
    lower, upper
        Position limits, shape (7,) [rad]; -inf / inf for continuous joints.
    velocity
        Speed limits, shape (7,) [rad/s].
    acceleration
        Acceleration limits, shape (7,) [rad/s^2].
    continuous
        Mask of the continuous joints, shape (7,).
    """

    lower: FloatArray
    upper: FloatArray
    velocity: FloatArray
    acceleration: FloatArray
    continuous: NDArray[np.bool_]

    @classmethod
    def from_robot(cls, robot: RobotModel) -> JointLimits:
        """The planning model's limits (Kinova's conservative 50 deg/s on every joint)."""
        return cls(np.asarray(robot.q_lower, float), np.asarray(robot.q_upper, float),
                   np.asarray(robot.v_max, float), np.asarray(robot.a_max, float),
                   np.asarray(robot.continuous, bool))


@dataclass(frozen=True)
class PrecomputedTrajectory:
    """The elements of a ``PreComputedJointTrajectory``, one row per 1 ms.

    Attributes
    ----------
    times
        ``time_from_start`` of each element, shape (N,) [s]; 0, period, 2 period, ...
    angles
        ``joint_angles``, shape (N, 7) [deg].
    speeds
        ``joint_speeds``, shape (N, 7) [deg/s].
    accelerations
        ``joint_accelerations``, shape (N, 7) [deg/s^2].
    time_scale
        The speed scale applied: element time = lead_in + trajectory time / time_scale.
    lead_in
        Duration of the elements prepended to move from the measured configuration to the
        trajectory's first point, at rest at both ends [s] (0 when they coincide).
    """

    times: FloatArray
    angles: FloatArray
    speeds: FloatArray
    accelerations: FloatArray
    time_scale: float
    lead_in: float

    @property
    def duration(self) -> float:
        """Time of the last element [s]."""
        return float(self.times[-1])

    def __len__(self) -> int:
        return int(self.times.shape[0])


def _joint(i: int) -> str:
    return f"joint_{i + 1}"


def joint_error(q: FloatArray, q_ref: FloatArray,
                continuous: NDArray[np.bool_] = GEN3_CONTINUOUS) -> FloatArray:
    """``q - q_ref`` [rad], continuous joints taken the short way round (in (-pi, pi])."""
    d = np.asarray(q, float) - np.asarray(q_ref, float)
    d = d.copy()
    d[continuous] = wrap_angle(d[continuous])
    return d


def _first_nonfinite(name: str, times: FloatArray, arr: FloatArray) -> None:
    bad = ~np.isfinite(arr)
    if bad.any():
        k = int(np.argwhere(bad)[0][0])
        raise ConversionError(f"trajectory point {k} (t = {times[k]:.3f} s) has a non-finite "
                              f"{name}")


def _check_limits(what: str, times: FloatArray, q: FloatArray, qd: FloatArray,
                  qdd: FloatArray, limits: JointLimits) -> None:
    """Refuse the first sample beyond a position, speed or acceleration limit."""
    checks = (
        ("position", q, limits.lower - _ABS, limits.upper + _ABS, "rad"),
        ("speed", np.abs(qd), None, limits.velocity * (1 + _REL) + _ABS, "rad/s"),
        ("acceleration", np.abs(qdd), None, limits.acceleration * (1 + _REL) + _ABS,
         "rad/s^2"),
    )
    for name, value, lo, hi, unit in checks:
        over = value > hi
        if lo is not None:
            over |= value < lo
        if over.any():
            k, j = (int(x) for x in np.argwhere(over)[0])
            if lo is None:
                bound = f"beyond {hi[j]:.4f} {unit}"
            else:
                bound = f"outside [{limits.lower[j]:.4f}, {limits.upper[j]:.4f}] {unit}"
            raise ConversionError(
                f"{what} {k} (t = {times[k]:.3f} s): {_joint(j)} {name} "
                f"{value[k, j]:.4f} {unit} {bound}")


def _hermite(ts: FloatArray, P: FloatArray, V: FloatArray, A: FloatArray,  # noqa: N803
             t: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Positions and speeds of the cubic Hermite spline through (ts, P, V), accelerations
    interpolated linearly, at times ``t`` (within [ts[0], ts[-1]])."""
    if ts.shape[0] == 1:
        n = t.shape[0]
        return np.repeat(P, n, 0), np.repeat(V, n, 0), np.repeat(A, n, 0)
    i = np.clip(np.searchsorted(ts, t, side="right") - 1, 0, ts.shape[0] - 2)
    h = ts[i + 1] - ts[i]
    safe = np.where(h > 0.0, h, 1.0)
    u = np.where(h > 0.0, (t - ts[i]) / safe, 0.0)[:, None]
    hh = h[:, None]
    p0, p1, v0, v1 = P[i], P[i + 1], V[i], V[i + 1]
    u2, u3 = u * u, u * u * u
    q = ((2 * u3 - 3 * u2 + 1) * p0 + (u3 - 2 * u2 + u) * hh * v0
         + (-2 * u3 + 3 * u2) * p1 + (u3 - u2) * hh * v1)
    dq = ((6 * u2 - 6 * u) * p0 + (3 * u2 - 4 * u + 1) * hh * v0
          + (-6 * u2 + 6 * u) * p1 + (3 * u2 - 2 * u) * hh * v1) / safe[:, None]
    qd = np.where(hh > 0.0, dq, v0)
    qdd = (1.0 - u) * A[i] + u * A[i + 1]
    return q, qd, qdd


def _shift_turns(q: FloatArray, q_ref: FloatArray, continuous: NDArray[np.bool_]) -> FloatArray:
    """``q`` with each continuous joint's column shifted by whole turns so that its first
    value is the nearest equivalent of ``q_ref``."""
    out = np.array(q, dtype=float)
    turns = np.round((q_ref - out[0]) / (2 * np.pi))
    out[:, continuous] += 2 * np.pi * turns[continuous]
    return out


def trajectory_to_precomputed(
    trajectory: JointTrajectory,
    q_measured: FloatArray,
    limits: JointLimits,
    *,
    period: float = KINOVA_TRAJECTORY_PERIOD,
    speed_scale: float = 1.0,
    angle_convention: Literal["signed", "unsigned"] = "signed",
    start_tolerance: float = START_TOLERANCE,
    max_duration: float = KINOVA_MAX_TRAJECTORY_DURATION,
    max_elements: int = KINOVA_MAX_TRAJECTORY_ELEMENTS,
) -> PrecomputedTrajectory:
    """Elements of a ``PreComputedJointTrajectory`` that play ``trajectory``.

    Parameters
    ----------
    trajectory
        Joint trajectory [rad, rad/s, rad/s^2, s], starting and ending at rest.
    q_measured
        The arm's measured configuration, shape (7,) [rad], continuous joints unwrapped as
        the platform reports them.
    limits
        Position, speed and acceleration limits, checked on the input samples and on every
        element.
    period
        Element spacing [s]; the arm accepts 0.001 only.
    speed_scale
        In (0, 1]: the trajectory is played slower, element time = trajectory time /
        speed_scale (speeds scale by speed_scale, accelerations by its square).
    angle_convention
        Range of the first element of each continuous joint: "signed" (-180, 180] deg,
        "unsigned" [0, 360) deg. The whole joint column is shifted by the same whole turns,
        so later elements stay continuous (and may leave that range). Bounded joints are
        sent as they are (within their limits, inside (-180, 180)).
    start_tolerance
        Largest distance of the first point from ``q_measured`` [rad] (continuous joints
        modulo a turn).
    max_duration, max_elements
        Kinova's limits on one trajectory.

    Returns
    -------
    PrecomputedTrajectory
        Elements every ``period``, strictly increasing in time, held at the final point up to
        the next multiple of ``period``. The first element is exactly ``q_measured``: when
        the planned start differs from it (within ``start_tolerance``), a min-jerk lead-in
        from rest to rest, using at most 10 % of the speed and acceleration limits (and at
        least 0.02 s), is prepended (`PrecomputedTrajectory.lead_in`).

    Raises
    ------
    ConversionError
        Before anything could be sent, naming the point and joint: wrong shapes, non-finite
        values, a first point too far from the measured configuration, a trajectory that does
        not start or end at rest, a sample or element beyond a limit, or one longer than
        Kinova allows.
    """
    if not (np.isfinite(speed_scale) and 0.0 < speed_scale <= 1.0):
        raise ConversionError(f"speed_scale must be in (0, 1], got {speed_scale}")
    if not (np.isfinite(period) and period > 0.0):
        raise ConversionError(f"the element period must be positive, got {period} s")
    n = limits.lower.shape[0]
    ts = np.asarray(trajectory.times, float)
    P = np.asarray(trajectory.positions, float)  # noqa: N806
    V = np.asarray(trajectory.velocities, float)  # noqa: N806
    A = np.asarray(trajectory.accelerations, float)  # noqa: N806
    for name, arr in (("positions", P), ("velocities", V), ("accelerations", A)):
        if arr.ndim != 2 or arr.shape != (ts.shape[0], n):
            raise ConversionError(f"trajectory {name} must have shape ({ts.shape[0]}, {n}), "
                                  f"got {arr.shape}")
    q_meas = np.asarray(q_measured, float)
    if q_meas.shape != (n,) or not np.all(np.isfinite(q_meas)):
        raise ConversionError(f"the measured configuration must be {n} finite angles, got "
                              f"{q_meas!r}")
    if not np.all(np.isfinite(ts)):
        raise ConversionError("trajectory times hold NaN or infinite values")
    ts = ts - ts[0]
    for name, arr in (("position", P), ("velocity", V), ("acceleration", A)):
        _first_nonfinite(name, ts, arr)

    P = _shift_turns(P, q_meas, limits.continuous)  # noqa: N806
    err = np.abs(joint_error(P[0], q_meas, limits.continuous))
    if err.max() > start_tolerance:
        j = int(err.argmax())
        raise ConversionError(
            f"trajectory point 0 is {err[j]:.3f} rad from the measured configuration at "
            f"{_joint(j)} (at most {start_tolerance} rad)")
    for k, what in ((0, "starts"), (-1, "ends")):
        fast = np.abs(V[k])
        if fast.max() > REST_SPEED:
            j = int(fast.argmax())
            raise ConversionError(
                f"trajectory {what} moving ({_joint(j)} at {V[k, j]:.4f} rad/s): the arm "
                f"plays trajectories from rest to rest")
    _check_limits("trajectory point", ts, P, V, A, limits)

    delta = P[0] - q_meas  # what the lead-in covers
    lead_n = 0
    if np.any(delta != 0.0):
        gap = np.abs(delta)
        lead = max(_LEAD_MIN,
                   float(np.max(_MINJERK_V * gap / (_LEAD_SHARE * limits.velocity))),
                   float(np.sqrt(np.max(_MINJERK_A * gap
                                        / (_LEAD_SHARE * limits.acceleration)))))
        lead_n = int(np.ceil(lead / period - 1e-9))
    duration = lead_n * period + float(ts[-1]) / speed_scale
    if duration > max_duration:
        raise ConversionError(
            f"trajectory lasts {duration:.2f} s at speed_scale {speed_scale} (planned "
            f"{ts[-1]:.2f} s); the arm plays at most {max_duration:.0f} s in one trajectory")
    count = lead_n + int(np.ceil(float(ts[-1]) / speed_scale / period - 1e-9)) + 1
    if count > max_elements:
        raise ConversionError(
            f"trajectory needs {count} elements at {period * 1000:.1f} ms (duration "
            f"{duration:.2f} s); the arm takes at most {max_elements}")

    t_own: FloatArray = np.arange(count - lead_n, dtype=float) * period
    t_plan = np.minimum(t_own * speed_scale, ts[-1])
    q, qd, qdd = _hermite(ts, P, V, A, t_plan)
    held = t_plan >= ts[-1]  # at (or held after) the final point: at rest there
    q[held], qd[held], qdd[held] = P[-1], 0.0, 0.0
    qd *= speed_scale
    qdd *= speed_scale**2
    if lead_n:
        # min-jerk from the measured point to the planned start, at rest at both ends
        tl = lead_n * period
        x = (np.arange(lead_n, dtype=float) / lead_n)[:, None]
        lq = q_meas + delta * (10 * x**3 - 15 * x**4 + 6 * x**5)
        lqd = delta * (30 * x**2 - 60 * x**3 + 30 * x**4) / tl
        lqdd = delta * (60 * x - 180 * x**2 + 120 * x**3) / tl**2
        q, qd, qdd = np.vstack([lq, q]), np.vstack([lqd, qd]), np.vstack([lqdd, qdd])
    times: FloatArray = np.arange(count, dtype=float) * period
    _check_limits("element", times, q, qd, qdd, limits)

    deg = np.rad2deg(q)
    first = deg[0, limits.continuous]
    if angle_convention == "signed":
        turns = np.ceil((first - 180.0) / 360.0)
    elif angle_convention == "unsigned":
        turns = np.floor(first / 360.0)
    else:
        raise ConversionError(f"unknown angle convention {angle_convention!r}")
    deg[:, limits.continuous] -= 360.0 * turns
    return PrecomputedTrajectory(times, deg, np.rad2deg(qd), np.rad2deg(qdd), speed_scale,
                                 lead_n * period)


def degrees_to_radians_measured(
    degrees: FloatArray,
    reference: FloatArray | None = None,
    continuous: NDArray[np.bool_] = GEN3_CONTINUOUS,
) -> FloatArray:
    """Actuator positions as reported ([0, 360) deg, or any equivalent) to model radians.

    Parameters
    ----------
    degrees
        Measured actuator positions, shape (n,) [deg].
    reference
        Angles the result should be near, shape (n,) [rad] (the last measurement or the
        command); None: no history yet.
    continuous
        Mask of the continuous joints.

    Returns
    -------
    np.ndarray
        Shape (n,) [rad]: bounded joints in (-pi, pi]; continuous joints the equivalent
        nearest ``reference`` (in (-pi, pi] without one), so they stay continuous across
        the arm's 360 -> 0 wrap.

    Raises
    ------
    ConversionError
        On non-finite readings or inconsistent shapes.
    """
    d = np.asarray(degrees, float)
    mask = np.asarray(continuous, bool)
    if d.ndim != 1 or d.shape != mask.shape:
        raise ConversionError(f"expected {mask.shape[0]} actuator positions, got shape "
                              f"{d.shape}")
    if not np.all(np.isfinite(d)):
        raise ConversionError(f"the arm reported non-finite joint angles {d.tolist()} deg")
    q = wrap_angle(np.deg2rad(d))
    if reference is not None:
        ref = np.asarray(reference, float)
        if ref.shape != d.shape or not np.all(np.isfinite(ref)):
            raise ConversionError(f"the unwrapping reference must be {d.shape[0]} finite "
                                  f"angles, got {ref!r}")
        q[mask] = ref[mask] + wrap_angle(q[mask] - ref[mask])
    return q


def gripper_width_to_position(width: float) -> float:
    """Opening between the pads [m] to Kortex's relative finger position (0 open, 1 closed).

    Raises
    ------
    ConversionError
        Outside [0, `GRIPPER_STROKE`] or non-finite.
    """
    w = float(width)
    if not np.isfinite(w) or w < -_ABS or w > GRIPPER_STROKE + _ABS:
        raise ConversionError(f"gripper width {width} m outside [0, {GRIPPER_STROKE}] m")
    return float(np.clip(1.0 - w / GRIPPER_STROKE, 0.0, 1.0))


def gripper_position_to_width(position: float) -> float:
    """Kortex's relative finger position (0 open, 1 closed) to the opening [m].

    Readings slightly outside [0, 1] are clipped (the gripper's own calibration).

    Raises
    ------
    ConversionError
        On a non-finite reading.
    """
    p = float(position)
    if not np.isfinite(p):
        raise ConversionError(f"the gripper reported a non-finite position {position}")
    return float(GRIPPER_STROKE * (1.0 - np.clip(p, 0.0, 1.0)))


def gripper_percent_to_width(percent: float) -> float:
    """The cyclic feedback's finger position (0 open .. 100 % closed) to the opening [m]."""
    return gripper_position_to_width(float(percent) / 100.0)


def tool_wrench_to_world(force: FloatArray, torque: FloatArray, q: FloatArray,
                         robot: RobotModel, frame: str = "tool_frame"
                         ) -> tuple[FloatArray, FloatArray]:
    """Rotate a wrench given in the axes of ``frame`` into world (base_link) axes.

    Parameters
    ----------
    force, torque
        Shape (3,) [N], [N m], in the axes of ``frame``.
    q
        Configuration the wrench was measured at, shape (7,) [rad].
    robot, frame
        The model and the frame whose axes the wrench is given in.

    Returns
    -------
    (force, torque) in world axes, about the same point.
    """
    R = robot.fk(q, frame)[:3, :3]  # noqa: N806
    return R @ np.asarray(force, float), R @ np.asarray(torque, float)


def joint_speed_command(
    q_ref: FloatArray,
    qd_ref: FloatArray,
    q_measured: FloatArray,
    *,
    speed_scale: float,
    gain: float,
    v_max: FloatArray,
    continuous: NDArray[np.bool_] = GEN3_CONTINUOUS,
) -> FloatArray:
    """Joint speeds [deg/s] for one streaming period of ``SendJointSpeedsCommand``.

    The reference runs at ``speed_scale`` of its own time, so its speed is scaled by it; the
    position error (continuous joints the short way) is fed back with ``gain`` [1/s]; each
    joint is clipped to ``v_max`` [rad/s].

    Raises
    ------
    ConversionError
        On non-finite inputs.
    """
    e = joint_error(q_ref, q_measured, continuous)
    qd = speed_scale * np.asarray(qd_ref, float) + gain * e
    if not np.all(np.isfinite(qd)):
        raise ConversionError(f"non-finite joint speed command {qd.tolist()} rad/s")
    return np.rad2deg(np.clip(qd, -v_max, v_max))


def remaining_path(trajectory: JointTrajectory, tau: float, q_now: FloatArray,
                   spacing: float = 0.05,
                   continuous: NDArray[np.bool_] = GEN3_CONTINUOUS) -> FloatArray:
    """Waypoints from ``q_now`` along what is left of ``trajectory`` after time ``tau``.

    The arm brakes past (or short of) the point it was at when stopped: the sample nearest
    ``q_now`` within 1 s around ``tau`` is taken as where it is, and the samples after it
    (``spacing`` [s] apart, the final one always) follow ``q_now``.

    Returns
    -------
    np.ndarray
        Shape (M, 7) [rad], row 0 is ``q_now``; one row when nothing is left.
    """
    ts = np.asarray(trajectory.times, float) - float(trajectory.times[0])
    P = np.asarray(trajectory.positions, float)  # noqa: N806
    near = np.flatnonzero((ts >= tau - 1.0) & (ts <= tau + 1.0))
    if near.size == 0:
        near = np.array([int(np.argmin(np.abs(ts - tau)))])
    dist = [np.abs(joint_error(P[k], q_now, continuous)).max() for k in near]
    k0 = int(near[int(np.argmin(dist))])
    rows = [np.asarray(q_now, float)]
    last_t = ts[k0]
    for k in range(k0 + 1, ts.shape[0]):
        if ts[k] - last_t >= spacing or k == ts.shape[0] - 1:
            rows.append(P[k])
            last_t = ts[k]
    out = np.array(rows)
    # the remaining samples follow the stopped arm's turn of each continuous joint
    if out.shape[0] > 1:
        out[1:] = _shift_turns(out[1:], out[0], continuous)
    if out.shape[0] == 2 and np.abs(joint_error(out[1], out[0], continuous)).max() < 1e-6:
        return out[:1]
    return out


__all__ = [
    "GRIPPER_STROKE",
    "KINOVA_MAX_TRAJECTORY_DURATION",
    "KINOVA_MAX_TRAJECTORY_ELEMENTS",
    "KINOVA_TRAJECTORY_PERIOD",
    "REST_SPEED",
    "START_TOLERANCE",
    "ConversionError",
    "JointLimits",
    "PrecomputedTrajectory",
    "degrees_to_radians_measured",
    "gripper_percent_to_width",
    "gripper_position_to_width",
    "gripper_width_to_position",
    "joint_error",
    "joint_speed_command",
    "remaining_path",
    "tool_wrench_to_world",
]
