"""Lifting a person's 2-D keypoints to the world frame: each joint's depth read from the depth
image aligned to the colour image (the nearest plausible depth cluster around it), back-projected
and checked against the arm's segment lengths (`lift_keypoints`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from perception.exceptions import PerceptionError
from perception.pose_detectors import Keypoints2D
from perception.types import CameraIntrinsics, FloatArray, HumanKeypoints
from perception.validation import as_pose, check_finite, check_float, check_int

# Plausible distances between the optional joints and the right shoulder, m (generous: they only
# gate the torso points, not the person).
_LEFT_SHOULDER_RANGE = (0.15, 0.60)
_HEAD_RANGE = (0.10, 0.50)


class PoseLiftError(PerceptionError):
    """The 2-D keypoints cannot be lifted to a plausible 3-D arm; the message says why."""


# --- lifting to 3-D ----------------------------------------------------------------------------


@dataclass(frozen=True)
class LiftOptions:
    """Settings of :func:`lift_keypoints`.

    Attributes
    ----------
    window_px : half-size of the square depth window around each joint's pixel, px.
    min_confidence : joints below this detector confidence count as missing, in [0, 1].
    min_valid_px : fewest valid depth pixels a depth cluster needs to be used.
    cluster_gap_m : sorted window depths further apart than this start a new cluster, m.
    segment_min_m, segment_max_m : plausible upper-arm and forearm lengths, m (adult keypoint
        distances fall well inside 0.15 .. 0.45 m).
    """

    window_px: int = 5
    min_confidence: float = 0.3
    min_valid_px: int = 3
    cluster_gap_m: float = 0.05
    segment_min_m: float = 0.15
    segment_max_m: float = 0.45

    def __post_init__(self) -> None:
        owner = "LiftOptions"
        check_int(owner, "window_px", self.window_px, 0)
        check_float(owner, "min_confidence", self.min_confidence, 0.0, 1.0)
        check_int(owner, "min_valid_px", self.min_valid_px, 1)
        check_float(owner, "cluster_gap_m", self.cluster_gap_m, 0.0, low_open=True)
        check_float(owner, "segment_min_m", self.segment_min_m, 0.0)
        check_float(owner, "segment_max_m", self.segment_max_m, 0.0, low_open=True)
        if self.segment_min_m >= self.segment_max_m:
            raise ValueError(f"{owner}.segment_min_m ({self.segment_min_m}) must be below"
                             f" segment_max_m ({self.segment_max_m})")
        if (self.window_px * 2 + 1) ** 2 < self.min_valid_px:
            raise ValueError(f"{owner}.min_valid_px ({self.min_valid_px}) exceeds the"
                             f" {2 * self.window_px + 1} px window")


def _depth_clusters(depth: NDArray[np.floating], u: float, v: float, opt: LiftOptions
                    ) -> list[float]:
    """Median depth (m) of each cluster of valid depths in the window around pixel (u, v),
    nearest first; clusters of fewer than ``min_valid_px`` pixels are dropped."""
    h, w = depth.shape
    col, row = int(round(u)), int(round(v))
    if not (0 <= col < w and 0 <= row < h):
        return []
    r = opt.window_px
    patch = depth[max(0, row - r):row + r + 1, max(0, col - r):col + r + 1]
    with np.errstate(invalid="ignore"):
        values = np.sort(patch[np.isfinite(patch) & (patch > 0)].astype(np.float64))
    if values.size == 0:
        return []
    breaks = np.nonzero(np.diff(values) > opt.cluster_gap_m)[0] + 1
    return [float(np.median(c)) for c in np.split(values, breaks) if c.size >= opt.min_valid_px]


def _pixel_to_camera(u: float, v: float, z: float, intr: CameraIntrinsics) -> FloatArray:
    """Camera-optical-frame point (m) at depth ``z`` along the ray of pixel (u, v)."""
    return np.array([(u - intr.cx) * z / intr.fx, (v - intr.cy) * z / intr.fy, z])


def _to_world(T_world_camera: FloatArray, p_camera: FloatArray) -> FloatArray:
    return T_world_camera[:3, :3] @ p_camera + T_world_camera[:3, 3]


def _lift_joint(
    kp: Keypoints2D,
    name: str,
    depth: NDArray[np.floating],
    intr: CameraIntrinsics,
    T_world_camera: FloatArray,
    opt: LiftOptions,
    anchor: FloatArray | None,
    distance_range: tuple[float, float] | None,
) -> tuple[FloatArray | None, str]:
    """World point (m) of one joint, or None and why. With an ``anchor`` (world, m) the nearest
    depth cluster whose point lies within ``distance_range`` of it is taken, else the nearest."""
    joint = kp.joint(name)
    if joint is None:
        return None, f"{name} not detected"
    if joint.confidence < opt.min_confidence:
        return None, f"{name} confidence {joint.confidence:.2f} < {opt.min_confidence:.2f}"
    clusters = _depth_clusters(depth, joint.u, joint.v, opt)
    if not clusters:
        return None, f"{name} at ({joint.u:.1f}, {joint.v:.1f}) px has no valid depth"
    points = [_to_world(T_world_camera, _pixel_to_camera(joint.u, joint.v, z, intr))
              for z in clusters]
    if anchor is None or distance_range is None:
        return points[0], ""
    lo, hi = distance_range
    for p in points:
        if lo <= float(np.linalg.norm(p - anchor)) <= hi:
            return p, ""
    return None, (f"no depth at {name} puts it {lo:.2f}..{hi:.2f} m from the previous joint"
                  f" (candidate depths {[round(z, 3) for z in clusters]} m)")


def lift_keypoints_or_raise(
    kp: Keypoints2D,
    depth: NDArray[np.floating],
    intrinsics: CameraIntrinsics,
    T_world_camera: FloatArray,
    window_px: int = 5,
    min_confidence: float = 0.3,
    *,
    stamp: float = 0.0,
    options: LiftOptions | None = None,
) -> HumanKeypoints:
    """As :func:`lift_keypoints`, but raise PoseLiftError (with the reason) instead of
    returning None."""
    opt = options if options is not None else LiftOptions(window_px=window_px,
                                                          min_confidence=min_confidence)
    if depth.ndim != 2:
        raise ValueError(f"depth must be (H, W), got shape {depth.shape}")
    size = (intrinsics.height, intrinsics.width)
    if depth.shape != size or (kp.height, kp.width) != size:
        raise ValueError(f"sizes differ: depth {depth.shape}, keypoints {(kp.height, kp.width)},"
                         f" intrinsics {size} (depth must be aligned to the colour image)")
    T = as_pose(T_world_camera, "T_world_camera")
    stamp = check_finite("stamp", stamp)
    seg = (opt.segment_min_m, opt.segment_max_m)
    shoulder, why = _lift_joint(kp, "right_shoulder", depth, intrinsics, T, opt, None, None)
    if shoulder is None:
        raise PoseLiftError(why)
    elbow, why = _lift_joint(kp, "right_elbow", depth, intrinsics, T, opt, shoulder, seg)
    if elbow is None:
        raise PoseLiftError(why)
    wrist, why = _lift_joint(kp, "right_wrist", depth, intrinsics, T, opt, elbow, seg)
    if wrist is None:
        raise PoseLiftError(why)
    left, _ = _lift_joint(kp, "left_shoulder", depth, intrinsics, T, opt, shoulder,
                          _LEFT_SHOULDER_RANGE)
    head, _ = _lift_joint(kp, "nose", depth, intrinsics, T, opt, shoulder, _HEAD_RANGE)
    return HumanKeypoints(shoulder=shoulder, elbow=elbow, wrist=wrist, stamp=stamp,
                          left_shoulder=left, head=head)


def lift_keypoints(
    kp: Keypoints2D,
    depth: NDArray[np.floating],
    intrinsics: CameraIntrinsics,
    T_world_camera: FloatArray,
    window_px: int = 5,
    min_confidence: float = 0.3,
    *,
    stamp: float = 0.0,
    options: LiftOptions | None = None,
) -> HumanKeypoints | None:
    """Lift one person's 2-D keypoints to world-frame 3-D keypoints with the aligned depth.

    Depth rule: the valid depths (finite, > 0) in the (2 ``window_px`` + 1)^2 window around a
    joint's pixel are sorted and split into clusters wherever consecutive depths differ by more
    than ``cluster_gap_m``; clusters with fewer than ``min_valid_px`` pixels are dropped and
    each remaining cluster gives its median depth. A joint pixel on the silhouette edge or over
    a hole then still finds the body's depth, and the background (farther) is skipped:

    - the right shoulder takes the nearest cluster;
    - the elbow takes the nearest cluster whose back-projected point lies between
      ``segment_min_m`` and ``segment_max_m`` from the shoulder, the wrist likewise from the
      elbow, so a wrist window that also sees the background or a nearer occluder picks the
      depth that makes an arm;
    - the left shoulder and the nose (``head``) take the nearest cluster within a generous
      distance of the right shoulder, else are left None (they are optional).

    Each joint is back-projected through its sub-pixel (u, v) in the camera optical frame
    (x right, y down, z forward) and moved to the world frame with ``T_world_camera``. The
    points are on the body's surface, a few cm in front of the joint centres.

    Parameters
    ----------
    kp : the detector's keypoints; its image size must equal the depth's.
    depth : (H, W) metres along the optical axis, aligned to the colour image; 0 or NaN invalid.
    intrinsics : the colour camera's intrinsics.
    T_world_camera : (4, 4) pose of the camera optical frame in the world frame.
    window_px, min_confidence : see :class:`LiftOptions` (ignored when ``options`` is given).
    stamp : the frame's stamp, s, copied to the result.
    options : all lifting settings.

    Returns
    -------
    The keypoints (world frame, m), or None when a required joint (right shoulder, elbow,
    wrist) is missing, below ``min_confidence``, has no valid depth, or no depth gives an
    upper arm and a forearm of plausible length (use :func:`lift_keypoints_or_raise` for the
    reason).

    Raises
    ------
    ValueError
        When the image sizes differ or ``T_world_camera`` is not a rigid transform (caller
        errors, not "no person").
    """
    try:
        return lift_keypoints_or_raise(kp, depth, intrinsics, T_world_camera, window_px,
                                       min_confidence, stamp=stamp, options=options)
    except PoseLiftError:
        return None
