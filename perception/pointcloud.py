"""Depth back-projection and the object's point cloud (the perceive step's geometry)."""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

from perception.exceptions import ObjectNotFoundError
from perception.types import FloatArray, ObjectObservation, RGBDFrame


def backproject(
    depth: NDArray[np.floating], K: FloatArray, mask: NDArray[np.bool_] | None = None
) -> tuple[FloatArray, NDArray[np.int64]]:
    """Lift depth pixels to 3D points in the camera optical frame.

    Parameters
    ----------
    depth : (H, W) metres along the optical axis; 0 or NaN marks invalid pixels.
    K : (3, 3) pinhole intrinsics, pixels.
    mask : (H, W) optional selection of pixels.

    Returns
    -------
    points_camera : (N, 3) m, camera optical frame (x right, y down, z forward).
    pixels : (N, 2) int (row, col) of each point.
    """
    if depth.ndim != 2:
        raise ValueError(f"depth must be (H, W), got shape {depth.shape}")
    valid = np.isfinite(depth) & (depth > 0)
    if mask is not None:
        if mask.shape != depth.shape:
            raise ValueError(f"mask shape {mask.shape} differs from depth shape {depth.shape}")
        valid &= mask
    rows, cols = np.nonzero(valid)
    z = depth[rows, cols].astype(np.float64)
    x = (cols - K[0, 2]) * z / K[0, 0]
    y = (rows - K[1, 2]) * z / K[1, 1]
    return np.column_stack([x, y, z]), np.column_stack([rows, cols]).astype(np.int64)


def transform_points(T_a_b: FloatArray, points_b: FloatArray) -> FloatArray:
    """Express (N, 3) points given in frame b in frame a."""
    return points_b @ T_a_b[:3, :3].T + T_a_b[:3, 3]


def nearest_distance(points: FloatArray, point: FloatArray) -> float:
    """Distance from ``point`` to the nearest of (N, 3) ``points`` (one frame), m; inf when
    there are none."""
    pts = np.asarray(points, float).reshape(-1, 3)
    if not len(pts):
        return float("inf")
    return float(np.linalg.norm(pts - np.asarray(point, float), axis=1).min())


def mask_bbox(mask: NDArray[np.bool_]) -> tuple[int, int, int, int]:
    """(col0, row0, col1, row1) of a non-empty mask, max exclusive."""
    rows, cols = np.nonzero(mask)
    if rows.size == 0:
        raise ObjectNotFoundError("the object mask is empty")
    return int(cols.min()), int(rows.min()), int(cols.max()) + 1, int(rows.max()) + 1


def estimate_support_height(
    frame: RGBDFrame, mask: NDArray[np.bool_], margin_px: int = 25
) -> float:
    """Height (world z, m) of the surface around the object: the median z of valid non-object
    pixels in a band around its box. Robust to the object's own shadowing of the band."""
    c0, r0, c1, r1 = mask_bbox(mask)
    h, w = mask.shape
    band = np.zeros_like(mask)
    rows = slice(max(0, r0 - margin_px), min(h, r1 + margin_px))
    cols = slice(max(0, c0 - margin_px), min(w, c1 + margin_px))
    band[rows, cols] = True
    band &= ~mask
    pts, _ = backproject(frame.depth, frame.intrinsics.K, band)
    if len(pts) < 20:
        raise ObjectNotFoundError("no valid depth around the object to find its supporting surface")
    z = transform_points(frame.T_world_camera, pts)[:, 2]
    # the lower half of the band is the surface (the band can also catch other raised things)
    return float(np.percentile(z, 30))


def observe_object(
    frame: RGBDFrame, mask: NDArray[np.bool_], name: str, min_points: int = 50
) -> ObjectObservation:
    """Build the object's observation from its mask: world-frame cloud, box and support height.

    Raises
    ------
    ObjectNotFoundError
        When the mask is empty or holds fewer than ``min_points`` pixels with valid depth.
    """
    if mask.shape != frame.depth.shape:
        raise ValueError(f"mask shape {mask.shape} differs from the frame's {frame.depth.shape}")
    if not mask.any():
        raise ObjectNotFoundError(f"the detector found no pixels of {name!r}")
    pts_c, pixels = backproject(frame.depth, frame.intrinsics.K, mask)
    if len(pts_c) < min_points:
        raise ObjectNotFoundError(
            f"only {len(pts_c)} pixels of {name!r} have valid depth (need {min_points})"
        )
    cloud = transform_points(frame.T_world_camera, pts_c)
    return ObjectObservation(
        name=name,
        mask=mask,
        bbox=mask_bbox(mask),
        cloud_world=cloud,
        pixels=pixels,
        support_height=estimate_support_height(frame, mask),
        frame=frame,
    )


