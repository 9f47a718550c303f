"""Execute grasp: open, move to pre-grasp, approach, close, lift; then check the object is held."""

from __future__ import annotations

import numpy as np
from py_trees.common import Status

from behaviours.common import HandoverLeaf
from behaviours.records import GraspAttempt, MissedGrasp
from motion.exceptions import MotionError, TrackingError
from motion.grasp_plan import GraspPlanOptions, plan_backout, plan_lift, plan_setdown
from motion.planning_scene import TARGET
from motion.trajectory import JointTrajectory

_PHASES = ("open", "to_pre", "approach", "close", "lift")


class ExecuteGrasp(HandoverLeaf):
    """Runs the planned grasp: open, approach, close and lift, each move within its deadline.

    An approach blocked short of the grasp (a finger on the table or the object) leaves the arm
    touching it: the leaf first backs the arm out along the approach axis, then fails, so the
    next grasp is planned from free space.

    A lift that does not finish (a lagging or blocked arm) leaves the object in the closed
    fingers, perhaps off the table: the leaf moves it back down to where it was taken, opens
    there, backs out, then fails. Where that set-down cannot be planned or does not finish, the
    fingers stay closed and the leaf fails; a later attempt then refuses to open them on the
    object (nobody holds it), so the pick ends and the tree retreats holding it.
    """

    reads = ("grasp_plan", "grasp_attempts", "observation", "missed_grasps")
    writes = ("grasp_attempts", "missed_grasps")

    # the arm may end the approach this far off its plan (fingers pressing on the object)
    replan_tolerance = 0.02  # rad
    # the set-down's deadline over its planned duration: it is the one move that lets go
    # safely, so an arm lagging its plan gets the time to finish it
    setdown_slack = 3.0

    def initialise(self) -> None:
        self._lift: JointTrajectory | None = None
        self._phase = 0
        self._started = False
        self._t0 = 0.0
        self._backout: JointTrajectory | None = None
        self._blocked = ""  # why the approach stopped, while backing out
        self._setdown: JointTrajectory | None = None
        self._opening = False  # opening on the object set down, before the back-out

    def _start(self, phase: str) -> None:
        plan = self.bb.grasp_plan
        if phase == "open":  # fully, or pre-shaped where open fingers would meet the table
            self.platform.gripper_open(plan.open_width)
        elif phase == "close":
            self.platform.gripper_close(plan.grip_force)
        elif phase == "lift":
            lift = plan.lift
            q = self.platform.joint_positions()
            if np.abs(q - plan.lift.positions[0]).max() > self.replan_tolerance:
                lift = plan_lift(self.robot, q, self.scene, self._plan_options(),
                                 speed_limit=self.zone)
            self._lift = lift
            self.platform.execute(lift)
        else:
            self.platform.execute(getattr(plan, phase))
        self._t0 = self.platform.motion_time()

    def _plan_options(self) -> GraspPlanOptions:
        """The options of the moves planned here, from where the arm is."""
        return GraspPlanOptions(velocity_scale=self.config.tree.speed_scale)

    def _gripper_done(self, elapsed: float) -> bool:
        """An opening or closing begun ``elapsed`` s ago has stopped (or run out of time)."""
        return elapsed > 0.3 and not self.platform.gripper_state().moving or elapsed > 2.0

    def _finished(self, phase: str) -> bool:
        elapsed = self.platform.motion_time() - self._t0
        if phase in ("open", "close"):
            return self._gripper_done(elapsed)
        traj = self._lift if phase == "lift" and self._lift is not None \
            else getattr(self.bb.grasp_plan, phase)
        limit = traj.duration + self.config.tree.tracking_margin
        if elapsed > limit:
            raise TrackingError(f"the arm did not finish the {phase} move within {limit:.1f} s")
        return self.platform.trajectory_done()

    def step(self) -> Status:
        if self._backout is not None:
            return self._backing_out()
        if self._setdown is not None or self._opening:
            return self._setting_down()
        while self._phase < len(_PHASES):
            phase = _PHASES[self._phase]
            if not self._started:
                if phase == "open" and self._holding():
                    return self.fail("the fingers are still closed on the object (a set-down "
                                     "that did not finish): not opening them with nobody "
                                     "holding it")
                self._start(phase)
                self._started = True
            try:
                finished = self._finished(phase)
            except TrackingError as exc:
                if phase == "lift":
                    return self._start_setdown(f"{type(exc).__name__}: {exc}")
                if phase != "approach":
                    raise
                return self._start_backout(f"{type(exc).__name__}: {exc}")
            if not finished:
                self.feedback_message = phase
                return Status.RUNNING
            self._phase += 1
            self._started = False
        return Status.SUCCESS

    def _holding(self) -> bool:
        """The fingers were last closed and stopped apart: on the object."""
        state = self.platform.gripper_state()
        return state.closing and state.width >= VerifyHeld.min_width

    def _start_setdown(self, failed: str) -> Status:
        """Move the object the unfinished lift holds back down to where it was taken
        (RUNNING), or fail with the fingers closed when that cannot be planned."""
        self.platform.stop()
        try:
            setdown = plan_setdown(self.robot, self.platform.joint_positions(),
                                   self.bb.grasp_plan.T_world_grasp, self.scene,
                                   self._plan_options(), speed_limit=self.zone)
        except MotionError as exc:
            return self.fail(f"{failed}; no set-down ({exc}): the fingers stay closed")
        self._setdown, self._blocked = setdown, failed
        self.platform.execute(setdown)
        self._t0 = self.platform.motion_time()
        self.feedback_message = "setting the object down where it was taken"
        return Status.RUNNING

    def _setting_down(self) -> Status:
        now = self.platform.motion_time()
        if self._setdown is not None:
            limit = self.setdown_slack * self._setdown.duration + self.config.tree.tracking_margin
            if self.platform.trajectory_done():
                self._setdown, self._opening = None, True
                self.platform.gripper_open(self.bb.grasp_plan.open_width)
                self._t0 = now
            elif now - self._t0 > limit:
                self.platform.stop()
                return self.fail(f"{self._blocked}; the set-down did not finish within "
                                 f"{limit:.1f} s: the fingers stay closed")
            self.feedback_message = "setting the object down where it was taken"
            return Status.RUNNING
        if self._gripper_done(now - self._t0):
            self._opening = False
            return self._start_backout(f"{self._blocked}; set the object down where it was "
                                       "taken", missed=None)
        self.feedback_message = "opening on the object set down"
        return Status.RUNNING

    def _start_backout(self, blocked: str, missed: str | None = "approach blocked") -> Status:
        """Back out along the approach (RUNNING), or fail when no back-out can be planned.
        Either way later looks skip the grasp and its near twins when ``missed`` says why."""
        self.platform.stop()
        if missed is not None:
            self.add_record("missed_grasps", MissedGrasp.seen(
                self.bb.grasp_plan.T_world_grasp, self.bb.observation.cloud_world, missed))
        try:
            backout = plan_backout(self.robot, self.platform.joint_positions(), self.scene,
                                   self._plan_options(), speed_limit=self.zone)
        except MotionError as exc:
            return self.fail(f"{blocked}; no back-out: {exc}")
        self._backout, self._blocked = backout, blocked
        self.platform.execute(backout)
        self._t0 = self.platform.motion_time()
        self.feedback_message = "backing out along the approach"
        return Status.RUNNING

    def _backing_out(self) -> Status:
        assert self._backout is not None
        if self.platform.trajectory_done():
            return self.fail(f"{self._blocked}; backed out along the approach")
        limit = self._backout.duration + self.config.tree.tracking_margin
        if self.platform.motion_time() - self._t0 > limit:
            return self.fail(f"{self._blocked}; the back-out did not finish within {limit:.1f} s")
        self.feedback_message = "backing out along the approach"
        return Status.RUNNING

    def fail(self, reason: str) -> Status:
        phase = _PHASES[min(self._phase, len(_PHASES) - 1)]
        self.bb.grasp_attempts = (*self.bb.grasp_attempts,
                                  GraspAttempt("execute", reason, phase=phase))
        return super().fail(reason)

    def terminate(self, new_status: Status) -> None:
        if new_status in (Status.INVALID, Status.FAILURE) and self._platform is not None:
            self.platform.stop()


