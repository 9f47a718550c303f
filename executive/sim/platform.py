"""PyBulletPlatform: the platform seam over a simulated Gen3, table, object and person.

One module over 500 lines: one class implementing the whole `executive.platform.Platform`
seam (motion, gripper, wrench, camera, ground truth), each method a few lines over the
simulated world it owns; the object comes from `executive/sim/object_library.py` (spawned by
`executive/sim/spawning.py`) and the person from `executive/sim/person.py`.
"""

from __future__ import annotations

import contextlib
import functools
import math
import tempfile
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from executive.config import SimConfig
from executive.monitor import SpeedSeparationMonitor
from executive.platform import GripperState, Platform, PlatformError, WorldFacts, Wrench
from executive.sim import quiet_stdout
from executive.sim.bullet import pybullet as p
from executive.sim.object_library import make_object
from executive.sim.person import ObjectProbe, PersonState, SimulatedPerson
from executive.sim.spawning import (
    SpawnedObject,
    base_link_pose,
    human_region_centroid,
    spawn_external,
    spawn_object,
)
from motion.retarget import JointRetargeter
from motion.robot import ARM_JOINTS, FINGER_JOINTS, URDF_PATH, RobotModel
from motion.speed_zone import SpeedZoneOptions
from motion.trajectory import JointTrajectory
from perception.pointcloud import backproject, transform_points
from perception.types import (
    LABEL_HUMAN,
    LABEL_ROBOT,
    CameraIntrinsics,
    FloatArray,
    HumanKeypoints,
    RGBDFrame,
)

TABLE_TOP = 0.0  # world z of the table surface, m (the arm is mounted on it)
PAUSE_RAMP = 0.2  # s for the speed override to go from full speed to a standstill
FINGER_OPEN = 0.0425  # m per finger
MAX_GRIP_FORCE = 235.0  # N per pad: the Robotiq 2F-85's most
FINGER_SPEED = 0.08  # m/s per finger, opening and closing
FINGER_STALL_SPEED = 0.005  # m/s: a closing finger slower than this has met the object
FINGER_START = 0.05  # s: a closing finger counts as stalled only after this long
FINGER_CLOSED = 0.0015  # m per finger: below this the fingers met each other, not an object
# D435i-like colour intrinsics at 640x480
D435I = CameraIntrinsics(fx=615.0, fy=615.0, cx=320.0, cy=240.0, width=640, height=480)
CAMERA_NEAR, CAMERA_FAR = 0.03, 3.0
FRICTION = {"lateralFriction": 1.0, "spinningFriction": 0.005, "rollingFriction": 0.0,
            "frictionAnchor": 1}
# m: the table's rolling resistance once the object has first been lifted off it. Bullet's
# round bodies gain speed as they roll on a level box (docs/calibration.md, ROLLING_FRICTION),
# so an object that fell back onto the table could roll off it at a speed no real one would
# reach; from the first lift, when the settled scene and the closing fingers are behind, the
# table resists rolling (Bullet combines it with the object's lateral friction, 1.0).
ROLLING_AFTER_LIFT = 0.001


T = TypeVar("T")


def _locked(method: Callable[..., T]) -> Callable[..., T]:
    """Serialise a platform method with the others so marked: an e-stop or a command from
    another thread (the operator service) lands between two simulation steps, never inside
    one (stop() clearing the trajectory that step() is sampling crashed the stepping thread)."""
    @functools.wraps(method)
    def wrapper(self: PyBulletPlatform, *args: Any, **kwargs: Any) -> T:
        with self._lock:
            return method(self, *args, **kwargs)

    return wrapper


def _pose_matrix(pos: tuple[float, ...], quat: tuple[float, ...]) -> FloatArray:
    T = np.eye(4)
    T[:3, :3] = np.asarray(p.getMatrixFromQuaternion(quat)).reshape(3, 3)
    T[:3, 3] = pos
    return T


