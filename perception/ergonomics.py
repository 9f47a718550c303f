"""Ergonomic handover position: the least-effort hand point of a planar two-link arm model.

Follows the handover-position step of Liu et al., "Leveraging Semantic and Geometric Information
for Zero-Shot Robot-to-Human Handover" (Sec. III, Handover Execution Module). All points are in
the world frame (z up), lengths in m, masses in kg, torques in N m, angles in rad unless a name
says ``_deg``.

The person's right arm is a 2-DoF planar chain in the *task plane*: the vertical plane through the
shoulder S and the robot's base point. With u the unit horizontal axis from the shoulder towards
the base and up = (0, 0, 1),

    elbow = S + l_u (sin t1 u - cos t1 up)
    hand  = elbow + l_f (sin(t1 + t2) u - cos(t1 + t2) up)

t1 (shoulder) is 0 with the arm hanging down and grows raising it forward towards the robot; t2
(elbow flexion) is 0 straight and grows bending the forearm further forward/up. The paper puts
both rotation axes pointing to the person's right, i.e. the plane is the arm's sagittal plane;
this parameterisation is the same model.

The cost of a posture is

    C_total = sum_j tau_j^2 / C_torque,max + sum_j (theta_mid,j - theta_j)^2 / C_disp,max

with tau_j the static gravity torques at shoulder and elbow and theta_mid,j the middle of joint
j's range. The paper does not state C_torque,max and C_disp,max; here each is the maximum of its
sum over the searched grid, so both terms lie in [0, 1] and C_total in [0, 2].

Segment masses default to the paper's 2.6 kg (upper arm) and 1.8 kg (forearm); the centres of mass
lie at 0.436 (upper arm) and 0.430 (forearm) of the segment length from the proximal joint, after
D. A. Winter, Biomechanics and Motor Control of Human Movement, Table 4.1 (Dempster's data).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from scipy.spatial import cKDTree

from perception.exceptions import NoFeasibleHandoverError
from perception.types import FloatArray, HumanKeypoints

_UP = np.array([0.0, 0.0, 1.0])
_MIN_BASE_OFFSET = 0.01  # m: closer than this the task plane's direction is undefined
_MIN_SEGMENT = 0.05  # m: shorter tracked segments are keypoint failures, not arms


@dataclass(frozen=True)
class ArmModelOptions:
    """Parameters of the planar arm model and of the posture grid.

    Attributes
    ----------
    upper_arm_mass, forearm_mass : float
        Segment masses, kg.
    upper_arm_com, forearm_com : float
        Centre of mass as a fraction of the segment length from the proximal joint (Winter,
        Table 4.1: 0.436 and 0.430).
    theta1_range_deg, theta2_range_deg : (float, float)
        Joint ranges of shoulder and elbow, degrees (paper: [-45, 180] x [-15, 140]).
    step_deg : float
        Grid step of both joints, degrees (paper: 1).
    gravity : float
        Gravitational acceleration, m/s^2.
    """

    upper_arm_mass: float = 2.6
    forearm_mass: float = 1.8
    upper_arm_com: float = 0.436
    forearm_com: float = 0.430
    theta1_range_deg: tuple[float, float] = (-45.0, 180.0)
    theta2_range_deg: tuple[float, float] = (-15.0, 140.0)
    step_deg: float = 1.0
    gravity: float = 9.81

    def __post_init__(self) -> None:
        for name in ("upper_arm_mass", "forearm_mass", "gravity", "step_deg"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be finite and positive, got {value!r}")
        for name in ("upper_arm_com", "forearm_com"):
            value = getattr(self, name)
            if not (0.0 <= value <= 1.0):
                raise ValueError(f"{name} must be a fraction in [0, 1], got {value!r}")
        for name in ("theta1_range_deg", "theta2_range_deg"):
            lo, hi = getattr(self, name)
            if not (np.isfinite(lo) and np.isfinite(hi) and lo < hi):
                raise ValueError(f"{name} must be finite (low, high), low < high, got {(lo, hi)}")


@dataclass
class PostureGrid:
    """Every grid posture of the arm with its cost and forward kinematics.

    Attributes
    ----------
    theta1, theta2 : (K,) arrays
        Shoulder and elbow angles, rad.
    torque_cost, displacement_cost : (K,) arrays
        The two normalised cost terms, each in [0, 1].
    cost : (K,) array
        C_total = torque_cost + displacement_cost, in [0, 2].
    hand_points, elbow_points : (K, 3) arrays
        Wrist (hand) and elbow positions, world frame, m.
    u : (3,) array
        Unit horizontal axis of the task plane, from the shoulder towards the robot base.
    """

    theta1: FloatArray
    theta2: FloatArray
    torque_cost: FloatArray
    displacement_cost: FloatArray
    cost: FloatArray
    hand_points: FloatArray
    elbow_points: FloatArray
    u: FloatArray


def _as_point(name: str, value: ArrayLike) -> FloatArray:
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape != (3,):
        raise ValueError(f"{name} must have shape (3,), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains NaN or infinite values")
    return arr


def task_plane(shoulder: ArrayLike, robot_base: ArrayLike) -> FloatArray:
    """Horizontal axis of the task plane.

    Parameters
    ----------
    shoulder, robot_base : (3,) arrays
        World frame, m.

    Returns
    -------
    (3,) array
        Unit vector, horizontal (z = 0), from the shoulder towards the robot base. The plane is
        spanned by it and (0, 0, 1) through the shoulder.

    Raises
    ------
    ValueError
        When the base lies horizontally within 1 cm of the shoulder (the plane is undefined).
    """
    s = _as_point("shoulder", shoulder)
    b = _as_point("robot_base", robot_base)
    d = b - s
    d[2] = 0.0
    norm = float(np.linalg.norm(d))
    if norm < _MIN_BASE_OFFSET:
        raise ValueError(
            f"robot_base is {norm:.4f} m horizontally from the shoulder (< {_MIN_BASE_OFFSET} m): "
            "the task plane is undefined"
        )
    return d / norm


def _grid_axis(lo_deg: float, hi_deg: float, step_deg: float) -> FloatArray:
    """lo, lo + step, ... up to hi inclusive (when hi falls on the grid), degrees."""
    count = int(np.floor((hi_deg - lo_deg) / step_deg + 1e-9)) + 1
    return lo_deg + step_deg * np.arange(count, dtype=np.float64)


def _normalised(values: FloatArray) -> FloatArray:
    peak = float(values.max())
    return values / peak if peak > 0.0 else np.zeros_like(values)


def evaluate_postures(
    keypoints: HumanKeypoints, robot_base: ArrayLike, options: ArmModelOptions | None = None
) -> PostureGrid:
    """Cost and forward kinematics of every posture on the joint grid.

    Parameters
    ----------
    keypoints : HumanKeypoints
        Tracked right shoulder, elbow and wrist, world frame, m; they fix S, l_u and l_f.
    robot_base : (3,) array
        The robot's base point, world frame, m; with the shoulder it fixes the task plane.
    options : ArmModelOptions, optional
        Masses, centres of mass, joint ranges and grid step; the paper's values by default.

    Returns
    -------
    PostureGrid
        K = n1 * n2 postures (226 * 156 with the defaults), theta1-major.

    Raises
    ------
    ValueError
        On non-finite keypoints, segments of 5 cm or less, or a base within 1 cm (horizontally)
        of the shoulder.
    """
    opts = options if options is not None else ArmModelOptions()
    shoulder = _as_point("keypoints.shoulder", keypoints.shoulder)
    elbow = _as_point("keypoints.elbow", keypoints.elbow)
    wrist = _as_point("keypoints.wrist", keypoints.wrist)
    l_u = float(np.linalg.norm(elbow - shoulder))
    l_f = float(np.linalg.norm(wrist - elbow))
    if l_u <= _MIN_SEGMENT:
        raise ValueError(f"upper arm (shoulder to elbow) is {l_u:.3f} m, <= {_MIN_SEGMENT} m")
    if l_f <= _MIN_SEGMENT:
        raise ValueError(f"forearm (elbow to wrist) is {l_f:.3f} m, <= {_MIN_SEGMENT} m")
    u = task_plane(shoulder, robot_base)

    t1_deg = _grid_axis(*opts.theta1_range_deg, opts.step_deg)
    t2_deg = _grid_axis(*opts.theta2_range_deg, opts.step_deg)
    t1_grid, t2_grid = np.meshgrid(np.radians(t1_deg), np.radians(t2_deg), indexing="ij")
    t1 = t1_grid.ravel()
    t2 = t2_grid.ravel()
    s1, c1 = np.sin(t1), np.cos(t1)
    s12, c12 = np.sin(t1 + t2), np.cos(t1 + t2)

    # Statics: weight -m g up at offset x u + y up from a joint has moment -m g x about
    # n = u x up, the axis both angles grow about, so the holding torque is +m g x.
    g = opts.gravity
    m_u, m_f = opts.upper_arm_mass, opts.forearm_mass
    r_u, r_f = opts.upper_arm_com, opts.forearm_com
    tau2 = g * m_f * r_f * l_f * s12
    tau1 = g * m_u * r_u * l_u * s1 + g * m_f * (l_u * s1 + r_f * l_f * s12)
    torque_sq = tau1**2 + tau2**2  # (N m)^2

    mid1 = np.radians(0.5 * sum(opts.theta1_range_deg))
    mid2 = np.radians(0.5 * sum(opts.theta2_range_deg))
    disp_sq = (mid1 - t1) ** 2 + (mid2 - t2) ** 2  # rad^2

    torque_cost = _normalised(torque_sq)
    displacement_cost = _normalised(disp_sq)

    elbow_pts = shoulder + l_u * (s1[:, None] * u - c1[:, None] * _UP)
    hand_pts = elbow_pts + l_f * (s12[:, None] * u - c12[:, None] * _UP)
    return PostureGrid(
        theta1=t1,
        theta2=t2,
        torque_cost=torque_cost,
        displacement_cost=displacement_cost,
        cost=torque_cost + displacement_cost,
        hand_points=hand_pts,
        elbow_points=elbow_pts,
        u=u,
    )


def unconstrained_optimum(grid: PostureGrid) -> int:
    """Index of the cheapest posture, ignoring what the robot can serve."""
    return int(np.argmin(grid.cost))


def best_feasible_posture(
    grid: PostureGrid,
    is_feasible: Callable[[np.ndarray], bool],
    max_checks: int = 400,
    min_separation: float = 0.01,
) -> int:
    """Index of the cheapest posture whose hand point passes the caller's feasibility test.

    Postures are tried in increasing cost (ties: grid order). A hand point within
    ``min_separation`` of one already rejected is skipped without calling ``is_feasible``, so the
    budget goes to distinct places rather than to near-duplicates of a failed one.

    Parameters
    ----------
    grid : PostureGrid
        From :func:`evaluate_postures`.
    is_feasible : callable
        Receives a (3,) hand point (world frame, m; a copy) and says whether the robot can serve
        it, e.g. reachable with the object held and clear of the table and the person.
    max_checks : int
        Most calls to ``is_feasible``.
    min_separation : float
        Skip radius around rejected hand points, m (0 disables skipping).

    Returns
    -------
    int
        Index into the grid arrays.

    Raises
    ------
    NoFeasibleHandoverError
        When no posture passed within the budget (the message says how many were checked).
    """
    if max_checks < 1:
        raise ValueError(f"max_checks must be at least 1, got {max_checks!r}")
    if not (np.isfinite(min_separation) and min_separation >= 0.0):
        raise ValueError(f"min_separation must be finite and >= 0 m, got {min_separation!r}")
    hands = grid.hand_points
    order = np.argsort(grid.cost, kind="stable")
    tree = cKDTree(hands) if min_separation > 0.0 else None
    skipped = np.zeros(hands.shape[0], dtype=bool)
    checks = 0
    n_skipped = 0
    for idx in order:
        if skipped[idx]:
            n_skipped += 1
            continue
        point = hands[idx].copy()
        checks += 1
        if bool(is_feasible(point)):
            return int(idx)
        if checks >= max_checks:
            break
        if tree is not None:
            # Mark the whole neighbourhood once, so later near-duplicates cost one lookup.
            near = tree.query_ball_point(point, min_separation * (1.0 - 1e-12))
            skipped[np.asarray(near, dtype=np.intp)] = True
    raise NoFeasibleHandoverError(
        f"no feasible hand point: checked {checks} of {hands.shape[0]} postures "
        f"(budget {max_checks}), {n_skipped} skipped within {min_separation} m of a "
        "rejected point"
    )
