"""Perceive: the object's mask from the detector and its world-frame point cloud."""

from __future__ import annotations

from py_trees.common import Status

from behaviours.common import HandoverLeaf
from executive.platform import CameraError
from motion.planning_scene import populate_scene
from perception.pointcloud import observe_object


class Perceive(HandoverLeaf):
    """Waits for the arm to be still, captures one frame and extracts the requested object.

    A camera drops frames now and then: a missing frame is waited for on the next ticks, up to
    ``tree.frame_timeout``."""

    reads = ("object_name",)
    writes = ("frame", "observation")

    def initialise(self) -> None:
        self._first_miss: float | None = None
        self._missed = 0

    def step(self) -> Status:
        if not self.platform.arm_still(0.02):
            self.feedback_message = "waiting for the arm to settle"
            return Status.RUNNING
        try:
            frame = self.platform.capture()
        except CameraError as exc:
            now = self.platform.now()
            self._first_miss = now if self._first_miss is None else self._first_miss
            self._missed += 1
            if now - self._first_miss > self.config.tree.frame_timeout:
                return self.fail(f"no camera frame for {now - self._first_miss:.1f} s "
                                 f"({self._missed} missed): {exc}")
            self.feedback_message = f"waiting for a camera frame ({self._missed} missed)"
            return Status.RUNNING
        mask = self.backends.detect(frame, self.bb.object_name)
        obs = observe_object(frame, mask, self.bb.object_name)
        self.bb.frame = frame
        self.bb.observation = obs
        people = self.platform.people()
        others = populate_scene(self.scene, obs, self.platform.joint_positions(),
                                people[0] if people else None)
        self.feedback_message = (f"{len(obs.cloud_world)} points, box {obs.bbox}, "
                                 f"{others} obstacle points")
        return Status.SUCCESS
