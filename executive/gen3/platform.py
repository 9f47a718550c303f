"""Gen3Platform: the platform seam over a real Kinova Gen3 and Robotiq 2F-85 (``kortex_api``).

How each part of the seam maps onto Kortex, and why:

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

``servo``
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

``speed_scale``
    A constant speed override: trajectories are played at ``speed_scale`` of their planned
    timing and the stream runs its retargeter at ``speed_scale`` of wall time; `motion_time`
    advances at ``speed_scale`` while a motion runs, so the tree's deadlines (planned duration
    plus a margin) still hold.

``pause`` / ``resume``
    Kortex has no speed override on a playing precomputed trajectory (``PauseAction`` exists
    in the Base service, but that it applies to PLAY_PRE_COMPUTED_TRAJECTORY is not
    documented), so a protective stop during ``execute`` is ``Base.Stop``: the arm brakes
    with its own deceleration, not the simulation's 0.2 s ramp. ``resume`` re-times what is
    left of the trajectory from where the arm stopped (`conversion.remaining_path`, toppra,
    each joint within the speeds and accelerations the original plan used) and plays it as a
    new trajectory; a tool speed cap the original plan had near a person is not re-imposed
    exactly. During ``servo`` the speed command is ramped to zero over 0.2 s and held; on
    ``resume`` the retargeter is reset to the measured configuration at rest.

``estop`` / ``reset_estop``
    ``Base.ApplyEmergencyStop`` / ``Base.ClearFaults``; motion commands and opening the
    gripper are refused in between.

``wrench``
    ``BaseCyclic`` feedback ``base.tool_external_wrench_force_*`` [N] and ``_torque_*``
    [N m], estimated by the arm from joint torques: it drifts by 10-20 N with time and
    configuration and is only meaningful while the arm is still. It is returned raw, never
    zeroed here: callers take a baseline once the arm is still and use the change from it
    (`behaviours.release_on_pull`). Kortex does not document its axes; ``wrench_frame``
    ("base", the default, or "tool") says which, and tool axes are rotated to world axes with
    the model's ``tool_frame``.

Measurements
    ``BaseCyclic.RefreshFeedback`` (TCP, or a second session over UDP): ``actuators[i].
    position`` [deg, reported in [0, 360)], ``.velocity`` [deg/s], and ``interconnect.
    gripper_feedback.motor[0].position`` [% closed]. Angles become radians, bounded joints in
    (-pi, pi], continuous joints unwrapped near the previous reading.

Gripper
    ``Base.SendGripperCommand`` in GRIPPER_POSITION mode, relative position 0 (open) or 1
    (closed); the Robotiq stops on the object and holds it. The opening is taken as linear in
    the reported position (85 mm open at 0 %, 0 at 100 %).

Camera and people
    A `CameraSource` gives frames and its hand-eye calibration; `capture` poses a frame with
    the joint angles interpolated at its stamp: ``T_world_camera = fk(q, "end_effector_link")
    @ T_endeffector_camera``. A `PeopleSource` (e.g. ``perception.person_pose.
    PersonPoseEstimator``) turns the latest frame into keypoints.

Connection
    A session per `Gen3Config` (``CreateSessionInfo``, timeouts in ms). A router error or a
    client-side failure (``KClientException``, ``OSError``) marks the connection lost; the next
    call rebuilds transport, router, session and clients (``reconnect_attempts`` tries,
    doubling backoff), stops the arm and drops the motion; the next motion query then raises
    `ConnectionLostError`. A refused request (``KServerException``) is a PlatformError.

The clock and sleep are injectable (tests run on simulated time); the streaming thread paces
itself in wall time, so a streaming platform needs a wall-like clock.
"""

from __future__ import annotations

import collections
import copy
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from executive.gen3.config import Gen3Config
from executive.gen3.conversion import (
    START_TOLERANCE,
    JointLimits,
    PrecomputedTrajectory,
    degrees_to_radians_measured,
    gripper_percent_to_width,
    gripper_position_to_width,
    joint_error,
    joint_speed_command,
    remaining_path,
    tool_wrench_to_world,
    trajectory_to_precomputed,
)
from executive.gen3.kortex import KortexModules, load_kortex
from executive.platform import CameraError, GripperState, Platform, PlatformError, Wrench
from motion.exceptions import MotionError
from motion.retarget import JointRetargeter
from motion.robot import RobotModel
from motion.trajectory import JointTrajectory, TrajectoryOptions, time_optimal
from perception.types import CameraIntrinsics, FloatArray, HumanKeypoints, RGBDFrame

N_JOINTS = 7
PAUSE_RAMP = 0.2  # s for a streamed speed command to ramp to zero on a protective stop
STILL_SPEED = 0.05  # rad/s: a streamed motion is done once the arm is this still
SETTLED_SPEED = 0.01  # rad/s: the wrench estimate settles once the arm is this still
FEEDBACK_MAX_AGE = 0.004  # s a feedback reading is reused for
HISTORY = 1.0  # s of joint readings kept to pose camera frames at their stamp
FOREIGN_STAMP = 0.5  # s: a frame stamp further than this outside the history is another clock
GRIPPER_MOVING = 0.005  # relative position change within GRIPPER_WINDOW: still moving
GRIPPER_WINDOW = 0.2  # s
GRIPPER_START = 0.1  # s after a command the gripper counts as moving before it shows it
RETIME_SPACING = 0.05  # s between the waypoints kept of a stopped trajectory
RETIME_FLOOR = 0.05  # fraction of the model's limits a re-timed joint may use at least
FINGER_ID = 1  # Kinova's Python example addresses the 2F-85's single finger as 1


