"""The wrist camera and the people seen in its frames, posed with the arm's joint angles.

A `CameraSource` gives frames and its hand-eye calibration; `Sources.capture` poses a
frame with the joint angles interpolated at its stamp: ``T_world_camera = fk(q,
"end_effector_link") @ T_endeffector_camera``. A `PeopleSource` (e.g. ``perception.
person_pose.PersonPoseEstimator``) turns the latest frame into keypoints.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from executive.gen3.config import Gen3Config
from executive.gen3.feedback import HISTORY
from executive.platform import CameraError, PlatformError
from motion.robot import RobotModel
from perception.types import CameraIntrinsics, FloatArray, HumanKeypoints, RGBDFrame

FOREIGN_STAMP = 0.5  # s: a frame stamp further than this outside the history is another clock


class CameraSource(Protocol):
    """A wrist camera: registered colour and depth, and where it sits on the wrist.

    Attributes
    ----------
    T_endeffector_camera
        Pose of the camera's optical frame (x right, y down, z along the view) in the arm's
        ``end_effector_link`` (the bracelet the camera mounts on), shape (4, 4) [m]: the
        hand-eye calibration.
    """

    T_endeffector_camera: FloatArray

    def read(self) -> tuple[NDArray[np.uint8], NDArray[np.float32], CameraIntrinsics, float]:
        """The next frame: rgb (H, W, 3) uint8, depth (H, W) float32 [m] (0 where invalid),
        intrinsics, and its capture stamp [s], on the platform's clock to pose the frame at
        that instant; a stamp on another clock (a camera's hardware clock) is replaced by
        the platform time at which ``read`` returned.

        Raises
        ------
        TimeoutError
            When no frame came in time.
        """
        ...


class PeopleSource(Protocol):
    """A person keypoint estimator working on the wrist camera's frames."""

    def people(self, frame: RGBDFrame) -> list[HumanKeypoints]:
        """People seen in ``frame``, world frame keypoints [m]."""
        ...


class Sources:
    """Frames from the wrist camera, posed, and the people in the latest one.

    Parameters
    ----------
    config
        ``people_frame_max_age``: how old a frame `people` reuses may be.
    camera
        The wrist camera; None: `capture` raises CameraError.
    people
        The person keypoint estimator; None: `people` returns [].
    q_at
        Joint angles at a stamp [rad] (from the recent feedback readings).
    kin, kin_lock
        The kinematics workspace that poses the frames, and the lock it is used under.
    clock
        Time source [s].
    """

    def __init__(self, config: Gen3Config, camera: CameraSource | None,
                 people: PeopleSource | None, q_at: Callable[[float], FloatArray],
                 kin: RobotModel, kin_lock: threading.Lock,
                 clock: Callable[[], float]) -> None:
        self.config = config
        self._camera = camera
        self._people_source = people
        self._q_at = q_at
        self._kin = kin
        self._kin_lock = kin_lock
        self._clock = clock
        self._last_frame: RGBDFrame | None = None
        self._people_cache: tuple[RGBDFrame, list[HumanKeypoints]] | None = None

    def capture(self) -> RGBDFrame:
        """A frame from the wrist camera, posed with the joint angles at its stamp
        (interpolated over the last second of readings).

        Raises
        ------
        CameraError
            No camera configured, a camera timeout, or a malformed frame.
        """
        cam = self._camera
        if cam is None:
            raise CameraError("no camera is configured on the Gen3 platform (camera=None)")
        try:
            rgb, depth, K, stamp = cam.read()  # noqa: N806
        except TimeoutError as exc:
            raise CameraError(f"the wrist camera timed out: {exc}") from exc
        rgb = np.asarray(rgb)
        depth = np.asarray(depth)
        shape = (K.height, K.width)
        if rgb.shape != (*shape, 3) or rgb.dtype != np.uint8:
            raise CameraError(f"the camera gave rgb {rgb.dtype} {rgb.shape}, expected uint8 "
                              f"{(*shape, 3)}")
        if depth.shape != shape or depth.dtype != np.float32:
            raise CameraError(f"the camera gave depth {depth.dtype} {depth.shape}, expected "
                              f"float32 {shape} in metres")
        t_read = self._clock()
        stamp = float(stamp)
        if not np.isfinite(stamp):
            raise CameraError(f"the camera gave a non-finite stamp {stamp}")
        if not t_read - HISTORY - FOREIGN_STAMP <= stamp <= t_read + FOREIGN_STAMP:
            stamp = t_read  # another clock: the frame is as recent as the read
        T_ee_cam = np.asarray(cam.T_endeffector_camera, float)  # noqa: N806
        if T_ee_cam.shape != (4, 4) or not np.all(np.isfinite(T_ee_cam)):
            raise PlatformError(f"T_endeffector_camera must be a finite 4x4 pose, got "
                                f"shape {T_ee_cam.shape}")
        q = self._q_at(stamp)
        with self._kin_lock:
            T_world_ee = self._kin.fk(q, "end_effector_link")  # noqa: N806
        frame = RGBDFrame(rgb=rgb, depth=depth, intrinsics=K,
                          T_world_camera=T_world_ee @ T_ee_cam, stamp=stamp)
        self._last_frame = frame
        return frame

    def people(self) -> list[HumanKeypoints]:
        """People in the latest frame (one captured now when the last is older than
        ``people_frame_max_age``); [] without a people source."""
        source = self._people_source
        if source is None:
            return []
        frame = self._last_frame
        if frame is None or float(self._clock()) - frame.stamp > \
                self.config.people_frame_max_age:
            frame = self.capture()
        cached = self._people_cache
        if cached is not None and cached[0] is frame:
            return list(cached[1])
        found = list(source.people(frame))
        self._people_cache = (frame, found)
        return list(found)


__all__ = ["FOREIGN_STAMP", "CameraSource", "PeopleSource", "Sources"]
