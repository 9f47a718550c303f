"""Gen3Platform: the platform seam over a real Kinova Gen3 and Robotiq 2F-85 (``kortex_api``).

How each part of the seam maps onto Kortex, and why, is told by its module in this package:
``execute`` and its protective stop in `playback`, ``servo`` in `stream`, the connection in
`link`, the measurements in `feedback`, the gripper in `gripper`, the wrench in `wrench`, the
camera and people in `sources`. `Gen3Platform` composes them under one lock, and maps the
rest:

``speed_scale``
    A constant speed override: trajectories are played at ``speed_scale`` of their planned
    timing and the stream runs its retargeter at ``speed_scale`` of wall time; `motion_time`
    advances at ``speed_scale`` while a motion runs, so the tree's deadlines (planned duration
    plus a margin) still hold.

``pause`` / ``resume``
    During ``execute``, ``Base.Stop`` and the rest re-timed on ``resume`` (see `playback`).
    During ``servo`` the speed command is ramped to zero over 0.2 s and held; on
    ``resume`` the retargeter is reset to the measured configuration at rest.

``estop`` / ``reset_estop``
    ``Base.ApplyEmergencyStop`` / ``Base.ClearFaults``; motion commands and opening the
    gripper are refused in between.

The clock and sleep are injectable (tests run on simulated time); the streaming thread paces
itself in wall time, so a streaming platform needs a wall-like clock.
"""

from __future__ import annotations

import copy
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from executive.gen3.config import Gen3Config
from executive.gen3.conversion import JointLimits
from executive.gen3.feedback import Feedback, Measured, check_arm_faults
from executive.gen3.gripper import Gripper
from executive.gen3.kortex import KortexModules, load_kortex
from executive.gen3.link import ConnectionLostError, KortexLink
from executive.gen3.playback import TrajectoryPlayer
from executive.gen3.sources import CameraSource, PeopleSource, Sources
from executive.gen3.stream import JointSpeedStream, check_retargeter
from executive.gen3.wrench import measured_wrench, wrench_settled
from executive.platform import GripperState, Platform, PlatformError, Wrench
from motion.retarget import JointRetargeter
from motion.robot import RobotModel
from motion.trajectory import JointTrajectory
from perception.types import FloatArray, HumanKeypoints, RGBDFrame


