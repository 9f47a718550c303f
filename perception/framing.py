"""Whether the object is cut by the image's border, and where the camera should look instead.

A long or wide object (a hammer, a frying pan, a kettle) seen from the observation pose can
run out of the wrist camera's image: at the library's seeds 0-14, 25 of the 225 scenes had the
object's box on the image edge (the hammer at 12 of 15), so the visual prompt's grid and the
cloud miss part of it. `reframed_cameras` gives camera poses for a second look that takes it
in, looking half-way from the middle of the part seen to the cut edge, from further back or
turned towards it.

All poses and points are in the world frame (z up), lengths in metres.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from perception.types import FloatArray, ObjectObservation, RGBDFrame
from perception.validation import as_pose, as_vector

SIDES = ("left", "top", "right", "bottom")


@dataclass(frozen=True)
class FramingOptions:
    """When a view counts as cut, and how far a second look backs off.

    Attributes
    ----------
    border_px : a box within this many pixels of the image's edge is cut by it.
    back_off : the second look's distance to the point it looks at, as a multiple of the
        first look's distance to that point.
    max_distance : the second look's distance at most, m.
    """

    border_px: int = 1
    back_off: float = 1.3
    max_distance: float = 0.8

    def __post_init__(self) -> None:
        if not (isinstance(self.border_px, int) and 0 <= self.border_px < 100):
            raise ValueError(f"FramingOptions.border_px must be a count in [0, 100), got "
                             f"{self.border_px!r}")
        if not (math.isfinite(self.back_off) and self.back_off >= 1.0):
            raise ValueError(f"FramingOptions.back_off must be finite and >= 1, got "
                             f"{self.back_off!r}")
        if not (math.isfinite(self.max_distance) and self.max_distance > 0.0):
            raise ValueError(f"FramingOptions.max_distance must be finite and > 0 m, got "
                             f"{self.max_distance!r}")


def cut_sides(bbox: tuple[int, int, int, int], width: int, height: int,
              border_px: int = 1) -> tuple[str, ...]:
    """The image sides the box ``(col0, row0, col1, row1)`` (max exclusive) touches, of
    `SIDES`; empty when the object is in full view."""
    c0, r0, c1, r1 = bbox
    if not (0 <= c0 < c1 <= width and 0 <= r0 < r1 <= height):
        raise ValueError(f"box {bbox} does not lie in a {width}x{height} image")
    touched = (c0 <= border_px, r0 <= border_px, c1 >= width - border_px,
               r1 >= height - border_px)
    return tuple(side for side, t in zip(SIDES, touched, strict=True) if t)


def _turned_to(R: FloatArray, z_new: FloatArray) -> FloatArray:
    """``R`` turned by the least rotation that takes its z axis to ``z_new`` (the image keeps
    its roll about the line of sight)."""
    turn, _ = Rotation.align_vectors(z_new[None, :], R[None, :, 2])
    return np.asarray(turn.as_matrix() @ R, dtype=float)


def reframed_cameras(frame: RGBDFrame, observation: ObjectObservation,
                     options: FramingOptions | None = None) -> list[FloatArray]:
    """Camera poses (T_world_camera, 4x4) for a second look that takes in an object cut by
    the border, best first; empty when the object is in full view.

    Each looks at the point where the ray through the box's middle, moved half-way to each cut
    edge, meets the horizontal plane at the median height of the object's points (an object cut on
    two opposite sides is looked at through its box's middle along that axis: only backing
    off helps there):

    1. the same orientation, its axis through that point, backed off (``options.back_off``);
    2. turned to look at it from the first camera's place, then backed off along the new axis;
    3. turned to look at it from the first camera's place.

    The arm reaches some of these from a given observation pose and not others.
    """
    opts = options or FramingOptions()
    K = frame.intrinsics
    sides = cut_sides(observation.bbox, K.width, K.height, opts.border_px)
    if not sides:
        return []
    T = as_pose(frame.T_world_camera, "frame.T_world_camera")
    c0, r0, c1, r1 = observation.bbox
    u, v = (c0 + c1) / 2.0, (r0 + r1) / 2.0
    # half-way from the box's middle to the cut edge: centring the edge itself overshot (an
    # object cut by a little came out cut on the other side)
    if ("left" in sides) != ("right" in sides):
        u = (u + (c0 if "left" in sides else c1)) / 2.0
    if ("top" in sides) != ("bottom" in sides):
        v = (v + (r0 if "top" in sides else r1)) / 2.0
    cloud = np.asarray(observation.cloud_world, float)
    if cloud.ndim != 2 or cloud.shape[1] != 3 or len(cloud) == 0:
        raise ValueError("the observation has no world-frame points to look at")
    height = float(np.median(cloud[:, 2]))
    ray = T[:3, :3] @ np.array([(u - K.cx) / K.fx, (v - K.cy) / K.fy, 1.0])
    eye = T[:3, 3]
    if ray[2] > -1e-6:  # the ray does not come down to the object
        return []
    target = eye + ray * ((height - eye[2]) / ray[2])
    return cameras_looking_at(T, target, opts)


def cameras_looking_at(T_world_camera: FloatArray, target_world: FloatArray,
                       options: FramingOptions | None = None) -> list[FloatArray]:
    """Camera poses (T_world_camera, 4x4) that look at ``target_world`` (m), best first:

    1. the camera's orientation, its axis through the target, backed off to
       ``options.back_off`` times its distance now (at most ``options.max_distance``);
    2. turned to look at the target from where the camera is, then backed off the same;
    3. turned to look at it from where the camera is.

    Empty when the camera is at the target.
    """
    opts = options or FramingOptions()
    T = as_pose(T_world_camera, "T_world_camera")
    target = as_vector(target_world, "target_world", 3)
    eye = T[:3, 3]
    distance = float(np.linalg.norm(target - eye))
    if distance < 1e-6:
        return []
    farther = min(max(distance * opts.back_off, distance), max(opts.max_distance, distance))
    R_turned = _turned_to(T[:3, :3], (target - eye) / distance)
    poses = []
    for R, d in ((T[:3, :3], farther), (R_turned, farther), (R_turned, distance)):
        pose = np.eye(4)
        pose[:3, :3] = R
        pose[:3, 3] = target - R[:, 2] * d
        poses.append(pose)
    return poses
