"""Depth back-projection and the object's point cloud (the perceive step's geometry)."""

from __future__ import annotations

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
