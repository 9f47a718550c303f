"""Look where it fell: after a drop, a look at the table under the place the object left the
fingers, when the observation pose does not show it.

An object that slips out in the carry falls from wherever the arm was, often beside the
table's middle the observation pose looks at, and a round one rolls on. Deliver recorded the
tool's pose at the drop (``carry_drops``); this leaf moves the wrist camera to look at the
table below it (`perception.framing.cameras_looking_at`) and perceives there. Without a drop it
fails at once and leaves the session's reason as it was (the observation pose's "not found").
"""

from __future__ import annotations

import numpy as np
from py_trees.common import Status

from behaviours.common import HandoverLeaf
from behaviours.perceive import CameraMove, perceive_in, refill_scene
from executive.platform import CameraError
from motion.camera_view import CAMERA_FRAME, plan_camera_view
from motion.exceptions import MotionError
from perception.exceptions import PerceptionError
from perception.framing import cameras_looking_at

__all__ = ["LookWhereDropped"]


class LookWhereDropped(HandoverLeaf):
    """Moves the camera to look at the table below the last drop, and perceives the object
    there; fails, saying where it looked, when it is not seen there either."""

    reads = ("object_name", "carry_drops")
    writes = ("frame", "observation")

    def initialise(self) -> None:
        self._move = CameraMove()
        self._target: np.ndarray | None = None

    def step(self) -> Status:
        if not self._move.started:
            drops = self.recorded("carry_drops")
            if not drops:
                # nothing fell: the look from the observation pose said why it failed
                self.feedback_message = "nothing was dropped: no other place to look"
                return Status.FAILURE
            self._target = np.asarray(drops[-1].T_world_tool, float)[:3, 3].copy()
            self._target[2] = self.table_top
            q = self.platform.joint_positions()
            cameras = cameras_looking_at(self.robot.fk(q, CAMERA_FRAME), self._target)
            try:
                traj = plan_camera_view(self.robot, self.scene, q, cameras,
                                        self.config.tree.speed_scale, speed_limit=self.zone)
            except MotionError as exc:
                return self.fail(f"not seen from the observation pose, and no look where it "
                                 f"fell ({self._where()}): {exc}")
            self._move.start(self, traj)
        state = self._move.state(self)
        if state == "late":
            return self.fail(f"the arm did not reach the look where it fell "
                             f"({self._where()}) in time")
        if state != "there":
            self.feedback_message = (f"moving to look where it fell ({self._where()})"
                                     if state == "moving" else "waiting for the arm to settle")
            return Status.RUNNING
        try:
            frame = self.platform.capture()
            observation = perceive_in(self, frame)
        except (CameraError, PerceptionError) as exc:
            return self.fail(f"not seen from the observation pose, nor where it fell "
                             f"({self._where()}): {type(exc).__name__}: {exc}")
        self.bb.frame = frame
        self.bb.observation = observation
        refill_scene(self, observation)
        self.feedback_message = (f"found where it fell ({self._where()}): "
                                 f"{len(observation.cloud_world)} points")
        return Status.SUCCESS

    def _where(self) -> str:
        if self._target is None:
            return "?"
        return f"x {self._target[0]:.2f} m, y {self._target[1]:.2f} m"

    def terminate(self, new_status: Status) -> None:
        if new_status == Status.INVALID and self._move.started and self._platform is not None:
            self.platform.stop()
