"""Trajectories played by the arm's own controller: sent, followed, stopped and re-timed.

``execute``
    ``Base.PlayPreComputedJointTrajectory``. The toppra trajectory is resampled to Kinova's
    1 ms elements (deg, deg/s, deg/s^2; `conversion.trajectory_to_precomputed`), checked
    against the joint limits and Kinova's 30 s / 30000-element limits before anything is
    sent, and its first element is the measured configuration (a min-jerk lead-in covers a
    small offset of the planned start). The arm's own controller follows it at 1 kHz, so
    Python need not be real-time. Progress comes from action notifications
    (``OnNotificationActionTopic``): ACTION_END ends it, ACTION_ABORT or
    ACTION_PREPROCESS_ABORT is kept and raised as PlatformError (with the sub error code or the
    trajectory error report) by the next motion query or command. No ACTION_END within the
    scaled duration plus ``action_timeout_margin`` stops the arm and raises the same way.

``pause`` / ``resume`` during ``execute``
    Kortex has no speed override on a playing precomputed trajectory (``PauseAction`` exists
    in the Base service, but that it applies to PLAY_PRE_COMPUTED_TRAJECTORY is not
    documented), so a protective stop during ``execute`` is ``Base.Stop``: the arm brakes
    with its own deceleration, not the simulation's 0.2 s ramp. ``resume`` re-times what is
    left of the trajectory from where the arm stopped (`conversion.remaining_path`, toppra,
    each joint within the speeds and accelerations the original plan used) and plays it as a
    new trajectory; a tool speed cap the original plan had near a person is not re-imposed
    exactly.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from executive.gen3.config import Gen3Config
from executive.gen3.conversion import (
    JointLimits,
    PrecomputedTrajectory,
    joint_error,
    remaining_path,
    trajectory_to_precomputed,
)
from executive.gen3.feedback import Feedback
from executive.gen3.kortex import KortexModules
from executive.gen3.link import N_JOINTS, ActionEvent, KortexLink
from executive.platform import PlatformError
from motion.exceptions import MotionError
from motion.trajectory import JointTrajectory, TrajectoryOptions, time_optimal
from perception.types import FloatArray

RETIME_SPACING = 0.05  # s between the waypoints kept of a stopped trajectory
RETIME_FLOOR = 0.05  # fraction of the model's limits a re-timed joint may use at least


@dataclass
class Playing:
    """A precomputed trajectory sent to the arm."""

    trajectory: JointTrajectory  # what is played, in plan time
    elements: PrecomputedTrajectory
    final: FloatArray  # where the motion ends, rad
    sent_at: float
    deadline: float
    started_at: float | None = None
    identifier: int | None = None
    ended: bool = False
    paused_tau: float | None = None  # plan time reached when a protective stop stopped it


class TrajectoryPlayer:
    """The trajectory the arm plays, or the configuration it holds at rest (the caller
    holds the platform lock).

    Parameters
    ----------
    kortex
        The ``kortex_api`` modules (or a stand-in).
    link
        The connection the trajectories are sent on.
    feedback
        The readings a trajectory starts from.
    config
        Speed scale, trajectory period, angle convention, timeouts and the goal tolerance.
    limits, continuous
        The joint limits a trajectory is checked against, and the continuous joints.
    clock, sleep
        Time source [s] and wait.

    Attributes
    ----------
    playing
        The trajectory sent last, until it is done, dropped, aborted or stopped.
    cancel_pending
        True while the terminal notification of an action we stopped ourselves is due (it
        is then no fault).
    hold_q
        The configuration held at rest [rad]: the setpoint when nothing plays.
    """

    def __init__(self, kortex: KortexModules, link: KortexLink, feedback: Feedback,
                 config: Gen3Config, limits: JointLimits, continuous: NDArray[np.bool_],
                 clock: Callable[[], float], sleep: Callable[[float], None]) -> None:
        self._k = kortex
        self._link = link
        self._feedback = feedback
        self.config = config
        self._limits = limits
        self._continuous = continuous
        self._clock = clock
        self._sleep = sleep
        pb = kortex.Base_pb2
        self._ev_end, self._ev_abort = pb.ACTION_END, pb.ACTION_ABORT
        self._ev_start = pb.ACTION_START
        self._ev_pre_start, self._ev_pre_abort = pb.ACTION_PREPROCESS_START, \
            pb.ACTION_PREPROCESS_ABORT
        self._play_type = pb.PLAY_PRE_COMPUTED_TRAJECTORY
        self.playing: Playing | None = None
        self.cancel_pending = False
        self.hold_q = np.zeros(N_JOINTS)

    @property
    def active(self) -> bool:
        """True while a trajectory plays (sent, not yet ended)."""
        p = self.playing
        return p is not None and not p.ended

    def progress(self, p: Playing) -> float:
        """Plan time reached along ``p`` [s]."""
        start = p.started_at if p.started_at is not None else p.sent_at
        tau = self.config.speed_scale * (self._clock() - start - p.elements.lead_in)
        return float(np.clip(tau, 0.0, p.trajectory.duration))

    def elements(self, trajectory: JointTrajectory, q: FloatArray) -> PrecomputedTrajectory:
        """``trajectory`` as Kinova's elements from the arm at ``q``.

        Raises
        ------
        ConversionError
            On wrong shapes, non-finite values, a first point more than 0.05 rad from ``q``
            or a limit broken.
        """
        return trajectory_to_precomputed(
            trajectory, q, self._limits, period=self.config.trajectory_period,
            speed_scale=self.config.speed_scale, angle_convention=self.config.angle_convention)

    # --- sending ---------------------------------------------------------------------------
    def start(self, trajectory: JointTrajectory, poll: Callable[[], None]) -> None:
        """Stop a playing trajectory, then play ``trajectory`` (``poll`` processes the
        notifications while the stopped one's arrives)."""
        p = self.playing
        if p is not None and not p.ended:
            self.cancel_pending = True
            self._link.call("stopping the previous trajectory", "Stop")
        self.playing = None
        final = np.asarray(trajectory.positions[-1], float)
        self.play(trajectory, final, poll)

    def _wait_for_cancel(self, poll: Callable[[], None]) -> None:
        """Let the notification of an action we stopped arrive before the next is sent."""
        t_end = self._clock() + self.config.stop_settle_timeout
        while self.cancel_pending and self._clock() < t_end:
            poll()
            if self.cancel_pending:
                self._sleep(0.01)
        poll()
        self.cancel_pending = False

    def play(self, trajectory: JointTrajectory, final: FloatArray,
             poll: Callable[[], None]) -> None:
        """Send ``trajectory`` from the arm as it is now, ending at ``final``."""
        self._wait_for_cancel(poll)
        m = self._feedback.refresh(fresh=True)
        elements = self.elements(trajectory, m.q)
        if len(elements) == 1:  # nothing to move
            self.hold_q = m.q.copy()
            return
        pb = self._k.Base_pb2
        msg = pb.PreComputedJointTrajectory()
        msg.mode = pb.TRAJECTORY_CONTINUITY_MODE_POSITION
        for k in range(len(elements)):
            e = msg.trajectory_elements.add()
            e.joint_angles.extend(elements.angles[k].tolist())
            e.joint_speeds.extend(elements.speeds[k].tolist())
            e.joint_accelerations.extend(elements.accelerations[k].tolist())
            e.time_from_start = float(elements.times[k])
        sent = self._clock()
        self.playing = Playing(trajectory, elements, final, sent,
                               sent + elements.duration + self.config.action_timeout_margin)
        try:
            self._link.call("a precomputed trajectory", "PlayPreComputedJointTrajectory", msg)
        except PlatformError:
            self.playing = None
            raise

    def drop(self) -> bool:
        """Forget the trajectory (the caller stops the arm): the abort the arm then reports
        for it is ours, not a fault. True when one was playing."""
        active = self.active
        if active:
            self.cancel_pending = True
        self.playing = None
        return active

    def forget(self) -> None:
        """Forget the trajectory and a pending cancellation (after a reconnection)."""
        self.playing, self.cancel_pending = None, False

    # --- notifications ---------------------------------------------------------------------
    def on_event(self, event: ActionEvent) -> tuple[bool, PlatformError | None]:
        """Process one action notification.

        Returns
        -------
        changed
            True when it ended, aborted or rejected the trajectory (the motion clock is
            then re-based at its stamp).
        fault
            The abort or the rejection to raise by the next motion query, else None.
        """
        t, kind_of_event, kind, details, ident = event
        if kind is not None and kind != self._play_type:
            return False, None
        terminal = kind_of_event in (self._ev_end, self._ev_abort, self._ev_pre_abort)
        if terminal and self.cancel_pending:
            self.cancel_pending = False  # the action we stopped ourselves
            return False, None
        p = self.playing
        if p is None or p.ended or p.paused_tau is not None or t < p.sent_at:
            return False, None
        if kind_of_event in (self._ev_pre_start, self._ev_start) and p.identifier is None:
            p.identifier = ident
        elif p.identifier is not None and ident is not None and ident != p.identifier:
            return False, None
        if kind_of_event == self._ev_start and p.started_at is None:
            p.started_at = t
        elif kind_of_event == self._ev_end:
            p.ended = True
            return True, None
        elif kind_of_event == self._ev_abort:
            self.playing = None
            latest = self._feedback.latest
            self.hold_q = latest.q.copy() if latest else self.hold_q
            return True, PlatformError(
                f"the arm aborted the trajectory: {self._sub_error(details)}")
        elif kind_of_event == self._ev_pre_abort:
            self.playing = None
            return True, PlatformError(
                f"the arm rejected the trajectory before playing it: {self._report()}")
        return False, None

    def overdue(self) -> PlatformError | None:
        """Drop a trajectory with no ACTION_END by its deadline (the caller stops the arm)
        and return the fault to raise; None when there is none."""
        p = self.playing
        if p is not None and not p.ended and p.paused_tau is None and \
                self._clock() > p.deadline:
            self.cancel_pending = True
            self.playing = None
            return PlatformError(
                f"no ACTION_END within {p.deadline - p.sent_at:.1f} s of sending a "
                f"{p.elements.duration:.1f} s trajectory (margin "
                f"{self.config.action_timeout_margin:.1f} s): the arm was stopped")
        return None

    def _sub_error(self, code: int) -> str:
        try:
            name = self._k.Errors_pb2.SubErrorCodes.Name(code)
        except Exception:  # noqa: BLE001 - a code this kortex_api version does not name
            name = "sub error"
        return f"{name} ({code})"

    def _report(self) -> str:
        """The arm's trajectory error report, as text."""
        try:
            report = self._link.call("the trajectory error report",
                                     "GetTrajectoryErrorReport")
        except PlatformError as exc:
            return f"no error report ({exc})"
        pb = self._k.Base_pb2
        lines = []
        for e in getattr(report, "trajectory_error_elements", []):
            names = []
            for enum, value in (("TrajectoryErrorType", e.error_type),
                                ("TrajectoryErrorIdentifier", e.error_identifier)):
                try:
                    names.append(getattr(pb, enum).Name(value))
                except Exception:  # noqa: BLE001
                    names.append(str(value))
            lines.append(f"joint_{int(e.index) + 1} {'/'.join(names)}: value {e.error_value} "
                         f"outside [{e.min_value}, {e.max_value}] {e.message}".strip())
        return "; ".join(lines) or "the report is empty"

    # --- queries ---------------------------------------------------------------------------
    def setpoint(self, q: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """The trajectory's state at the progress reached (the arm at ``q`` while stopped
        by a protective stop, its final point once ended), or the held configuration."""
        z = np.zeros(N_JOINTS)
        p = self.playing
        if p is not None and not p.ended:
            if p.paused_tau is not None:
                return q.copy(), z, z.copy()
            return p.trajectory.sample_state(self.progress(p))
        if p is not None:
            return p.final.copy(), z, z.copy()
        return self.hold_q.copy(), z, z.copy()

    def done(self, q: FloatArray) -> bool:
        """True when nothing plays, or once ACTION_END came (the trajectory is then
        forgotten and its final point held).

        Raises
        ------
        PlatformError
            ACTION_END with the arm at ``q`` away from the final point.
        """
        p = self.playing
        if p is None:
            return True
        if not p.ended:
            return False
        err = np.abs(joint_error(q, p.final, self._continuous))
        self.playing = None
        self.hold_q = p.final.copy()
        if err.max() > self.config.goal_tolerance:
            raise PlatformError(
                f"the arm reported ACTION_END {err.max():.3f} rad from the trajectory's "
                f"final point (joint_{int(err.argmax()) + 1}, tolerance "
                f"{self.config.goal_tolerance} rad)")
        return True

    # --- protective stop -------------------------------------------------------------------
    def pause(self) -> None:
        """``Base.Stop`` on a playing trajectory, keeping the plan time it reached."""
        p = self.playing
        if p is not None and not p.ended:
            p.paused_tau = self.progress(p)
            self.cancel_pending = True
            self._link.call("the protective stop", "Stop")

    def resume(self, q: FloatArray, poll: Callable[[], None]) -> bool:
        """Play the re-timed rest of a trajectory stopped by `pause`, from the arm at ``q``
        (or hold ``q`` when nothing is left). False when no trajectory was stopped.

        Raises
        ------
        PlatformError
            When the rest cannot be re-timed (the trajectory is then dropped).
        """
        p = self.playing
        if p is None or p.paused_tau is None:
            return False
        self.playing = None
        waypoints = remaining_path(p.trajectory, p.paused_tau, q, RETIME_SPACING,
                                   self._continuous)
        if waypoints.shape[0] > 1:
            try:
                rest = self._retime(p.trajectory, waypoints)
            except MotionError as exc:
                raise PlatformError(f"cannot re-time the rest of the trajectory after "
                                    f"the protective stop: {exc}") from exc
            self.play(rest, p.final, poll)
        else:
            self.hold_q = q.copy()
        return True

    def _retime(self, original: JointTrajectory, waypoints: FloatArray) -> JointTrajectory:
        """Fastest timing of ``waypoints`` with each joint within what ``original`` used."""
        v_used = np.max(np.abs(original.velocities), axis=0)
        a_used = np.max(np.abs(original.accelerations), axis=0)
        v = np.clip(v_used, RETIME_FLOOR * self._limits.velocity, self._limits.velocity)
        a = np.clip(a_used, RETIME_FLOOR * self._limits.acceleration,
                    self._limits.acceleration)
        return time_optimal(waypoints, v, a, TrajectoryOptions(sample_dt=0.004),
                            continuous=self._continuous)


__all__ = ["RETIME_FLOOR", "RETIME_SPACING", "Playing", "TrajectoryPlayer"]
