"""Kinematic model of the Kinova Gen3 (7-DoF, vision bracelet) with a parallel gripper.

The public joint vector is always the seven arm angles in radians, ordered ``joint_1`` ..
``joint_7``. Pinocchio represents the continuous joints (1, 3, 5, 7) as unit complex numbers
``(cos q, sin q)``; `RobotModel.to_pin` / `RobotModel.from_pin` convert between the two.
The finger joints are locked (fully closed) in the kinematic model: they move no arm frame.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin

URDF_PATH: Path = Path(__file__).resolve().parent / "assets" / "gen3_gripper.urdf"
"""The robot description shared by Pinocchio and pybullet."""

ARM_JOINTS: tuple[str, ...] = (
    "joint_1",
    "joint_2",
    "joint_3",
    "joint_4",
    "joint_5",
    "joint_6",
    "joint_7",
)
FINGER_JOINTS: tuple[str, ...] = ("finger_left_joint", "finger_right_joint")
FINGER_STROKE: float = 0.0425
"""Travel of each finger [m]; the pads are ``2 * q`` apart."""

FRAMES: tuple[str, ...] = (
    "base_link",
    "end_effector_link",
    "tool_frame",
    "camera_color_frame",
    "gripper_base_link",
)
"""Frames callers are expected to use (every URDF link is available)."""

# Kinova's MoveIt defaults (arms/gen3/7dof/config/joint_limits.yaml).
_V_MAX = np.full(7, 0.8727)
# The yaml allows 10 rad/s^2 on the wrist; 2.0 keeps the wrist from snapping around while the
# shoulder joints are still ramping at 1.0, which gives visibly smoother motion for a person
# waiting to take an object.
_A_MAX = np.array([1.0, 1.0, 1.0, 1.0, 2.0, 2.0, 2.0])

# Kinova's "home" posture: elbow bent, wrist pointing down and away from singularities.
_HOME = np.array([0.0, 0.26, 3.14, -2.27, 0.0, 0.96, 1.57])

# camera_color_frame at (0.45, 0, 0.48) m, optical axis through (0.55, 0, 0) (12 deg forward of
# straight down), image x along -y of base_link. Computed once with solve_ik from _HOME and
# checked by tests/test_robot_model.py.
_OBSERVE = np.array(
    [0.00276084, 0.13194007, -3.14047840, -1.67145790, -0.00102881, -1.13280101, 1.57498675]
)


def wrap_angle(a: np.ndarray | float) -> np.ndarray:
    """Wrap angles to the half-open interval (-pi, pi] [rad]."""
    a = np.asarray(a, dtype=float)
    return a - 2.0 * np.pi * np.ceil((a - np.pi) / (2.0 * np.pi))


class RobotModel:
    """Pinocchio model of the arm, with the fingers locked.

    Parameters
    ----------
    urdf_path
        Robot description; defaults to `URDF_PATH`.

    Attributes
    ----------
    n : int
        Number of arm joints (7).
    q_lower, q_upper : np.ndarray, shape (7,)
        Position limits [rad]; -inf / +inf for continuous joints.
    continuous : np.ndarray of bool, shape (7,)
        True for the continuous joints (1, 3, 5, 7).
    v_max : np.ndarray, shape (7,)
        Velocity limits used for planning [rad/s].
    a_max : np.ndarray, shape (7,)
        Acceleration limits used for planning [rad/s^2].
    effort : np.ndarray, shape (7,)
        Torque limits [N m].
    home, observe : np.ndarray, shape (7,)
        Named configurations [rad].

    Notes
    -----
    One `pin.Data` is shared by all calls: an instance is not thread-safe.
    """

    n: int = 7

    def __init__(self, urdf_path: str | Path | None = None) -> None:
        path = Path(urdf_path) if urdf_path is not None else URDF_PATH
        full = pin.buildModelFromUrdf(str(path))
        lock = [full.getJointId(name) for name in FINGER_JOINTS]
        self.pin_model: pin.Model = pin.buildReducedModel(full, lock, pin.neutral(full))
        self.pin_data: pin.Data = self.pin_model.createData()
        model = self.pin_model

        names = [model.names[j] for j in range(1, model.njoints)]
        if tuple(names) != ARM_JOINTS:
            raise ValueError(f"{path}: expected arm joints {ARM_JOINTS}, found {tuple(names)}")

        idx_q = np.array([model.joints[j].idx_q for j in range(1, model.njoints)])
        nqs = np.array([model.joints[j].nq for j in range(1, model.njoints)])
        self.continuous: np.ndarray = nqs == 2
        self._cont = np.flatnonzero(self.continuous)
        self._rev = np.flatnonzero(~self.continuous)
        self._cos_idx = idx_q[self._cont]
        self._sin_idx = idx_q[self._cont] + 1
        self._rev_idx = idx_q[self._rev]

        self.q_lower: np.ndarray = np.full(7, -np.inf)
        self.q_upper: np.ndarray = np.full(7, np.inf)
        self.q_lower[self._rev] = model.lowerPositionLimit[self._rev_idx]
        self.q_upper[self._rev] = model.upperPositionLimit[self._rev_idx]
        # Same bounds in Pinocchio's configuration layout, for clamping inside solvers.
        self.pin_lower: np.ndarray = np.full(model.nq, -np.inf)
        self.pin_upper: np.ndarray = np.full(model.nq, np.inf)
        self.pin_lower[self._rev_idx] = self.q_lower[self._rev]
        self.pin_upper[self._rev_idx] = self.q_upper[self._rev]

        self.v_max: np.ndarray = _V_MAX.copy()
        self.a_max: np.ndarray = _A_MAX.copy()
        self.effort: np.ndarray = np.array(model.effortLimit, dtype=float).copy()
        self.home: np.ndarray = _HOME.copy()
        self.observe: np.ndarray = _OBSERVE.copy()
        self._frame_ids: dict[str, int] = {}
        self._reach = self._wrist_reach()

    # ------------------------------------------------------------------ conversions
    def to_pin(self, q: np.ndarray) -> np.ndarray:
        """Convert 7 joint angles [rad] to Pinocchio's configuration vector (nq = 11)."""
        q = self._check_q(q)
        qp = np.empty(self.pin_model.nq)
        qc = q[self._cont]
        qp[self._cos_idx] = np.cos(qc)
        qp[self._sin_idx] = np.sin(qc)
        qp[self._rev_idx] = q[self._rev]
        return qp

    def from_pin(self, qp: np.ndarray) -> np.ndarray:
        """Convert a Pinocchio configuration to 7 joint angles [rad], continuous in (-pi, pi]."""
        qp = np.asarray(qp, dtype=float)
        if qp.shape != (self.pin_model.nq,):
            raise ValueError(f"expected a Pinocchio configuration of shape "
                             f"({self.pin_model.nq},), got {qp.shape}")
        q = np.empty(7)
        q[self._cont] = wrap_angle(np.arctan2(qp[self._sin_idx], qp[self._cos_idx]))
        q[self._rev] = qp[self._rev_idx]
        return q

    def frame_id(self, frame: str) -> int:
        """Pinocchio frame index of ``frame``; raises ValueError for an unknown name."""
        fid = self._frame_ids.get(frame)
        if fid is None:
            if not self.pin_model.existFrame(frame):
                raise ValueError(f"unknown frame {frame!r}; known frames include {FRAMES}")
            fid = self.pin_model.getFrameId(frame)
            self._frame_ids[frame] = fid
        return fid

    # ------------------------------------------------------------------ reach
    def _wrist_reach(self) -> tuple[np.ndarray, np.ndarray, float]:
        """The wrist centre in the tool frame, the shoulder in base_link, and how far apart
        they can ever be, m (with the slack their small offsets from the axes they turn about
        allow)."""
        model = self.pin_model
        q = self.observe
        T_tool = self.fk(q, "tool_frame")
        wrist = np.linalg.inv(T_tool) @ np.r_[self.fk(q, "joint_6")[:3, 3], 1.0]
        shoulder = self.fk(q, "joint_2")[:3, 3]
        # the chain from the shoulder (joint 2) to the wrist (joint 6) stretched straight: the
        # sum of its joint-to-joint offsets bounds every configuration's distance
        stretched = sum(float(np.linalg.norm(model.jointPlacements[j].translation))
                        for j in range(model.getJointId("joint_3"),
                                       model.getJointId("joint_6") + 1))
        # joint 7 turns the wrist centre about the tool axis, joint 1 the shoulder about the
        # base's: both circles' diameters count, and a millimetre
        slack = 2.0 * float(np.hypot(*wrist[:2])) + 2.0 * float(np.hypot(*shoulder[:2])) + 1e-3
        return wrist[:3].copy(), shoulder.copy(), stretched + slack

    def may_reach(self, T_base_tool: np.ndarray) -> bool:
        """A necessary condition for an IK solution of the tool at ``T_base_tool`` (4, 4): the
        wrist centre it implies lies within the arm's stretched length of the shoulder.
        False means no configuration reaches it; True promises nothing."""
        T = np.asarray(T_base_tool, dtype=float)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise ValueError(f"expected a finite (4, 4) pose, got shape {T.shape}")
        wrist_in_tool, shoulder, reach = self._reach
        wrist = T[:3, :3] @ wrist_in_tool + T[:3, 3]
        return bool(np.linalg.norm(wrist - shoulder) <= reach)

    # ------------------------------------------------------------------ kinematics
    def fk(self, q: np.ndarray, frame: str = "tool_frame") -> np.ndarray:
        """Pose of ``frame`` in base_link, T_base_frame, shape (4, 4), metres."""
        fid = self.frame_id(frame)
        pin.forwardKinematics(self.pin_model, self.pin_data, self.to_pin(q))
        return pin.updateFramePlacement(self.pin_model, self.pin_data, fid).homogeneous.copy()

    def frame_jacobian(self, q: np.ndarray, frame: str = "tool_frame") -> np.ndarray:
        """Jacobian of ``frame``, shape (6, 7), rows (v [m/s], w [rad/s]) in world axes.

        LOCAL_WORLD_ALIGNED: the linear part is the velocity of the frame origin, both parts
        expressed in base_link axes; columns are d/dq of the 7 joint angles.
        """
        fid = self.frame_id(frame)
        return pin.computeFrameJacobian(
            self.pin_model, self.pin_data, self.to_pin(q), fid, pin.LOCAL_WORLD_ALIGNED
        ).copy()

    # ------------------------------------------------------------------ limits
    def within_limits(self, q: np.ndarray, tol: float = 0.0) -> bool:
        """True when ``q`` is finite and every limited joint is within its range (+- tol rad)."""
        q = np.asarray(q, dtype=float)
        if q.shape != (7,) or not np.all(np.isfinite(q)):
            return False
        return bool(np.all(q >= self.q_lower - tol) and np.all(q <= self.q_upper + tol))

    def wrap(self, q: np.ndarray) -> np.ndarray:
        """Copy of ``q`` with the continuous joints wrapped to (-pi, pi]."""
        q = self._check_q(q).copy()
        q[self._cont] = wrap_angle(q[self._cont])
        return q

    def random_configuration(self, rng: np.random.Generator, margin: float = 0.0) -> np.ndarray:
        """Uniform random configuration: continuous joints in (-pi, pi], others within limits.

        ``margin`` [rad] keeps the limited joints that far inside their range.
        """
        lo = np.where(self.continuous, -np.pi, self.q_lower + margin)
        hi = np.where(self.continuous, np.pi, self.q_upper - margin)
        return rng.uniform(lo, hi)

    @staticmethod
    def _check_q(q: np.ndarray) -> np.ndarray:
        q = np.asarray(q, dtype=float)
        if q.shape != (7,):
            raise ValueError(f"expected 7 joint angles, got shape {q.shape}")
        return q
