"""Release on pull: open only on evidence that the person's hand pulls the object.

The wrist reading is compared with a baseline taken once the arm is still (the median of
``release.baseline_time`` of readings), so a biased or drifting wrench estimate does not matter.
The evidence is `perception.pull_detection.PullDetector`'s: a change above ``release.threshold``
(6 N) held for ``release.hold_time``, pointing within 60 degrees of the way a pull towards the
person's body would, with their wrist at the object (within ``release.hand_distance`` of the
handle, or ``release.object_distance`` of the held cloud's nearest point), the arm still
and the object clear of the table. A push from a hand, a surface taking the weight or a bias
along anything else keeps the gripper closed, and the feedback says which evidence is missing.
The threshold sits above what is not a pull (sensor noise of a few tenths of a newton in
simulation and about 1 N on a real wrist estimate, the 2-5 N the receiving hand's grasp alone
adds, the ~0.7 N of residual arm acceleration) and below the 10-15 N a person uses to take an
object; published handover controllers use 5 to 15 N. The baseline is only ever the still one:
a Gen3's estimate (and the simulated one) shifts by several newtons with the arm's
configuration, so a force taken elsewhere, during the carry, is no reference. A person who
grabbed the object before the arm stopped may be pulling already while the baseline is taken;
only a further pull then opens the gripper. The exception: when Deliver stopped for a person who
took hold, the force it measured just before their pull, at nearly the same configuration
(``EARLY_REFERENCE_RANGE``), is the reference, and the pull must then last ``EARLY_HOLD_TIME``,
above a threshold raised by what the estimate can shift over the configuration change
(``ESTIMATE_SHIFT``). Once open, the arm stays still until the person's wrist has carried the
object ``CLEAR_DISTANCE`` away (at most ``CLEAR_TIMEOUT``): retreating while the object is still
between the fingers knocks it, and the arm, about.
"""

from __future__ import annotations

import numpy as np
from py_trees.common import Status

from behaviours.common import HandoverLeaf
from behaviours.deliver import PULLED_OUT_WINDOW, TAKE_HOLD_DISTANCE
from behaviours.execute_grasp import VerifyHeld
from behaviours.records import Delivery, Release
from perception.pointcloud import nearest_distance, transform_points
from perception.pull_detection import (
    PullDetector,
    PullDetectorOptions,
    PullEvidence,
    PullSample,
    still_baseline,
)

CLEAR_DISTANCE = 0.10  # m the person's wrist moves away with the object before the arm does
CLEAR_TIMEOUT = 2.0  # s: the arm moves off after this anyway (the person may stand still)
# A person who took hold during the carry: the force just before their pull is the reference
# while the arm stopped within this of where it was then (largest joint change) ...
EARLY_REFERENCE_RANGE = 0.5  # rad
# ... the threshold grows by what the estimate can shift over that change
# (docs/calibration.md) ...
ESTIMATE_SHIFT = 15.0  # N/rad
# ... and the pull must last this long (a bump does not)
EARLY_HOLD_TIME = 0.5  # s
# the force change must point within acos(this) of the person's pull (60 degrees) ...
MIN_ALIGNMENT = 0.5
# ... or, measured from the force before a hold taken during the carry, not against it
EARLY_MIN_ALIGNMENT = 0.0
# the arm counts as still (nothing of its own motion in the estimate) below this joint speed
STILL_SPEED = 0.05  # rad/s
# ... after this many readings in a row looked like one
PULL_LIKE_READINGS = 3
# the fingers closing in by more than this from their opening at the baseline: the object
# slides out of them (a rigid object pulled or held keeps them where they are)
SLIP_WIDTH = 0.002  # m


