"""Retreat: back off along the tool axis, then return to the observation pose (the moves
are planned by `motion.retreat.RetreatPlanner`; this leaf runs them with their deadlines, and
stops them on a contact `motion.contact_watch.ContactWatch` feels)."""

from __future__ import annotations

import numpy as np
from py_trees.common import Status

from behaviours.common import HandoverLeaf
from behaviours.records import RetreatContact, RetreatOutcome
from motion.contact_watch import Contact, ContactWatch
from motion.exceptions import MotionError
from motion.retreat import RetreatOptions, RetreatPlanner
from motion.speed_zone import held_reach
from motion.trajectory import JointTrajectory
from perception.types import FloatArray

# contacts a retreat moves off before it stays where it is: a second one means the way off
# the first met something too
MAX_CONTACTS = 2


class Retreat(HandoverLeaf):
    """Moves the arm away, leaving the gripper as it is (closed on a kept object), and back to
    the observation pose (also before a fresh look at the table).

    When no collision-free way home can be planned, or a move does not finish in time
    (blocked, or an arm lagging its trajectory), the arm stops and stays where it is, still,
    with whatever it holds: that is the safe state, so the step succeeds and says so (the
    ``retreat`` key and the feedback).

    Every move is watched for a contact (the wrist force changing by more than the arm's own
    motion explains): an object still caught in the open fingers, dragged along with the
    hand holding it. The arm then stops and moves a few centimetres off the contact, across
    the fingers' width or up, whichever the push allows, and plans home again from there; a
    contact on that way too, or no free way off, and it stays where it is.
    """

    writes = ("retreat",)

    def __init__(self, name: str, back_off: float = 0.08) -> None:
        super().__init__(name)
        self.back_off = back_off

    def initialise(self) -> None:
        self._planner: RetreatPlanner | None = None
        # already at the observation pose (a first look): nothing to do, not even backing off
        at_home = (self._platform is not None and self._scene is not None
                   and self._context is not None and self._context.robot is not None
                   and self.planner.at_home(self.platform.joint_positions()))
        self._moves: list[str] = [] if at_home else ["back", "home"]
        self._active = False
        self._watch = ContactWatch()
        self._contacts: list[RetreatContact] = []
        self._push: FloatArray | None = None  # world frame: how the contact pushed the tool

    @property
    def planner(self) -> RetreatPlanner:
        if self._planner is None:
            # a retreat holding the object comes after something went wrong, often a person's
            # push or lift that may have turned it in the fingers: the model of it is then
            # stale, so the zone is kept as if the object could lie anywhere within its reach
            zone = self.zone.widened(held_reach(self.scene.held_points))
            self._planner = RetreatPlanner(
                self.robot, self.scene, RetreatOptions(
                    back_off=self.back_off, home_velocity_scale=self.config.tree.speed_scale),
                speed_limit=zone)
        return self._planner

    def step(self) -> Status:
        while self._moves:
            if not self._active:
                try:
                    traj = self._plan(self._moves[0])
                except MotionError as exc:
                    self.platform.stop()
                    return self._stay(str(exc))
                if traj is None:
                    self._moves.pop(0)
                    continue
                self.platform.execute(traj)
                self._active = True
                self._watch.reset()
                self._deadline = self.platform.motion_time() + traj.duration + \
                    self.config.tree.tracking_margin
            if not self.platform.trajectory_done():
                # the commanded joints: a drag that moves the arm must not widen the threshold
                q_cmd = self.platform.setpoint()[0]
                q_now = self.platform.joint_positions()
                contact = self._watch.update(self.platform.now(), self.platform.wrench().force,
                                             q_cmd, float(np.max(np.abs(q_now - q_cmd))))
                if contact is not None:
                    return self._met(contact, self._push_of(contact, q_now, q_cmd))
                if self.platform.motion_time() > self._deadline:
                    # blocked or lagging: pushing on is no safer than stopping where it is
                    self.platform.stop()
                    return self._stay(f"the arm did not finish the {self._moves[0]} move in "
                                      "time (blocked or lagging): stopped where it is")
                self.feedback_message = f"retreating ({self._moves[0]})"
                return Status.RUNNING
            self._moves.pop(0)
            self._active = False
        self.bb.retreat = RetreatOutcome(True, contacts=tuple(self._contacts))
        self.feedback_message = ("retreated" if not self._contacts else
                                 f"retreated, moving off {len(self._contacts)} contact(s)")
        return Status.SUCCESS

    def _push_of(self, contact: Contact, q_now: FloatArray, q_cmd: FloatArray) -> FloatArray:
        """The way the contact pushes the tool, world frame: the force change, or, when the
        arm lagging its setpoint tripped the watch, the way the tool was held back from
        where it was sent (the force change may be small and point anywhere)."""
        if contact.lag:
            held_back = (self.robot.fk(q_now, "tool_frame")[:3, 3]
                         - self.robot.fk(q_cmd, "tool_frame")[:3, 3])
            if float(np.linalg.norm(held_back)) > 1e-4:
                return held_back
        return np.asarray(contact.change, float)

    def _met(self, contact: Contact, push: FloatArray) -> Status:
        """Stop on a contact; move off it along ``push`` (then home) or stay where it is."""
        self.platform.stop()  # holds where the arm is, not where it was sent: no spring
        move = self._moves[0]
        self._contacts.append(RetreatContact(
            t=contact.t, move=move,
            force_change=(float(contact.change[0]), float(contact.change[1]),
                          float(contact.change[2])),
            threshold=contact.threshold, lag=contact.lag))
        what = (f"a contact on the {move} move (the arm {contact.lag:.2f} rad behind its "
                "setpoint)" if contact.lag else
                f"a contact on the {move} move ({contact.magnitude:.0f} N over "
                f"{contact.threshold:.0f} N)")
        if len(self._contacts) >= MAX_CONTACTS:
            return self._stay(f"{what}, after moving off another: stopped where it is")
        self._push = push
        self._moves = ["escape", "home"]
        self._active = False
        self.feedback_message = f"{what}: stopped, moving off it"
        return Status.RUNNING

    def _stay(self, reason: str) -> Status:
        self.bb.retreat = RetreatOutcome(False, reason, contacts=tuple(self._contacts))
        self.feedback_message = f"staying where it is: {reason}"
        return Status.SUCCESS

    def _plan(self, move: str) -> JointTrajectory | None:
        q = self.platform.joint_positions()
        if move == "back":
            return self.planner.back_off(q)  # None: no straight way back, go home directly
        if move == "escape":
            if self._push is None:
                raise MotionError("a move off a contact with no contact felt")
            return self.planner.escape(q, self._push)
        planned, traj = self.planner.home(q)
        if planned == "up":  # blocked straight home (low over the table): rise, then home
            self._moves.insert(0, "up")
        return traj
