"""The operator page's live images: the wrist camera with the regions and the chosen grasp
drawn in, and (in simulation) the cell from a fixed third-person viewpoint.

Both are rendered by the simulated platform's own ``render(T, K)`` (pybullet's
``getCameraImage``), which reads the world and changes nothing in it: the session's physics,
its random streams and its transitions are the same with the page watching or not. The region
clouds and the grasp are world-frame points from the perception steps, projected into the
camera as it is now; while the gripper holds the object they move with the tool (the object is
carried rigidly from the grasp pose), and once the gripper opens again they are no longer drawn
(the object has gone to the person).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from perception.types import CameraIntrinsics, FloatArray

#: Region and grasp colours (RGB), as in the Rerun recording and the legend on the page.
HUMAN_COLOR = (255, 140, 0)
ROBOT_COLOR = (30, 144, 255)
GRASP_COLOR = (0, 200, 60)
JPEG_QUALITY = 80
LIVE_SIZE = (320, 240)  # the page's images, px: a quarter of the wrist camera's pixels

#: The fixed third-person viewpoint: from the side of the table, the arm on the left, the
#: person on the right, the object between them.
SCENE_EYE = (0.62, -1.65, 0.9)
SCENE_TARGET = (0.64, 0.0, 0.18)
SCENE_FOV_DEG = 58.0


def scaled(K: CameraIntrinsics, width: int, height: int) -> CameraIntrinsics:
    """``K`` for the same field of view at ``width`` x ``height`` pixels."""
    sx, sy = width / K.width, height / K.height
    return replace(K, fx=K.fx * sx, fy=K.fy * sy, cx=K.cx * sx, cy=K.cy * sy, width=width,
                   height=height)


def intrinsics_for_fov(width: int, height: int, fov_deg: float) -> CameraIntrinsics:
    """A pinhole camera of ``width`` x ``height`` px and a vertical field of view [deg]."""
    f = height / (2.0 * np.tan(np.radians(fov_deg) / 2.0))
    return CameraIntrinsics(fx=f, fy=f, cx=width / 2.0, cy=height / 2.0, width=width,
                            height=height)


def look_at(eye: Any, target: Any, up: Any = (0.0, 0.0, 1.0)) -> FloatArray:
    """T_world_camera of an optical frame (z forward, x right, y down) at ``eye`` looking at
    ``target``."""
    eye, target = np.asarray(eye, float), np.asarray(target, float)
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, np.asarray(up, float))
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, z, eye
    return T


SCENE_T = look_at(SCENE_EYE, SCENE_TARGET)
SCENE_K = intrinsics_for_fov(*LIVE_SIZE, SCENE_FOV_DEG)


def project(points: Any, T_world_camera: FloatArray, K: CameraIntrinsics) -> np.ndarray:
    """Pixel (column, row) of the world points in front of the camera and inside its image,
    as an (N, 2) int array."""
    pts = np.asarray(points, float).reshape(-1, 3)
    if not len(pts):
        return np.zeros((0, 2), int)
    T = np.linalg.inv(T_world_camera)
    cam = pts @ T[:3, :3].T + T[:3, 3]
    front = cam[:, 2] > 1e-3
    cam = cam[front]
    u = K.fx * cam[:, 0] / cam[:, 2] + K.cx
    v = K.fy * cam[:, 1] / cam[:, 2] + K.cy
    inside = (u >= 0) & (u < K.width) & (v >= 0) & (v < K.height)
    return np.stack([u[inside], v[inside]], axis=1).astype(int)


def _gripper_outline(T_world_grasp: FloatArray, width: float) -> list[np.ndarray]:
    """Polylines of a parallel-jaw gripper at a grasp (x the closing axis, z the approach):
    the two fingers, the bar joining them and the approach stem, world frame."""
    half, finger, stem = max(width, 0.02) / 2.0 + 0.01, 0.045, 0.05
    local = [np.array([[-half, 0, 0], [-half, 0, -finger], [half, 0, -finger], [half, 0, 0]]),
             np.array([[0, 0, -finger], [0, 0, -finger - stem]])]
    return [pts @ T_world_grasp[:3, :3].T + T_world_grasp[:3, 3] for pts in local]


@dataclass
class _Carry:
    """The object as the gripper carries it: the transform applied to the perceived points."""

    regions_id: int | None = None  # the regions whose points were held and then let go
    offset: FloatArray | None = None  # T_world_tool_at_close^-1, while holding
    released: bool = False


class LiveView:
    """Renders and annotates the page's images for one session (its thread only)."""

    def __init__(self, robot: Any = None, size: tuple[int, int] = LIVE_SIZE) -> None:
        self.robot = robot
        self.size = size
        self._carry = _Carry()
        self._closed_before = False

    @staticmethod
    def can_render(platform: Any) -> bool:
        return callable(getattr(platform, "render", None)) and \
            callable(getattr(platform, "camera_pose", None))

    def carry_state(self, platform: Any, regions: Any, plan: Any) -> FloatArray | None:
        """The transform taking the perceived (world) points to where the object is now, or
        None when they are not to be drawn (the object has been let go). Call it after every
        tick: it follows the gripper closing and opening."""
        try:
            closing = bool(platform.gripper_state().closing)
        except Exception:  # a platform without a gripper reading: the points as perceived
            return np.eye(4)
        carry = self._carry
        if regions is not None and id(regions) != carry.regions_id and carry.released:
            carry.released = False  # a fresh look after a drop: new points
        if closing and not self._closed_before and plan is not None:
            carry.offset = np.linalg.inv(np.asarray(plan.T_world_grasp, float))
            carry.regions_id = None if regions is None else id(regions)
        elif not closing and self._closed_before:
            carry.offset = None
            carry.released = True
        self._closed_before = closing
        if carry.released:
            return None
        if carry.offset is None or self.robot is None:
            return np.eye(4)
        T_tool = np.asarray(self.robot.fk(np.asarray(platform.joint_positions(), float)))
        return T_tool @ carry.offset

    def camera(self, platform: Any, regions: Any = None, plan: Any = None,
               moved: FloatArray | None | bool = True) -> np.ndarray:
        """The wrist camera now, RGB, with the region points and the grasp drawn; ``moved``
        is `carry_state`'s answer for this tick (by default asked here)."""
        import cv2

        K_full = getattr(platform, "camera_intrinsics", None)
        from executive.sim.platform import D435I  # the simulated wrist camera

        K = scaled(K_full if isinstance(K_full, CameraIntrinsics) else D435I, *self.size)
        T_cam = np.asarray(platform.camera_pose(), float)
        image = np.ascontiguousarray(platform.render(T_cam, K).rgb[..., :3])
        if moved is True:
            moved = self.carry_state(platform, regions, plan)
        if moved is None or moved is False:
            return image
        layer = image.copy()
        if regions is not None:
            for points, colour in ((getattr(regions, "pc_human", None), HUMAN_COLOR),
                                   (getattr(regions, "pc_robot", None), ROBOT_COLOR)):
                if points is None or not len(points):
                    continue
                pts = np.asarray(points, float).reshape(-1, 3)[::max(1, len(points) // 3000)]
                pix = project(pts @ moved[:3, :3].T + moved[:3, 3], T_cam, K)
                layer[pix[:, 1], pix[:, 0]] = colour
                for du, dv in ((1, 0), (0, 1), (1, 1)):  # 2x2 dots: visible at 320 px
                    q = pix + (du, dv)
                    ok = (q[:, 0] < K.width) & (q[:, 1] < K.height)
                    layer[q[ok, 1], q[ok, 0]] = colour
        image = cv2.addWeighted(layer, 0.6, image, 0.4, 0.0)
        if plan is not None:
            T_grasp = moved @ np.asarray(plan.T_world_grasp, float)
            for line in _gripper_outline(T_grasp, float(getattr(plan, "width", 0.0) or 0.06)):
                T = np.linalg.inv(T_cam)
                cam = line @ T[:3, :3].T + T[:3, 3]
                if np.any(cam[:, 2] <= 1e-3):
                    continue
                uv = np.stack([K.fx * cam[:, 0] / cam[:, 2] + K.cx,
                               K.fy * cam[:, 1] / cam[:, 2] + K.cy], axis=1)
                cv2.polylines(image, [np.round(uv).astype(np.int32)], False, GRASP_COLOR, 2,
                              cv2.LINE_AA)
        return image

    def scene(self, platform: Any) -> np.ndarray:
        """The cell from the fixed third-person viewpoint, RGB."""
        K = scaled(SCENE_K, *self.size)
        return np.ascontiguousarray(platform.render(SCENE_T, K).rgb[..., :3])


def jpeg(rgb: np.ndarray, quality: int = JPEG_QUALITY) -> bytes:
    import cv2

    ok, buf = cv2.imencode(".jpg", cv2.cvtColor(np.asarray(rgb, np.uint8), cv2.COLOR_RGB2BGR),
                           [int(cv2.IMWRITE_JPEG_QUALITY), quality])
    if not ok:
        raise RuntimeError("could not encode the image as JPEG")
    return bytes(buf.tobytes())
