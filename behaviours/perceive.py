"""Perceive: the object's mask from the detector and its world-frame point cloud."""

from __future__ import annotations

import numpy as np
from py_trees.common import Status

from behaviours.common import HandoverLeaf
from motion.planning_scene import populate_scene
from perception.exceptions import ObjectNotFoundError
from perception.pointcloud import observe_object
from perception.types import RGBDFrame


def detect_by_segmentation(frame: RGBDFrame, name: str) -> np.ndarray:
    """The simulated detector: pixels of the instance whose class is ``name``."""
    if frame.segmentation is None or frame.instance_names is None:
        raise ObjectNotFoundError("this camera gives no instance segmentation to detect with")
    ids = [i for i, n in frame.instance_names.items() if n == name]
    if not ids:
        raise ObjectNotFoundError(f"the detector sees no {name!r}")
    return np.isin(frame.segmentation, ids)


class Perceive(HandoverLeaf):
    """Waits for the arm to be still, captures one frame and extracts the requested object."""

    reads = ("object_name",)
    writes = ("frame", "observation")

    def step(self) -> Status:
        if not self.platform.arm_still(0.02):
            self.feedback_message = "waiting for the arm to settle"
            return Status.RUNNING
        frame = self.platform.capture()
        mask = detect_by_segmentation(frame, self.bb.object_name)
        obs = observe_object(frame, mask, self.bb.object_name)
        self.bb.frame = frame
        self.bb.observation = obs
        people = self.platform.people()
        others = populate_scene(self.scene, obs, self.platform.joint_positions(),
                                people[0] if people else None)
        self.feedback_message = (f"{len(obs.cloud_world)} points, box {obs.bbox}, "
                                 f"{others} obstacle points")
        return Status.SUCCESS
