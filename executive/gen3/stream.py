"""A retargeter streamed to the arm as joint speeds, from a thread with a watchdog.

High-level joint speeds (``Base.SendJointSpeedsCommand``) at 40 Hz, from a dedicated
thread that calls the retargeter's ``update`` once per `control_period` (0.025 s) and
sends its speed plus a feedback term on the position error
(`conversion.joint_speed_command`). Not 1 kHz low-level servoing: in LOW_LEVEL_SERVOING
the arm stops computing ``tool_external_wrench_*`` (Kinova's answers on the kortex GitHub
tracker, #52 and #222), which the carry and the release need; it also bypasses the arm's
own limits and protection zones, and a Python loop at 1 kHz is not reliable. 40 Hz is
the rate Kinova states for the high-level API (kortex tracker #13). A watchdog stops the
arm (``Base.Stop``) when a cycle is late by more than ``servo_watchdog`` or the loop
hangs in a call; the fault is raised by the next motion query. The loop calls ``update``
under the platform lock; a caller's ``set_target`` / ``stop`` on the same retargeter land
between two updates, as ruckig's binding holds the GIL for a whole update. A stream
started while a trajectory plays replaces it with its first speed command (from the
trajectory's setpoint); an arm that refuses that is stopped, and the stream restarts
from rest.

On a protective stop the speed command is ramped to zero over `PAUSE_RAMP` and held.
"""

from __future__ import annotations

import threading
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from executive.gen3.config import Gen3Config
from executive.gen3.conversion import (
    START_TOLERANCE,
    JointLimits,
    joint_error,
    joint_speed_command,
)
from executive.gen3.feedback import Feedback, Measured
from executive.gen3.kortex import KortexModules
from executive.gen3.link import N_JOINTS, ConnectionLostError, KortexLink, describe
from executive.platform import PlatformError
from motion.exceptions import MotionError
from motion.retarget import JointRetargeter
from perception.types import FloatArray

PAUSE_RAMP = 0.2  # s for a streamed speed command to ramp to zero on a protective stop
STILL_SPEED = 0.05  # rad/s: a streamed motion is done once the arm is this still


def check_retargeter(retargeter: JointRetargeter, q: FloatArray, control_period: float,
                     continuous: NDArray[np.bool_]) -> None:
    """Refuse a retargeter that cannot be streamed from the arm at ``q``.

    Raises
    ------
    PlatformError
        On a ``dt`` other than ``control_period``, a retargeter never reset or reset more
        than 0.05 rad from ``q``.
    """
    if abs(retargeter.dt - control_period) > 1e-12:
        raise PlatformError(f"the retargeter runs at dt = {retargeter.dt} s, the "
                            f"control loop at {control_period} s")
    try:
        state = retargeter.state
    except RuntimeError as exc:
        raise PlatformError(f"the retargeter was never reset: {exc}") from exc
    err = np.abs(joint_error(state.position, q, continuous))
    if not np.all(np.isfinite(err)) or err.max() > START_TOLERANCE:
        raise PlatformError(f"the retargeter starts {err.max():.3f} rad from the arm "
                            f"(joint_{int(np.nanargmax(err)) + 1})")


