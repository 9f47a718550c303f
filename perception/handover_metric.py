"""The paper's handover-grasp success test (Liu et al., Sec. IV-A, "Metric").

The paper's wording: "A robot grasp is considered successful if it avoids the human grasp region
and its approach direction does not intrude into the human workspace. [...] In practice, for
every grasp in G_robot, we randomly sample N points from PC_human and determine proportion p that
lie on the same side of a plane defined by the grasp point and direction, where the direction
acts as the normal vector. [...] We choose N = 100 and p > 0.8 is considered a success."

How it is read here (world frame, m):

* The plane passes through the grasp point T (between the finger tips) with normal z, the
  approach direction (third rotation column, gripper towards object). "The same side" is not
  said to be the same as what; it is read as the side z points to, where the paper wants "the
  majority of the object within the human grasp region" to lie ("in the direction from the
  grasp contact point and approach direction", "on the opposite side of the robot's motion"):
  x counts when (x - T) . z > 0, strictly (a point on the plane does not count). The gripper
  comes from the other side, so those points lie beyond the grasp, away from the robot's hand.
* p is the share of N points drawn from PC_human uniformly without replacement, or with
  replacement when PC_human holds fewer than N points (the paper does not say).
* "Avoids the human grasp region" is read as the region rule of the selection (Eq. 1): the grasp
  is in the person's region when some point of PC_human lies strictly closer than eps to T.
  The test uses every point of PC_human, not only the sample.
* success = (p > p_min) and not in the person's region (both strict as in the paper).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from scipy.spatial import cKDTree

from perception.types import FloatArray, Grasp


@dataclass(frozen=True)
class HandoverGraspSuccess:
    """Outcome of the paper's success test for one grasp.

    Attributes
    ----------
    success : bool
        ``p > p_min`` and not ``in_human_region``.
    p : float
        Share in [0, 1] of the sampled PC_human points x with (x - T) . z > 0.
    in_human_region : bool
        Some point of PC_human lies strictly closer than ``eps`` to the grasp point T.
    """

    success: bool
    p: float
    in_human_region: bool


def _grasp_pose(grasp: Grasp | ArrayLike) -> FloatArray:
    pose = np.asarray(grasp.T_world_grasp if isinstance(grasp, Grasp) else grasp, dtype=float)
    if pose.shape != (4, 4):
        raise ValueError(f"grasp pose must have shape (4, 4), got {pose.shape}")
    if not np.all(np.isfinite(pose)):
        raise ValueError("grasp pose contains NaN or infinite values")
    return pose


def handover_grasp_success(
    grasp: Grasp | ArrayLike,
    pc_human: ArrayLike,
    n: int = 100,
    p_min: float = 0.8,
    rng: np.random.Generator | int = 0,
    eps: float = 0.02,
) -> HandoverGraspSuccess:
    """The paper's success test of a robot grasp for the handover (module docstring).

    Parameters
    ----------
    grasp : Grasp or (4, 4) array
        The grasp pose T_world_grasp: origin T at the point between the finger tips, z (third
        rotation column) the approach direction, world frame, m. z need not be unit length.
    pc_human : (M, 3) array
        Object points inside the person's region mask, world frame, m; M >= 1.
    n : int
        Number of points drawn from ``pc_human`` (paper: N = 100); without replacement when
        M >= n, with replacement otherwise.
    p_min : float
        Success threshold in [0, 1]: success needs p > p_min (paper: 0.8).
    rng : int or numpy Generator
        Seed or generator of the draw; the same seed gives the same result.
    eps : float
        Region threshold, m (paper: 0.02): the grasp is in the person's region when some point
        of ``pc_human`` lies strictly closer than ``eps`` to T.

    Returns
    -------
    HandoverGraspSuccess
        ``success``, ``p`` = #{x drawn : (x - T) . z > 0} / n and ``in_human_region``.

    Raises
    ------
    ValueError
        On a malformed pose (or a zero approach axis), an empty or malformed ``pc_human``, a
        non-positive ``n``, ``p_min`` outside [0, 1], a non-positive ``eps`` or a bad ``rng``.
    """
    pose = _grasp_pose(grasp)
    pts = np.asarray(pc_human, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 3 or pts.shape[0] == 0:
        raise ValueError(f"pc_human must have shape (M, 3) with M >= 1, got {pts.shape}")
    if not np.all(np.isfinite(pts)):
        raise ValueError("pc_human contains NaN or infinite values")
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"n must be a positive integer, got {n!r}")
    if not (0.0 <= p_min <= 1.0):
        raise ValueError(f"p_min must lie in [0, 1], got {p_min!r}")
    if not (np.isfinite(eps) and eps > 0.0):
        raise ValueError(f"eps must be a finite positive distance in m, got {eps!r}")
    if isinstance(rng, np.random.Generator):
        generator = rng
    elif isinstance(rng, (int, np.integer)) and not isinstance(rng, bool):
        generator = np.random.default_rng(int(rng))
    else:
        raise ValueError(f"rng must be an int seed or a numpy Generator, got {rng!r}")

    point = pose[:3, 3]
    approach = pose[:3, 2]
    if np.linalg.norm(approach) < 1e-9:
        raise ValueError("grasp pose has a zero approach axis (rotation column 2)")
    m = pts.shape[0]
    sample = pts[generator.choice(m, size=int(n), replace=m < n)]
    p = float(np.count_nonzero((sample - point) @ approach > 0.0)) / int(n)
    dist, _ = cKDTree(pts).query(point, k=1)
    in_region = bool(dist < eps)
    return HandoverGraspSuccess(success=(p > p_min) and not in_region, p=p,
                                in_human_region=in_region)