class ConnectionLostError(PlatformError):
    """The connection to the arm was lost (and, if the message says so, rebuilt)."""


class CameraSource(Protocol):
    """A wrist camera: registered colour and depth, and where it sits on the wrist.

    Attributes
    ----------
    T_endeffector_camera
        Pose of the camera's optical frame (x right, y down, z along the view) in the arm's
        ``end_effector_link`` (the bracelet the camera mounts on), shape (4, 4) [m]: the
        hand-eye calibration.
    """

    T_endeffector_camera: FloatArray

    def read(self) -> tuple[NDArray[np.uint8], NDArray[np.float32], CameraIntrinsics, float]:
        """The next frame: rgb (H, W, 3) uint8, depth (H, W) float32 [m] (0 where invalid),
        intrinsics, and its capture stamp [s], on the platform's clock to pose the frame at
        that instant; a stamp on another clock (a camera's hardware clock) is replaced by
        the platform time at which ``read`` returned.

        Raises
        ------
        TimeoutError
            When no frame came in time.
        """
        ...


class PeopleSource(Protocol):
    """A person keypoint estimator working on the wrist camera's frames."""

    def people(self, frame: RGBDFrame) -> list[HumanKeypoints]:
        """People seen in ``frame``, world frame keypoints [m]."""
        ...


@dataclass
class _Measured:
    """One parsed feedback reading."""

    t: float
    q: FloatArray  # rad, continuous joints unwrapped
    qd: FloatArray  # rad/s
    force: FloatArray  # N, as reported (wrench_frame axes)
    torque: FloatArray  # N m
    gripper: float | None  # relative, 0 open .. 1 closed
    faults: tuple[int, int]


@dataclass
class _Link:
    """One connection: transports, routers, sessions, clients and the subscription."""

    transport: Any
    router: Any
    session: Any | None = None
    udp_transport: Any | None = None
    udp_router: Any | None = None
    udp_session: Any | None = None
    base: Any | None = None
    cyclic: Any | None = None
    handle: Any | None = None


@dataclass
class _Playing:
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


@dataclass
class _Stream:
    """A retargeter streamed as joint speeds by a thread."""

    retargeter: JointRetargeter
    wall_period: float
    stop: threading.Event = field(default_factory=threading.Event)
    thread: threading.Thread | None = None
    watchdog: threading.Thread | None = None
    last_beat: float = 0.0
    last_command: FloatArray = field(default_factory=lambda: np.zeros(N_JOINTS))  # deg/s
    paused_since: float | None = None
    pause_command: FloatArray = field(default_factory=lambda: np.zeros(N_JOINTS))
    superseding: bool = False  # the first command replaces a playing trajectory
    tripped: str | None = None
    error: PlatformError | None = None