class JointSpeedStream:
    """A retargeter streamed as joint speeds by a thread, watched by a second one.

    Parameters
    ----------
    retargeter
        What is streamed; `retargeter` may be replaced while the stream runs (same loop,
        new plan).
    wall_period
        Wall time between two commands [s]: the control period over the speed scale.
    kortex
        The ``kortex_api`` modules (or a stand-in).
    link
        The connection the commands are sent on (never rebuilt from the loop).
    feedback
        The readings each cycle starts from.
    config
        ``servo_watchdog``, ``speed_scale`` and ``servo_position_gain``.
    limits, continuous
        The joint speed limits the command is clipped to, and the continuous joints.
    clock
        Time source [s]; the loop paces itself in wall time, so a wall-like one.
    lock
        The platform lock, held for each cycle (the retargeter's ``update`` included).
    paused
        Whether a protective stop is on: the command then ramps to zero.

    Attributes
    ----------
    thread, watchdog
        The streaming and watchdog threads, once `start` ran.
    superseding
        True until the first command went out when it replaces a playing trajectory.
    tripped
        Why the watchdog stopped the arm, else None.
    error
        The failure that ended the loop (the arm was then stopped), else None.
    """

    def __init__(
        self,
        retargeter: JointRetargeter,
        wall_period: float,
        *,
        kortex: KortexModules,
        link: KortexLink,
        feedback: Feedback,
        config: Gen3Config,
        limits: JointLimits,
        continuous: NDArray[np.bool_],
        clock: Callable[[], float],
        lock: threading.RLock,
        paused: Callable[[], bool],
    ) -> None:
        self.retargeter = retargeter
        self.wall_period = wall_period
        self._k = kortex
        self._link = link
        self._feedback = feedback
        self._config = config
        self._limits = limits
        self._continuous = continuous
        self._clock = clock
        self._lock = lock
        self._paused = paused
        self.stop = threading.Event()
        self.thread: threading.Thread | None = None
        self.watchdog: threading.Thread | None = None
        self.last_beat = 0.0
        self.last_command: FloatArray = np.zeros(N_JOINTS)  # deg/s
        self.paused_since: float | None = None
        self.pause_command: FloatArray = np.zeros(N_JOINTS)
        self.superseding = False  # the first command replaces a playing trajectory
        self.tripped: str | None = None
        self.error: PlatformError | None = None
        self._detached = False

    # --- life cycle ------------------------------------------------------------------------
    def start(self) -> None:
        """Start the streaming and the watchdog threads."""
        self.thread = threading.Thread(target=self._stream_loop, name="gen3-servo",
                                       daemon=True)
        self.watchdog = threading.Thread(target=self._watchdog_loop,
                                         name="gen3-servo-watchdog", daemon=True)
        self.thread.start()
        self.watchdog.start()

    def detach(self) -> None:
        """End both threads (the arm is not stopped) and wait for them, unless called from
        one of them."""
        self.stop.set()
        self._detached = True
        for thread in (self.thread, self.watchdog):
            if thread is not None and thread is not threading.current_thread():
                thread.join(timeout=2.0 * self.wall_period + 1.0)

    # --- what the platform reports ---------------------------------------------------------
    def setpoint(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        """The retargeter's commanded position, velocity and acceleration."""
        st = self.retargeter.state
        return st.position.copy(), st.velocity.copy(), st.acceleration.copy()

    def done(self, m: Measured) -> bool:
        """True once the retargeter finished and the arm is still at reading ``m``."""
        return bool(self.retargeter.state.finished
                    and float(np.max(np.abs(m.qd))) < STILL_SPEED)

    # --- the threads -----------------------------------------------------------------------
    def _stream_loop(self) -> None:
        bound = self._config.servo_watchdog
        next_t = self._clock()
        while not self.stop.is_set():
            if not self._lock.acquire(timeout=self.wall_period):
                continue  # the lock is busy: the lateness check below catches a long wait
            try:
                if self.stop.is_set() or self._detached:
                    break
                self._stream_cycle()
            except PlatformError as exc:
                self.error = exc
                self.stop.set()
                self._link.stop_unlocked()
                break
            except Exception as exc:  # noqa: BLE001 - a bug must still stop the arm
                self.error = PlatformError(f"the streaming loop failed: {describe(exc)}")
                self.stop.set()
                self._link.stop_unlocked()
                break
            finally:
                self._lock.release()
            self.last_beat = self._clock()
            next_t += self.wall_period
            delay = next_t - self._clock()
            if -delay > bound:
                self.tripped = (f"the streaming loop fell {-delay:.3f} s behind its "
                                f"{self.wall_period:.3f} s period (bound {bound} s)")
                self.stop.set()
                self._link.stop_unlocked()
                break
            if delay > 0.0:
                self.stop.wait(delay)

    def _watchdog_loop(self) -> None:
        bound = self._config.servo_watchdog
        while not self.stop.wait(bound / 2.0):
            silent = self._clock() - self.last_beat
            if silent > self.wall_period + bound:
                self.tripped = (f"the streaming loop sent nothing for {silent:.3f} s "
                                f"(period {self.wall_period:.3f} s, bound {bound} s)")
                self.stop.set()
                self._link.stop_unlocked()
                return

    def _stream_cycle(self) -> None:
        m = self._feedback.refresh(fresh=True, reconnect=False)
        now = m.t
        if self._paused():
            if self.paused_since is None:
                self.paused_since, self.pause_command = now, self.last_command.copy()
            ramp = max(0.0, 1.0 - (now - self.paused_since) / PAUSE_RAMP)
            command = self.pause_command * ramp
        else:
            try:
                state = self.retargeter.update()
            except MotionError as exc:
                raise PlatformError(f"the streamed retargeter failed: {exc}") from exc
            command = joint_speed_command(
                state.position, state.velocity, m.q, speed_scale=self._config.speed_scale,
                gain=self._config.servo_position_gain, v_max=self._limits.velocity,
                continuous=self._continuous)
        self._send_speeds(command)
        self.last_command = command

    def _send_speeds(self, command_deg: FloatArray) -> None:
        pb = self._k.Base_pb2
        msg = pb.JointSpeeds()
        for i, value in enumerate(command_deg.tolist()):
            s = msg.joint_speeds.add()
            s.joint_identifier = i
            s.value = float(value)
            s.duration = 0
        try:
            self._link.call("joint speeds", "SendJointSpeedsCommand", msg, reconnect=False)
        except ConnectionLostError:
            raise
        except PlatformError:
            if not self.superseding:
                raise
            # the arm kept the trajectory: stop it, and stream on from rest where it stopped
            self._link.call("stopping the trajectory for streaming", "Stop", reconnect=False)
            self.retargeter.reset(self._feedback.refresh(fresh=True, reconnect=False).q)
            command_deg[:] = 0.0
        self.superseding = False


__all__ = ["PAUSE_RAMP", "STILL_SPEED", "JointSpeedStream", "check_retargeter"]
