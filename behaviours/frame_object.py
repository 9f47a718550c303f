"""Frame object: a second look from further back when the object runs out of the image."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from py_trees.common import Status

from behaviours.common import HandoverLeaf
from behaviours.perceive import CameraMove, perceive_in, refill_scene
from executive.platform import CameraError
from motion.camera_view import plan_camera_view
from motion.exceptions import MotionError
from perception.exceptions import PerceptionError
from perception.framing import cut_sides, reframed_cameras
from perception.types import ObjectObservation


def _cuts(observation: ObjectObservation) -> int:
    K = observation.frame.intrinsics
    return len(cut_sides(observation.bbox, K.width, K.height))


class FrameObject(HandoverLeaf):
    """Takes a second look, from further back, at an object the first view cut at its border.

    With ``tree.second_look`` (off by default: see docs/benchmarks.md) the camera keeps its
    orientation, its axis through the cut part and backed off (`perception.framing`); the
    object is perceived again, and the view that cuts it on fewer sides (or, as often, shows
    more of it) is kept. Without it, ``tree.complete_cut_view`` (on) takes the same look but
    keeps the first view for everything chosen on it (regions, grasps) and adds what the second
    shows to the model of the object's extent alone (`ObjectObservation.completion_world`): a
    cut handle is otherwise missing from what the carry plans around and the separation guard
    keeps from the person. It never fails the tree: a second look that cannot be planned,
    finished in time or perceived keeps the first view and says so.
    """

    reads = ("object_name", "observation")
    writes = ("frame", "observation")

    def initialise(self) -> None:
        self._move = CameraMove()
        self._q_first = np.zeros(0)

    def _keep_first(self, why: str) -> Status:
        self.feedback_message = f"kept the first view: {why}"
        return Status.SUCCESS

    def step(self) -> Status:
        first: ObjectObservation = self.bb.observation
        tree = self.config.tree
        if not self._move.started and not (tree.second_look or tree.complete_cut_view):
            self.feedback_message = "no second look (tree.second_look is off)"
            return Status.SUCCESS
        if not self._move.started:
            poses = reframed_cameras(first.frame, first)
            if not poses:
                self.feedback_message = "the object is in full view"
                return Status.SUCCESS
            # where the first frame was taken: its view of the gripper is filtered there
            self._q_first = self.platform.joint_positions()
            try:
                traj = plan_camera_view(self.robot, self.scene, self.platform.joint_positions(),
                                        poses, self.config.tree.speed_scale,
                                        speed_limit=self.zone)
            except MotionError as exc:
                return self._keep_first(str(exc))
            self._move.start(self, traj)
        state = self._move.state(self)
        if state == "late":
            return self._keep_first("the arm did not reach the second look in time")
        if state != "there":
            self.feedback_message = ("moving back for a second look" if state == "moving"
                                     else "waiting for the arm to settle")
            return Status.RUNNING
        try:
            frame = self.platform.capture()
            second = perceive_in(self, frame)
        except (CameraError, PerceptionError) as exc:
            return self._keep_first(f"no second view: {exc}")
        if not tree.second_look:
            return self._complete(first, second)
        if (_cuts(second), -len(second.cloud_world)) > (_cuts(first), -len(first.cloud_world)):
            return self._keep_first(f"the second ({len(second.cloud_world)} points, box "
                                    f"{second.bbox}) showed less of it")
        self.bb.frame = frame
        self.bb.observation = second
        refill_scene(self, second)
        self.feedback_message = (f"second look: {len(second.cloud_world)} points, box "
                                 f"{second.bbox} (first {len(first.cloud_world)}, "
                                 f"{first.bbox})")
        return Status.SUCCESS

    def _complete(self, first: ObjectObservation, second: ObjectObservation) -> Status:
        """Keep the first view, its model of the object completed by the second's points."""
        completed = replace(first, completion_world=np.asarray(second.cloud_world, float).copy())
        self.bb.observation = completed
        refill_scene(self, completed, self._q_first)
        self.feedback_message = (f"kept the first view ({len(first.cloud_world)} points, box "
                                 f"{first.bbox}); its model completed by {len(second.cloud_world)}"
                                 f" points from a second (box {second.bbox})")
        return Status.SUCCESS
