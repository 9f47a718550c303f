"""The receiving person's right-arm keypoints from a real RGB-D frame (in place of AlphaPose).

Pipeline: a 2-D pose detector (`perception.pose_detectors`: :class:`MediaPipePoseDetector` or
:class:`OnnxPoseDetector`) gives pixel keypoints; `perception.pose_lifting.lift_keypoints` reads
each joint's depth and back-projects it to the world frame; `perception.person_tracking`'s
:class:`PersonTracker` smooths the 3-D keypoints and bridges short dropouts; here
:class:`PersonPoseEstimator` ties them into the platform's ``people()`` contract.
"""

from __future__ import annotations

import numpy as np

from perception.person_tracking import PersonTracker, max_joint_distance
from perception.pose_detectors import PoseDetector
from perception.pose_lifting import LiftOptions, PoseLiftError, lift_keypoints_or_raise
from perception.types import HumanKeypoints, RGBDFrame

# --- the platform's people() -------------------------------------------------------------------


class PersonPoseEstimator:
    """The platform's ``people()`` on real RGB-D frames.

    Parameters
    ----------
    detector : the 2-D pose detector.
    tracker : smooths and holds the receiving person; None reports raw per-frame lifts.
    lift : the lifting settings.
    """

    def __init__(
        self,
        detector: PoseDetector,
        tracker: PersonTracker | None = None,
        lift: LiftOptions | None = None,
    ) -> None:
        self.detector = detector
        self.tracker = tracker
        self.lift = lift if lift is not None else LiftOptions()
        self.last_rejections: list[str] = []
        """Why each detection of the last frame could not be lifted."""

    def people(self, frame: RGBDFrame) -> list[HumanKeypoints]:
        """People in the frame (world frame, m), the receiving person first.

        The receiving person is, without a tracker, the detection whose right shoulder is
        nearest the camera (the person facing the robot's wrist camera is the one reaching for
        the object). With a tracker it is the detection nearest the tracked person when within
        ``max_jump`` of it, else the one nearest the camera; it is returned smoothed (or held
        through a dropout). The other people follow unsmoothed, nearest the camera first.
        """
        self.last_rejections = []
        lifted: list[HumanKeypoints] = []
        for kp in self.detector.detect(frame.rgb):
            try:
                lifted.append(lift_keypoints_or_raise(
                    kp, frame.depth, frame.intrinsics, frame.T_world_camera,
                    stamp=frame.stamp, options=self.lift,
                ))
            except PoseLiftError as exc:
                self.last_rejections.append(str(exc))
        camera = np.asarray(frame.T_world_camera, dtype=np.float64)[:3, 3]
        lifted.sort(key=lambda p: float(np.linalg.norm(p.shoulder - camera)))
        if self.tracker is None:
            return lifted
        chosen: HumanKeypoints | None = None
        current = self.tracker.estimate
        if current is not None and lifted:
            nearest = min(lifted, key=lambda p: max_joint_distance(p, current))
            if max_joint_distance(nearest, current) <= self.tracker.options.max_jump:
                chosen = nearest
        if chosen is None and lifted:
            chosen = lifted[0]
        tracked = self.tracker.update(chosen, frame.stamp)
        others = [p for p in lifted if p is not chosen]
        return ([tracked] if tracked is not None else []) + others