class ReleaseOnPull(HandoverLeaf):
    """Opens the gripper only on evidence that the person pulls the object."""

    reads = ("target", "delivery")
    writes = ("release",)

    def initialise(self) -> None:
        self._phase = "settle"
        self._t0: float | None = None
        self._still_since: float | None = None
        self._samples: list[np.ndarray] = []
        self._baseline = np.zeros(3)
        self._peak = 0.0
        self._pulled_out = False
        # the person took hold of the object during the carry (Deliver stopped for them)
        delivery: Delivery | None = self.bb.delivery if self.bb.exists("delivery") else None
        self._early = delivery is not None and delivery.taken_early
        self._before_hold = None if not self._early or delivery is None else (
            delivery.force_before_hold, delivery.q_before_hold)
        # the person's wrist was at the object while watching (or they held it already)
        self._person_came = self._early
        self._reach = self.config.release.hand_distance  # wrist to handle, m
        self._baseline_source = "still"
        self._wrist0: np.ndarray | None = None
        self._clear_t0 = 0.0
        self._detector: PullDetector | None = None
        self._why_not = ""  # the last reason a force change was not taken for a pull
        self._released_with: PullEvidence | None = None
        self._candidate_at: float | None = None  # last reading that looked like a pull
        self._held_width: float | None = None  # the fingers' opening at the baseline, m
        self._pull_like_run = 0  # readings in a row that looked like a pull

    def step(self) -> Status:
        cfg = self.config.release
        now = self.platform.now()
        if self._t0 is None:
            self._t0 = now
        if now - self._t0 > cfg.timeout and self._phase not in ("opening", "clearing"):
            self.bb.release = Release(opened=False, peak_pull=self._peak,
                                      taken_during_carry=self._early, not_a_pull=self._why_not)
            if self._why_not:
                return self.fail(f"no pull within {cfg.timeout:.0f} s: keeping the object (a "
                                 f"force change was no pull: {self._why_not})")
            if self._early:
                return self.fail(
                    f"no pull within {cfg.timeout:.0f} s beyond the baseline; the person took "
                    "hold during the carry, so the baseline may hold their pull: keeping the "
                    "object")
            return self.fail(f"no pull within {cfg.timeout:.0f} s: keeping the object")
        if self._phase == "settle":
            if self.platform.arm_still(0.01):
                self._still_since = now if self._still_since is None else self._still_since
                if now - self._still_since >= cfg.settle_time:
                    self._phase = "baseline"
                    self._samples = []
                    self._base_t0 = now
            else:
                self._still_since = None
            self.feedback_message = "waiting for the arm to be still"
            return Status.RUNNING
        if self._phase == "baseline":
            self._samples.append(self.platform.wrench().force)
            if now - self._base_t0 >= cfg.baseline_time and len(self._samples) >= 3:
                self._baseline = still_baseline(self._samples)
                self._held_width = self.platform.gripper_state().width
                q_ref = self.platform.joint_positions()
                hold = cfg.hold_time
                if self._early and self._before_hold is not None and None not in \
                        self._before_hold:
                    force, q = (np.asarray(x, float) for x in self._before_hold)
                    moved = float(np.abs(self.platform.joint_positions() - q).max())
                    if moved <= EARLY_REFERENCE_RANGE:
                        # the still baseline holds the person's pull already
                        self._baseline, q_ref = force, q
                        hold = max(cfg.hold_time, EARLY_HOLD_TIME)
                        # the wrist must be where a holding hand's is, not only nearby
                        self._reach = TAKE_HOLD_DISTANCE
                        self._baseline_source = "before the person's hold"
                # a reference taken on the move (a person who took hold during the carry)
                # carries the load's inertia in an unknown direction: only a push is refused
                alignment = (MIN_ALIGNMENT if self._baseline_source == "still"
                             else EARLY_MIN_ALIGNMENT)
                self._detector = PullDetector(PullDetectorOptions(
                    threshold=cfg.threshold, hold_time=hold, hand_distance=self._reach,
                    object_distance=cfg.object_distance, shift_per_rad=ESTIMATE_SHIFT,
                    min_alignment=alignment),
                    self._baseline, q_ref)
                self._phase = "watch"
            self.feedback_message = "taking the wrench baseline"
            return Status.RUNNING
        if self._phase == "watch":
            assert self._detector is not None  # made with the baseline
            sample = self._sample(now)
            evidence = self._detector.update(sample)
            self._peak = max(self._peak, evidence.change)
            at_object = evidence.at_object
            self._person_came |= at_object
            # a pull that takes the object clean out may pass the threshold between readings:
            # half of it, the right way, with the hand at the object, is evidence enough here
            pull_like = (evidence.at_object
                         and evidence.along >= 0.5 * evidence.threshold
                         and evidence.alignment >= self._detector.options.min_alignment)
            # ... for a few readings in a row: an object shoved out of the fingers jolts the
            # wrench pull-like for one
            self._pull_like_run = self._pull_like_run + 1 if pull_like else 0
            if self._pull_like_run >= PULL_LIKE_READINGS:
                self._candidate_at = now
            width = self.platform.gripper_state().width
            if width < VerifyHeld.min_width or (self._held_width is not None
                                                and self._held_width - width > SLIP_WIDTH):
                if not self._person_came:
                    return self.fail("the object slipped out of the gripper with nobody at it")
                pulled = self._early or (self._candidate_at is not None
                                         and now - self._candidate_at <= PULLED_OUT_WINDOW)
                if not pulled:
                    # pushed or knocked, not pulled: it may still rest on the fingers
                    return self.fail("the object slipped in the gripper without a pull: "
                                     "keeping the gripper closed")
                # pulled clean out of the fingers (the person may be away with it already):
                # nothing is held, so opening is safe and keeps the fingers off it
                self.platform.gripper_open()
                self.scene.detach()
                self._phase, self._open_t0, self._pulled_out = "opening", now, True
            elif evidence.pull:
                self.platform.gripper_open()
                self.scene.detach()
                self._phase = "opening"
                self._open_t0 = now
                self._released_with = evidence
            doubt = not evidence.candidate and evidence.change > evidence.threshold
            if doubt:
                self._why_not = evidence.reason
            self.feedback_message = (f"pull {evidence.change:.1f} N (threshold "
                                     f"{evidence.threshold:.1f} N)"
                                     + (f": {evidence.reason}" if doubt else ""))
            return Status.RUNNING
        if self._phase == "opening":
            opened_for = now - self._open_t0
            if opened_for > 0.3 and not self.platform.gripper_state().moving or opened_for > 1.5:
                self._phase, self._clear_t0 = "clearing", now
                self._wrist0 = self._wrist()
            self.feedback_message = "opening"
            return Status.RUNNING
        # clearing: the arm stays still until the person has carried the object out of the
        # open fingers (their wrist moved away), so moving off does not knock it against them
        moved = (np.inf if self._wrist0 is None or self._wrist() is None
                 else float(np.linalg.norm(self._wrist() - self._wrist0)))
        if moved >= CLEAR_DISTANCE or now - self._clear_t0 >= CLEAR_TIMEOUT:
            self.bb.release = Release(
                opened=True, peak_pull=self._peak, taken_during_carry=self._early,
                baseline=tuple(self._baseline.tolist()), baseline_source=self._baseline_source,
                opened_at=self._open_t0, pulled_out=self._pulled_out,
                cleared_after_s=now - self._clear_t0,
                pull_alignment=(None if self._released_with is None
                                else self._released_with.alignment))
            self.feedback_message = f"released at {self._peak:.1f} N"
            return Status.SUCCESS
        self.feedback_message = "waiting for the object to leave the fingers"
        return Status.RUNNING

    def _sample(self, now: float) -> PullSample:
        """This tick's reading for the pull detector (world frame)."""
        q = self.platform.joint_positions()
        people = self.platform.people()
        person = people[0] if people else None
        bottom = to_object = None
        held = self.scene.held_points if self._scene is not None else None
        robot = None if self._context is None else self._context.robot
        if robot is not None and held is not None and len(held):
            held_world = transform_points(robot.fk(q, "tool_frame"), held)
            bottom = float(held_world[:, 2].min()) - self.table_top
            if person is not None:
                to_object = nearest_distance(held_world, person.wrist)
        return PullSample(
            t=now, force=self.platform.wrench().force, q=q,
            handle=np.asarray(self.bb.target.hand_point, float),
            wrist=None if person is None else np.asarray(person.wrist, float),
            shoulder=None if person is None else np.asarray(person.shoulder, float),
            arm_still=self.platform.arm_still(STILL_SPEED), object_bottom=bottom,
            wrist_to_object=to_object)

    def _wrist(self) -> np.ndarray | None:
        people = self.platform.people()
        return None if not people else np.asarray(people[0].wrist, float)
