"""The retreat's contact watch in the Retreat leaf: a kinematic stand-in platform follows the
planned moves exactly, and its wrist force rises where the test says an object is caught in
the open fingers."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest
from py_trees.common import Status

from behaviours.context import NAMESPACE, LeafContext
from behaviours.retreat import Retreat
from executive.config import SessionConfig
from executive.platform import GripperState, Wrench
from executive.session import speed_zone_options
from motion.collision import CollisionScene
from motion.robot import RobotModel
from motion.speed_zone import SpeedZone
from motion.trajectory import JointTrajectory

MODEL = RobotModel()
DT = 1.0 / 30.0


class _Arm:
    """Follows each trajectory to the letter; ``force(arm)`` gives the wrist force (N)."""

    def __init__(self, q: np.ndarray, force: Callable[[_Arm], np.ndarray],
                 blocked_after: float = np.inf) -> None:
        self.t = 0.0
        self.q = q.copy()
        self.cmd = q.copy()
        self.force = force
        self.blocked_after = blocked_after  # s into the first move: the arm stops following
        self.traj: JointTrajectory | None = None
        self.t0 = 0.0
        self.moves: list[JointTrajectory] = []
        self.stops = 0

    def now(self) -> float:
        return self.t

    def motion_time(self) -> float:
        return self.t

    def step(self) -> None:
        self.t += DT
        if self.traj is not None:
            self.cmd = self.traj.sample(min(self.t - self.t0, self.traj.duration))[0]
            if not (len(self.moves) == 1 and self.t - self.t0 > self.blocked_after):
                self.q = self.cmd.copy()

    def execute(self, traj: JointTrajectory) -> None:
        self.traj, self.t0 = traj, self.t
        self.moves.append(traj)

    def trajectory_done(self) -> bool:
        return self.traj is None or self.t - self.t0 >= self.traj.duration

    def stop(self) -> None:
        self.stops += 1
        self.traj = None
        self.cmd = self.q.copy()  # holds where the arm is

    def joint_positions(self) -> np.ndarray:
        return self.q.copy()

    def setpoint(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return self.cmd.copy(), np.zeros(7), np.zeros(7)

    def wrench(self) -> Wrench:
        return Wrench(force=self.force(self), torque=np.zeros(3), stamp=self.t)

    def gripper_state(self) -> GripperState:
        return GripperState(width=0.085, closing=False, moving=False)

    def people(self) -> list[object]:
        return []


def _retreat(arm: _Arm, tag: str) -> Retreat:
    config = SessionConfig()
    scene = CollisionScene(MODEL)
    scene.set_table(0.0)
    zone = SpeedZone(MODEL, scene, speed_zone_options(config))
    leaf = Retreat("Retreat")
    leaf.setup(context=LeafContext(platform=arm, config=config,  # type: ignore[arg-type]
                                   robot=MODEL, scene=scene, zone=zone,
                                   namespace=f"{NAMESPACE}/{tag}"))
    return leaf


def _run(leaf: Retreat, arm: _Arm, ticks: int = 3000) -> Status:
    for _ in range(ticks):
        leaf.tick_once()
        if leaf.status != Status.RUNNING:
            return leaf.status
        arm.step()
    return leaf.status


def _start() -> np.ndarray:
    q = MODEL.observe.copy()
    q[1] += 0.35
    q[3] += 0.30
    return q


def _caught_until(distance: float) -> Callable[[_Arm], np.ndarray]:
    """A head caught on a finger: the force grows 3000 N/m as the tool leaves its start, up to
    ``distance``, then the object comes free."""
    T0 = MODEL.fk(_start())

    def force(arm: _Arm) -> np.ndarray:
        moved = float(np.linalg.norm(MODEL.fk(arm.q)[:3, 3] - T0[:3, 3]))
        return np.array([0.0, 3000.0 * moved if moved < distance else 0.0, 0.0])

    return force


def test_a_free_retreat_meets_no_contact() -> None:
    arm = _Arm(_start(), lambda arm: np.array([5.0, -3.0, -12.0]))  # a steady offset
    leaf = _retreat(arm, "free")
    assert _run(leaf, arm) == Status.SUCCESS
    outcome = leaf.bb.retreat
    assert outcome.retreated and outcome.contacts == ()
    assert MODEL.fk(arm.q)[:3, 3] == pytest.approx(MODEL.fk(MODEL.observe)[:3, 3], abs=0.02)


def test_a_contact_stops_the_back_off_and_the_arm_moves_off_it_then_home() -> None:
    # caught for the first 3 cm: the back-off feels 30 N after 1 cm and stops
    arm = _Arm(_start(), _caught_until(0.03))
    leaf = _retreat(arm, "once")
    assert _run(leaf, arm) == Status.SUCCESS
    outcome = leaf.bb.retreat
    assert outcome.retreated, outcome
    assert [c.move for c in outcome.contacts] == ["back"]
    assert np.linalg.norm(outcome.contacts[0].force_change) > 30.0
    assert arm.stops >= 1 and len(arm.moves) >= 3  # back, the move off it, home


def test_a_second_contact_leaves_the_arm_where_it_is() -> None:
    # caught however far the tool goes: every move meets it again
    arm = _Arm(_start(), _caught_until(np.inf))
    leaf = _retreat(arm, "twice")
    assert _run(leaf, arm) == Status.SUCCESS
    outcome = leaf.bb.retreat
    assert not outcome.retreated
    assert len(outcome.contacts) == 2 and outcome.contacts[0].move == "back"
    assert "stopped where it is" in outcome.reason
    assert arm.traj is None  # stopped, nothing moving


def test_an_arm_held_back_from_its_setpoint_is_a_contact_whatever_the_wrist_reads() -> None:
    # the first move is blocked after 0.3 s, the wrist force steady: the lag trips the watch,
    # the arm holds where it is, moves off the way it was held back, then goes home
    arm = _Arm(_start(), lambda arm: np.array([5.0, -3.0, -12.0]), blocked_after=0.3)
    leaf = _retreat(arm, "blocked")
    assert _run(leaf, arm) == Status.SUCCESS
    outcome = leaf.bb.retreat
    assert outcome.retreated, outcome
    assert len(outcome.contacts) == 1
    contact = outcome.contacts[0]
    assert contact.lag > 0.05 and contact.move == "back"
    assert np.linalg.norm(contact.force_change) < 1.0  # nothing the force watch would see
    assert arm.stops >= 1 and len(arm.moves) >= 3
