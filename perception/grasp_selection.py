"""Handover grasp selection: rank grasps away from the person's region.

Implements the geometric ranking of Liu et al., "Leveraging Semantic and Geometric Information
for Zero-Shot Robot-to-Human Handover" (Sec. III, Grasp Selection Module) and the selection rules
of its ablation study (Sec. IV-A). All inputs are in the world frame (z up), lengths in metres,
angles in radians.

Each grasp g_i is a 4x4 pose [R_i, T_i; 0, 1]: T_i is the point between the finger tips and
z_i = R_i [0, 0, 1]^T the approach direction. With PC_human and PC_robot the object points inside
the person's and the robot's region masks, the regions are (paper, Eq. 1)

* G_human = {g_i : exists p in PC_human with ||T_i - p|| < eps},
* G_robot = {g_i : exists p in PC_robot with ||T_i - p|| < eps} minus G_human,

and the handover grasp is (Eq. 2-4)

* g* = argmax over g_i in G_robot of s_i,
  s_i = alpha / |G_human| * sum_{g_j in G_human} d(g_i, g_j)
        + (1 - alpha) / |G_human| * sum_{g_j in G_human} theta(g_i, g_j),
* d(g_i, g_j) = (||T_i - T_j|| - mu_d) / sigma_d,
* theta(g_i, g_j) = (arccos(z_i . z_j) - mu_theta) / sigma_theta,

with mu and sigma the mean and the (population) standard deviation over all |G_robot| x |G_human|
pairs. ``rank_grasps`` returns every candidate of the chosen mode ordered best first, so that the
tree can move on to the next grasp when one cannot be planned.

Modes (the comparisons of Sec. IV-A):

* ``"A3"`` (= ``"B2"``, the full method, the default): G_robot ranked by s_i.
* ``"A2"`` (human region only): every candidate outside G_human ranked by s_i against G_human.
* ``"A1"`` (no regions): over all n candidates, the pair score of an unordered pair i < j is
  P_ij = alpha * (||T_i - T_j|| - mu_d) / sigma_d
         + (1 - alpha) * (arccos(z_i . z_j) - mu_theta) / sigma_theta,
  mu and sigma now over the n (n - 1) / 2 pairs. The best pair is argmax P_ij and one of its two
  grasps is chosen by a fair coin (seeded ``rng``). The ranking continues as a walk down the
  pairs by decreasing P_ij that lists each grasp the first time it appears: the other grasp of
  the best pair, then the grasps of the next best pairs, a coin ordering the two grasps of every
  pair that brings both. Equivalently each grasp is ranked by its best pair score
  b_i = max_{j != i} P_ij (the reported score). Ties between pairs go to the lexicographically
  smaller pair (min(i, j), max(i, j)).
* ``"B1"`` (no geometric ranking): G_robot in a uniformly random order (seeded ``rng``); the
  reported scores are the random priorities in [0, 1), largest first.

In A2, A3 and B1 equal scores keep the input order (a stable sort). Empty candidate sets raise
``NoGraspError`` with the counts; a single A1 candidate is returned alone (there is no pair).

Departures from the paper's text, each deliberate:

* The paper does not remove grasps lying in both regions from G_robot; here they are removed, so
  the robot never takes hold of the part offered to the person.
* The paper's second sum runs over G_robot but carries a 1/|G_human| factor; that is a typo, and
  both means here run over G_human.
* A (numerically) zero standard deviation (at most 1e-9 m, 1e-9 rad) makes its term zero instead
  of dividing by zero.
* When G_human is empty the score is the distance to the centroid of PC_human (farther is
  better); when PC_human is empty too, the grasp quality. ``GraspRanking.fallback`` says which.
  A2 falls back the same way; A1 and B1 need no G_human.
* The cosine z_i . z_j is clipped to [-(1 - 2^-48), 1 - 2^-48] before it is inverted, so
  identical (or opposite) approach directions, whose rounded dot product may land a few ulps
  either side of +-1, all read one and the same angle (8.4e-8 rad, or pi minus it) and cannot
  fake a spread. Angles closer than 8.4e-8 rad to 0 or pi are resolved no finer than that.

How the score is evaluated. The R x H pair matrices are never stored: row blocks of them are
made, reduced and dropped. Distances come from one small matrix product per block,
||T_i - T_j||^2 = [a_i, |a_i|^2, 1] . [-2 b_j, 1, |b_j|^2] (a, b the grasp points less the centroid
of the G_human points), followed by a square root; cosines from z_r z_h^T, followed by arcsin
(theta = pi/2 - arcsin(z_i . z_j): a little cheaper than arccos, and centred for the spread).
Row sums give the row means and mu = the mean of the row means. The spreads use
sigma^2 = E[x^2] - mu^2, with the closed form
E[||T_i - T_j||^2] = mean_i |a_i|^2 + mean_j |b_j|^2 - 2 mean_i a_i . mean_j b_j
for distances and one sum of squares per block for angles (taken of s = pi/2 - theta, which has
the same spread). That formula is used only when it is well conditioned (sigma^2 >= E[x^2] / 16
in float32, >= 1e-6 E[x^2] in float64); otherwise the term is evaluated again in float64 with the
shifted two-pass formula sigma^2 = mean (x - c)^2 - (mean x - c)^2, c the mean of a 64 x 64
sample of pairs in float64, which is exact for identical values.

Precision (``precision`` argument, ``GraspSelectionOptions.precision``):

* ``"float64"``: distances as direct differences (``scipy.spatial.distance.cdist``), cosines by
  a float64 product. The scores agree with a direct transcription of Eq. 2-4 to ~1e-12 (relative
  to the score's scale of 1) except through the angle clip above.
* ``"float32"``: block products, square roots, arcsin and row sums in float32, totals and
  moments in float64; at 2,000 x 2,000 about 3x faster than float64 and 15-20x faster than the
  dense computation (``benchmarks/selection_bench.py``). Distances err by ~1e-7 r^2 / d (r the
  largest distance of a grasp point from the G_human centroid, d the pair's distance; a row where
  a product rounds below zero is summed again exactly in float64). Angles err by ~1e-6 rad,
  except within ~2e-3 rad of 0 or pi: the robot directions are scaled by 1 - 2^-19 to keep
  arcsin in its domain without a clip pass, so such a pair reads about sqrt(theta^2 + 2^-18)
  (theta = 0 reads 2.0e-3 rad). Against float64 the scores differ by ~1e-6 on random grasps and
  by up to ~1e-4 when most pairs are exactly parallel (a few distinct approach directions), which
  can swap grasps whose scores differ by less (``tests/test_grasp_selection.py`` checks 1e-4).
  An ill-conditioned spread is always recomputed in float64 (above), so zero spreads stay zero.
* ``"auto"`` (default): float64 below 2^18 pairs (every tree-sized problem: a few hundred
  candidates), float32 from there on.

From 2^20 pairs the two halves of the rows are swept on two threads (numpy's loops and BLAS
release the GIL), which pays when a second core is free.

One module over 500 lines: the paper's equations (1)-(7), the ablation's selection rules
and their vectorised forms are read side by side with the paper; splitting them would separate
each equation from the rule that uses it.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Literal, get_args

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree
from scipy.spatial.distance import cdist

from perception.exceptions import NoGraspError
from perception.types import FloatArray, Grasp, GraspRanking, IntArray
from perception.validation import as_points

Precision = Literal["auto", "float64", "float32"]
SelectionMode = Literal["A1", "A2", "A3", "B1", "B2"]
RngLike = np.random.Generator | int

PRECISIONS: tuple[str, ...] = get_args(Precision)
MODES: tuple[str, ...] = get_args(SelectionMode)

# Standard deviations at or below these are rounding noise of identical values: the term is 0.
_SIGMA_D_TOL = 1e-9  # m
_SIGMA_THETA_TOL = 1e-9  # rad
# float64 cosines are clipped to +-(1 - 2^-48): 32 ulps below 1, far above the rounding of a dot
# product of two normalised vectors (a few ulps), so every (anti)parallel pair hits the clip.
_COS_LIMIT_F64 = 1.0 - 2.0**-48
# float32 robot directions are scaled by 1 - 2^-19 (32 float32 ulps): |z_i . z_j| stays below 1.
_COS_SCALE_F32 = 1.0 - 2.0**-19
# The one-pass spread sigma^2 = E[x^2] - mu^2 is trusted when sigma^2 >= kappa * E[x^2].
_KAPPA = {np.dtype(np.float32): 1.0 / 16.0, np.dtype(np.float64): 1e-6}
_AUTO_FLOAT32_PAIRS = 1 << 18
# Rows and columns of the float64 sample whose mean shifts the two-pass spread: identical values
# give their exact value, so the shifted squares vanish.
_PILOT = 64
# Pair entries per block: 512 KiB of float32, L2-resident. Measured: 2^18 and more let OpenBLAS
# hand the block products to its worker threads, which stall for milliseconds on a loaded machine.
_BLOCK_ENTRIES = 1 << 17
_DOT_CHUNK = 8192
# From this many pairs the row halves of a sweep run on two threads.
_THREAD_PAIRS = 1 << 20
_POOL: ThreadPoolExecutor | None = None
_POOL_LOCK = threading.Lock()


@dataclass(frozen=True)
class GraspSelectionOptions:
    """Parameters of the grasp ranking.

    Attributes
    ----------
    eps : float
        Distance threshold between a grasp point and a region point, m (paper: 0.02).
    alpha : float
        Weight of the distance term; ``1 - alpha`` weighs the approach-angle term (paper: 0.5).
    precision : {"auto", "float64", "float32"}
        Arithmetic of the pair terms (see the module docstring); ``"auto"`` is float64 below
        2^18 pairs.
    """

    eps: float = 0.02
    alpha: float = 0.5
    precision: Precision = "auto"

    def __post_init__(self) -> None:
        if not (np.isfinite(self.eps) and self.eps > 0.0):
            raise ValueError(f"eps must be a finite positive distance in m, got {self.eps!r}")
        _check_alpha(self.alpha)
        _check_precision(self.precision)


def _check_alpha(alpha: float) -> None:
    if not (0.0 <= alpha <= 1.0):
        raise ValueError(f"alpha must lie in [0, 1], got {alpha!r}")


def _check_precision(precision: str) -> None:
    if precision not in PRECISIONS:
        raise ValueError(f"precision must be one of {PRECISIONS}, got {precision!r}")


def _as_points(name: str, value: ArrayLike) -> FloatArray:
    """(N, 3) finite float array, N may be 0; ValueError naming ``name`` otherwise."""
    return as_points(value, name)


def _as_poses(name: str, value: ArrayLike) -> FloatArray:
    """(N, 4, 4) finite float array with N >= 1; ValueError naming ``name`` otherwise."""
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim != 3 or arr.shape[1:] != (4, 4) or arr.shape[0] == 0:
        raise ValueError(f"{name} must have shape (N, 4, 4) with N >= 1, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains NaN or infinite values")
    return arr


def _stack_grasps(name: str, grasps: Sequence[Grasp] | ArrayLike) -> FloatArray:
    """Poses of a sequence of Grasp (or an (N, 4, 4) array) as (N, 4, 4); N may be 0."""
    if isinstance(grasps, Sequence) and not isinstance(grasps, np.ndarray):
        if len(grasps) == 0:
            return np.zeros((0, 4, 4))
        if all(isinstance(g, Grasp) for g in grasps):
            mats = [np.asarray(g.T_world_grasp, dtype=np.float64)
                    for g in grasps if isinstance(g, Grasp)]
            for i, m in enumerate(mats):
                if m.shape != (4, 4):
                    raise ValueError(
                        f"{name}[{i}].T_world_grasp must have shape (4, 4), got {m.shape}"
                    )
            return _as_poses(name, np.stack(mats))
    arr = np.asarray(grasps, dtype=np.float64)
    if arr.ndim == 3 and arr.shape[0] == 0:
        return np.zeros((0, 4, 4))
    return _as_poses(name, arr)


def _unit_approaches(name: str, poses: FloatArray) -> FloatArray:
    """Approach axes z_i = R_i e_3 of (N, 4, 4) poses, normalised; ValueError if one is zero."""
    z = np.ascontiguousarray(poses[:, :3, 2])
    norm = np.sqrt(np.einsum("ij,ij->i", z, z))
    if np.any(norm < 1e-9):
        raise ValueError(f"{name} has a pose with a zero approach axis (rotation column 2)")
    return z / norm[:, None]


def _near(positions: FloatArray, cloud: FloatArray, eps: float) -> NDArray[np.bool_]:
    """Mask of the positions with some cloud point strictly closer than ``eps``."""
    if cloud.shape[0] == 0 or positions.shape[0] == 0:
        return np.zeros(positions.shape[0], dtype=bool)
    dist, _ = cKDTree(cloud).query(positions, k=1, distance_upper_bound=eps)
    return dist < eps  # misses come back as inf; the strict test matches the paper's "<"


def _split(
    positions: FloatArray, human_pts: FloatArray, robot_pts: FloatArray, eps: float
) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """Masks of G_human and of the grasps near PC_robot (G_robot is ``near & ~human``)."""
    return _near(positions, human_pts, eps), _near(positions, robot_pts, eps)


def _grasp_points(name: str, grasps: Sequence[Grasp] | ArrayLike) -> FloatArray:
    """Grasp points T_i, (N, 3), of Grasps, (N, 4, 4) poses or (N, 3) points."""
    if isinstance(grasps, Sequence) and len(grasps) > 0 and isinstance(grasps[0], Grasp):
        return _stack_grasps(name, grasps)[:, :3, 3]
    arr = np.asarray(grasps, dtype=np.float64)
    if arr.ndim == 3:
        return _stack_grasps(name, arr)[:, :3, 3]
    return _as_points(name, arr)


def split_by_regions(
    grasps: Sequence[Grasp] | ArrayLike,
    pc_human: ArrayLike,
    pc_robot: ArrayLike,
    eps: float = 0.02,
) -> tuple[IntArray, IntArray]:
    """Split grasps into G_human and G_robot (paper, Eq. 1; the overlap goes to G_human).

    Parameters
    ----------
    grasps : sequence of Grasp, (N, 4, 4) poses or (N, 3) grasp points
        Candidates; only the grasp points T_i are used, world frame, m.
    pc_human, pc_robot : (M, 3) arrays
        Object points inside the person's / robot's region mask, world frame, m (may be empty).
    eps : float
        Distance threshold, m; a grasp belongs to a region when some region point lies strictly
        closer than ``eps`` (||T_i - p|| < eps).

    Returns
    -------
    human_idx, robot_idx : (H,), (R,) int arrays
        Increasing indices into ``grasps`` of G_human and of G_robot. A grasp in both regions is
        kept in G_human only (the paper does not remove this overlap).

    Raises
    ------
    ValueError
        On a malformed argument (the message names it) or a non-positive ``eps``.
    """
    return _split_points("grasps", grasps, pc_human, pc_robot, eps)


def split_regions(
    positions: ArrayLike, pc_human: ArrayLike, pc_robot: ArrayLike, eps: float = 0.02
) -> tuple[IntArray, IntArray]:
    """``split_by_regions`` on grasp points T_i, (N, 3) world frame, m (the earlier name)."""
    return _split_points("positions", positions, pc_human, pc_robot, eps)


def _split_points(
    name: str,
    grasps: Sequence[Grasp] | ArrayLike,
    pc_human: ArrayLike,
    pc_robot: ArrayLike,
    eps: float,
) -> tuple[IntArray, IntArray]:
    if not (np.isfinite(eps) and eps > 0.0):
        raise ValueError(f"eps must be a finite positive distance in m, got {eps!r}")
    pos = _grasp_points(name, grasps)
    human, near_robot = _split(
        pos, _as_points("pc_human", pc_human), _as_points("pc_robot", pc_robot), eps
    )
    return np.flatnonzero(human), np.flatnonzero(near_robot & ~human)


# --- pair terms ------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Term:
    """Row means of one pair term over the R x H pairs, with its mean and spread."""

    row_means: FloatArray  # (R,)
    mu: float
    sigma: float

    def standardised_row_means(self, tol: float) -> FloatArray:
        """mean_j (x_ij - mu) / sigma = (row mean - mu) / sigma; 0 when sigma <= tol."""
        if self.sigma <= tol:
            return np.zeros(self.row_means.shape[0])
        return (self.row_means - self.mu) / self.sigma


def _blocks(n_rows: int, n_cols: int) -> range:
    return range(0, n_rows, max(1, _BLOCK_ENTRIES // max(n_cols, 1)))


def _sum_squares(flat: NDArray[np.floating]) -> float:
    """sum x^2 of a contiguous vector by BLAS dot products.

    OpenBLAS runs a float64 dot of more than 10,000 entries on its worker threads, whose wake-up
    costs milliseconds per call on a loaded machine, so float64 goes in chunks of _DOT_CHUNK;
    its float32 dot is single-threaded.
    """
    if flat.dtype == np.float32:
        return float(np.dot(flat, flat))
    return float(
        sum(np.dot(flat[k : k + _DOT_CHUNK], flat[k : k + _DOT_CHUNK])
            for k in range(0, flat.shape[0], _DOT_CHUNK))
    )


def _distance_sweep_f64(
    p_r: FloatArray, p_h: FloatArray, shift: float | None
) -> tuple[FloatArray, float]:
    """Row sums of ||T_i - T_j|| (direct differences) and, with a shift c, sum (d - c)^2."""
    n_r = p_r.shape[0]
    step = _blocks(n_r, p_h.shape[0]).step
    sums = np.empty(n_r)
    sq = 0.0
    for lo in range(0, n_r, step):
        d = cdist(p_r[lo : lo + step], p_h)
        sums[lo : lo + step] = d.sum(axis=1)
        if shift is not None:
            d -= shift
            sq += _sum_squares(d.reshape(-1))
    return sums, sq


def _angle_sweep(
    z_r: NDArray[np.floating], z_h_t: NDArray[np.floating], shift: float | None
) -> tuple[FloatArray, float]:
    """Row sums of s = arcsin(z_i . z_j) = pi/2 - theta and sum (s - c)^2 (c = shift or 0).

    arcsin is a little cheaper than arccos, and s is theta less pi/2, near its mean for spread
    directions, which conditions the one-pass spread. float64 inputs are clipped to
    +-_COS_LIMIT_F64; float32 robot directions must come scaled by _COS_SCALE_F32 (no clip pass
    is needed then).
    """
    dtype = z_r.dtype
    n_r, n_h = z_r.shape[0], z_h_t.shape[1]
    step = _blocks(n_r, n_h).step
    buf = np.empty((min(step, n_r), n_h), dtype=dtype)
    ones = np.ones(n_h, dtype=dtype)
    sums = np.empty(n_r, dtype=dtype)
    sq = 0.0
    lim = dtype.type(_COS_LIMIT_F64)
    for lo in range(0, n_r, step):
        hi = min(lo + step, n_r)
        x = buf[: hi - lo]
        np.matmul(z_r[lo:hi], z_h_t, out=x)
        if dtype == np.float64:
            np.clip(x, -lim, lim, out=x)
        np.arcsin(x, out=x)
        np.matmul(x, ones, out=sums[lo:hi])
        if shift is not None:
            np.subtract(x, dtype.type(shift), out=x)
        sq += _sum_squares(x.reshape(-1))
    return sums.astype(np.float64), sq


def _distance_sweep_f32(p_r: FloatArray, p_h: FloatArray, shift: None = None) -> tuple[
    FloatArray, float
]:
    """Row sums of ||T_i - T_j|| from float32 products ||a||^2 + ||b||^2 - 2 a.b, then sqrt.

    ``p_r``, ``p_h`` are centred (float64). Rows where a product rounded below zero (a pair
    closer than ~1e-3 of the object's size) are summed again exactly in float64. The second
    value (a sum of squares in the other sweeps) is 0: the distances' comes in closed form.
    """
    n_r, n_h = p_r.shape[0], p_h.shape[0]
    left = np.empty((n_r, 5), dtype=np.float32)
    left[:, :3] = p_r
    left[:, 3] = np.einsum("ij,ij->i", p_r, p_r)
    left[:, 4] = 1.0
    right = np.empty((5, n_h), dtype=np.float32)
    right[:3] = -2.0 * p_h.T
    right[3] = 1.0
    right[4] = np.einsum("ij,ij->i", p_h, p_h)
    step = _blocks(n_r, n_h).step
    buf = np.empty((min(step, n_r), n_h), dtype=np.float32)
    ones = np.ones(n_h, dtype=np.float32)
    sums32 = np.empty(n_r, dtype=np.float32)
    with np.errstate(invalid="ignore"):
        for lo in range(0, n_r, step):
            hi = min(lo + step, n_r)
            x = buf[: hi - lo]
            np.matmul(left[lo:hi], right, out=x)
            np.sqrt(x, out=x)  # NaN where the product rounded below zero: repaired below
            np.matmul(x, ones, out=sums32[lo:hi])
    sums = sums32.astype(np.float64)
    for i in np.flatnonzero(~np.isfinite(sums)):
        sums[i] = float(np.linalg.norm(p_h - p_r[i], axis=1).sum())
    return sums, 0.0


def _worker_pool() -> ThreadPoolExecutor | None:
    """One helper thread for the row halves of large sweeps; None on a single-core machine."""
    global _POOL
    if (os.cpu_count() or 1) < 2:
        return None
    with _POOL_LOCK:
        if _POOL is None:
            _POOL = ThreadPoolExecutor(max_workers=1, thread_name_prefix="grasp-score")
    return _POOL


def _by_row_halves(
    sweep: Callable[..., tuple[FloatArray, float]],
    rows: NDArray[np.floating],
    other: NDArray[np.floating],
    n_pairs: int,
    shift: float | None = None,
) -> tuple[FloatArray, float]:
    """``sweep(rows, other, shift)``, the two halves of ``rows`` on two threads when large.

    numpy releases the GIL inside its loops and BLAS calls, so the halves run in parallel on
    two free cores; each sweep allocates its own block buffer.
    """
    pool = _worker_pool() if n_pairs >= _THREAD_PAIRS and rows.shape[0] >= 2 else None
    if pool is None:
        return sweep(rows, other, shift)
    half = rows.shape[0] // 2
    first = pool.submit(sweep, rows[:half], other, shift)
    sums_hi, sq_hi = sweep(rows[half:], other, shift)
    sums_lo, sq_lo = first.result()
    return np.concatenate([sums_lo, sums_hi]), sq_lo + sq_hi


def _spread(mean_sq: float, mu: float, dtype: np.dtype) -> float | None:
    """sqrt(E[x^2] - mu^2) when that one-pass formula is well conditioned, else None."""
    var = mean_sq - mu * mu
    if var >= _KAPPA[dtype] * mean_sq and var > 0.0:
        return float(np.sqrt(var))
    return None


def _distance_term(p_r: FloatArray, p_h: FloatArray, dtype: np.dtype) -> _Term:
    """Row means, mean and spread of ||T_i - T_j|| over the R x H pairs (centred inputs)."""
    n_r, n_h = p_r.shape[0], p_h.shape[0]
    # E[||a_i - b_j||^2] = mean |a_i|^2 + mean |b_j|^2 - 2 mean(a) . mean(b): no pass needed
    mean_sq = max(
        float(
            np.einsum("ij,ij->", p_r, p_r) / n_r
            + np.einsum("ij,ij->", p_h, p_h) / n_h
            - 2.0 * p_r.mean(axis=0) @ p_h.mean(axis=0)
        ),
        0.0,
    )
    n = n_r * n_h
    sweep = _distance_sweep_f32 if dtype == np.float32 else _distance_sweep_f64
    sums, _ = _by_row_halves(sweep, p_r, p_h, n)
    mu = float(sums.sum()) / n
    sigma = _spread(mean_sq, mu, dtype)
    if sigma is None:  # ill-conditioned or zero spread: exact shifted two-pass in float64
        shift = float(cdist(p_r[:_PILOT], p_h[:_PILOT]).mean())
        sums, sq = _by_row_halves(_distance_sweep_f64, p_r, p_h, n, shift)
        mu = float(sums.sum()) / n
        sigma = float(np.sqrt(max(sq / n - (mu - shift) ** 2, 0.0)))
    return _Term(sums / n_h, mu, sigma)


def _angle_term(z_r: FloatArray, z_h: FloatArray, dtype: np.dtype) -> _Term:
    """Row means, mean and spread of arccos(z_i . z_j) over the R x H pairs (unit inputs).

    Evaluated on s = arcsin(z_i . z_j) = pi/2 - theta: same spread, mean pi/2 - mean s.
    """
    n_r, n_h = z_r.shape[0], z_h.shape[0]
    z_h_t = np.ascontiguousarray(z_h.T)
    n = n_r * n_h
    if dtype == np.float32:
        rows = (z_r * _COS_SCALE_F32).astype(np.float32)
        sums, sq = _by_row_halves(_angle_sweep, rows, z_h_t.astype(np.float32), n)
    else:
        sums, sq = _by_row_halves(_angle_sweep, z_r, z_h_t, n)
    mu = float(sums.sum()) / n
    sigma = _spread(sq / n, mu, dtype)
    if sigma is None:  # ill-conditioned or zero spread: exact shifted two-pass in float64
        cos = np.clip(z_r[:_PILOT] @ z_h_t[:, :_PILOT], -_COS_LIMIT_F64, _COS_LIMIT_F64)
        shift = float(np.arcsin(cos).mean())
        sums, sq = _by_row_halves(_angle_sweep, z_r, z_h_t, n, shift)
        mu = float(sums.sum()) / n
        sigma = float(np.sqrt(max(sq / n - (mu - shift) ** 2, 0.0)))
    # theta = pi/2 - s: row means and mean flip about pi/2, the spread is the same
    return _Term(0.5 * np.pi - sums / n_h, 0.5 * np.pi - mu, sigma)


def _resolve_dtype(precision: str, n_pairs: int) -> np.dtype:
    _check_precision(precision)
    if precision == "float32" or (precision == "auto" and n_pairs >= _AUTO_FLOAT32_PAIRS):
        return np.dtype(np.float32)
    return np.dtype(np.float64)


def _scores(
    t_r: FloatArray, t_h: FloatArray, z_r: FloatArray, z_h: FloatArray, alpha: float,
    precision: str,
) -> FloatArray:
    """Eq. 2-4 for validated inputs: positions (R, 3), (H, 3); unit approaches (R, 3), (H, 3)."""
    dtype = _resolve_dtype(precision, t_r.shape[0] * t_h.shape[0])
    origin = t_h.mean(axis=0)  # distances are translation invariant; centring keeps them exact
    dist = _distance_term(t_r - origin, t_h - origin, dtype)
    angle = _angle_term(z_r, z_h, dtype)
    return alpha * dist.standardised_row_means(_SIGMA_D_TOL) + (
        1.0 - alpha
    ) * angle.standardised_row_means(_SIGMA_THETA_TOL)


def score_grasps(
    robot_grasps: Sequence[Grasp] | ArrayLike,
    human_grasps: Sequence[Grasp] | ArrayLike,
    alpha: float = 0.5,
    *,
    precision: Precision = "auto",
) -> FloatArray:
    """The paper's score of each robot grasp against the human-region grasps (Eq. 2-4).

    Parameters
    ----------
    robot_grasps : sequence of Grasp or (R, 4, 4) array
        The grasps to score (G_robot in the full method), world frame (translation in m), R >= 1.
    human_grasps : sequence of Grasp or (H, 4, 4) array
        G_human, world frame, H >= 1.
    alpha : float
        Weight of the distance term in [0, 1].
    precision : {"auto", "float64", "float32"}
        Arithmetic of the pair terms (module docstring: float32 trades ~1e-6 in the scores,
        up to ~1e-4 with many parallel approaches, for ~3x speed; ``"auto"`` is float64 below
        2^18 pairs).

    Returns
    -------
    (R,) array
        s_i = alpha * mean_j d(g_i, g_j) + (1 - alpha) * mean_j theta(g_i, g_j), dimensionless:
        d = (||T_i - T_j|| - mu_d) / sigma_d and theta = (arccos(z_i . z_j) - mu_theta) /
        sigma_theta are standardised over the R x H pairs (population standard deviation); a
        spread of at most 1e-9 (m or rad) makes its term 0. Larger is better.

    Raises
    ------
    ValueError
        On an empty or malformed set (the message names it), a zero approach axis, or ``alpha``
        or ``precision`` out of range.
    """
    _check_alpha(alpha)
    _check_precision(precision)
    t_r = _stack_grasps("robot_grasps", robot_grasps)
    t_h = _stack_grasps("human_grasps", human_grasps)
    for name, arr in (("robot_grasps", t_r), ("human_grasps", t_h)):
        if arr.shape[0] == 0:
            raise ValueError(f"{name} must have shape (N, 4, 4) with N >= 1, got {arr.shape}")
    return _scores(
        t_r[:, :3, 3], t_h[:, :3, 3], _unit_approaches("robot_grasps", t_r),
        _unit_approaches("human_grasps", t_h), alpha, precision,
    )


def pairwise_scores(
    T_robot: ArrayLike,  # noqa: N803
    T_human: ArrayLike,  # noqa: N803
    alpha: float = 0.5,
    precision: Precision = "auto",
) -> FloatArray:
    """``score_grasps`` on pose arrays (the earlier name).

    Parameters
    ----------
    T_robot : (R, 4, 4) array
        Poses of the G_robot grasps, world frame (translation in m).
    T_human : (H, 4, 4) array
        Poses of the G_human grasps, world frame, H >= 1.
    alpha : float
        Weight of the distance term in [0, 1].
    precision : {"auto", "float64", "float32"}
        See ``score_grasps``.

    Returns
    -------
    (R,) array
        The scores of Eq. 2-4, larger is better (see ``score_grasps``).
    """
    _check_alpha(alpha)
    _check_precision(precision)
    t_r = _as_poses("T_robot", T_robot)
    t_h = _as_poses("T_human", T_human)
    return _scores(
        t_r[:, :3, 3], t_h[:, :3, 3], _unit_approaches("T_robot", t_r),
        _unit_approaches("T_human", t_h), alpha, precision,
    )


# --- A1: the best pair over all candidates ---------------------------------------------------


@dataclass(frozen=True)
class _PairRanking:
    order: IntArray  # candidate indices, best first
    scores: FloatArray  # best pair score of each, in that order
    pair: tuple[int, int]  # the best pair, the coin's choice first


def _pair_moments(values: FloatArray, n: int) -> tuple[float, float]:
    """Mean and population spread of the off-diagonal i < j entries of a symmetric matrix."""
    m = n * (n - 1) / 2.0
    mu = float(values.sum() - np.trace(values)) / (2.0 * m)
    dev = values - mu
    np.fill_diagonal(dev, 0.0)  # the diagonal is no pair
    return mu, float(np.sqrt(_sum_squares(dev.reshape(-1)) / (2.0 * m)))


def _best_pair_ranking(
    positions: FloatArray, approaches: FloatArray, alpha: float, rng: np.random.Generator
) -> _PairRanking:
    """A1 over n >= 2 candidates: pair scores P_ij, best pair per grasp, the coin-ordered walk."""
    n = positions.shape[0]
    dist = cdist(positions, positions)  # exactly symmetric: (x_i - x_j)^2 == (x_j - x_i)^2
    cos = approaches @ approaches.T
    # symmetrised (a BLAS product need not be), so both grasps of a pair see one score
    cos = np.clip(0.5 * (cos + cos.T), -_COS_LIMIT_F64, _COS_LIMIT_F64)
    angle = np.arccos(cos)
    np.fill_diagonal(dist, 0.0)
    np.fill_diagonal(angle, 0.0)
    pair_score = np.zeros((n, n))
    for weight, values, tol in (
        (alpha, dist, _SIGMA_D_TOL),
        (1.0 - alpha, angle, _SIGMA_THETA_TOL),
    ):
        mu, sigma = _pair_moments(values, n)
        if sigma > tol:
            pair_score += (weight / sigma) * (values - mu)
    np.fill_diagonal(pair_score, -np.inf)
    partner = np.argmax(pair_score, axis=1)  # first maximum: the lexicographically first pair
    best = pair_score[np.arange(n), partner]
    idx = np.arange(n)
    lo, hi = np.minimum(idx, partner), np.maximum(idx, partner)
    order = np.lexsort((idx, hi, lo, -best))
    # Two grasps that enter the walk by the same pair are adjacent; a fair coin orders them.
    k = 0
    while k < n - 1:
        a, b = order[k], order[k + 1]
        if lo[a] == lo[b] and hi[a] == hi[b]:
            if rng.random() < 0.5:
                order[k], order[k + 1] = b, a
            k += 2
        else:
            k += 1
    return _PairRanking(order, best[order], (int(order[0]), int(order[1])))


# --- ranking ---------------------------------------------------------------------------------


def _as_rng(rng: RngLike) -> np.random.Generator:
    if isinstance(rng, np.random.Generator):
        return rng
    if isinstance(rng, (int, np.integer)) and not isinstance(rng, bool):
        return np.random.default_rng(int(rng))
    raise ValueError(f"rng must be an int seed or a numpy Generator, got {rng!r}")


def _region_scores(
    grasps: Sequence[Grasp],
    poses: FloatArray,
    ranked: IntArray,
    human_idx: IntArray,
    human_pts: FloatArray,
    opts: GraspSelectionOptions,
) -> tuple[FloatArray, str | None]:
    """Scores of ``ranked`` against G_human (Eq. 2-4), or the documented fallbacks."""
    positions = poses[:, :3, 3]
    if human_idx.size > 0:
        approaches = _unit_approaches("grasps", poses)
        scores = _scores(
            positions[ranked], positions[human_idx], approaches[ranked], approaches[human_idx],
            opts.alpha, opts.precision,
        )
        return scores, None
    if human_pts.shape[0] > 0:
        fallback = "G_human is empty: grasps ranked by distance to the centroid of PC_human."
        return np.linalg.norm(positions[ranked] - human_pts.mean(axis=0), axis=1), fallback
    scores = np.array([float(grasps[int(i)].quality) for i in ranked])
    if not np.all(np.isfinite(scores)):
        raise ValueError("grasps has a candidate with a non-finite quality")
    return scores, "PC_human is empty: grasps ranked by grasp quality."


def rank_grasps(
    grasps: Sequence[Grasp],
    pc_human: ArrayLike,
    pc_robot: ArrayLike,
    options: GraspSelectionOptions | None = None,
    *,
    mode: SelectionMode = "A3",
    rng: RngLike = 0,
) -> GraspRanking:
    """Rank grasp candidates for the handover, best first, by the rule of ``mode``.

    Parameters
    ----------
    grasps : sequence of Grasp
        Candidates; ``T_world_grasp`` in the world frame.
    pc_human, pc_robot : (M, 3) arrays
        Object points inside the person's / robot's region mask, world frame, m (may be empty).
        A1 does not use them to select; every mode reports the split.
    options : GraspSelectionOptions, optional
        Threshold, weight and precision; the paper's values by default.
    mode : {"A3", "B2", "A2", "A1", "B1"}
        ``"A3"`` (= ``"B2"``) ranks G_robot by the paper's score; ``"A2"`` every grasp outside
        G_human by the same score; ``"A1"`` all candidates by their best pair score, the best
        pair's two grasps first in a coin-flipped order; ``"B1"`` G_robot in a random order
        (module docstring).
    rng : int or numpy Generator
        Seed or generator of A1's coins and B1's order (unused by A2 and A3); the same seed
        gives the same ranking.

    Returns
    -------
    GraspRanking
        ``grasps`` in ranking order with their ``scores`` (non-increasing: the paper's score in
        A2/A3, the best pair score in A1, the random priority in B1) and ``ranked_indices``
        into ``grasps``. ``human_indices`` are G_human, ``n_robot`` counts G_robot after removing
        the overlap with G_human; ``robot_indices`` repeats ``ranked_indices`` in A3/B1 and is
        G_robot in increasing order in A1/A2. ``pair`` is A1's best pair (the chosen grasp
        first). ``fallback`` is set when G_human or PC_human is empty (A2, A3) or A1 has a single
        candidate.

    Raises
    ------
    NoGraspError
        When there are no candidates, or the set the mode ranks is empty (G_robot for A3/B1,
        the candidates outside G_human for A2).
    ValueError
        On malformed poses or clouds (the message names the argument), an unknown mode or a bad
        rng.
    """
    opts = options if options is not None else GraspSelectionOptions()
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
    generator = _as_rng(rng)
    n = len(grasps)
    if n == 0:
        raise NoGraspError(f"no grasp candidates to select from (0 candidates, mode {mode})")
    poses = _stack_grasps("grasps", grasps)
    human_pts = _as_points("pc_human", pc_human)
    robot_pts = _as_points("pc_robot", pc_robot)
    positions = poses[:, :3, 3]
    in_human, near_robot = _split(positions, human_pts, robot_pts, opts.eps)
    human_idx = np.flatnonzero(in_human)
    robot_idx = np.flatnonzero(near_robot & ~in_human)
    counts = (
        f"{n} candidates, {human_idx.size} in G_human, {int(near_robot.sum())} within "
        f"{opts.eps} m of the robot region ({int((near_robot & in_human).sum())} of them also "
        f"in G_human)"
    )

    fallback: str | None = None
    pair: tuple[int, int] | None = None
    if mode == "A1":
        if n == 1:
            ranked, scores = np.zeros(1, dtype=np.intp), np.zeros(1)
            fallback = "A1: a single candidate, no pair to choose from."
        else:
            walk = _best_pair_ranking(
                positions, _unit_approaches("grasps", poses), opts.alpha, generator
            )
            ranked, scores, pair = walk.order, walk.scores, walk.pair
    elif mode == "A2":
        outside = np.setdiff1d(np.arange(n), human_idx)
        if outside.size == 0:
            raise NoGraspError(f"mode A2: every candidate is in G_human ({counts})")
        scores, fallback = _region_scores(grasps, poses, outside, human_idx, human_pts, opts)
        order = np.argsort(-scores, kind="stable")
        ranked, scores = outside[order], scores[order]
    else:
        if robot_idx.size == 0:
            raise NoGraspError(f"no grasp in the robot region: {counts}")
        if mode == "B1":
            keys = generator.random(robot_idx.size)
            order = np.argsort(-keys, kind="stable")
            ranked, scores = robot_idx[order], keys[order]
        else:
            scores, fallback = _region_scores(
                grasps, poses, robot_idx, human_idx, human_pts, opts
            )
            order = np.argsort(-scores, kind="stable")
            ranked, scores = robot_idx[order], scores[order]

    ranked_t = tuple(int(i) for i in ranked)
    in_robot_order = mode in ("A3", "B2", "B1")
    return GraspRanking(
        grasps=[grasps[i] for i in ranked_t],
        scores=np.asarray(scores, dtype=np.float64),
        n_candidates=n,
        n_human=int(human_idx.size),
        n_robot=int(robot_idx.size),
        fallback=fallback,
        human_indices=tuple(int(i) for i in human_idx),
        robot_indices=ranked_t if in_robot_order else tuple(int(i) for i in robot_idx),
        mode=mode,
        ranked_indices=ranked_t,
        pair=pair,
    )
