"""May fetch: whether a fetch (pick, then carry) may start.

The first fetch of a session always may. A later one may only when every fetch before it ended
with the object slipping out of the fingers in the carry (Deliver's ``carry_drops``) and the
fingers hold nothing now: the object lies somewhere on or off the table, and the next look
finds it (or does not, and the session ends safely). Any other failure of a fetch (no grasp, no
person, a protective stop) is not undone by picking again, and a robot that still holds the
object must never go looking for it: then this leaf fails and the failing step's reason stays
the session's.
"""

from __future__ import annotations

from py_trees.common import Status

from behaviours.common import HandoverLeaf
from behaviours.execute_grasp import VerifyHeld

__all__ = ["MayFetch"]


class MayFetch(HandoverLeaf):
    """Lets the first fetch start, and a later one only after the object slipped out in a
    carry."""

    reads = ("carry_drops",)
    writes = ()

    def __init__(self, name: str) -> None:
        super().__init__(name)
        self._fetches = 0  # fetches this leaf let start or refused, this session

    def step(self) -> Status:
        self._fetches += 1
        if self._fetches == 1:
            self.feedback_message = "first fetch"
            return Status.SUCCESS
        if len(self.recorded("carry_drops")) < self._fetches - 1:
            # the last fetch failed for another reason: leave its reason as the session's
            self.feedback_message = "the last fetch did not end in a drop: no fetch again"
            return Status.FAILURE
        if self.platform.gripper_state().width >= VerifyHeld.min_width:
            return self.fail("the fingers are not empty after the drop: not fetching again")
        self.feedback_message = (f"fetch {self._fetches}: the object slipped out in the last "
                                 "carry, look for it on the table")
        return Status.SUCCESS
