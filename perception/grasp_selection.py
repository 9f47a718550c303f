"""Handover grasp selection: rank robot-region grasps away from the person's region.

Implements the geometric ranking of Liu et al., "Leveraging Semantic and Geometric Information
for Zero-Shot Robot-to-Human Handover" (Sec. III, Grasp Selection Module). All inputs are in the
world frame (z up), lengths in metres, angles in radians.

Each grasp g_i is a 4x4 pose [R_i, T_i]: T_i is the point between the finger tips and
z_i = R_i[:, 2] the approach direction. With PC_human and PC_robot the object points inside the
person's and the robot's region masks,

* G_human = {g_i : some p in PC_human has |T_i - p| < eps},
* G_robot = {g_i : some p in PC_robot has |T_i - p| < eps} minus G_human,
* g* = argmax over G_robot of
  alpha * mean_{g_j in G_human} d(g_i, g_j) + (1 - alpha) * mean_{g_j in G_human} theta(g_i, g_j),

with d = (|T_i - T_j| - mu_d) / sigma_d and theta = (arccos(z_i . z_j) - mu_theta) / sigma_theta
standardised over all (G_robot, G_human) pairs.

Departures from the paper's text, each deliberate:

* The paper does not remove grasps lying in both regions from G_robot; here they are removed, so
  the robot never takes hold of the part offered to the person.
* The paper's second sum runs over G_robot but carries a 1/|G_human| factor; that is a typo, and
  both means here run over G_human.
* A (numerically) zero standard deviation makes its term zero instead of dividing by zero.
* When G_human is empty the score is the distance to the centroid of PC_human (farther is
  better); when PC_human is empty too, the grasp quality. ``GraspRanking.fallback`` says which.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree
from scipy.spatial.distance import cdist

from perception.exceptions import NoGraspError
from perception.types import FloatArray, Grasp, GraspRanking

IntArray = NDArray[np.intp]

# Standard deviations at or below these are rounding noise of identical values: the term is 0.
_SIGMA_D_TOL = 1e-9  # m
_SIGMA_THETA_TOL = 1e-9  # rad


@dataclass(frozen=True)
class GraspSelectionOptions:
    """Parameters of the grasp ranking.

    Attributes
    ----------
    eps : float
        Distance threshold between a grasp point and a region point, m (paper: 0.02).
    alpha : float
        Weight of the distance term; ``1 - alpha`` weighs the approach-angle term (paper: 0.5).
    """

    eps: float = 0.02
    alpha: float = 0.5

    def __post_init__(self) -> None:
        if not (np.isfinite(self.eps) and self.eps > 0.0):
            raise ValueError(f"eps must be a finite positive distance in m, got {self.eps!r}")
        if not (0.0 <= self.alpha <= 1.0):
            raise ValueError(f"alpha must lie in [0, 1], got {self.alpha!r}")


def _as_points(name: str, value: ArrayLike) -> FloatArray:
    """(N, 3) finite float array, N may be 0; ValueError naming ``name`` otherwise."""
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape in ((0,), (0, 3)):
        return np.zeros((0, 3))
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"{name} must have shape (N, 3), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains NaN or infinite values")
    return arr


def _as_poses(name: str, value: ArrayLike) -> FloatArray:
    """(N, 4, 4) finite float array with N >= 1; ValueError naming ``name`` otherwise."""
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim != 3 or arr.shape[1:] != (4, 4) or arr.shape[0] == 0:
        raise ValueError(f"{name} must have shape (N, 4, 4) with N >= 1, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains NaN or infinite values")
    return arr


def _near(positions: FloatArray, cloud: FloatArray, eps: float) -> NDArray[np.bool_]:
    """Mask of the positions with some cloud point strictly closer than ``eps``."""
    if cloud.shape[0] == 0 or positions.shape[0] == 0:
        return np.zeros(positions.shape[0], dtype=bool)
    dist, _ = cKDTree(cloud).query(positions, k=1, distance_upper_bound=eps)
    return dist < eps  # misses come back as inf; the strict test matches the paper's "<"


def split_regions(
    positions: ArrayLike, pc_human: ArrayLike, pc_robot: ArrayLike, eps: float = 0.02
) -> tuple[IntArray, IntArray]:
    """Split grasp points into the human-region and robot-region sets.

    Parameters
    ----------
    positions : (N, 3) array
        Grasp points T_i, world frame, m.
    pc_human, pc_robot : (M, 3) arrays
        Object points inside the person's / robot's region mask, world frame, m (may be empty).
    eps : float
        Distance threshold, m; a grasp belongs to a region when some region point lies strictly
        closer than ``eps``.

    Returns
    -------
    human_idx, robot_idx : (H,), (R,) int arrays
        Increasing indices into ``positions`` of G_human and of G_robot. A grasp in both regions
        is kept in G_human only (the paper does not remove this overlap).
    """
    if not (np.isfinite(eps) and eps > 0.0):
        raise ValueError(f"eps must be a finite positive distance in m, got {eps!r}")
    pos = _as_points("positions", positions)
    human = _near(pos, _as_points("pc_human", pc_human), eps)
    robot = _near(pos, _as_points("pc_robot", pc_robot), eps) & ~human
    return np.flatnonzero(human), np.flatnonzero(robot)


def _approach_angles(z_a: FloatArray, z_b: FloatArray) -> FloatArray:
    """(A, B) angles between unit vectors, rad: arccos(clip(z_a . z_b, -1, 1)).

    Evaluated as 2 atan2(|a - b|, |a + b|), equal for unit vectors but free of arccos's loss of
    precision near 0 and pi (where one rounding step in the dot product is ~1e-8 rad of angle,
    enough to fake a spread among identical approach directions).
    """
    return 2.0 * np.arctan2(cdist(z_a, z_b), cdist(z_a, -z_b))


def _standardised_row_means(values: FloatArray, tol: float) -> FloatArray:
    """Row means of (values - mu) / sigma with mu, sigma over the whole matrix; 0 if sigma ~ 0."""
    sigma = float(values.std())
    if sigma <= tol:
        return np.zeros(values.shape[0])
    # mean_j (v_ij - mu) / sigma == (mean_j v_ij - mu) / sigma: no normalised copy needed.
    return (values.mean(axis=1) - values.mean()) / sigma


def pairwise_scores(T_robot: ArrayLike, T_human: ArrayLike, alpha: float = 0.5) -> FloatArray:  # noqa: N803
    """The paper's score of each robot-region grasp against the human-region grasps.

    Parameters
    ----------
    T_robot : (R, 4, 4) array
        Poses of the G_robot grasps, world frame (translation in m).
    T_human : (H, 4, 4) array
        Poses of the G_human grasps, world frame, H >= 1.
    alpha : float
        Weight of the distance term in [0, 1].

    Returns
    -------
    (R,) array
        alpha * mean_j d(g_i, g_j) + (1 - alpha) * mean_j theta(g_i, g_j), dimensionless (both
        terms are standardised over the R x H pairs). Larger is better.
    """
    if not (0.0 <= alpha <= 1.0):
        raise ValueError(f"alpha must lie in [0, 1], got {alpha!r}")
    t_r = _as_poses("T_robot", T_robot)
    t_h = _as_poses("T_human", T_human)
    z_r = t_r[:, :3, 2]
    z_h = t_h[:, :3, 2]
    for name, z in (("T_robot", z_r), ("T_human", z_h)):
        if np.any(np.linalg.norm(z, axis=1) < 1e-9):
            raise ValueError(f"{name} has a pose with a zero approach axis (rotation column 2)")
    z_r = z_r / np.linalg.norm(z_r, axis=1, keepdims=True)
    z_h = z_h / np.linalg.norm(z_h, axis=1, keepdims=True)

    dist = cdist(t_r[:, :3, 3], t_h[:, :3, 3])  # (R, H), m
    angle = _approach_angles(z_r, z_h)  # (R, H), rad
    return alpha * _standardised_row_means(dist, _SIGMA_D_TOL) + (
        1.0 - alpha
    ) * _standardised_row_means(angle, _SIGMA_THETA_TOL)


def rank_grasps(
    grasps: Sequence[Grasp],
    pc_human: ArrayLike,
    pc_robot: ArrayLike,
    options: GraspSelectionOptions | None = None,
) -> GraspRanking:
    """Rank the robot-region grasps by the paper's handover score, best first.

    Parameters
    ----------
    grasps : sequence of Grasp
        Candidates; ``T_world_grasp`` in the world frame.
    pc_human, pc_robot : (M, 3) arrays
        Object points inside the person's / robot's region mask, world frame, m (may be empty).
    options : GraspSelectionOptions, optional
        Threshold and weight; the paper's values by default.

    Returns
    -------
    GraspRanking
        ``grasps`` and ``scores`` are G_robot sorted by decreasing score (ties keep the input
        order); ``robot_indices`` are their indices into ``grasps`` in that order and
        ``human_indices`` the indices of G_human. ``n_robot`` counts G_robot after removing the
        overlap with G_human. ``fallback`` is set when G_human or PC_human is empty.

    Raises
    ------
    NoGraspError
        When there are no candidates or G_robot is empty.
    ValueError
        On malformed poses or clouds (the message names the argument).
    """
    opts = options if options is not None else GraspSelectionOptions()
    n = len(grasps)
    if n == 0:
        raise NoGraspError("no grasp candidates to select from (0 candidates)")
    mats = [np.asarray(g.T_world_grasp, dtype=np.float64) for g in grasps]
    for i, m in enumerate(mats):
        if m.shape != (4, 4):
            raise ValueError(f"grasps[{i}].T_world_grasp must have shape (4, 4), got {m.shape}")
    poses = _as_poses("grasps", np.stack(mats))
    human_pts = _as_points("pc_human", pc_human)
    robot_pts = _as_points("pc_robot", pc_robot)
    positions = poses[:, :3, 3]

    in_human = _near(positions, human_pts, opts.eps)
    near_robot = _near(positions, robot_pts, opts.eps)
    human_idx = np.flatnonzero(in_human)
    robot_idx = np.flatnonzero(near_robot & ~in_human)
    if robot_idx.size == 0:
        raise NoGraspError(
            f"no grasp in the robot region: {n} candidates, {human_idx.size} in G_human, "
            f"{int(near_robot.sum())} within {opts.eps} m of the robot region "
            f"({int((near_robot & in_human).sum())} of them also in G_human)"
        )

    fallback: str | None = None
    if human_idx.size > 0:
        scores = pairwise_scores(poses[robot_idx], poses[human_idx], opts.alpha)
    elif human_pts.shape[0] > 0:
        fallback = (
            "G_human is empty: robot-region grasps ranked by distance to the centroid of PC_human."
        )
        scores = np.linalg.norm(positions[robot_idx] - human_pts.mean(axis=0), axis=1)
    else:
        fallback = "PC_human is empty: robot-region grasps ranked by grasp quality."
        scores = np.array([float(grasps[int(i)].quality) for i in robot_idx])
        if not np.all(np.isfinite(scores)):
            raise ValueError("grasps has a robot-region candidate with a non-finite quality")

    order = np.argsort(-scores, kind="stable")
    ranked = robot_idx[order]
    return GraspRanking(
        grasps=[grasps[int(i)] for i in ranked],
        scores=scores[order],
        n_candidates=n,
        n_human=int(human_idx.size),
        n_robot=int(robot_idx.size),
        fallback=fallback,
        human_indices=tuple(int(i) for i in human_idx),
        robot_indices=tuple(int(i) for i in ranked),
    )
