"""The arm's measured state: feedback readings parsed, cached and kept for a while.

``BaseCyclic.RefreshFeedback`` (TCP, or a second session over UDP): ``actuators[i].
position`` [deg, reported in [0, 360)], ``.velocity`` [deg/s], and ``interconnect.
gripper_feedback.motor[0].position`` [% closed]. Angles become radians, bounded joints in
(-pi, pi], continuous joints unwrapped near the previous reading.

A reading is reused for `FEEDBACK_MAX_AGE`; the joint readings of the last `HISTORY` pose
camera frames at their stamp, and the gripper's of the last `GRIPPER_WINDOW` tell whether
it moves.
"""

from __future__ import annotations

import collections
import threading
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from executive.gen3.conversion import degrees_to_radians_measured
from executive.gen3.link import N_JOINTS, KortexLink
from executive.platform import PlatformError
from perception.types import FloatArray

SETTLED_SPEED = 0.01  # rad/s: the wrench estimate settles once the arm is this still
FEEDBACK_MAX_AGE = 0.004  # s a feedback reading is reused for
HISTORY = 1.0  # s of joint readings kept to pose camera frames at their stamp
GRIPPER_WINDOW = 0.2  # s of gripper readings kept to tell whether it moves


@dataclass
class Measured:
    """One parsed feedback reading."""

    t: float
    q: FloatArray  # rad, continuous joints unwrapped
    qd: FloatArray  # rad/s
    force: FloatArray  # N, as reported (wrench_frame axes)
    torque: FloatArray  # N m
    gripper: float | None  # relative, 0 open .. 1 closed
    faults: tuple[int, int]


def check_arm_faults(m: Measured) -> None:
    """Refuse to move an arm whose reading ``m`` shows faults.

    Raises
    ------
    PlatformError
        When either fault bank of ``m`` is set.
    """
    if any(m.faults):
        raise PlatformError(f"the arm reports faults (bank A {m.faults[0]:#x}, bank B "
                            f"{m.faults[1]:#x}): clear them on the arm, then reset_estop")


class Feedback:
    """The latest reading, the recent joint and gripper readings, and since when the arm
    has been still.

    Parameters
    ----------
    link
        The connection the readings are requested on.
    continuous
        Which joints are continuous (unwrapped near the previous reading), shape (7,).
    clock
        Time source [s]: stamps the readings.
    lock
        The platform lock; `q_at` takes it to read the history.

    Attributes
    ----------
    latest
        The last reading; None before the first and after a reconnection.
    history
        (stamp, q) of the last `HISTORY` seconds, oldest first.
    gripper_history
        (stamp, relative position) of the last `GRIPPER_WINDOW` seconds, oldest first.
    still_since
        Stamp of the first of the readings since which every joint is below
        `SETTLED_SPEED`; None while the arm moves.
    """

    def __init__(self, link: KortexLink, continuous: NDArray[np.bool_],
                 clock: Callable[[], float], lock: threading.RLock) -> None:
        self._link = link
        self._continuous = continuous
        self._clock = clock
        self._lock = lock
        self.latest: Measured | None = None
        self._q_ref: FloatArray | None = None
        self.history: collections.deque[tuple[float, FloatArray]] = collections.deque()
        self.gripper_history: collections.deque[tuple[float, float]] = collections.deque()
        self.still_since: float | None = None

    def refresh(self, fresh: bool = False, reconnect: bool = True) -> Measured:
        """The latest reading, a new one when it is older than `FEEDBACK_MAX_AGE` or
        ``fresh``.

        Raises
        ------
        PlatformError
            When the platform is closed, the request fails, or the feedback does not hold
            7 actuators.
        """
        if self._link.closed:
            raise PlatformError("the Gen3 platform is closed")
        m = self.latest
        now = self._clock()
        if m is not None and not fresh and now - m.t <= FEEDBACK_MAX_AGE:
            return m
        fb = self._link.call("reading the feedback", "RefreshFeedback", service="cyclic",
                             reconnect=reconnect)
        acts = list(fb.actuators)
        if len(acts) != N_JOINTS:
            raise PlatformError(f"the feedback holds {len(acts)} actuators, expected "
                                f"{N_JOINTS}")
        deg = np.array([a.position for a in acts], float)
        q = degrees_to_radians_measured(deg, self._q_ref, self._continuous)
        qd = np.deg2rad(np.array([a.velocity for a in acts], float))
        b = fb.base
        force = np.array([b.tool_external_wrench_force_x, b.tool_external_wrench_force_y,
                          b.tool_external_wrench_force_z], float)
        torque = np.array([b.tool_external_wrench_torque_x, b.tool_external_wrench_torque_y,
                           b.tool_external_wrench_torque_z], float)
        motors = list(fb.interconnect.gripper_feedback.motor)
        grip = None if not motors else float(motors[0].position) / 100.0
        faults = (int(getattr(b, "fault_bank_a", 0)), int(getattr(b, "fault_bank_b", 0)))
        m = Measured(now, q, qd, force, torque, grip, faults)
        self.latest, self._q_ref = m, q
        self.history.append((now, q.copy()))
        while self.history and now - self.history[0][0] > HISTORY:
            self.history.popleft()
        if grip is not None:
            self.gripper_history.append((now, grip))
            while self.gripper_history and now - self.gripper_history[0][0] > GRIPPER_WINDOW:
                self.gripper_history.popleft()
        if float(np.max(np.abs(qd))) < SETTLED_SPEED:
            self.still_since = now if self.still_since is None else self.still_since
        else:
            self.still_since = None
        return m

    def q_at(self, stamp: float) -> FloatArray:
        """Joint angles at ``stamp`` from the recent readings (the latest outside them)."""
        with self._lock:
            if not self.history or stamp >= self.history[-1][0]:
                return self.refresh().q.copy()
            ts = np.array([h[0] for h in self.history])
            qs = np.array([h[1] for h in self.history])
        if stamp <= ts[0]:
            return qs[0].copy()
        return np.array([np.interp(stamp, ts, qs[:, j]) for j in range(N_JOINTS)])


__all__ = ["FEEDBACK_MAX_AGE", "GRIPPER_WINDOW", "HISTORY", "SETTLED_SPEED", "Feedback",
           "Measured", "check_arm_faults"]
