"""Release on pull against a scripted platform: the gripper opens only with a person there."""

from __future__ import annotations

from dataclasses import dataclass, field
from types import SimpleNamespace

import numpy as np
import py_trees
from py_trees.common import Status

from behaviours.context import NAMESPACE, LeafContext
from behaviours.release_on_pull import ReleaseOnPull
from executive.config import SessionConfig
from executive.platform import GripperState, Wrench
from motion.collision import CollisionScene
from motion.robot import RobotModel
from perception.types import HumanKeypoints

HAND_POINT = np.array([0.7, 0.1, 0.2])


@dataclass
class _Platform:
    """Only what the leaf uses; ``script(t)`` gives (force, wrist, finger width) at time t."""

    script: object
    t: float = 0.0
    opened_at: float | None = None
    log: list[str] = field(default_factory=list)

    def now(self) -> float:
        return self.t

    def arm_still(self, tol: float) -> bool:
        return True

    def joint_positions(self) -> np.ndarray:
        return np.zeros(7)  # the arm stands still at the handover pose

    def wrench(self) -> Wrench:
        force, _, _ = self.script(self.t)  # type: ignore[operator]
        return Wrench(force=np.asarray(force, float), torque=np.zeros(3), stamp=self.t)

    def people(self) -> list[HumanKeypoints]:
        _, wrist, _ = self.script(self.t)  # type: ignore[operator]
        if wrist is None:
            return []
        w = np.asarray(wrist, float)
        return [HumanKeypoints(shoulder=w + [0.3, 0, 0.3], elbow=w + [0.15, 0, 0.1], wrist=w,
                               stamp=self.t)]

    def gripper_state(self) -> GripperState:
        _, _, width = self.script(self.t)  # type: ignore[operator]
        if self.opened_at is not None:
            width = 0.08
        return GripperState(width=width, closing=self.opened_at is None, moving=False)

    def gripper_open(self, width: float | None = None) -> None:
        self.opened_at = self.t


_SCENE = CollisionScene(RobotModel())


def _run(script: object, seconds: float = 20.0) -> tuple[Status, _Platform, ReleaseOnPull]:
    py_trees.blackboard.Blackboard.clear()
    writer = py_trees.blackboard.Client(name="test", namespace=NAMESPACE)
    writer.register_key("target", access=py_trees.common.Access.WRITE)
    writer.target = SimpleNamespace(hand_point=HAND_POINT)
    platform = _Platform(script)
    leaf = ReleaseOnPull("Release on pull")
    leaf.setup(context=LeafContext(platform=platform, config=SessionConfig(), scene=_SCENE))
    status = Status.RUNNING
    while platform.t < seconds:
        leaf.tick_once()
        status = leaf.status
        if status != Status.RUNNING:
            break
        platform.t += 1.0 / 30.0
    return status, platform, leaf


BASE = np.array([0.0, 0.0, -3.0])  # the held object's weight, N


def test_a_pull_with_the_wrist_at_the_object_opens() -> None:
    def script(t: float):
        pull = [8.0, 0.0, 0.0] if t > 1.0 else [0.0, 0.0, 0.0]
        return BASE + pull, HAND_POINT, 0.03

    status, platform, _ = _run(script)
    assert status == Status.SUCCESS
    assert platform.opened_at is not None and platform.opened_at > 1.0


def test_a_pull_with_nobody_at_the_object_keeps_it() -> None:
    def script(t: float):
        return BASE + [12.0, 0.0, 0.0], HAND_POINT + [0.5, 0.0, 0.0], 0.03

    status, platform, leaf = _run(script)
    assert status == Status.FAILURE and platform.opened_at is None
    assert "no pull" in leaf.feedback_message


def test_pulled_out_after_the_person_came_opens_the_empty_fingers() -> None:
    def script(t: float):
        if t < 1.01:
            return BASE, HAND_POINT, 0.03
        if t < 1.14:
            # the pull (towards the shoulder, +x) on its way past the threshold for a few
            # readings: more than half of it, the right way, with the hand at the object
            return BASE + [4.0, 0.0, 0.0], HAND_POINT, 0.03
        # the person has taken it and is already 30 cm away; the fingers closed on nothing
        return np.zeros(3), HAND_POINT + [0.3, 0.0, 0.0], 0.0

    status, platform, _ = _run(script)
    assert status == Status.SUCCESS and platform.opened_at is not None
    assert platform.opened_at > 1.14
    release = py_trees.blackboard.Blackboard.get(f"{NAMESPACE}/release")
    assert release.pulled_out is True


def test_fingers_closing_after_the_person_came_without_a_pull_stay_closed() -> None:
    def script(t: float):
        if t < 1.0:
            return BASE, HAND_POINT, 0.03
        # the object left the fingers but no pull was ever seen (pushed or knocked out)
        return np.zeros(3), HAND_POINT + [0.3, 0.0, 0.0], 0.0

    status, platform, leaf = _run(script)
    assert status == Status.FAILURE and platform.opened_at is None
    assert "without a pull" in leaf.feedback_message


def test_a_slip_with_nobody_there_fails_without_opening() -> None:
    def script(t: float):
        return (BASE, None, 0.03) if t < 1.0 else (np.zeros(3), None, 0.0)

    status, platform, leaf = _run(script)
    assert status == Status.FAILURE and platform.opened_at is None
    assert "slipped" in leaf.feedback_message


def test_one_pull_like_jolt_as_the_object_is_shoved_out_keeps_the_gripper_closed() -> None:
    def script(t: float):
        if t < 1.01:
            return BASE, HAND_POINT, 0.03
        if t < 1.04:  # the object leaving the fingers jolts the wrench the pull's way once
            return BASE + [9.0, 0.0, 0.0], HAND_POINT, 0.03
        return np.zeros(3), HAND_POINT, 0.0

    status, platform, leaf = _run(script)
    assert status == Status.FAILURE and platform.opened_at is None
    assert "without a pull" in leaf.feedback_message


def test_a_pull_like_change_while_the_fingers_close_in_is_no_pull() -> None:
    def script(t: float):
        if t < 1.0:
            return BASE, HAND_POINT, 0.030
        # the object slides: the fingers close in by 1.5 mm and then hold there, the wrench
        # changes by its weight leaving them, the pull's way
        return BASE + [9.0, 0.0, 0.0], HAND_POINT, 0.0275

    status, platform, leaf = _run(script)
    assert status == Status.FAILURE and platform.opened_at is None
    assert "without a pull" in leaf.feedback_message