def _describe(exc: BaseException) -> str:
    """A Kortex exception as text (its ``str`` can itself fail on some versions)."""
    try:
        text = str(exc)
    except Exception:  # noqa: BLE001 - a known kortex_api defect
        text = ""
    if text:
        return f"{type(exc).__name__}: {text}"
    parts = [type(exc).__name__]
    for getter in ("get_error_code", "get_error_sub_code"):
        fn = getattr(exc, getter, None)
        if fn is not None:
            try:
                parts.append(f"{getter[4:]}={fn()}")
            except Exception:  # noqa: BLE001
                pass
    return " ".join(parts)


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
        self._camera = camera
        self._people_source = people
        self._clock = clock
        self._sleep = sleep
        self._lock = threading.RLock()
        # a private pinocchio workspace: the caller's model is used from the tree thread
        self._kin = copy.copy(robot)
        self._kin.pin_data = robot.pin_model.createData()
        self._kin_lock = threading.Lock()
        self._limits = JointLimits.from_robot(robot)
        self._continuous = np.asarray(robot.continuous, bool)

        pb = self._k.Base_pb2
        self._ev_end, self._ev_abort = pb.ACTION_END, pb.ACTION_ABORT
        self._ev_start = pb.ACTION_START
        self._ev_pre_start, self._ev_pre_abort = pb.ACTION_PREPROCESS_START, \
            pb.ACTION_PREPROCESS_ABORT
        self._play_type = pb.PLAY_PRE_COMPUTED_TRAJECTORY

        self._events: collections.deque[tuple[float, int, int | None, int, int | None]] = \
            collections.deque()
        self._link: _Link | None = None
        self._lost = False
        self._lost_reason = ""
        self._motion_at_loss = False
        self._closed = False
        self.reconnects = 0
        """How many times the connection was rebuilt."""

        self._measured: _Measured | None = None
        self._q_ref: FloatArray | None = None
        self._history: collections.deque[tuple[float, FloatArray]] = collections.deque()
        self._gripper_history: collections.deque[tuple[float, float]] = collections.deque()
        self._gripper_closing = False
        self.requested_grip_force: float | None = None  # N per pad; not sent (see gripper_close)
        self._gripper_command_at = -np.inf
        self._still_since: float | None = None

        self._playing: _Playing | None = None
        self._stream: _Stream | None = None
        self._cancel_pending = False
        self._fault: PlatformError | None = None
        self._estopped = False
        self._paused = False
        self._hold_q = np.zeros(N_JOINTS)
        now = clock()
        self._mt_base, self._mt_wall, self._mt_rate = now, now, 1.0

        self._last_frame: RGBDFrame | None = None
        self._people_cache: tuple[RGBDFrame, list[HumanKeypoints]] | None = None

        try:
            self._link = self._open_link()
        except PlatformError:
            raise
        except Exception as exc:
            raise PlatformError(f"cannot connect to the Gen3 at {config.robot_ip}:"
                                f"{config.port}: {_describe(exc)}") from exc
        with self._lock:
            self._hold_q = self._refresh(fresh=True).q.copy()

    # --- connection ------------------------------------------------------------------------
    def _session_info(self) -> Any:
        info = self._k.Session_pb2.CreateSessionInfo()
        info.username = self.config.username
        info.password = self.config.password
        info.session_inactivity_timeout = self.config.session_inactivity_timeout_ms
        info.connection_inactivity_timeout = self.config.connection_inactivity_timeout_ms
        return info

    def _open_link(self) -> _Link:
        k, cfg = self._k, self.config
        transport = k.TCPTransport()
        link = _Link(transport, k.RouterClient(transport, self._on_router_error))
        try:
            transport.connect(cfg.robot_ip, cfg.port)
            link.session = k.SessionManager(link.router)
            link.session.CreateSession(self._session_info())
            if cfg.feedback_over_udp:
                link.udp_transport = k.UDPTransport()
                link.udp_router = k.RouterClient(link.udp_transport, self._on_router_error)
                link.udp_transport.connect(cfg.robot_ip, cfg.udp_port)
                link.udp_session = k.SessionManager(link.udp_router)
                link.udp_session.CreateSession(self._session_info())
                link.cyclic = k.BaseCyclicClient(link.udp_router)
            else:
                link.cyclic = k.BaseCyclicClient(link.router)
            link.base = k.BaseClient(link.router)
            count = int(link.base.GetActuatorCount().count)
            if count != N_JOINTS:
                raise PlatformError(f"the arm at {cfg.robot_ip} has {count} actuators; this "
                                    f"platform drives the 7-DoF Gen3")
            mode = k.Base_pb2.ServoingModeInformation()
            mode.servoing_mode = k.Base_pb2.SINGLE_LEVEL_SERVOING  # high-level control
            link.base.SetServoingMode(mode)
            link.handle = link.base.OnNotificationActionTopic(
                self._on_action, k.Base_pb2.NotificationOptions())
        except BaseException:
            self._close_link(link)
            raise
        return link

    def _close_link(self, link: _Link) -> None:
        """Release a connection, best effort: it may be half built or already dead."""
        options = self._k.RouterClientSendOptions()
        options.timeout_ms = int(self.config.close_timeout * 1000)
        steps: list[tuple[Any, str, tuple[Any, ...]]] = []
        if link.base is not None and link.handle is not None:
            steps.append((link.base, "Unsubscribe", (link.handle,)))
        for session, router, transport in ((link.udp_session, link.udp_router,
                                            link.udp_transport),
                                           (link.session, link.router, link.transport)):
            if session is not None:
                steps.append((session, "CloseSession", (options,)))
            if router is not None:
                steps.append((router, "SetActivationStatus", (False,)))
            if transport is not None:
                steps.append((transport, "disconnect", ()))
        for target, method, args in steps:
            try:
                getattr(target, method)(*args)
            except Exception:  # noqa: BLE001 - closing what may be gone already
                pass

    def _on_router_error(self, exc: Any) -> None:
        # the router's thread: flag only, the next call rebuilds the connection
        self._mark_lost(f"router error: {_describe(exc)}")

    def _on_action(self, notification: Any) -> None:
        # the router's thread: never take the platform lock here (a call waiting for its
        # reply on this thread would deadlock); queue it for the next query
        handle = getattr(notification, "handle", None)
        self._events.append((
            self._clock(),
            int(getattr(notification, "action_event", 0)),
            None if handle is None else int(getattr(handle, "action_type", 0)),
            int(getattr(notification, "abort_details", 0)),
            None if handle is None else int(getattr(handle, "identifier", 0)),
        ))

    def _motion_active(self) -> bool:
        p = self._playing
        return self._stream is not None or (p is not None and not p.ended)

    def _mark_lost(self, reason: str) -> None:
        if not self._lost:
            self._lost_reason = reason
        self._lost = True
        self._motion_at_loss = self._motion_at_loss or self._motion_active()

    def _connected(self, reconnect: bool = True) -> _Link:
        if self._closed:
            raise PlatformError("the Gen3 platform is closed")
        if self._link is not None and not self._lost:
            return self._link
        if not reconnect:
            raise ConnectionLostError(f"connection to the arm lost ({self._lost_reason})")
        return self._reconnect()

    def _reconnect(self) -> _Link:
        cfg = self.config
        reason = self._lost_reason or "no connection"
        moving = self._motion_at_loss or self._motion_active()
        self._detach_stream(stop_arm=False)
        if self._link is not None:
            self._close_link(self._link)
            self._link = None
        last = "no attempt made"
        for attempt in range(cfg.reconnect_attempts):
            if attempt:
                self._sleep(min(cfg.reconnect_backoff * 2 ** (attempt - 1),
                                cfg.reconnect_backoff_max))
            try:
                link = self._open_link()
            except Exception as exc:  # noqa: BLE001 - every failure is retried
                last = _describe(exc)
                continue
            self._link, self._lost = link, False
            self.reconnects += 1
            # never carry on by itself: stop the arm and forget the motion
            try:
                assert link.base is not None
                link.base.Stop()
            except Exception:  # noqa: BLE001 - the arm is stopped by its own timeout too
                pass
            self._playing, self._cancel_pending, self._motion_at_loss = None, False, False
            self._events.clear()
            self._measured = None
            self._update_rate()
            if moving:
                self._fault = ConnectionLostError(
                    f"connection to the arm lost ({reason}); reconnected after "
                    f"{attempt + 1} attempt(s); motion dropped: the arm was stopped and "
                    f"nothing resumes by itself")
            return link
        raise ConnectionLostError(
            f"connection to the arm lost ({reason}); {cfg.reconnect_attempts} reconnect "
            f"attempt(s) failed (last: {last})")

    def _call(self, what: str, method: str, *args: Any, service: str = "base",
              reconnect: bool = True) -> Any:
        """One Kortex request, with the connection handling of the module docstring."""
        link = self._connected(reconnect)
        target = link.base if service == "base" else link.cyclic
        try:
            return getattr(target, method)(*args)
        except self._k.KServerException as exc:
            raise PlatformError(f"the arm refused {what}: {_describe(exc)}") from exc
        except (self._k.KClientException, OSError, RuntimeError) as exc:
            self._mark_lost(f"{what} failed: {_describe(exc)}")
            raise ConnectionLostError(
                f"connection to the arm lost during {what} ({_describe(exc)}); the next "
                f"call reconnects") from exc

    # --- measurements ----------------------------------------------------------------------
    def _refresh(self, fresh: bool = False, reconnect: bool = True) -> _Measured:
        if self._closed:
            raise PlatformError("the Gen3 platform is closed")
        m = self._measured
        now = self._clock()
        if m is not None and not fresh and now - m.t <= FEEDBACK_MAX_AGE:
            return m
        fb = self._call("reading the feedback", "RefreshFeedback", service="cyclic",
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
        m = _Measured(now, q, qd, force, torque, grip, faults)
        self._measured, self._q_ref = m, q
        self._history.append((now, q.copy()))
        while self._history and now - self._history[0][0] > HISTORY:
            self._history.popleft()
        if grip is not None:
            self._gripper_history.append((now, grip))
            while self._gripper_history and now - self._gripper_history[0][0] > GRIPPER_WINDOW:
                self._gripper_history.popleft()
        if float(np.max(np.abs(qd))) < SETTLED_SPEED:
            self._still_since = now if self._still_since is None else self._still_since
        else:
            self._still_since = None
        return m

    def _update(self, fresh: bool = False) -> _Measured:
        """A (recent) reading, and the notifications and timeouts processed."""
        m = self._refresh(fresh)
        self._poll()
        return m

    def _q_at(self, stamp: float) -> FloatArray:
        """Joint angles at ``stamp`` from the recent readings (the latest outside them)."""
        with self._lock:
            if not self._history or stamp >= self._history[-1][0]:
                return self._refresh().q.copy()
            ts = np.array([h[0] for h in self._history])
            qs = np.array([h[1] for h in self._history])
        if stamp <= ts[0]:
            return qs[0].copy()
        return np.array([np.interp(stamp, ts, qs[:, j]) for j in range(N_JOINTS)])

    # --- notifications, faults, motion time -------------------------------------------------
    def _poll(self) -> None:
        s = self._stream
        if s is not None and (s.tripped is not None or s.error is not None):
            self._fault = s.error or PlatformError(f"{s.tripped}: the arm was stopped")
            self._detach_stream(stop_arm=False)
        while self._events:
            t, event, kind, details, ident = self._events.popleft()
            if kind is not None and kind != self._play_type:
                continue
            terminal = event in (self._ev_end, self._ev_abort, self._ev_pre_abort)
            if terminal and self._cancel_pending:
                self._cancel_pending = False  # the action we stopped ourselves
                continue
            p = self._playing
            if p is None or p.ended or p.paused_tau is not None or t < p.sent_at:
                continue
            if event in (self._ev_pre_start, self._ev_start) and p.identifier is None:
                p.identifier = ident
            elif p.identifier is not None and ident is not None and ident != p.identifier:
                continue
            if event == self._ev_start and p.started_at is None:
                p.started_at = t
            elif event == self._ev_end:
                p.ended = True
                self._update_rate(at=t)
            elif event == self._ev_abort:
                self._playing = None
                self._hold_q = self._measured.q.copy() if self._measured else self._hold_q
                self._fault = PlatformError(
                    f"the arm aborted the trajectory: {self._sub_error(details)}")
                self._update_rate(at=t)
            elif event == self._ev_pre_abort:
                self._playing = None
                self._fault = PlatformError(
                    f"the arm rejected the trajectory before playing it: {self._report()}")
                self._update_rate(at=t)
        p = self._playing
        if p is not None and not p.ended and p.paused_tau is None and \
                self._clock() > p.deadline:
            self._cancel_pending = True
            self._playing = None
            try:
                self._call("stopping a late trajectory", "Stop")
            finally:
                self._fault = PlatformError(
                    f"no ACTION_END within {p.deadline - p.sent_at:.1f} s of sending a "
                    f"{p.elements.duration:.1f} s trajectory (margin "
                    f"{self.config.action_timeout_margin:.1f} s): the arm was stopped")
                self._update_rate()

    def _sub_error(self, code: int) -> str:
        try:
            name = self._k.Errors_pb2.SubErrorCodes.Name(code)
        except Exception:  # noqa: BLE001 - a code this kortex_api version does not name
            name = "sub error"
        return f"{name} ({code})"

    def _report(self) -> str:
        """The arm's trajectory error report, as text."""
        try:
            report = self._call("the trajectory error report", "GetTrajectoryErrorReport")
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

    def _progress(self, p: _Playing) -> float:
        """Plan time reached along ``p`` [s]."""
        start = p.started_at if p.started_at is not None else p.sent_at
        tau = self.config.speed_scale * (self._clock() - start - p.elements.lead_in)
        return float(np.clip(tau, 0.0, p.trajectory.duration))

    # --- clock -----------------------------------------------------------------------------
    def now(self) -> float:
        return float(self._clock())

    def step(self, dt: float) -> None:
        """Wait ``dt`` [s], then read the feedback and process notifications and timeouts."""
        if not (np.isfinite(dt) and dt > 0.0):
            raise PlatformError(f"step must be positive, got {dt} s")
        self._sleep(dt)
        with self._lock:
            lost_before = self._lost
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

    def _check_arm_faults(self, m: _Measured) -> None:
        if any(m.faults):
            raise PlatformError(f"the arm reports faults (bank A {m.faults[0]:#x}, bank B "
                                f"{m.faults[1]:#x}): clear them on the arm, then reset_estop")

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
            self._check_arm_faults(m)
            # validate against the arm as it is now, before stopping anything
            trajectory_to_precomputed(
                trajectory, m.q, self._limits, period=self.config.trajectory_period,
                speed_scale=self.config.speed_scale,
                angle_convention=self.config.angle_convention)
            if self._stream is not None:
                self._detach_stream(stop_arm=True)
            p = self._playing
            if p is not None and not p.ended:
                self._cancel_pending = True
                self._call("stopping the previous trajectory", "Stop")
            self._playing = None
            final = np.asarray(trajectory.positions[-1], float)
            self._play(trajectory, final)
            self._update_rate()

    def _wait_for_cancel(self) -> None:
        """Let the notification of an action we stopped arrive before the next is sent."""
        t_end = self._clock() + self.config.stop_settle_timeout
        while self._cancel_pending and self._clock() < t_end:
            self._poll()
            if self._cancel_pending:
                self._sleep(0.01)
        self._poll()
        self._cancel_pending = False

    def _play(self, trajectory: JointTrajectory, final: FloatArray) -> None:
        self._wait_for_cancel()
        m = self._refresh(fresh=True)
        elements = trajectory_to_precomputed(
            trajectory, m.q, self._limits, period=self.config.trajectory_period,
            speed_scale=self.config.speed_scale, angle_convention=self.config.angle_convention)
        if len(elements) == 1:  # nothing to move
            self._hold_q = m.q.copy()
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
        self._playing = _Playing(trajectory, elements, final, sent,
                                 sent + elements.duration + self.config.action_timeout_margin)
        try:
            self._call("a precomputed trajectory", "PlayPreComputedJointTrajectory", msg)
        except PlatformError:
            self._playing = None
            raise

    def servo(self, retargeter: JointRetargeter) -> None:
        """Stream ``retargeter`` as joint speeds from a thread (see the module docstring).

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
            self._check_arm_faults(m)
            if abs(retargeter.dt - self.control_period) > 1e-12:
                raise PlatformError(f"the retargeter runs at dt = {retargeter.dt} s, the "
                                    f"control loop at {self.control_period} s")
            try:
                state = retargeter.state
            except RuntimeError as exc:
                raise PlatformError(f"the retargeter was never reset: {exc}") from exc
            err = np.abs(joint_error(state.position, m.q, self._continuous))
            if not np.all(np.isfinite(err)) or err.max() > START_TOLERANCE:
                raise PlatformError(f"the retargeter starts {err.max():.3f} rad from the arm "
                                    f"(joint_{int(np.nanargmax(err)) + 1})")
            if self._stream is not None:
                self._stream.retargeter = retargeter  # same loop, new plan
                return
            stream = _Stream(retargeter, self.control_period / self.config.speed_scale)
            p = self._playing
            if p is not None and not p.ended:
                # the first speed command replaces the trajectory; its abort is ours
                stream.superseding, self._cancel_pending = True, True
            self._playing = None
            stream.last_beat = self._clock()
            stream.thread = threading.Thread(target=self._stream_loop, args=(stream,),
                                             name="gen3-servo", daemon=True)
            stream.watchdog = threading.Thread(target=self._watchdog_loop, args=(stream,),
                                               name="gen3-servo-watchdog", daemon=True)
            self._stream = stream
            self._update_rate()
            stream.thread.start()
            stream.watchdog.start()

    def _stream_loop(self, stream: _Stream) -> None:
        bound = self.config.servo_watchdog
        next_t = self._clock()
        while not stream.stop.is_set():
            if not self._lock.acquire(timeout=stream.wall_period):
                continue  # the lock is busy: the lateness check below catches a long wait
            try:
                if stream.stop.is_set() or self._stream is not stream:
                    break
                self._stream_cycle(stream)
            except PlatformError as exc:
                stream.error = exc
                stream.stop.set()
                self._stop_unlocked()
                break
            except Exception as exc:  # noqa: BLE001 - a bug must still stop the arm
                stream.error = PlatformError(f"the streaming loop failed: {_describe(exc)}")
                stream.stop.set()
                self._stop_unlocked()
                break
            finally:
                self._lock.release()
            stream.last_beat = self._clock()
            next_t += stream.wall_period
            delay = next_t - self._clock()
            if -delay > bound:
                stream.tripped = (f"the streaming loop fell {-delay:.3f} s behind its "
                                  f"{stream.wall_period:.3f} s period (bound {bound} s)")
                stream.stop.set()
                self._stop_unlocked()
                break
            if delay > 0.0:
                stream.stop.wait(delay)

    def _watchdog_loop(self, stream: _Stream) -> None:
        bound = self.config.servo_watchdog
        while not stream.stop.wait(bound / 2.0):
            silent = self._clock() - stream.last_beat
            if silent > stream.wall_period + bound:
                stream.tripped = (f"the streaming loop sent nothing for {silent:.3f} s "
                                  f"(period {stream.wall_period:.3f} s, bound {bound} s)")
                stream.stop.set()
                self._stop_unlocked()
                return

    def _stop_unlocked(self) -> None:
        """Base.Stop without the platform lock (the loop may hold it, hung in a call)."""
        link = self._link
        if link is None or link.base is None:
            return
        try:
            link.base.Stop()
        except Exception:  # noqa: BLE001 - nothing more to do from a watchdog
            pass

    def _stream_cycle(self, stream: _Stream) -> None:
        m = self._refresh(fresh=True, reconnect=False)
        now = m.t
        if self._paused:
            if stream.paused_since is None:
                stream.paused_since, stream.pause_command = now, stream.last_command.copy()
            ramp = max(0.0, 1.0 - (now - stream.paused_since) / PAUSE_RAMP)
            command = stream.pause_command * ramp
        else:
            try:
                state = stream.retargeter.update()
            except MotionError as exc:
                raise PlatformError(f"the streamed retargeter failed: {exc}") from exc
            command = joint_speed_command(
                state.position, state.velocity, m.q, speed_scale=self.config.speed_scale,
                gain=self.config.servo_position_gain, v_max=self._limits.velocity,
                continuous=self._continuous)
        self._send_speeds(stream, command, m)
        stream.last_command = command

    def _send_speeds(self, stream: _Stream, command_deg: FloatArray, m: _Measured) -> None:
        pb = self._k.Base_pb2
        msg = pb.JointSpeeds()
        for i, value in enumerate(command_deg.tolist()):
            s = msg.joint_speeds.add()
            s.joint_identifier = i
            s.value = float(value)
            s.duration = 0
        try:
            self._call("joint speeds", "SendJointSpeedsCommand", msg, reconnect=False)
        except ConnectionLostError:
            raise
        except PlatformError:
            if not stream.superseding:
                raise
            # the arm kept the trajectory: stop it, and stream on from rest where it stopped
            self._call("stopping the trajectory for streaming", "Stop", reconnect=False)
            stream.retargeter.reset(self._refresh(fresh=True, reconnect=False).q)
            command_deg[:] = 0.0
        stream.superseding = False

    def _drop_motion(self) -> None:
        """Forget the stream and the playing trajectory (the caller stops the arm); the abort
        the arm then reports for that trajectory is ours, not a fault."""
        self._detach_stream(stop_arm=False)
        p = self._playing
        if p is not None and not p.ended:
            self._cancel_pending = True
        self._playing = None

    def _detach_stream(self, stop_arm: bool) -> None:
        s = self._stream
        if s is None:
            return
        s.stop.set()
        self._stream = None
        for thread in (s.thread, s.watchdog):
            if thread is not None and thread is not threading.current_thread():
                thread.join(timeout=2.0 * s.wall_period + 1.0)
        if stop_arm:
            self._call("stopping the stream", "Stop")
        self._hold_q = self._measured.q.copy() if self._measured else self._hold_q
        self._update_rate()

    def setpoint(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        """The state commanded now: the retargeter's, the trajectory's at the progress
        reached, or the held configuration at rest."""
        with self._lock:
            m = self._update()
            self._raise_fault()
            z = np.zeros(N_JOINTS)
            if self._stream is not None:
                st = self._stream.retargeter.state
                return st.position.copy(), st.velocity.copy(), st.acceleration.copy()
            p = self._playing
            if p is not None and not p.ended:
                if p.paused_tau is not None:
                    return m.q.copy(), z, z.copy()
                return p.trajectory.sample_state(self._progress(p))
            if p is not None:
                return p.final.copy(), z, z.copy()
            return self._hold_q.copy(), z, z.copy()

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
                return bool(self._stream.retargeter.state.finished
                            and float(np.max(np.abs(m.qd))) < STILL_SPEED)
            p = self._playing
            if p is None:
                return True
            if not p.ended:
                return False
            err = np.abs(joint_error(m.q, p.final, self._continuous))
            self._playing = None
            self._hold_q = p.final.copy()
            if err.max() > self.config.goal_tolerance:
                raise PlatformError(
                    f"the arm reported ACTION_END {err.max():.3f} rad from the trajectory's "
                    f"final point (joint_{int(err.argmax()) + 1}, tolerance "
                    f"{self.config.goal_tolerance} rad)")
            return True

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
                self._call("stop", "Stop")
            finally:
                if self._measured is not None:
                    self._hold_q = self._measured.q.copy()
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
        sent = False
        link = self._link
        if link is not None and link.base is not None and not self._lost:
            try:
                link.base.ApplyEmergencyStop()
                sent = True
            except Exception:  # noqa: BLE001 - retried below, with the reconnection
                sent = False
        with self._lock:
            self._drop_motion()
            self._update_rate()
            if not sent:
                try:
                    self._call("the emergency stop", "ApplyEmergencyStop")
                except PlatformError as exc:
                    raise PlatformError(f"the emergency stop could not be sent ({exc}): use "
                                        f"the arm's hardware emergency stop") from exc

    def reset_estop(self) -> None:
        """``Base.ClearFaults``; nothing moves until a new command."""
        with self._lock:
            self._call("clearing the faults", "ClearFaults")
            self._estopped = False
            self._hold_q = self._refresh(fresh=True).q.copy()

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
            p = self._playing
            if self._stream is None and p is not None and not p.ended:
                p.paused_tau = self._progress(p)
                self._cancel_pending = True
                self._call("the protective stop", "Stop")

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
                self._playing = None  # the stopped motion is dropped with the fault
            self._update_rate()
            self._raise_fault()
            if self._stream is not None:
                self._stream.retargeter.reset(m.q)
                self._stream.paused_since = None
                return
            p = self._playing
            if p is None or p.paused_tau is None:
                return
            self._playing = None
            waypoints = remaining_path(p.trajectory, p.paused_tau, m.q, RETIME_SPACING,
                                       self._continuous)
            if waypoints.shape[0] > 1:
                try:
                    rest = self._retime(p.trajectory, waypoints)
                except MotionError as exc:
                    raise PlatformError(f"cannot re-time the rest of the trajectory after "
                                        f"the protective stop: {exc}") from exc
                self._play(rest, p.final)
            else:
                self._hold_q = m.q.copy()
            self._update_rate()

    def _retime(self, original: JointTrajectory, waypoints: FloatArray) -> JointTrajectory:
        """Fastest timing of ``waypoints`` with each joint within what ``original`` used."""
        v_used = np.max(np.abs(original.velocities), axis=0)
        a_used = np.max(np.abs(original.accelerations), axis=0)
        v = np.clip(v_used, RETIME_FLOOR * self._limits.velocity, self._limits.velocity)
        a = np.clip(a_used, RETIME_FLOOR * self._limits.acceleration,
                    self._limits.acceleration)
        return time_optimal(waypoints, v, a, TrajectoryOptions(sample_dt=0.004),
                            continuous=self._continuous)

    @property
    def paused(self) -> bool:
        return self._paused

    # --- gripper ---------------------------------------------------------------------------
    def _gripper_command(self, value: float, what: str) -> None:
        pb = self._k.Base_pb2
        cmd = pb.GripperCommand()
        cmd.mode = pb.GRIPPER_POSITION
        finger = cmd.gripper.finger.add()
        finger.finger_identifier = FINGER_ID
        finger.value = float(value)
        self._call(what, "SendGripperCommand", cmd)
        self._gripper_command_at = self._clock()

    def gripper_open(self) -> None:
        with self._lock:
            self._refuse_if_estopped("opening the gripper")
            self._gripper_command(0.0, "opening the gripper")
            self._gripper_closing = False

    def gripper_close(self, force: float | None = None) -> None:
        """Close to the fully closed position. ``force`` is not sent: the Kortex high-level
        API has no force command for the Robotiq 2F-85 (it closes with the force set on the
        gripper); the last one asked for is kept in ``requested_grip_force``."""
        self.requested_grip_force = force
        with self._lock:
            self._gripper_command(1.0, "closing the gripper")
            self._gripper_closing = True

    def gripper_state(self) -> GripperState:
        """Opening from the cyclic feedback (``GetMeasuredGripperMovement`` when the feedback
        has no gripper motor); moving while it changed by 0.5 % within 0.2 s."""
        with self._lock:
            m = self._update()
            position = m.gripper
            if position is None:
                req = self._k.Base_pb2.GripperRequest()
                req.mode = self._k.Base_pb2.GRIPPER_POSITION
                reply = self._call("reading the gripper", "GetMeasuredGripperMovement", req)
                fingers = list(reply.finger)
                if not fingers:
                    raise PlatformError("the arm reports no gripper")
                width = gripper_position_to_width(fingers[0].value)
                moving = m.t - self._gripper_command_at < GRIPPER_START
            else:
                width = gripper_percent_to_width(100.0 * position)
                recent = [g for t, g in self._gripper_history if m.t - t <= GRIPPER_WINDOW]
                changed = bool(recent) and max(abs(g - position) for g in recent) > \
                    GRIPPER_MOVING
                moving = changed or m.t - self._gripper_command_at < GRIPPER_START
            return GripperState(width=width, closing=self._gripper_closing, moving=moving)

    # --- sensors ---------------------------------------------------------------------------
    def wrench(self) -> Wrench:
        """The arm's raw tool wrench estimate in world axes (see the module docstring: it
        drifts; use changes from a baseline taken while the arm is still)."""
        with self._lock:
            m = self._update()
        force, torque = m.force.copy(), m.torque.copy()
        if self.config.wrench_frame == "tool":
            with self._kin_lock:
                force, torque = tool_wrench_to_world(force, torque, m.q, self._kin)
        return Wrench(force=force, torque=torque, stamp=m.t)

    def wrench_settled(self) -> bool:
        """True once the arm has been still (< 0.01 rad/s) for ``wrench_settle_time``: the
        earliest a still baseline of `wrench` is worth taking."""
        with self._lock:
            m = self._update()
            return self._still_since is not None and \
                m.t - self._still_since >= self.config.wrench_settle_time

    def capture(self) -> RGBDFrame:
        """A frame from the wrist camera, posed with the joint angles at its stamp
        (interpolated over the last second of readings).

        Raises
        ------
        CameraError
            No camera configured, a camera timeout, or a malformed frame.
        """
        cam = self._camera
        if cam is None:
            raise CameraError("no camera is configured on the Gen3 platform (camera=None)")
        try:
            rgb, depth, K, stamp = cam.read()  # noqa: N806
        except TimeoutError as exc:
            raise CameraError(f"the wrist camera timed out: {exc}") from exc
        rgb = np.asarray(rgb)
        depth = np.asarray(depth)
        shape = (K.height, K.width)
        if rgb.shape != (*shape, 3) or rgb.dtype != np.uint8:
            raise CameraError(f"the camera gave rgb {rgb.dtype} {rgb.shape}, expected uint8 "
                              f"{(*shape, 3)}")
        if depth.shape != shape or depth.dtype != np.float32:
            raise CameraError(f"the camera gave depth {depth.dtype} {depth.shape}, expected "
                              f"float32 {shape} in metres")
        t_read = self._clock()
        stamp = float(stamp)
        if not np.isfinite(stamp):
            raise CameraError(f"the camera gave a non-finite stamp {stamp}")
        if not t_read - HISTORY - FOREIGN_STAMP <= stamp <= t_read + FOREIGN_STAMP:
            stamp = t_read  # another clock: the frame is as recent as the read
        T_ee_cam = np.asarray(cam.T_endeffector_camera, float)  # noqa: N806
        if T_ee_cam.shape != (4, 4) or not np.all(np.isfinite(T_ee_cam)):
            raise PlatformError(f"T_endeffector_camera must be a finite 4x4 pose, got "
                                f"shape {T_ee_cam.shape}")
        q = self._q_at(stamp)
        with self._kin_lock:
            T_world_ee = self._kin.fk(q, "end_effector_link")  # noqa: N806
        frame = RGBDFrame(rgb=rgb, depth=depth, intrinsics=K,
                          T_world_camera=T_world_ee @ T_ee_cam, stamp=stamp)
        self._last_frame = frame
        return frame

    def people(self) -> list[HumanKeypoints]:
        """People in the latest frame (one captured now when the last is older than
        ``people_frame_max_age``); [] without a people source."""
        source = self._people_source
        if source is None:
            return []
        frame = self._last_frame
        if frame is None or self.now() - frame.stamp > self.config.people_frame_max_age:
            frame = self.capture()
        cached = self._people_cache
        if cached is not None and cached[0] is frame:
            return list(cached[1])
        found = list(source.people(frame))
        self._people_cache = (frame, found)
        return list(found)

    # --- life cycle ------------------------------------------------------------------------
    def close(self) -> None:
        """Stop a running motion, unsubscribe, close the sessions and the transports."""
        with self._lock:
            if self._closed:
                return
            moving = self._motion_active()
            self._detach_stream(stop_arm=False)
            link, self._link = self._link, None
            self._closed = True
            if link is not None:
                if moving and not self._lost and link.base is not None:
                    try:
                        link.base.Stop()
                    except Exception:  # noqa: BLE001 - closing anyway
                        pass
                self._close_link(link)
            self._playing = None

    def __enter__(self) -> Gen3Platform:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


__all__ = ["CameraSource", "ConnectionLostError", "Gen3Platform", "PeopleSource"]