class PyBulletPlatform(Platform):
    """A simulated handover cell.

    Parameters
    ----------
    config : the world's settings (time step, grip force, wrench noise, the person).
    object_name, instance : which object to place on the table: of the library, or of the
        external set ``config.objects_dir`` when one is given.
    seed : draws the object's position and yaw and the sensor noise.
    q_start : initial arm configuration (rad), e.g. the observation pose.
    """

    def __init__(
        self,
        config: SimConfig,
        object_name: str,
        instance: int,
        seed: int,
        q_start: FloatArray,
        workdir: Path | None = None,
        monitor_limits: SpeedZoneOptions | None = None,
    ) -> None:
        self.config = config
        self._lock = threading.RLock()
        self.rng = np.random.default_rng(seed)
        # the wrench noise has its own stream, drawn once per physics step: reading the wrench
        # (a recorder, a monitor, a second leaf) must never change what the simulation does
        self._noise_rng = np.random.default_rng([seed, 0x5EED])
        self._wrench_noise = np.zeros(3)
        # unknown names and malformed sets raise before any simulation starts
        if config.objects_dir is not None:
            from executive.sim.object_sets import load_object_set

            external = load_object_set(config.objects_dir).get(object_name, instance)
        else:
            model = make_object(object_name, instance)
        self._tmp = tempfile.TemporaryDirectory(prefix="handover-sim-")
        self.workdir = workdir or Path(self._tmp.name)
        mode = p.GUI if config.gui else p.DIRECT
        with quiet_stdout():
            self.client = p.connect(mode)
        c = self.client
        p.resetSimulation(physicsClientId=c)
        p.setGravity(0, 0, -9.81, physicsClientId=c)
        p.setTimeStep(config.time_step, physicsClientId=c)
        p.setPhysicsEngineParameter(numSolverIterations=config.solver_iterations,
                                    physicsClientId=c)
        self._t = 0.0
        self._build_table()
        self._load_robot(q_start)
        xy = (0.52 + self.rng.uniform(-0.05, 0.05), self.rng.uniform(-0.10, 0.10))
        yaw = float(self.rng.uniform(-math.pi, math.pi))
        if config.objects_dir is not None:
            self.object: SpawnedObject = spawn_external(c, external, xy, yaw, TABLE_TOP)
        else:
            self.object = spawn_object(c, model, xy, yaw, TABLE_TOP, self.workdir)
        self.object_name = object_name
        self.person = SimulatedPerson(c, config.person, TABLE_TOP)
        self.person.offer(ObjectProbe(self.object.body_id, self._human_point, self._lifted))
        self._bias = np.asarray(config.wrench_bias, dtype=float)
        self._traj: JointTrajectory | None = None
        self._servo: JointRetargeter | None = None
        self._tau = 0.0  # time along the trajectory, s (stands still while paused)
        self._rate = 1.0  # speed override: 1 running, 0 paused
        self._pausing = False
        self._paused_total = 0.0
        self._estopped = False
        self._hold_q = np.asarray(q_start, dtype=float).copy()
        self._last_command = (self._hold_q.copy(), np.zeros(7), np.zeros(7))
        self._gripper_closing = False
        self._grip_force = self.config.grip_force  # N per pad, the last close's
        self._pressing = False  # the fingers are pushed closed with _finger_push, N
        self._finger_push = 0.0
        self._closing_since = 0.0
        self.peak_tool_speed = 0.0
        self.peak_wrench_change = 0.0
        self.monitor: SpeedSeparationMonitor = SpeedSeparationMonitor(
            monitor_limits or SpeedZoneOptions())
        self._kinematics = RobotModel()  # the commanded tool speed, for the monitor
        self._step_hooks: list[Callable[[], None]] = []
        self._pushes: list[tuple[float, FloatArray]] = []  # (until t, force N) on the object
        self._table_resists_rolling = False  # ROLLING_AFTER_LIFT set, from the first lift
        # the object's centre of mass in the tool frame at the end of its lift (None while it
        # is not carried), the largest slip from there, and whether a carry ever lost it
        self._carry_ref: FloatArray | None = None
        self._carry_slip: float | None = None
        self._carry_lost: bool | None = None
        self._carry_grasp: FloatArray | None = None  # T_object_tool at the last carry's start

    # --- world building ------------------------------------------------------------------------
    def _build_table(self) -> None:
        c = self.client
        half = [0.55, 0.7, 0.02]
        centre = [0.35, 0.0, TABLE_TOP - half[2]]
        col = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=c)
        vis = p.createVisualShape(p.GEOM_BOX, halfExtents=half, rgbaColor=[0.55, 0.42, 0.3, 1],
                                  physicsClientId=c)
        self.table = p.createMultiBody(0, col, vis, basePosition=centre, physicsClientId=c)
        p.changeDynamics(self.table, -1, **FRICTION, physicsClientId=c)
        floor = p.createCollisionShape(p.GEOM_PLANE, physicsClientId=c)
        self.floor = p.createMultiBody(0, floor, basePosition=[0, 0, TABLE_TOP - 0.75],
                                       physicsClientId=c)

    def _load_robot(self, q_start: FloatArray) -> None:
        c = self.client
        self.robot = p.loadURDF(str(URDF_PATH), [0, 0, TABLE_TOP], useFixedBase=True,
                                flags=p.URDF_USE_INERTIA_FROM_FILE, physicsClientId=c)
        joints: dict[str, int] = {}
        links: dict[str, int] = {}
        for j in range(p.getNumJoints(self.robot, physicsClientId=c)):
            info = p.getJointInfo(self.robot, j, physicsClientId=c)
            joints[info[1].decode()] = j
            links[info[12].decode()] = j
        self._arm = [joints[n] for n in ARM_JOINTS]
        self._link_names = {j: name for name, j in links.items()}
        self._fingers = [joints[n] for n in FINGER_JOINTS]
        self._finger_links = set(self._fingers)
        self._mount = joints["gripper_mount"]
        self._camera_link = links["camera_color_frame"]
        self._tool_link = links["tool_frame"]
        self._arm_effort = [p.getJointInfo(self.robot, j, physicsClientId=c)[10]
                            for j in self._arm]
        for j, q in zip(self._arm, q_start, strict=True):
            p.resetJointState(self.robot, j, float(q), physicsClientId=c)
        for j in self._fingers:
            p.resetJointState(self.robot, j, FINGER_OPEN, physicsClientId=c)
            p.changeDynamics(self.robot, j, **FRICTION, physicsClientId=c)
        # one actuated finger and a mirrored follower: two force-limited fingers drift otherwise
        gear = p.createConstraint(self.robot, self._fingers[0], self.robot, self._fingers[1],
                                  p.JOINT_GEAR, [1, 0, 0], [0, 0, 0], [0, 0, 0],
                                  physicsClientId=c)
        # pressing with a set force, the follower holds against the whole pad force
        gear_force = 200.0 if self.config.finger_control == "position" else 2.0 * MAX_GRIP_FORCE
        p.changeConstraint(gear, gearRatio=-1, maxForce=gear_force, erp=0.2,
                           physicsClientId=c)
        p.setJointMotorControl2(self.robot, self._fingers[1], p.VELOCITY_CONTROL, force=0,
                                physicsClientId=c)
        p.enableJointForceTorqueSensor(self.robot, self._mount, True, physicsClientId=c)
        self._open_fingers()
        self._command_arm(np.asarray(q_start, float), np.zeros(7))

    # --- ground truth probes for the simulated person --------------------------------------------
    def _human_point(self) -> FloatArray:
        return human_region_centroid(self.client, self.object)

    def _lifted(self) -> bool:
        """Off the table: no contact with it and the lowest point clear by 1 cm."""
        low = self.object_bounds()[0][2]
        return bool(low > TABLE_TOP + 0.01 and not self.object_on_table())

    # --- clock ---------------------------------------------------------------------------------
    def now(self) -> float:
        return self._t

    @_locked
    def step(self, dt: float) -> None:
        if dt <= 0:
            raise PlatformError(f"step must be positive, got {dt} s")
        n = max(1, int(round(dt / self.config.time_step)))
        for _ in range(n):
            self._control()
            self._press_fingers()
            self.person.update(self._t, self.config.time_step)
            self._apply_pushes()
            p.stepSimulation(physicsClientId=self.client)
            self._t += self.config.time_step
            self._wrench_noise = self._noise_rng.normal(0.0, self.config.wrench_noise, 3)
            fingers = self.finger_contacts()  # read once: the monitor and the carry share it
            self._measure(fingers)
            lifted: bool | None = None  # asked only while it matters, at most once a step
            if not self._table_resists_rolling:
                lifted = self._lifted()
                if lifted:
                    p.changeDynamics(self.table, -1, rollingFriction=ROLLING_AFTER_LIFT,
                                     physicsClientId=self.client)
                    self._table_resists_rolling = True
            self._track_carry(fingers, lifted)
            for hook in self._step_hooks:
                hook()

    def _object_in_tool(self) -> FloatArray:
        """T_tool_object: the object's base frame (its base link's centre of mass) in the
        tool frame, (4, 4)."""
        tool = p.getLinkState(self.robot, self._tool_link, physicsClientId=self.client)
        return np.linalg.inv(_pose_matrix(tool[4], tool[5])) @ self.object_pose()

    def _track_carry(self, fingers: int, lifted: bool | None) -> None:
        """Ground truth for a carry's stability (read only: nothing in the world changes):
        from the end of a lift (both fingers on the object, off the table) until a person
        holds it, how far its centre of mass moves in the tool frame, and whether the
        fingers lose it. ``fingers`` touch the object now; ``lifted`` is `_lifted` when this
        step already asked it."""
        if self._carry_ref is None:
            if (not self.person.holds() and fingers == len(self._finger_links)
                    and (self._lifted() if lifted is None else lifted)):
                T_tool_object = self._object_in_tool()
                self._carry_ref = T_tool_object[:3, 3]
                self._carry_grasp = np.asarray(np.linalg.inv(T_tool_object), dtype=np.float64)
                self._carry_slip = self._carry_slip or 0.0
                self._carry_lost = bool(self._carry_lost)
            return
        if self.person.holds():
            self._carry_ref = None  # handed over: the carry is done
            return
        if fingers == 0:
            self._carry_ref, self._carry_lost = None, True
            return
        slip = float(np.linalg.norm(self._object_in_tool()[:3, 3] - self._carry_ref))
        self._carry_slip = max(self._carry_slip or 0.0, slip)

    def add_step_hook(self, hook: Callable[[], None]) -> None:
        """Call ``hook()`` after every control step (monitors that watch each step)."""
        self._step_hooks.append(hook)

    # --- the world disturbed (fault injection) ---------------------------------------------
    def set_object_friction(self, lateral: float) -> None:
        """Set the object's lateral friction coefficient (a slippery object slips out)."""
        if not (math.isfinite(lateral) and lateral >= 0.0):
            raise PlatformError(f"friction must be finite and >= 0, got {lateral}")
        for li in (-1, *range(p.getNumJoints(self.object.body_id, physicsClientId=self.client))):
            p.changeDynamics(self.object.body_id, li, lateralFriction=lateral,
                             physicsClientId=self.client)

    def object_mass(self) -> float:
        """The object's true mass, kg (the sum over its links)."""
        body = self.object.body_id
        links = (-1, *range(p.getNumJoints(body, physicsClientId=self.client)))
        return float(sum(p.getDynamicsInfo(body, li, physicsClientId=self.client)[0]
                         for li in links))

    def object_friction(self) -> float:
        """The object's lateral friction coefficient (of its base link)."""
        return float(p.getDynamicsInfo(self.object.body_id, -1, physicsClientId=self.client)[1])

    def push_object(self, force: FloatArray, duration: float) -> None:
        """Push the object with ``force`` (N, world frame) at the top of its bounding box for
        ``duration`` s, as a person's elbow knocking it over would."""
        f = np.asarray(force, dtype=float).reshape(3)
        if not (np.all(np.isfinite(f)) and duration > 0.0):
            raise PlatformError(f"a push needs a finite force and duration > 0, got {f}, "
                                f"{duration}")
        self._pushes.append((self._t + duration, f))

    def object_pose(self) -> FloatArray:
        """T_world_object: the object's base frame in the world, (4, 4)."""
        return _pose_matrix(*p.getBasePositionAndOrientation(self.object.body_id,
                                                             physicsClientId=self.client))

    def object_bounds(self) -> tuple[FloatArray, FloatArray]:
        """World-frame axis-aligned bounds (low, high corners, m) of the whole object."""
        body = self.object.body_id
        boxes = [p.getAABB(body, li, physicsClientId=self.client) for li in self.object.link_labels]
        lo = np.min([np.asarray(b[0]) for b in boxes], axis=0)
        hi = np.max([np.asarray(b[1]) for b in boxes], axis=0)
        return lo, hi

    def _apply_pushes(self) -> None:
        if not self._pushes:
            return
        self._pushes = [(until, f) for until, f in self._pushes if self._t < until]
        body = self.object.body_id
        lo, hi = self.object_bounds()
        top = np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, hi[2]])
        for _, f in self._pushes:
            p.applyExternalForce(body, -1, f.tolist(), top.tolist(), p.WORLD_FRAME,
                                 physicsClientId=self.client)

    def _measure(self, fingers: int) -> None:
        """Ground truth for the speed and separation monitor, every control step; ``fingers``
        touch the object now."""
        c = self.client
        ls = p.getLinkState(self.robot, self._tool_link, computeLinkVelocity=1,
                            physicsClientId=c)
        speed = float(np.linalg.norm(ls[6]))
        self.peak_tool_speed = max(self.peak_tool_speed, speed)
        reach = self.monitor.limits.radius + 0.1
        # the object counts as part of the arm while the fingers touch it and the person does
        # not hold it: not while it stands on the table before the pick, nor once it fell
        carried = not self.person.holds() and fingers > 0
        bodies = [self.robot, self.object.body_id] if carried else [self.robot]
        d_any = d_body = np.inf
        for name, part in self.person.parts.items():
            for b in bodies:
                pts = p.getClosestPoints(b, part, reach, physicsClientId=c)
                if not pts:
                    continue
                d = min(pt[8] for pt in pts)
                d_any = min(d_any, d)
                if name not in ("hand", "forearm"):
                    d_body = min(d_body, d)
        q_cmd, qd_cmd, _ = self._last_command
        moving = self._traj is not None or self._servo is not None
        commanded = float(np.linalg.norm(self._kinematics.frame_jacobian(q_cmd)[:3] @ qd_cmd)) \
            if moving else 0.0
        self.monitor.observe(self._t, self.joint_positions(), speed, d_any, d_body, commanded)
        for pt in p.getContactPoints(self.robot, self.table, physicsClientId=c):
            if pt[3] not in self._finger_links:
                self.monitor.contact(self._t, f"arm link {self._link_names[pt[3]]} "
                                              f"touched the table")
        if self.person.parts:
            for b, what in ((self.robot, "the arm"), (self.object.body_id, "the object")):
                if b == self.object.body_id and self.person.holds():
                    continue
                if p.getContactPoints(b, self.person.torso, physicsClientId=c):
                    self.monitor.contact(self._t, f"{what} touched the person's torso")

    def _control(self) -> None:
        dt = self.config.time_step
        # the speed override ramps down to a standstill on a protective stop and back up
        step = dt / PAUSE_RAMP
        self._rate = max(0.0, self._rate - step) if self._pausing else min(1.0, self._rate + step)
        self._paused_total += (1.0 - self._rate) * dt
        if self._servo is not None:
            if self._pausing:  # hold where the stream is; it restarts from rest on resume
                q = self._last_command[0]
                self._last_command = (q, np.zeros(7), np.zeros(7))
            else:
                st = self._servo.update()
                self._last_command = (st.position, st.velocity, st.acceleration)
                if st.finished:
                    self._hold_q = st.position
        elif self._traj is not None:
            q, qd, qdd = self._traj.sample_state(self._tau)
            qd, qdd = qd * self._rate, qdd * self._rate ** 2
            if self._tau >= self._traj.duration:
                self._hold_q = q
                qd, qdd = np.zeros(7), np.zeros(7)
            self._last_command = (q, qd, qdd)
            self._tau += self._rate * dt
        else:
            return
        self._command_arm(self._last_command[0], self._last_command[1])

    # --- emergency stop ----------------------------------------------------------------------
    @_locked
    def estop(self) -> None:
        self._estopped = True
        self.stop()

    @_locked
    def reset_estop(self) -> None:
        self._estopped = False

    @property
    def estopped(self) -> bool:
        return self._estopped

    def _refuse_if_estopped(self, what: str) -> None:
        if self._estopped:
            raise PlatformError(f"emergency stop engaged: {what} refused until it is reset")

    # --- protective stop ---------------------------------------------------------------------
    @_locked
    def pause(self) -> None:
        self._pausing = True

    @_locked
    def resume(self) -> None:
        if self._pausing and self._servo is not None:
            self._servo.reset(self._last_command[0])
        self._pausing = False

    @property
    def paused(self) -> bool:
        return self._pausing

    def motion_time(self) -> float:
        return self._t - self._paused_total

    def _command_arm(self, q: FloatArray, qd: FloatArray) -> None:
        p.setJointMotorControlArray(self.robot, self._arm, p.POSITION_CONTROL,
                                    targetPositions=q.tolist(), targetVelocities=qd.tolist(),
                                    forces=self._arm_effort, positionGains=[0.5] * 7,
                                    velocityGains=[1.0] * 7, physicsClientId=self.client)

    # --- arm -------------------------------------------------------------------------------------
    def joint_positions(self) -> FloatArray:
        st = p.getJointStates(self.robot, self._arm, physicsClientId=self.client)
        return np.array([s[0] for s in st])

    def joint_velocities(self) -> FloatArray:
        st = p.getJointStates(self.robot, self._arm, physicsClientId=self.client)
        return np.array([s[1] for s in st])

    @_locked
    def execute(self, trajectory: JointTrajectory) -> None:
        self._refuse_if_estopped("a trajectory")
        q0 = trajectory.positions[0]
        err = np.abs(q0 - self.joint_positions())
        if not np.all(np.isfinite(trajectory.positions)):
            raise PlatformError("trajectory holds NaN or infinite positions")
        if err.max() > 0.05:
            worst = int(err.argmax()) + 1
            raise PlatformError(
                f"trajectory starts {err.max():.3f} rad from the arm (joint_{worst})")
        self._traj = trajectory
        self._servo = None
        self._tau = 0.0

    @property
    def control_period(self) -> float:
        return self.config.time_step

    @_locked
    def servo(self, retargeter: JointRetargeter) -> None:
        self._refuse_if_estopped("streaming")
        if abs(retargeter.dt - self.control_period) > 1e-12:
            raise PlatformError(f"the retargeter runs at dt = {retargeter.dt} s, the control "
                                f"loop at {self.control_period} s")
        err = np.abs(retargeter.state.position - self.joint_positions())
        if err.max() > 0.05:
            raise PlatformError(f"the retargeter starts {err.max():.3f} rad from the arm")
        self._servo = retargeter
        self._traj = None

    def setpoint(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        # the state last sent to the arm: a retargeter reset to it continues one cycle on
        if self._traj is None and self._servo is None:
            return self._hold_q.copy(), np.zeros(7), np.zeros(7)
        q, qd, qdd = self._last_command
        return q.copy(), qd.copy(), qdd.copy()

    def trajectory_done(self) -> bool:
        if self._servo is not None:
            return bool(self._servo.state.finished and self.arm_still(0.05))
        if self._traj is None:
            return True
        if self._tau < self._traj.duration:
            return False
        err = np.abs(self._traj.positions[-1] - self.joint_positions())
        return bool(err.max() < 0.02 and self.arm_still(0.05))

    @_locked
    def stop(self) -> None:
        self._hold_q = self.joint_positions()
        self._traj = None
        self._servo = None
        self._command_arm(self._hold_q, np.zeros(7))

    # --- gripper -------------------------------------------------------------------------------
    def _open_fingers(self, per_finger: float = FINGER_OPEN) -> None:
        self._pressing = False
        self._finger_push = 0.0
        p.setJointMotorControl2(self.robot, self._fingers[0], p.POSITION_CONTROL,
                                targetPosition=per_finger, force=self.config.grip_force,
                                maxVelocity=FINGER_SPEED, physicsClientId=self.client)

    def _close_fingers(self, pad_force: float) -> None:
        if self.config.finger_control == "position":
            # a position motor's force limit: the pads settle at 10-30 N whatever it is
            # (docs/calibration.md, "The simulated gripper's force")
            p.setJointMotorControl2(self.robot, self._fingers[0], p.POSITION_CONTROL,
                                    targetPosition=0.0, force=pad_force,
                                    maxVelocity=FINGER_SPEED, physicsClientId=self.client)
            return
        # The 2F-85 closes at a set speed, then presses with a set force. A stalled pybullet
        # motor does not push with its force limit (velocity or position control settle at
        # whatever the contact solver leaves: 10-30 N pads whatever the limit), so the
        # fingers close under a velocity motor and, once they stall on the object, are
        # pushed with an explicit joint force every physics step. The mirrored finger takes
        # half of it through the gear: the actuated finger is pushed with twice the pad force.
        self._pressing = False
        self._finger_push = 2.0 * pad_force
        self._closing_since = self._t
        p.setJointMotorControl2(self.robot, self._fingers[0], p.VELOCITY_CONTROL,
                                targetVelocity=-FINGER_SPEED, force=self._finger_push,
                                physicsClientId=self.client)

    def _press_fingers(self) -> None:
        if self._finger_push <= 0.0:
            return
        if not self._pressing:
            q, qd = p.getJointState(self.robot, self._fingers[0],
                                    physicsClientId=self.client)[:2]
            if self._t - self._closing_since < FINGER_START or abs(qd) > FINGER_STALL_SPEED \
                    or q < FINGER_CLOSED:
                return  # still closing (or closed on nothing): the motor closes them
            self._pressing = True
            p.setJointMotorControl2(self.robot, self._fingers[0], p.VELOCITY_CONTROL,
                                    force=0.0, physicsClientId=self.client)
        # a joint force lasts one physics step
        p.setJointMotorControl2(self.robot, self._fingers[0], p.TORQUE_CONTROL,
                                force=-self._finger_push, physicsClientId=self.client)

    @_locked
    def gripper_open(self, width: float | None = None) -> None:
        self._refuse_if_estopped("opening the gripper")
        self._gripper_closing = False
        if width is not None and not (math.isfinite(width) and 0.0 < width):
            raise PlatformError(f"gripper opening must be a positive width in m, got {width}")
        self._open_fingers(FINGER_OPEN if width is None else min(FINGER_OPEN, 0.5 * width))

    @_locked
    def gripper_close(self, force: float | None = None) -> None:
        if force is not None and not (math.isfinite(force) and 0.0 < force <= MAX_GRIP_FORCE):
            raise PlatformError(f"grip force must be in (0, {MAX_GRIP_FORCE:.0f}] N, got "
                                f"{force}")
        self._gripper_closing = True
        self._grip_force = self.config.grip_force if force is None else float(force)
        self._close_fingers(self._grip_force)

    def gripper_state(self) -> GripperState:
        st = p.getJointStates(self.robot, self._fingers, physicsClientId=self.client)
        width = float(sum(s[0] for s in st))
        moving = any(abs(s[1]) > 2e-3 for s in st)
        return GripperState(width=width, closing=self._gripper_closing, moving=moving)

    # --- sensors -------------------------------------------------------------------------------
    def camera_pose(self) -> FloatArray:
        ls = p.getLinkState(self.robot, self._camera_link, computeForwardKinematics=1,
                            physicsClientId=self.client)
        return _pose_matrix(ls[4], ls[5])

    def capture(self) -> RGBDFrame:
        return self.render(self.camera_pose())

    def render(self, T: FloatArray, K: CameraIntrinsics = D435I) -> RGBDFrame:
        """A frame (with segmentation and part labels) from a camera at ``T`` = T_world_camera
        (optical frame: z forward, y down) with intrinsics ``K``: the wrist camera's, or any
        viewpoint ground truth needs."""
        eye = T[:3, 3]
        view = p.computeViewMatrix(eye.tolist(), (eye + T[:3, 2]).tolist(), (-T[:3, 1]).tolist(),
                                   physicsClientId=self.client)
        fov = math.degrees(2 * math.atan(K.height / (2 * K.fy)))
        proj = p.computeProjectionMatrixFOV(fov, K.width / K.height, CAMERA_NEAR, CAMERA_FAR,
                                            physicsClientId=self.client)
        _, _, rgba, zbuf, seg = p.getCameraImage(
            K.width, K.height, view, proj, renderer=p.ER_TINY_RENDERER,
            flags=p.ER_SEGMENTATION_MASK_OBJECT_AND_LINKINDEX, physicsClientId=self.client)
        rgb = np.asarray(rgba, dtype=np.uint8).reshape(K.height, K.width, 4)[:, :, :3].copy()
        zb = np.asarray(zbuf, dtype=np.float64).reshape(K.height, K.width)
        depth = (CAMERA_FAR * CAMERA_NEAR
                 / (CAMERA_FAR - (CAMERA_FAR - CAMERA_NEAR) * zb)).astype(np.float32)
        depth[zb >= 1.0] = 0.0
        seg = np.asarray(seg, dtype=np.int64).reshape(K.height, K.width)
        body = np.where(seg >= 0, seg & ((1 << 24) - 1), -1).astype(np.int32)
        link = np.where(seg >= 0, (seg >> 24) - 1, -2)
        labels = np.zeros((K.height, K.width), dtype=np.uint8)
        on_obj = body == self.object.body_id
        for li, lab in self.object.link_labels.items():
            sel = on_obj & (link == li)
            labels[sel] = LABEL_HUMAN if lab == "human" else LABEL_ROBOT
        if self.object.human_box is not None:
            self._label_box(labels, on_obj & (depth > 0.0), depth, T, K)
        names = {self.object.body_id: self.object_name, self.table: "table"}
        return RGBDFrame(rgb=rgb, depth=depth, intrinsics=K, T_world_camera=T, stamp=self._t,
                         segmentation=body, instance_names=names, part_labels=labels)

    def _label_box(self, labels: np.ndarray, pixels: np.ndarray, depth: np.ndarray,
                   T_world_camera: FloatArray, K: CameraIntrinsics) -> None:
        """Label the object's pixels whose surface point lies in the human box."""
        assert self.object.human_box is not None
        pts_camera, pix = backproject(depth, K.K, pixels)
        T_base_camera = np.linalg.inv(base_link_pose(self.client, self.object)) @ T_world_camera
        inside = self.object.human_box.contains(transform_points(T_base_camera, pts_camera))
        labels[pix[:, 0], pix[:, 1]] = np.where(inside, LABEL_HUMAN, LABEL_ROBOT)

    def wrench(self) -> Wrench:
        js = p.getJointState(self.robot, self._mount, physicsClientId=self.client)
        f_child = -np.asarray(js[2][:3])
        m_child = -np.asarray(js[2][3:])
        ls = p.getLinkState(self.robot, self._mount, computeForwardKinematics=1,
                            physicsClientId=self.client)
        R = np.asarray(p.getMatrixFromQuaternion(ls[5])).reshape(3, 3)
        return Wrench(force=R @ f_child + self._bias + self._wrench_noise, torque=R @ m_child,
                      stamp=self._t)

    def people(self) -> list[HumanKeypoints]:
        if not self.person.present:
            return []
        return [self.person.keypoints(self._t)]

    # --- ground truth ----------------------------------------------------------------------------
    def object_in_gripper(self) -> bool:
        return self.finger_contacts() == len(self._finger_links)

    def finger_contacts(self) -> int:
        """How many finger links touch the object."""
        touching = {c[3] for c in p.getContactPoints(self.robot, self.object.body_id,
                                                    physicsClientId=self.client)}
        return len(self._finger_links & touching)

    def object_on_table(self) -> bool:
        return bool(p.getContactPoints(self.table, self.object.body_id,
                                       physicsClientId=self.client))

    def robot_touches_object(self) -> bool:
        """Whether any link of the arm or the gripper touches the object."""
        return bool(p.getContactPoints(self.robot, self.object.body_id,
                                       physicsClientId=self.client))

    def facts(self) -> WorldFacts:
        holds = self.person.holds()
        in_gripper = self.object_in_gripper()
        x, y, z = p.getBasePositionAndOrientation(self.object.body_id,
                                                  physicsClientId=self.client)[0]
        return WorldFacts(
            person_holds_object=bool(holds and not in_gripper),
            object_in_gripper=in_gripper,
            object_on_table=self.object_on_table(),
            person_state=self.person.state.value,
            person_pulled=self.person.pulled,
            peak_tool_speed=self.peak_tool_speed,
            grip_force_n=self._grip_force,
            object_mass_kg=self.object_mass(),
            object_position=(float(x), float(y), float(z)),
            carry_slip_m=self._carry_slip,
            carry_lost=self._carry_lost,
            T_object_tool_carried=None if self._carry_grasp is None else tuple(
                tuple(float(v) for v in row) for row in self._carry_grasp),
        )

    @_locked
    def close(self) -> None:
        with contextlib.suppress(Exception):
            p.disconnect(self.client)
        self._tmp.cleanup()

    def __enter__(self) -> PyBulletPlatform:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


__all__ = ["PyBulletPlatform", "TABLE_TOP", "D435I", "PersonState"]
