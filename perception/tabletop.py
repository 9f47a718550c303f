"""Objects on a table from depth alone: the classical offline segmentation for a real RGB-D camera.

Method, in the camera optical frame (x right, y down, z along the view), metres:

1. Pixels with valid depth between ``min_depth`` and ``max_depth`` are back-projected through
   the frame's intrinsics (nearer pixels are the robot's own fingers in a wrist camera's view);
   every ``stride``-th row and column is kept for the fitting and clustering (speed).
2. The table is the dominant plane: RANSAC over point triples (``ransac_iterations``, inliers
   within ``plane_threshold``, hypotheses scored on a random subset of at most
   ``_SCORE_POINTS`` points), refined by least squares (total least squares, SVD) on all its
   inliers. It must hold at least ``min_plane_fraction`` of the points.
3. Points between ``min_height`` and ``max_height`` above the plane are grouped by Euclidean
   clustering (points closer than ``cluster_tolerance`` are linked; connected components). With
   ``footprint`` (default) the points are first dropped onto the plane, so what links is where
   they stand on the table: a view from above does not see an object's vertical faces, and a
   step between its parts (a spoon's handle and its bowl) would otherwise split it in two. A
   cluster is an object when it has ``min_cluster_points`` points and, if ``max_base_height`` is
   set, its lowest point is within that of the table (this drops a hand hovering over the table,
   but only suits oblique views: seen from straight above, a box shows only its top).
4. Every full-resolution pixel above ``min_height`` joins the cluster of its nearest subsampled
   point (in the same space, footprint or 3-D) when that point is within ``cluster_tolerance``.

Limitations: parts of an object lower than ``min_height`` merge with the table (the floor of
a frying pan: only its rim and handle are found); objects whose footprints come closer than
``cluster_tolerance`` (or overlap: a spoon in a pan) come out as one; the dominant plane must be
the table (not a wall or the floor), so the table should fill much of the view. The defaults
suit a D435-class sensor at about 0.5 m (depth noise of 1-2 mm); raise ``plane_threshold`` and
``min_height`` together for noisier depth.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from perception.exceptions import ObjectNotFoundError, PerceptionError
from perception.pointcloud import backproject
from perception.types import FloatArray, RGBDFrame

_SCORE_POINTS = 4000  # RANSAC hypotheses are counted on at most this many points
_REFINE_ROUNDS = 2  # least-squares refit, re-select inliers, refit


class TabletopError(PerceptionError):
    """Depth-only tabletop segmentation failed."""


class NoValidDepthError(TabletopError):
    """The frame has too few pixels with valid depth in range."""


class NoTablePlaneError(TabletopError):
    """No plane holding enough of the points was found."""


@dataclass(frozen=True)
class TabletopOptions:
    """Settings of the depth-only tabletop segmentation.

    Attributes
    ----------
    plane_threshold : RANSAC inlier distance to the plane, m.
    ransac_iterations : point triples tried.
    seed : seeds the RANSAC sampling (the result is deterministic for a given frame).
    min_plane_fraction : least share of the (subsampled, valid) points the table must hold.
    min_height : least height above the table for a point to belong to an object, m.
    max_height : greatest height above the table for a point to belong to an object, m.
    max_base_height : if set, an object's lowest point is at most this high above the table, m;
        higher clusters float (a hand) and are dropped. None (default) keeps them.
    cluster_tolerance : points closer than this are in the same object, m.
    min_cluster_points : fewest subsampled points of an object.
    min_depth : nearer pixels are ignored (the robot's own fingers), m.
    max_depth : farther pixels are ignored, m.
    stride : every ``stride``-th row and column is used for fitting and clustering, px.
    footprint : cluster the points' footprints on the table rather than the 3-D points.
    """

    plane_threshold: float = 0.005
    ransac_iterations: int = 200
    seed: int = 0
    min_plane_fraction: float = 0.2
    min_height: float = 0.006
    max_height: float = 0.5
    max_base_height: float | None = None
    cluster_tolerance: float = 0.015
    min_cluster_points: int = 20
    min_depth: float = 0.2
    max_depth: float = 1.5
    stride: int = 4
    footprint: bool = True

    def __post_init__(self) -> None:
        positive = ("plane_threshold", "cluster_tolerance", "max_depth", "max_height")
        for name in positive:
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        if self.ransac_iterations < 1 or self.stride < 1 or self.min_cluster_points < 1:
            raise ValueError("ransac_iterations, stride and min_cluster_points must be >= 1")
        if not 0.0 < self.min_plane_fraction <= 1.0:
            raise ValueError(f"min_plane_fraction must be in (0, 1], got {self.min_plane_fraction}")
        if not 0.0 <= self.min_height < self.max_height:
            raise ValueError("need 0 <= min_height < max_height")
        if not 0.0 <= self.min_depth < self.max_depth:
            raise ValueError("need 0 <= min_depth < max_depth")


def _check_points(points: NDArray[np.floating], name: str = "points") -> FloatArray:
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"{name} must be (N, 3), got shape {pts.shape}")
    if not np.isfinite(pts).all():
        raise ValueError(f"{name} hold NaN or infinite values")
    return pts


def _refit(points: FloatArray) -> tuple[FloatArray, float]:
    """Total-least-squares plane (unit normal n, offset d with n . p + d = 0) through points."""
    centroid = points.mean(axis=0)
    normal = np.linalg.svd(points - centroid, full_matrices=False)[2][-1]
    return normal, float(-normal @ centroid)


def fit_table_plane(
    points: NDArray[np.floating],
    options: TabletopOptions,
    rng: np.random.Generator | None = None,
    up: NDArray[np.floating] | None = None,
) -> tuple[FloatArray, float]:
    """The dominant plane of a cloud, by RANSAC and a least-squares refit on its inliers.

    Parameters
    ----------
    points : (N, 3) m, in any frame (the camera optical frame for ``segment_tabletop``).
    options : ``plane_threshold``, ``ransac_iterations``, ``min_plane_fraction``, ``seed``.
    rng : draws the point triples; ``numpy.random.default_rng(options.seed)`` when None.
    up : (3,) optional direction the normal must point along (e.g. world z for world points).

    Returns
    -------
    normal : (3,) unit normal of the plane ``normal . p + offset = 0``. It points to the side of
        the plane holding the frame's origin (for camera-frame points: towards the camera, i.e.
        up out of the table), or along ``up`` when given; ``normal . p + offset`` is then the
        height of p above the plane, m.
    offset : m; with the default orientation, the distance from the origin to the plane.

    Raises
    ------
    NoTablePlaneError
        When the points are degenerate (collinear) or the best plane holds fewer than
        ``min_plane_fraction`` of them.
    ValueError
        When the points are not a finite (N, 3) array with N >= 3.
    """
    pts = _check_points(points)
    n = len(pts)
    if n < 3:
        raise ValueError(f"a plane needs at least 3 points, got {n}")
    rng = np.random.default_rng(options.seed) if rng is None else rng
    triples = pts[rng.integers(0, n, size=(options.ransac_iterations, 3))]  # (I, 3, 3)
    normals = np.cross(triples[:, 1] - triples[:, 0], triples[:, 2] - triples[:, 0])
    lengths = np.linalg.norm(normals, axis=1)
    ok = lengths > 1e-12
    if not ok.any():
        raise NoTablePlaneError(f"the {n} points are collinear: no plane to fit")
    normals = normals[ok] / lengths[ok, None]
    offsets = -np.einsum("ij,ij->i", normals, triples[ok, 0])
    subset = pts if n <= _SCORE_POINTS else pts[rng.choice(n, _SCORE_POINTS, replace=False)]
    counts = (np.abs(subset @ normals.T + offsets) <= options.plane_threshold).sum(axis=0)
    best = int(np.argmax(counts))
    normal, offset = normals[best], float(offsets[best])
    for _ in range(_REFINE_ROUNDS):
        inliers = np.abs(pts @ normal + offset) <= options.plane_threshold
        if inliers.sum() < 3:
            break
        normal, offset = _refit(pts[inliers])
    inliers = np.abs(pts @ normal + offset) <= options.plane_threshold
    share = float(inliers.mean())
    if share < options.min_plane_fraction:
        raise NoTablePlaneError(
            f"the best plane holds {share:.0%} of the {n} points"
            f" (need {options.min_plane_fraction:.0%}): no table in view"
        )
    flip = (normal @ np.asarray(up, dtype=np.float64) < 0) if up is not None else offset < 0
    if flip:
        normal, offset = -normal, -offset
    return normal, offset


def euclidean_clusters(
    points: NDArray[np.floating], tolerance: float, min_points: int
) -> list[NDArray[np.int64]]:
    """Connected components of the graph linking points at most ``tolerance`` apart.

    Parameters
    ----------
    points : (N, 3) m.
    tolerance : linking distance, m (> 0).
    min_points : smaller components are dropped (>= 1).

    Returns
    -------
    Index arrays (int64, ascending) into ``points``, one per component of at least
    ``min_points`` points, largest first (ties: the one holding the lowest index first).
    """
    pts = _check_points(points)
    if not tolerance > 0:
        raise ValueError(f"tolerance must be positive, got {tolerance}")
    if min_points < 1:
        raise ValueError(f"min_points must be >= 1, got {min_points}")
    n = len(pts)
    if n == 0:
        return []
    pairs = cKDTree(pts).query_pairs(r=tolerance, output_type="ndarray")
    graph = coo_matrix((np.ones(len(pairs), dtype=np.int8), (pairs[:, 0], pairs[:, 1])),
                       shape=(n, n))
    _, labels = connected_components(graph, directed=False)
    order = np.argsort(labels, kind="stable")
    groups = np.split(order, np.flatnonzero(np.diff(labels[order])) + 1)
    kept = [g.astype(np.int64) for g in groups if len(g) >= min_points]
    kept.sort(key=lambda g: (-len(g), int(g[0])))
    return kept


def _footprint(points: FloatArray, height: FloatArray, normal: FloatArray) -> FloatArray:
    """Points dropped along the plane normal onto the table, m."""
    return points - height[:, None] * normal


def segment_tabletop(frame: RGBDFrame, options: TabletopOptions | None = None
                     ) -> list[NDArray[np.bool_]]:
    """Masks of the objects standing on the table, from the frame's depth alone.

    Parameters
    ----------
    frame : depth (H, W) in m (0 or NaN invalid) and the pinhole intrinsics; rgb is not used.
    options : the segmentation settings; defaults when None.

    Returns
    -------
    (H, W) bool masks, one per object, largest (most pixels) first; empty when the table is
    clear. Pixels of an object lower than ``min_height`` above the table are not in its mask.

    Raises
    ------
    NoValidDepthError
        When fewer than 3 sampled pixels have valid depth in [``min_depth``, ``max_depth``].
    NoTablePlaneError
        When no plane holds ``min_plane_fraction`` of the points.
    ValueError
        When the depth image is not 2-D or disagrees with the intrinsics' size.
    """
    opt = TabletopOptions() if options is None else options
    depth = np.asarray(frame.depth)
    if depth.ndim != 2:
        raise ValueError(f"depth must be (H, W), got shape {depth.shape}")
    k = frame.intrinsics
    if depth.shape != (k.height, k.width):
        raise ValueError(f"depth is {depth.shape} but the intrinsics are for "
                         f"{(k.height, k.width)} (H, W)")
    with np.errstate(invalid="ignore"):
        in_range = (np.isfinite(depth) & (depth > 0) & (depth >= opt.min_depth)
                    & (depth <= opt.max_depth))
    sampled = np.zeros_like(in_range)
    sampled[:: opt.stride, :: opt.stride] = True
    sampled &= in_range
    pts, _ = backproject(depth, k.K, sampled)
    if len(pts) < 3:
        raise NoValidDepthError(
            f"only {len(pts)} sampled pixels have valid depth between {opt.min_depth} and"
            f" {opt.max_depth} m"
        )
    normal, offset = fit_table_plane(pts, opt)
    height = pts @ normal + offset
    above = (height > opt.min_height) & (height < opt.max_height)
    obj_height = height[above]
    obj_pts = _footprint(pts[above], obj_height, normal) if opt.footprint else pts[above]
    clusters = [c for c in euclidean_clusters(obj_pts, opt.cluster_tolerance,
                                              opt.min_cluster_points)
                if opt.max_base_height is None or obj_height[c].min() <= opt.max_base_height]
    if not clusters:
        return []
    # full resolution: each raised pixel joins the cluster of its nearest sampled point
    seeds = np.concatenate(clusters)
    seed_label = np.concatenate([np.full(len(c), i) for i, c in enumerate(clusters)])
    full_pts, full_pix = backproject(depth, k.K, in_range)
    full_height = full_pts @ normal + offset
    raised = (full_height > opt.min_height) & (full_height < opt.max_height)
    query = full_pts[raised]
    if opt.footprint:
        query = _footprint(query, full_height[raised], normal)
    dist, nearest = cKDTree(obj_pts[seeds]).query(query,
                                                  distance_upper_bound=opt.cluster_tolerance)
    hit = np.isfinite(dist)
    pix = full_pix[raised][hit]
    label = seed_label[nearest[hit]]
    masks = []
    for i in range(len(clusters)):
        mask = np.zeros(depth.shape, dtype=bool)
        sel = pix[label == i]
        mask[sel[:, 0], sel[:, 1]] = True
        masks.append(mask)
    masks.sort(key=lambda m: -int(m.sum()))
    return masks


def mask_under_box(
    masks: list[NDArray[np.bool_]], bbox: tuple[int, int, int, int]
) -> NDArray[np.bool_]:
    """The object mask that best fills a detector's box.

    Parameters
    ----------
    masks : (H, W) bool object masks, e.g. from ``segment_tabletop``.
    bbox : (col0, row0, col1, row1), pixels, exclusive max.

    Returns
    -------
    The mask with the highest intersection-over-union with the box's rectangle (so a small
    fragment inside the box loses to the object that fills it); ties go to the earlier mask.

    Raises
    ------
    ObjectNotFoundError
        When no mask has a pixel inside the box.
    ValueError
        When the box is empty.
    """
    c0, r0, c1, r1 = (int(v) for v in bbox)
    if c1 <= c0 or r1 <= r0:
        raise ValueError(f"bbox {bbox} is empty")
    area = (c1 - c0) * (r1 - r0)
    best, best_iou = None, 0.0
    for mask in masks:
        # negative starts would wrap around: clip to the image
        inside = int(mask[max(r0, 0):max(r1, 0), max(c0, 0):max(c1, 0)].sum())
        if inside == 0:
            continue
        iou = inside / (int(mask.sum()) + area - inside)
        if iou > best_iou:
            best, best_iou = mask, iou
    if best is None:
        raise ObjectNotFoundError(
            f"none of the {len(masks)} tabletop objects has a pixel inside the box {tuple(bbox)}"
        )
    return best
