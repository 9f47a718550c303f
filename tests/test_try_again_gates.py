"""The tree's gates for trying again: May fetch (a fetch again only after the object slipped
out of the fingers in the carry, with nothing in them) and May serve (another handover pose only
after no carry reached the last, with the object still held); neither over another step's
failure."""

from __future__ import annotations

from typing import TypeVar

import numpy as np
import py_trees
from py_trees.common import Status

from behaviours.context import NAMESPACE, LeafContext
from behaviours.may_fetch import MayFetch
from behaviours.may_serve import MayServe
from behaviours.records import CarryDrop, RefusedTarget
from executive.config import SessionConfig
from executive.platform import GripperState


class _Fingers:
    def __init__(self, width: float) -> None:
        self.width = width

    def gripper_state(self) -> GripperState:
        return GripperState(width=self.width, closing=True, moving=False)


Gate = TypeVar("Gate", MayFetch, MayServe)


def _gate(cls: type[Gate], tag: str, width: float) -> tuple[Gate, _Fingers]:
    """A gate set up on its own namespace over fingers ``width`` m apart."""
    fingers = _Fingers(width)
    leaf = cls("May fetch" if cls is MayFetch else "May serve")
    leaf.setup(context=LeafContext(platform=fingers,  # type: ignore[arg-type]
                                   config=SessionConfig(), namespace=f"{NAMESPACE}/{tag}"))
    return leaf, fingers


def _leaf(tag: str, width: float = 0.0) -> tuple[MayFetch, _Fingers]:
    return _gate(MayFetch, tag, width)


def _drop(tag: str, n: int) -> None:
    drops = tuple(CarryDrop(float(i), np.eye(4)) for i in range(n))
    py_trees.blackboard.Blackboard.set(f"{NAMESPACE}/{tag}/carry_drops", drops)


def _tick(leaf: MayFetch) -> Status:
    leaf.tick_once()
    return leaf.status


def test_the_first_fetch_always_starts() -> None:
    leaf, _ = _leaf("first", width=0.03)  # holding or not, nothing happened yet
    assert _tick(leaf) == Status.SUCCESS
    leaf.detach_blackboard()


def test_a_fetch_again_follows_only_a_drop_in_the_carry() -> None:
    leaf, _ = _leaf("drop")
    assert _tick(leaf) == Status.SUCCESS
    _drop("drop", 1)
    assert _tick(leaf) == Status.SUCCESS
    assert "slipped out" in leaf.feedback_message
    # the second fetch failed for another reason (no drop recorded): no third
    assert _tick(leaf) == Status.FAILURE
    leaf.detach_blackboard()


def test_another_failure_keeps_its_reason_as_the_sessions() -> None:
    leaf, _ = _leaf("other")
    board = py_trees.blackboard.Blackboard
    assert _tick(leaf) == Status.SUCCESS
    board.set(f"{NAMESPACE}/other/failure", "Track human: nobody seen")
    assert _tick(leaf) == Status.FAILURE
    assert board.get(f"{NAMESPACE}/other/failure") == "Track human: nobody seen"
    leaf.detach_blackboard()


def test_fingers_that_still_hold_something_never_go_looking() -> None:
    leaf, fingers = _leaf("held")
    assert _tick(leaf) == Status.SUCCESS
    _drop("held", 1)
    fingers.width = 0.02
    assert _tick(leaf) == Status.FAILURE
    assert "not empty" in py_trees.blackboard.Blackboard.get(f"{NAMESPACE}/held/failure")
    leaf.detach_blackboard()


# ------------------------------------------------------------------ another handover pose
def _serve(tag: str, width: float = 0.03) -> tuple[MayServe, _Fingers]:
    return _gate(MayServe, tag, width)


def _refuse(tag: str, n: int) -> None:
    refused = tuple(RefusedTarget(np.eye(4), "no collision-free carry") for _ in range(n))
    py_trees.blackboard.Blackboard.set(f"{NAMESPACE}/{tag}/refused_targets", refused)


def test_another_pose_follows_only_a_carry_that_could_not_be_planned() -> None:
    leaf, _ = _serve("serve")
    board = py_trees.blackboard.Blackboard
    board.set(f"{NAMESPACE}/serve/grasp_plan", object())
    assert _tick(leaf) == Status.SUCCESS
    _refuse("serve", 1)
    assert _tick(leaf) == Status.SUCCESS and "keeping clear" in leaf.feedback_message
    # the second carry ended otherwise (the person left): no third pose
    assert _tick(leaf) == Status.FAILURE
    # a new pick counts its own tries, whatever was refused before it
    board.set(f"{NAMESPACE}/serve/grasp_plan", object())
    assert _tick(leaf) == Status.SUCCESS
    assert _tick(leaf) == Status.FAILURE
    leaf.detach_blackboard()


def test_no_other_pose_once_the_fingers_hold_nothing() -> None:
    leaf, fingers = _serve("empty")
    py_trees.blackboard.Blackboard.set(f"{NAMESPACE}/empty/grasp_plan", object())
    assert _tick(leaf) == Status.SUCCESS
    _refuse("empty", 1)
    fingers.width = 0.0
    assert _tick(leaf) == Status.FAILURE
    leaf.detach_blackboard()


def test_with_nothing_dropped_there_is_no_other_place_to_look() -> None:
    # Look where it fell, the fallback of the look from the observation pose: without a drop
    # it fails at once, moves nothing and leaves the look's own reason as the session's
    from behaviours.look_where_dropped import LookWhereDropped

    leaf = LookWhereDropped("Look where it fell")
    leaf.setup(context=LeafContext(platform=_Fingers(0.0),  # type: ignore[arg-type]
                                   config=SessionConfig(), namespace=f"{NAMESPACE}/nowhere"))
    py_trees.blackboard.Blackboard.set(f"{NAMESPACE}/nowhere/failure",
                                       "Perceive: ObjectNotFoundError: no pixels")
    assert _tick(leaf) == Status.FAILURE  # type: ignore[arg-type]
    assert "no other place" in leaf.feedback_message
    assert py_trees.blackboard.Blackboard.get(f"{NAMESPACE}/nowhere/failure") == \
        "Perceive: ObjectNotFoundError: no pixels"
    leaf.detach_blackboard()