def grid_keys(points: FloatArray, size: float) -> NDArray[np.int64]:
    """One integer per grid cell of side ``size`` (m) holding each point (any dimension); a
    1-D key sorts far faster than rows."""
    idx = np.floor(points / size).astype(np.int64)
    idx -= idx.min(axis=0)
    span = idx.max(axis=0) + 1
    key = np.zeros(len(points), dtype=np.int64)
    for d in range(points.shape[1]):
        key = key * span[d] + idx[:, d]
    return key


def voxel_thin(points: FloatArray, voxel: float) -> FloatArray:
    """One point per occupied ``voxel`` cube (the first in row order), order kept."""
    if len(points) == 0:
        return points
    _, first = np.unique(grid_keys(points, voxel), return_index=True)
    return points[np.sort(first)]


def filled_object_cloud(observation: ObjectObservation) -> FloatArray:
    """The object's world-frame cloud (with a second view's completion, if any) with the unseen
    underside filled in (m): every point is also dropped onto the surface the object rests on,
    so the cloud bounds its volume."""
    seen = observation.model_cloud_world
    under = seen.copy()
    under[:, 2] = observation.support_height
    return np.vstack([seen, under])


def obstacle_cloud(
    frame: RGBDFrame,
    exclude: NDArray[np.bool_],
    support_height: float,
    min_height: float = 0.01,
    dilate_px: int = 4,
    voxel: float = 0.01,
) -> FloatArray:
    """Everything the camera sees above the support but the object: other objects (and the
    robot's own fingers, if in view), as a world-frame cloud (m) thinned to one point per
    ``voxel`` cube. `solid_columns` then fills what is under them.

    ``exclude`` (the object's mask) is grown by ``dilate_px`` pixels first, so depth from the
    object's silhouette edge is not mistaken for a neighbour. Returns shape (0, 3) when the
    view holds nothing else.
    """
    if exclude.shape != frame.depth.shape:
        raise ValueError(f"mask shape {exclude.shape} differs from the frame's "
                         f"{frame.depth.shape}")
    if dilate_px > 0:
        kernel = np.ones((2 * dilate_px + 1, 2 * dilate_px + 1), np.uint8)
        grown = cv2.dilate(exclude.astype(np.uint8), kernel).astype(bool)
    else:
        grown = exclude
    pts_c, _ = backproject(frame.depth, frame.intrinsics.K, ~grown)
    if len(pts_c) == 0:
        return np.zeros((0, 3))
    pts = transform_points(frame.T_world_camera, pts_c)
    pts = pts[pts[:, 2] > support_height + min_height]
    if len(pts) == 0:
        return np.zeros((0, 3))
    return voxel_thin(pts, voxel)


def column_tops(points: FloatArray, voxel: float) -> tuple[NDArray[np.int64], FloatArray]:
    """The ``voxel`` squares of the xy plane that ``points`` (N, 3) fall in, as integer cell
    indices (K, 2) (a cell's centre is ``(index + 0.5) * voxel``, m), and the highest z seen
    in each (K,), m."""
    keys = np.floor(points[:, :2] / voxel).astype(np.int64)
    cells, inverse = np.unique(keys, axis=0, return_inverse=True)
    top = np.full(len(cells), -np.inf)
    np.maximum.at(top, inverse.ravel(), points[:, 2])
    return cells, top


def solid_columns(points: FloatArray, support_height: float, voxel: float = 0.01) -> FloatArray:
    """Fill what a single view cannot see under a surface: for each ``voxel`` square of the
    support, points every ``voxel`` from the support up to the highest point seen there
    (world frame, m). Conservative for collision checking: overhangs become solid."""
    pts = np.asarray(points, float)
    if len(pts) == 0:
        return np.zeros((0, 3))
    if voxel <= 0:
        raise ValueError(f"voxel must be > 0 m, got {voxel}")
    uniq, top = column_tops(pts, voxel)
    heights = np.maximum(top - support_height, 0.0)
    counts = np.floor(heights / voxel).astype(np.int64) + 2
    col = np.repeat(np.arange(len(uniq)), counts)
    step = np.concatenate([np.arange(c) for c in counts]).astype(float)
    z = np.minimum(support_height + step * voxel, top[col])
    xy = (uniq[col] + 0.5) * voxel
    return np.column_stack([xy, z])
