"""Deliver: carry the held object to the handover pose, following the person's hand.

The carry is a collision-checked TOPP-RA trajectory to the pose computed for the person. When
the person's wrist moves more than ``motion.retarget_threshold`` from where it was when that
pose was computed, the goal moves with it: the tool pose is shifted by the wrist's
displacement, converted to joints by IK seeded with the current goal, and the arm switches to
ruckig's online re-targeting from the state it is being commanded (smooth across the switch
and every later jump). Each new goal's ruckig path is collision-checked before it is used; a
goal that cannot be served is skipped and the last good one kept.

Each re-targeted move is slowed until the tool keeps the reduced speed wherever it is near
the person (`motion.speed_zone.retarget_within_zone`), and streamed with those limits. The
arm comes to a smooth stop, and the step fails, when the person is lost for
``LOST_PERSON_TIMEOUT`` s. A person who takes hold of the object on its way (their hand at its
handle, the wrist force changing by more than the release threshold within a fraction of a
second) stops the arm smoothly where it is, so it does not drag their hand along; the step then
succeeds and the release follows. So does a hand at the object whose pull takes it clean out of
the fingers before the pull has lasted the hold time (the fingers close on nothing right after
such a force change): the person has it. Fingers that close on nothing otherwise are a slip:
the arm stops, the drop is recorded (``carry_drops``) and the step fails, so the tree may pick
the object up from the table again (trees/handover.xml, "Fetch").
A person whose body comes too close is the separation guard's
business (`executive/guard.py`): it holds the arm, and the goal is not followed meanwhile.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from py_trees.common import Status

from behaviours.common import HandoverLeaf
from behaviours.execute_grasp import VerifyHeld
from behaviours.records import CarryDrop, Delivery, RefusedTarget
from motion.collision import CollisionError
from motion.exceptions import MotionError, PlanningError
from motion.grasp_plan import CARRY_IGNORE, plan_carry
from motion.ik import IKOptions, pose_error, solve_ik
from motion.retarget import JointRetargeter, RetargetOptions
from motion.speed_zone import retarget_within_zone
from perception.pointcloud import nearest_distance, transform_points
from perception.pull_detection import PullDetector, PullDetectorOptions, PullSample
from perception.types import FloatArray, HumanKeypoints

LOST_PERSON_TIMEOUT = 1.0  # s without the person before delivery stops
MAX_SHIFT = 0.35  # m: a hand further from where the pose was computed is not followed
PULL_WINDOW = 0.4  # s over which a change of wrist force counts as a person's pull
# A hand holding the handle has its wrist about a hand's length (0.08 m) from it: a wrist
# further away is reaching or waiting, whatever the force does
TAKE_HOLD_DISTANCE = 0.11  # m
# While the arm moves, the wrist estimate changes with its configuration and the load's
# inertia: the threshold grows by this much per radian of the largest joint change in the
# window (docs/calibration.md)
MOVING_SHIFT = 25.0  # N/rad
# fingers closing past the object count as pulled out only this soon after a hand at the
# handle was seen pulling (here and in the release) ...
PULLED_OUT_WINDOW = 0.5  # s
# ... a hand at the object meaning its wrist this near some point of the held cloud: a hand's
# length, and the parts of the object the camera did not see (a wrist holding a paintbrush's
# handle was 0.112 m from the nearest point of its cloud)
PULLED_OUT_REACH = 0.15  # m
# ... and the change pointing within 60 degrees of the person's pull (cosine), as the release
# asks: an object slipping out on its own takes its weight off the wrist, upwards
PULLED_OUT_ALIGNMENT = 0.5



class Deliver(HandoverLeaf):
    """Carries the held object to the handover pose, following the person's hand.

    It stops where a person takes hold of the object on the way.
    """

    reads = ("target", "observation", "grasp_plan", "person", "carry_drops", "refused_targets")
    writes = ("target", "delivery", "carry", "carry_drops", "refused_targets")

    def initialise(self) -> None:
        self._started = False
        self._last_seen = 0.0
        self._retargeter: JointRetargeter | None = None
        self._stopping: str | None = None
        self._shift = np.zeros(3)
        self._goal_q: FloatArray | None = None
        self._retargets = 0
        self._peak_shift = 0.0
        self._reach: tuple[float, float] | None = None  # tool vs goal at the end, m and rad
        self._skipped: dict[str, int] = {}
        self._before_hold: tuple[tuple[float, ...], tuple[float, ...]] | None = None
        self._forces: list[tuple[float, FloatArray, FloatArray]] = []  # (t, force, q)
        self._hold: PullDetector | None = None  # the take-hold detector, made on first use
        self._was_candidate = False
        self._pulling_at: float | None = None  # last time a hand at the object pulled on it
        self._taken_hold = False
        self._arrived_early = False  # stopped where the person took hold

    def _handle(self, T_world_tool_now: FloatArray) -> FloatArray:
        """Where the part the person holds is now, world frame, m (the target's hand point
        carried along with the tool)."""
        target = self.bb.target
        T_goal = np.asarray(target.T_world_tool, float)
        local = T_goal[:3, :3].T @ (np.asarray(target.hand_point, float) - T_goal[:3, 3])
        return T_world_tool_now[:3, :3] @ local + T_world_tool_now[:3, 3]

    def _person_took_hold(self, person: HumanKeypoints | None, now: float) -> bool:
        """A hand at the object's handle (wrist within ``TAKE_HOLD_DISTANCE``) pulling on it:
        the wrist force changed within ``PULL_WINDOW`` by more than the release threshold plus
        ``MOVING_SHIFT`` per radian the arm moved meanwhile, for the release's hold time
        (`perception.pull_detection.PullDetector`, the arm moving). The change over a short
        window, not a difference from a baseline taken elsewhere: the wrist estimate shifts by
        several newtons with the arm's configuration along a carry. Any direction counts:
        stopping the arm is always safe."""
        force = self.platform.wrench().force
        q = self.platform.joint_positions()
        self._forces.append((now, force, q))
        self._forces = [x for x in self._forces if now - x[0] <= PULL_WINDOW]
        if person is None or now - self._forces[0][0] < 0.5 * PULL_WINDOW:
            if self._hold is not None:
                self._hold.reset()
            return False
        cfg = self.config.release
        if self._hold is None:
            self._hold = PullDetector(PullDetectorOptions(
                threshold=cfg.threshold, hold_time=cfg.hold_time,
                hand_distance=TAKE_HOLD_DISTANCE, min_alignment=-1.0,
                shift_per_rad=MOVING_SHIFT, require_still=False),
                self._forces[0][1], self._forces[0][2])
        self._hold.set_reference(self._forces[0][1], self._forces[0][2])
        T_now = self.robot.fk(q, "tool_frame")
        evidence = self._hold.update(PullSample(
            t=now, force=force, q=q, handle=self._handle(T_now),
            wrist=np.asarray(person.wrist, float), shoulder=np.asarray(person.shoulder, float),
            arm_still=False))
        if evidence.candidate and not self._was_candidate:
            # the force just before the pull, and where the arm was: the release's reference
            self._before_hold = (tuple(self._forces[0][1].tolist()),
                                 tuple(self._forces[0][2].tolist()))
        self._was_candidate = evidence.candidate
        # a hand anywhere on the object (people take a handle where it suits them, not at
        # its centre) with the force changing as much, the way they would pull: if the fingers
        # then close on nothing, it was pulled out of them
        if (evidence.change > evidence.threshold
                and evidence.alignment >= PULLED_OUT_ALIGNMENT
                and self._wrist_at_object(person.wrist, T_now)):
            self._pulling_at = now
        return evidence.pull

    def _wrist_at_object(self, wrist: FloatArray, T_world_tool: FloatArray) -> bool:
        """The wrist within ``PULLED_OUT_REACH`` of some point of the held object."""
        held = self.scene.held_points
        if held is None or not len(held):
            return False
        return nearest_distance(transform_points(T_world_tool, held), wrist) <= PULLED_OUT_REACH

    # ------------------------------------------------------------------ helpers
    def _make_retargeter(self, options: RetargetOptions | None = None) -> JointRetargeter:
        """A retargeter starting from the commanded state, so the switch is smooth."""
        q, qd, qdd = self.platform.setpoint()
        opts = options or RetargetOptions(velocity_scale=self.config.tree.speed_scale)
        r = JointRetargeter(self.robot.v_max, self.robot.a_max, self.platform.control_period,
                            opts)
        r.reset(q, qd, qdd)
        return r

    def _smooth_stop(self, reason: str) -> None:
        if self._stopping is not None:
            return
        self._stopping = reason
        if self._retargeter is None:
            self._retargeter = self._make_retargeter()
            self._retargeter.stop()
            self.platform.servo(self._retargeter)
        else:
            self._retargeter.stop()

    def _follow(self, person: HumanKeypoints) -> None:
        """Move the goal with the person's wrist, when it moved enough and can be served."""
        wrist0 = self.bb.person.wrist
        shift = np.asarray(person.wrist, float) - wrist0
        # never lower the offer below the height chosen with the table's clearance
        shift[2] = max(shift[2], 0.0)
        if np.linalg.norm(shift - self._shift) < self.config.motion.retarget_threshold:
            return
        if np.linalg.norm(shift) > MAX_SHIFT:
            self._skip(f"the hand moved {np.linalg.norm(shift):.2f} m, beyond {MAX_SHIFT} m")
            return
        T = self._T0.copy()
        T[:3, 3] += shift
        assert self._goal_q is not None
        ik = solve_ik(self.robot, T, q_seed=self._goal_q, options=IKOptions(restarts=2))
        if not ik.success:
            self._skip("the moved goal is out of reach")
            return
        q, qd, qdd = self.platform.setpoint()
        try:
            # slowed until the tool keeps the reduced speed, then checked: what is streamed
            # is exactly this trajectory until the next re-target
            path, opts = retarget_within_zone(
                self.zone, q, qd, qdd, ik.q, self.robot.v_max, self.robot.a_max,
                RetargetOptions(velocity_scale=self.config.tree.speed_scale),
                self.platform.control_period)
            self.scene.check_trajectory(path, "the re-targeted carry", ignore=CARRY_IGNORE)
        except MotionError as exc:
            self._skip(exc)
            return
        self._retargeter = self._make_retargeter(opts)
        self._retargeter.set_target(ik.q)
        self.platform.servo(self._retargeter)
        self.bb.carry = path
        target = self.bb.target
        self.bb.target = replace(target, T_world_tool=T, q_robot=ik.q,
                                 hand_point=target.hand_point + (shift - self._shift))
        self._shift = shift
        self._goal_q = ik.q
        self._deadline = (self.platform.motion_time() + path.duration
                          + self.config.tree.tracking_margin)
        self._retargets += 1
        self._peak_shift = max(self._peak_shift, float(np.linalg.norm(shift)))

    def _skip(self, reason: str | Exception) -> None:
        """Count a goal that could not be served, by kind (collision pairs by their names)."""
        if isinstance(reason, CollisionError):
            key = f"collides: {reason.contact}"
        else:
            key = str(reason)
        self._skipped[key] = self._skipped.get(key, 0) + 1

    def _delivery(self) -> Delivery:
        force, q = self._before_hold if self._before_hold is not None else (None, None)
        reach = self._reach or (None, None)
        return Delivery(retargets=self._retargets, skipped=dict(self._skipped),
                        peak_shift_m=self._peak_shift, taken_early=self._arrived_early,
                        force_before_hold=force, q_before_hold=q,
                        reach_error_m=reach[0], reach_error_rad=reach[1])

    def _measure_reach(self) -> None:
        """The tool's error against the goal it is served, from the measured joints."""
        T_now = self.robot.fk(self.platform.joint_positions(), "tool_frame")
        self._reach = pose_error(np.asarray(self.bb.target.T_world_tool, float), T_now)

    # ------------------------------------------------------------------ tick
    def step(self) -> Status:
        now = self.platform.now()
        if not self._started:
            target = self.bb.target
            try:
                traj = plan_carry(self.robot, self.platform.joint_positions(), target.q_robot,
                                  self.scene, self.config.tree.speed_scale,
                                  speed_limit=self.zone)
            except PlanningError as exc:
                # no motion started: the tree may look for another pose (trees/handover.xml,
                # "Serve"), which keeps clear of this one
                self.add_record("refused_targets", RefusedTarget(
                    np.array(target.T_world_tool, float), str(exc)[:500]))
                return self.fail(f"{type(exc).__name__}: {exc}")
            self.platform.execute(traj)
            self.bb.carry = traj
            self._started = True
            self._last_seen = now
            self._T0 = np.array(target.T_world_tool, float)
            self._goal_q = np.array(target.q_robot, float)
            self._deadline = (self.platform.motion_time() + traj.duration
                              + self.config.tree.tracking_margin)
        self.bb.delivery = self._delivery()

        if self._stopping is not None:
            if self.platform.trajectory_done():
                self.platform.stop()
                if self._taken_hold:
                    self._arrived_early = True
                    self._measure_reach()  # against the goal it stopped short of
                    self.bb.delivery = self._delivery()
                    # the handover happens here: the release watches the hand at the handle
                    q = self.platform.joint_positions()
                    T_now = self.robot.fk(q, "tool_frame")
                    self.bb.target = replace(self.bb.target, hand_point=self._handle(T_now),
                                             T_world_tool=T_now, q_robot=q)
                    self.feedback_message = "the person took hold on the way: stopped there"
                    return Status.SUCCESS
                return self.fail(self._stopping)
            self.feedback_message = f"stopping: {self._stopping}"
            return Status.RUNNING

        people = self.platform.people()
        person = people[0] if people else None
        if self._person_took_hold(person, now):
            # carrying on would drag the person's hand along: stop, and let them pull it free
            self._taken_hold = True
            self._smooth_stop("the person took hold of the object on its way")
            return Status.RUNNING
        if people:
            self._last_seen = now
            self.scene.set_person(people[0])
            if not self.platform.paused:  # the separation guard holds the arm: wait
                self._follow(people[0])
        elif now - self._last_seen > LOST_PERSON_TIMEOUT:
            self._smooth_stop("the person left during delivery")
            return Status.RUNNING
        if self.platform.gripper_state().width < VerifyHeld.min_width:
            if self._pulling_at is not None and now - self._pulling_at <= PULLED_OUT_WINDOW:
                # a hand at the object pulled it clean out of the fingers before its pull had
                # lasted the hold time: the person has it, and nothing is left to hold
                self._taken_hold = True
                self._smooth_stop("the person pulled the object out of the fingers on its way")
                return Status.RUNNING
            self.platform.stop()
            self.add_record("carry_drops", CarryDrop(
                now, self.robot.fk(self.platform.joint_positions(), "tool_frame")))
            return self.fail(CarryDrop.why)
        if self.platform.trajectory_done():
            self._measure_reach()
            self.bb.delivery = self._delivery()
            self.feedback_message = "at the handover pose"
            return Status.SUCCESS
        if self.platform.motion_time() > self._deadline:
            self.platform.stop()
            return self.fail("the arm did not reach the handover pose in time")
        self.feedback_message = "moving to the handover pose" + (
            f" (following the hand, {self._retargets} re-targets)"
            if self._retargeter is not None else "")
        return Status.RUNNING

    def terminate(self, new_status: Status) -> None:
        if new_status == Status.INVALID and self._platform is not None:
            self.platform.stop()