class Gen3Platform(Platform):
    """A real Kinova Gen3 with a Robotiq 2F-85 (see the module docstring for the design).

    Parameters
    ----------
    config
        Address, credentials and how cautiously to drive the arm.
    robot
        The kinematic model (limits, continuous joints, frames for the camera and wrench).
    camera
        The wrist camera; None: `capture` raises CameraError.
    people
        The person keypoint estimator; None: `people` returns [].
    kortex
        The ``kortex_api`` modules (`load_kortex` when None; tests pass a stand-in).
    clock, sleep
        Time source [s] and wait; `now` is ``clock()``, `step` sleeps with ``sleep``.

    Raises
    ------
    KortexUnavailableError
        When ``kortex`` is None and ``kortex_api`` is not installed.
    PlatformError
        When the arm cannot be reached or is not a 7-DoF arm.
    """

    def __init__(
        self,
        config: Gen3Config,
        robot: RobotModel,
        camera: CameraSource | None = None,
        people: PeopleSource | None = None,
        kortex: Any | None = None,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        self.config = config
        self.robot = robot
        self._k: KortexModules = load_kortex() if kortex is None else kortex
        self._clock = clock
        self._sleep = sleep
        self._lock = threading.RLock()
        # a private pinocchio workspace: the caller's model is used from the tree thread
        self._kin = copy.copy(robot)
        self._kin.pin_data = robot.pin_model.createData()
        self._kin_lock = threading.Lock()
        self._limits = JointLimits.from_robot(robot)
        self._continuous = np.asarray(robot.continuous, bool)

        self._link = KortexLink(self._k, config, clock, sleep,
                                motion_active=self._motion_active,
                                before_reconnect=self._before_reconnect,
                                after_reconnect=self._after_reconnect)
        self._feedback = Feedback(self._link, self._continuous, clock, self._lock)
        self._player = TrajectoryPlayer(self._k, self._link, self._feedback, config,
                                        self._limits, self._continuous, clock, sleep)
        self._gripper = Gripper(self._k, self._link, clock)
        self.requested_grip_force: float | None = None  # N per pad; not sent (see gripper_close)
        self._sources = Sources(config, camera, people, self._feedback.q_at, self._kin,
                                self._kin_lock, clock)

        self._stream: JointSpeedStream | None = None
        self._fault: PlatformError | None = None
        self._estopped = False
        self._paused = False
        now = clock()
        self._mt_base, self._mt_wall, self._mt_rate = now, now, 1.0

        self._link.connect()
        with self._lock:
            self._player.hold_q = self._feedback.refresh(fresh=True).q.copy()

    @property
    def reconnects(self) -> int:
        """How many times the connection was rebuilt."""
        return self._link.reconnects

    # --- connection ------------------------------------------------------------------------
    def _motion_active(self) -> bool:
        return self._stream is not None or self._player.active

    def _before_reconnect(self) -> None:
        self._detach_stream(stop_arm=False)

    def _after_reconnect(self, fault: ConnectionLostError | None) -> None:
        # the arm was told to stop: forget the motion and the readings
        self._player.forget()
        self._feedback.latest = None
        self._update_rate()
        if fault is not None:
            self._fault = fault

    def _update(self, fresh: bool = False) -> Measured:
        """A (recent) reading, and the notifications and timeouts processed."""
        m = self._feedback.refresh(fresh)
        self._poll()
        return m

    # --- notifications, faults, motion time -------------------------------------------------
    def _poll(self) -> None:
        s = self._stream
        if s is not None and (s.tripped is not None or s.error is not None):
            self._fault = s.error or PlatformError(f"{s.tripped}: the arm was stopped")
            self._detach_stream(stop_arm=False)
        events = self._link.events
        while events:
            event = events.popleft()
            changed, fault = self._player.on_event(event)
            if fault is not None:
                self._fault = fault
            if changed:
                self._update_rate(at=event[0])
        late = self._player.overdue()
        if late is not None:
            try:
                self._link.call("stopping a late trajectory", "Stop")
            finally:
                self._fault = late
                self._update_rate()

    def _raise_fault(self) -> None:
        fault, self._fault = self._fault, None
        if fault is not None:
            raise fault

    def _refuse_if_estopped(self, what: str) -> None:
        if self._estopped:
            raise PlatformError(f"emergency stop engaged: {what} refused until it is reset")

    def _update_rate(self, at: float | None = None) -> None:
        """Re-base `motion_time` on the current state: 0 while paused, ``speed_scale`` while
        a motion runs, 1 otherwise."""
        now = self._clock()
        t = now if at is None else min(max(at, self._mt_wall), now)
        rate = 0.0 if self._paused else (
            self.config.speed_scale if self._motion_active() else 1.0)
        self._mt_base += self._mt_rate * (t - self._mt_wall)
        self._mt_wall, self._mt_rate = t, rate

    # --- clock -----------------------------------------------------------------------------
    def now(self) -> float:
        return float(self._clock())

    def step(self, dt: float) -> None:
        """Wait ``dt`` [s], then read the feedback and process notifications and timeouts."""
        if not (np.isfinite(dt) and dt > 0.0):
            raise PlatformError(f"step must be positive, got {dt} s")
        self._sleep(dt)
        with self._lock:
            lost_before = self._link.lost
            try:
                self._update(fresh=True)
            except ConnectionLostError:
                if lost_before:  # the reconnection itself failed
                    raise
                # the tick loop's heartbeat: rebuild at once; a dropped motion is reported
                # by the next motion query, a failed reconnection raises here
                self._update(fresh=True)

    def motion_time(self) -> float:
        with self._lock:
            self._poll()
            return self._mt_base + self._mt_rate * (self._clock() - self._mt_wall)

    # --- arm -------------------------------------------------------------------------------
    def joint_positions(self) -> FloatArray:
        with self._lock:
            return self._update().q.copy()

    def joint_velocities(self) -> FloatArray:
        with self._lock:
            return self._update().qd.copy()

    @property
    def control_period(self) -> float:
        return self.config.servo_period

    def execute(self, trajectory: JointTrajectory) -> None:
        """Play ``trajectory`` with PlayPreComputedJointTrajectory (non-blocking).

        Raises
        ------
        PlatformError
            Before anything is sent: emergency stop, a pending fault, a first point more than
            0.05 rad from the arm, wrong shapes, non-finite values or a limit broken
            (`ConversionError`). Or when the arm refuses the trajectory.
        """
        if not isinstance(trajectory, JointTrajectory):
            raise PlatformError(f"execute takes a JointTrajectory, got "
                                f"{type(trajectory).__name__}")
        with self._lock:
            self._refuse_if_estopped("a trajectory")
            m = self._update(fresh=True)
            self._raise_fault()
            check_arm_faults(m)
            # validate against the arm as it is now, before stopping anything
            self._player.elements(trajectory, m.q)
            if self._stream is not None:
                self._detach_stream(stop_arm=True)
            self._player.start(trajectory, self._poll)
            self._update_rate()

    def servo(self, retargeter: JointRetargeter) -> None:
        """Stream ``retargeter`` as joint speeds from a thread (see `executive.gen3.stream`).

        Raises
        ------
        PlatformError
            On an emergency stop, a pending fault, a ``dt`` other than `control_period`, a
            retargeter never reset or reset more than 0.05 rad from the arm.
        """
        with self._lock:
            self._refuse_if_estopped("streaming")
            m = self._update(fresh=True)
            self._raise_fault()
            check_arm_faults(m)
            check_retargeter(retargeter, m.q, self.control_period, self._continuous)
            if self._stream is not None:
                self._stream.retargeter = retargeter  # same loop, new plan
                return
            stream = JointSpeedStream(
                retargeter, self.control_period / self.config.speed_scale, kortex=self._k,
                link=self._link, feedback=self._feedback, config=self.config,
                limits=self._limits, continuous=self._continuous, clock=self._clock,
                lock=self._lock, paused=lambda: self._paused)
            # the first speed command replaces a playing trajectory; its abort is ours
            stream.superseding = self._player.drop()
            stream.last_beat = self._clock()
            self._stream = stream
            self._update_rate()
            stream.start()

    def _drop_motion(self) -> None:
        """Forget the stream and the playing trajectory (the caller stops the arm); the abort
        the arm then reports for that trajectory is ours, not a fault."""
        self._detach_stream(stop_arm=False)
        self._player.drop()

    def _detach_stream(self, stop_arm: bool) -> None:
        s = self._stream
        if s is None:
            return
        self._stream = None
        s.detach()
        if stop_arm:
            self._link.call("stopping the stream", "Stop")
        latest = self._feedback.latest
        self._player.hold_q = latest.q.copy() if latest else self._player.hold_q
        self._update_rate()

    def setpoint(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        """The state commanded now: the retargeter's, the trajectory's at the progress
        reached, or the held configuration at rest."""
        with self._lock:
            m = self._update()
            self._raise_fault()
            if self._stream is not None:
                return self._stream.setpoint()
            return self._player.setpoint(m.q)

    def trajectory_done(self) -> bool:
        """True once ACTION_END came for the last trajectory (and the arm is at its final
        point), or a streamed retargeter finished and the arm is still.

        Raises
        ------
        PlatformError
            An abort, a rejection, an action timeout, a dropped stream or a lost connection
            since the last query; or ACTION_END with the arm away from the final point.
        """
        with self._lock:
            m = self._update(fresh=True)
            self._raise_fault()
            if self._stream is not None:
                return self._stream.done(m)
            return self._player.done(m.q)

    def stop(self) -> None:
        """Stop the arm where it is (``Base.Stop``) and drop the motion.

        Raises
        ------
        PlatformError
            When the arm cannot be reached (it then stops on its own connection timeout).
        """
        with self._lock:
            self._drop_motion()
            try:
                self._link.call("stop", "Stop")
            finally:
                latest = self._feedback.latest
                if latest is not None:
                    self._player.hold_q = latest.q.copy()
                self._update_rate()

    # --- emergency and protective stops ----------------------------------------------------
    def estop(self) -> None:
        """``Base.ApplyEmergencyStop``; every motion command is refused until `reset_estop`.

        Raises
        ------
        PlatformError
            When the request could not reach the arm: use the hardware emergency stop.
        """
        self._estopped = True
        stream = self._stream
        if stream is not None:
            stream.stop.set()
        # sent before taking the lock: the streaming loop may hold it, hung in a call
        sent = self._link.emergency_stop_unlocked()
        with self._lock:
            self._drop_motion()
            self._update_rate()
            if not sent:
                try:
                    self._link.call("the emergency stop", "ApplyEmergencyStop")
                except PlatformError as exc:
                    raise PlatformError(f"the emergency stop could not be sent ({exc}): use "
                                        f"the arm's hardware emergency stop") from exc

    def reset_estop(self) -> None:
        """``Base.ClearFaults``; nothing moves until a new command."""
        with self._lock:
            self._link.call("clearing the faults", "ClearFaults")
            self._estopped = False
            self._player.hold_q = self._feedback.refresh(fresh=True).q.copy()

    @property
    def estopped(self) -> bool:
        return self._estopped

    def pause(self) -> None:
        """Protective stop: ``Base.Stop`` on a trajectory, a 0.2 s ramp to zero on a stream."""
        with self._lock:
            if self._paused:
                return
            self._poll()
            self._paused = True
            self._update_rate()
            if self._stream is None:
                self._player.pause()

    def resume(self) -> None:
        """End a protective stop: re-time the rest of a stopped trajectory from where the arm
        is, or restart the stream from rest.

        Raises
        ------
        PlatformError
            On an emergency stop, a pending fault, or when the rest cannot be re-timed
            (the motion is then dropped).
        """
        with self._lock:
            if not self._paused:
                return
            self._refuse_if_estopped("resuming")
            m = self._update(fresh=True)
            self._paused = False
            if self._fault is not None:
                self._player.playing = None  # the stopped motion is dropped with the fault
            self._update_rate()
            self._raise_fault()
            if self._stream is not None:
                self._stream.retargeter.reset(m.q)
                self._stream.paused_since = None
                return
            if self._player.resume(m.q, self._poll):
                self._update_rate()

    @property
    def paused(self) -> bool:
        return self._paused

    # --- gripper ---------------------------------------------------------------------------
    def gripper_open(self, width: float | None = None) -> None:
        with self._lock:
            self._refuse_if_estopped("opening the gripper")
            self._gripper.open(width)

    def gripper_close(self, force: float | None = None) -> None:
        """Close to the fully closed position. ``force`` is not sent: the Kortex high-level
        API has no force command for the Robotiq 2F-85 (it closes with the force set on the
        gripper); the last one asked for is kept in ``requested_grip_force``."""
        self.requested_grip_force = force
        with self._lock:
            self._gripper.close()

    def gripper_state(self) -> GripperState:
        """Opening from the cyclic feedback (``GetMeasuredGripperMovement`` when the feedback
        has no gripper motor); moving while it changed by 0.5 % within 0.2 s."""
        with self._lock:
            m = self._update()
            return self._gripper.state(m, self._feedback.gripper_history)

    # --- sensors ---------------------------------------------------------------------------
    def wrench(self) -> Wrench:
        """The arm's raw tool wrench estimate in world axes (see `executive.gen3.wrench`: it
        drifts; use changes from a baseline taken while the arm is still)."""
        with self._lock:
            m = self._update()
        return measured_wrench(m, self.config.wrench_frame, self._kin, self._kin_lock)

    def wrench_settled(self) -> bool:
        """True once the arm has been still (< 0.01 rad/s) for ``wrench_settle_time``: the
        earliest a still baseline of `wrench` is worth taking."""
        with self._lock:
            m = self._update()
            return wrench_settled(m, self._feedback.still_since,
                                  self.config.wrench_settle_time)

    def capture(self) -> RGBDFrame:
        """A frame from the wrist camera, posed with the joint angles at its stamp
        (interpolated over the last second of readings).

        Raises
        ------
        CameraError
            No camera configured, a camera timeout, or a malformed frame.
        """
        return self._sources.capture()

    def people(self) -> list[HumanKeypoints]:
        """People in the latest frame (one captured now when the last is older than
        ``people_frame_max_age``); [] without a people source."""
        return self._sources.people()

    # --- life cycle ------------------------------------------------------------------------
    def close(self) -> None:
        """Stop a running motion, unsubscribe, close the sessions and the transports."""
        with self._lock:
            if self._link.closed:
                return
            moving = self._motion_active()
            self._detach_stream(stop_arm=False)
            self._link.close(stop_arm=moving)
            self._player.playing = None

    def __enter__(self) -> Gen3Platform:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


__all__ = ["CameraSource", "ConnectionLostError", "Gen3Platform", "PeopleSource"]
