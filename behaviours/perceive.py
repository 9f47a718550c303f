"""Perceive: the object's mask from the detector and its world-frame point cloud."""

from __future__ import annotations

import numpy as np
from py_trees.common import Status

from behaviours.common import HandoverLeaf
from motion.grasp_plan import TARGET
from perception.exceptions import ObjectNotFoundError
from perception.pointcloud import observe_object, obstacle_cloud, solid_columns
from perception.types import ObjectObservation, RGBDFrame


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
        others = self._build_scene(frame, mask, obs)
        self.feedback_message = (f"{len(obs.cloud_world)} points, box {obs.bbox}, "
                                 f"{others} obstacle points")
        return Status.SUCCESS

    def _build_scene(self, frame: RGBDFrame, mask: np.ndarray, obs: ObjectObservation) -> int:
        """The collision scene from this frame: table, object, anything else seen, and the
        person if one is tracked already."""
        scene = self.scene
        scene.clear()
        base = self.platform.camera_pose()  # a table centred under the view
        scene.set_table(obs.support_height, (float(base[0, 3]), float(base[1, 3])))
        scene.set_cloud(TARGET, solid_columns(obs.cloud_world, obs.support_height))
        seen = scene.outside_robot(obstacle_cloud(frame, mask, obs.support_height),
                                   self.platform.joint_positions())
        if len(seen):
            scene.set_cloud("other objects", solid_columns(seen, obs.support_height))
        others = len(seen)
        people = self.platform.people()
        if people:
            scene.set_person(people[0])
        return others
