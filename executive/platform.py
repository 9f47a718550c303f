"""The platform seam: everything the tree sees of the world.

A platform owns an arm, a gripper, a wrist camera, a wrist wrench sensor, a people tracker and a
clock. ``PyBulletPlatform`` implements it in simulation; a real-robot platform implements the same
methods. Fault injection wraps this interface, so behaviours never contain platform-specific code.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from executive.monitor import SpeedSeparationMonitor
from motion.retarget import JointRetargeter
from motion.trajectory import JointTrajectory
from perception.types import FloatArray, HumanKeypoints, RGBDFrame


class PlatformError(Exception):
    """The platform cannot do what was asked (hardware fault, bad command)."""


class CameraError(PlatformError):
    """No frame came from the camera (dropped, timed out): the next one may."""


@dataclass(frozen=True)
class Wrench:
    """Force (N) and torque (N m) acting on the gripper from the outside, world frame axes."""

    force: FloatArray
    torque: FloatArray
    stamp: float


@dataclass(frozen=True)
class GripperState:
    width: float  # current opening between the finger pads, m
    closing: bool  # the last command was close
    moving: bool



@dataclass(frozen=True)
class WorldFacts:
    """Ground truth a simulation can report after a session; None where the platform does not
    know (on hardware, every field). World frame, SI units.

    Parameters
    ----------
    person_holds_object
        The person holds the object and the gripper does not.
    object_in_gripper, object_on_table
        Whether the fingers, and the table, touch the object.
    person_state, person_pulled
        The simulated person's state and whether they pulled.
    peak_tool_speed
        The highest tool speed of the session, m/s.
    grip_force_n
        The last pad force commanded, N.
    object_mass_kg
        The object's true mass, kg.
    object_position
        The object's base position, m.
    carry_slip_m
        The largest displacement of the object's centre of mass in the tool frame from the
        end of a lift until a person held it, m; None when it was never lifted.
    carry_lost
        Whether the fingers lost the object between a lift and a person holding it; None
        when it was never lifted.
    T_object_tool_carried
        The tool's pose in the object's base frame as the last carry began (the grasp
        actually executed, after the fingers closed and the lift), (4, 4) rows; None when it
        was never lifted.
    """

    person_holds_object: bool | None = None
    object_in_gripper: bool | None = None
    object_on_table: bool | None = None
    person_state: str | None = None
    person_pulled: bool | None = None
    peak_tool_speed: float | None = None
    grip_force_n: float | None = None
    object_mass_kg: float | None = None
    object_position: tuple[float, float, float] | None = None
    carry_slip_m: float | None = None
    carry_lost: bool | None = None
    T_object_tool_carried: tuple[tuple[float, ...], ...] | None = None

    def to_json(self) -> dict[str, Any]:
        """The fields the platform knows (an empty object on hardware)."""
        out: dict[str, Any] = {}
        for f in fields(self):
            value = getattr(self, f.name)
            if value is not None:
                out[f.name] = list(value) if isinstance(value, tuple) else value
        return out

class Platform(ABC):
    """Abstract robot platform. All poses and clouds are in the world (robot base) frame."""

    monitor: SpeedSeparationMonitor | None = None
    """Fed on every control step with measured speed and distances, where the platform can."""

    # --- clock -------------------------------------------------------------------------------
    @abstractmethod
    def now(self) -> float:
        """Platform time, s (simulation time in pybullet)."""

    @abstractmethod
    def step(self, dt: float) -> None:
        """Advance the platform by ``dt`` seconds (simulation) or wait (hardware)."""

    # --- arm ---------------------------------------------------------------------------------
    @abstractmethod
    def joint_positions(self) -> FloatArray:
        """Measured arm joint angles joint_1..joint_7, rad."""

    @abstractmethod
    def joint_velocities(self) -> FloatArray:
        """Measured arm joint velocities, rad/s."""

    @abstractmethod
    def execute(self, trajectory: JointTrajectory) -> None:
        """Start following ``trajectory`` (non-blocking). Its first point must be the current
        configuration (within 0.05 rad), or PlatformError is raised and nothing moves."""

    @abstractmethod
    def servo(self, retargeter: JointRetargeter) -> None:
        """Stream ``retargeter``: call its `update` once every control cycle and follow the
        state it returns, until the next `execute`, `servo` or `stop`. Its ``dt`` must be
        `control_period`; it must have been reset to `setpoint` (PlatformError otherwise)."""

    @property
    @abstractmethod
    def control_period(self) -> float:
        """Period of the arm's control loop, s (the servo rate)."""

    @abstractmethod
    def setpoint(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        """The joint state being commanded now (position, velocity, acceleration), the start
        of a smooth change of plan."""

    @abstractmethod
    def estop(self) -> None:
        """Emergency stop: stop the arm now and refuse every motion command (PlatformError)
        until `reset_estop`."""

    @abstractmethod
    def reset_estop(self) -> None:
        """Clear an emergency stop; nothing moves until a new command."""

    @property
    @abstractmethod
    def estopped(self) -> bool:
        """True from `estop` until `reset_estop`."""

    @abstractmethod
    def pause(self) -> None:
        """Protective stop: bring the commanded motion smoothly to rest (a speed override
        ramped to zero) and hold; `resume` continues it where it stopped."""

    @abstractmethod
    def resume(self) -> None:
        """End a protective stop."""

    @property
    @abstractmethod
    def paused(self) -> bool:
        """True from `pause` until `resume`."""

    @abstractmethod
    def motion_time(self) -> float:
        """`now` less the time the motion was held by protective stops, s: motion deadlines
        count this, so a stop for a person does not fail the move."""

    @abstractmethod
    def trajectory_done(self) -> bool:
        """True once the last trajectory's final point has been reached (or none was given),
        or a streamed retargeter has finished and the arm is still."""

    @abstractmethod
    def stop(self) -> None:
        """Stop the arm where it is (hold position)."""

    # --- gripper -----------------------------------------------------------------------------
    @abstractmethod
    def gripper_open(self, width: float | None = None) -> None:
        """Open the fingers fully, or to ``width`` between the pads (m): a pre-shape for a
        grasp whose fully open fingers would meet the table."""

    @abstractmethod
    def gripper_close(self, force: float | None = None) -> None:
        """Close the fingers, pressing with ``force`` per pad (N) where the gripper can set
        it; None: the platform's default force."""

    @abstractmethod
    def gripper_state(self) -> GripperState: ...

    # --- sensors -----------------------------------------------------------------------------
    @abstractmethod
    def capture(self) -> RGBDFrame:
        """One registered RGB-D frame from the wrist camera; CameraError when none came."""

    @abstractmethod
    def wrench(self) -> Wrench:
        """External wrench at the wrist (as a real wrist estimate: may be biased)."""

    @abstractmethod
    def people(self) -> list[HumanKeypoints]:
        """Tracked people in view, with their right-arm keypoints."""

    # --- helpers -----------------------------------------------------------------------------
    def arm_still(self, tol: float = 0.01) -> bool:
        """True when every joint moves slower than ``tol`` rad/s."""
        return bool(np.all(np.abs(self.joint_velocities()) < tol))

    def facts(self) -> WorldFacts:
        """Ground truth a simulation can report (who holds the object, ...); none on hardware."""
        return WorldFacts()

    def close(self) -> None:  # noqa: B027 - a no-op default, not abstract: most hold nothing
        """Release the platform's resources; idempotent. The default holds none."""