class VerifyHeld(HandoverLeaf):
    """The object is held when the closed fingers stopped apart (not on each other).

    Fingers that closed on nothing mean the object is not where it was seen (it slipped out,
    fell, or was moved): the rest of the ranking is as stale as that grasp, so none of it is
    tried and the pick starts again from a fresh look, which skips that grasp's near twins
    (``missed_grasps``, relative to the object's centroid).
    """

    reads = ("grasp_attempts", "grasp_plan", "ranking", "observation", "missed_grasps")
    writes = ("grasp_attempts", "grasp_cursor", "missed_grasps")

    min_width = 0.003  # m: below this the fingers closed on nothing

    def step(self) -> Status:
        state = self.platform.gripper_state()
        if state.width < self.min_width:
            self.platform.gripper_open()
            self.bb.grasp_attempts = (*self.bb.grasp_attempts,
                                      GraspAttempt("verify", "closed on nothing"))
            self.bb.grasp_cursor = len(self.bb.ranking.grasps)
            self.add_record("missed_grasps", MissedGrasp.seen(
                self.bb.grasp_plan.T_world_grasp, self.bb.observation.cloud_world))
            return self.fail(f"the fingers closed to {state.width * 1000:.1f} mm: nothing held")
        plan = self.bb.grasp_plan
        if TARGET in self.scene.obstacles:
            # the object now moves with the arm; it is checked as part of it
            self.scene.pick(TARGET, plan.T_world_grasp)
        self.feedback_message = f"held at {state.width * 1000:.1f} mm"
        return Status.SUCCESS
