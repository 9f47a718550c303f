"""May serve: whether a handover pose may be computed and carried to (again).

The first try after each pick always may. A later one may only when every try before it, with
that grasp, ended with Deliver finding no carry to the pose (``refused_targets`` grew by one per
try) and the fingers still hold the object; Compute handover pose then keeps clear of the
refused poses. Any other end of a carry (a drop, the person gone, a protective stop) is not
mended by another pose: this leaf fails and the failing step's reason stays the session's.
"""

from __future__ import annotations

from typing import Any

from py_trees.common import Status

from behaviours.common import HandoverLeaf
from behaviours.execute_grasp import VerifyHeld

__all__ = ["MayServe"]


class MayServe(HandoverLeaf):
    """Lets the first pose search after a pick start, and a later one only after a carry that
    could not be planned."""

    reads = ("grasp_plan", "refused_targets")
    writes = ()

    def __init__(self, name: str) -> None:
        super().__init__(name)
        self._plan: Any = None  # the grasp the tries count for
        self._tries = 0
        self._refused_at_start = 0

    def step(self) -> Status:
        plan = self.bb.grasp_plan if self.bb.exists("grasp_plan") else None
        refused = len(self.recorded("refused_targets"))
        if plan is not self._plan:  # a new pick: its first try
            self._plan, self._tries, self._refused_at_start = plan, 0, refused
        self._tries += 1
        if self._tries == 1:
            self.feedback_message = "first handover pose for this grasp"
            return Status.SUCCESS
        if refused - self._refused_at_start < self._tries - 1:
            # the last try failed for another reason: leave its reason as the session's
            self.feedback_message = "the last carry was planned: no other pose"
            return Status.FAILURE
        if self.platform.gripper_state().width < VerifyHeld.min_width:
            return self.fail("the fingers closed on nothing: no other pose to carry to")
        self.feedback_message = (f"pose {self._tries}: no carry reached the last one, "
                                 "keeping clear of it")
        return Status.SUCCESS
