"""Perceive: the object's mask from the detector and its world-frame point cloud."""

from __future__ import annotations

from typing import Literal

from py_trees.common import Status

from behaviours.common import HandoverLeaf
from executive.platform import CameraError
from motion.planning_scene import populate_scene
from motion.trajectory import JointTrajectory
from perception.pointcloud import observe_object
from perception.types import FloatArray, ObjectObservation, RGBDFrame


def perceive_in(leaf: HandoverLeaf, frame: RGBDFrame) -> ObjectObservation:
    """The requested object in ``frame``: the detector's mask, its box and world-frame cloud."""
    name = leaf.bb.object_name
    return observe_object(frame, leaf.backends.detect(frame, name), name)


def refill_scene(leaf: HandoverLeaf, observation: ObjectObservation,
                 q: FloatArray | None = None) -> int:
    """Put the table, the object and what else the frame shows (and the person, if seen) in
    the collision scene; returns the count of other obstacle points. ``q`` (rad) is where the
    arm was when the frame was taken (its gripper is filtered from the view there): where it
    is now unless given."""
    people = leaf.platform.people()
    return populate_scene(leaf.scene, observation,
                          leaf.platform.joint_positions() if q is None else q,
                          people[0] if people else None)


class CameraMove:
    """The move of the wrist camera to another view, for the leaves that look again from
    elsewhere (Frame object, Look where it fell): started with a planned trajectory, then
    asked each tick whether the arm is there and still."""

    def __init__(self) -> None:
        self.started = False
        self._deadline = 0.0

    def start(self, leaf: HandoverLeaf, trajectory: JointTrajectory) -> None:
        leaf.platform.execute(trajectory)
        self.started = True
        self._deadline = (leaf.platform.motion_time() + trajectory.duration
                          + leaf.config.tree.tracking_margin)

    def state(self, leaf: HandoverLeaf) -> Literal["moving", "late", "settling", "there"]:
        """"late" (and the arm stopped) when it did not get there in time."""
        platform = leaf.platform
        if not platform.trajectory_done():
            if platform.motion_time() > self._deadline:
                platform.stop()
                return "late"
            return "moving"
        return "there" if platform.arm_still(0.02) else "settling"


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
        obs = perceive_in(self, frame)
        self.bb.frame = frame
        self.bb.observation = obs
        others = refill_scene(self, obs)
        self.feedback_message = (f"{len(obs.cloud_world)} points, box {obs.bbox}, "
                                 f"{others} obstacle points")
        return Status.SUCCESS
