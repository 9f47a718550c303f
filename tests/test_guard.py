"""Protective stop: the guard pauses the arm while the person's body is too close, resumes
after they step back; the simulated platform ramps its speed override down and back up."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pytest

from executive.config import SessionConfig
from executive.guard import GuardOptions, SeparationGuard
from motion.grasp_plan import plan_carry
from motion.ik import solve_ik
from motion.robot import RobotModel
from perception.types import HumanKeypoints

MODEL = RobotModel()


def _person(dx: float) -> HumanKeypoints:
    """The standard person moved ``dx`` along x (negative: towards the robot)."""
    off = np.array([dx, 0.0, 0.0])
    return HumanKeypoints(np.array([0.98, 0.18, 0.60]) + off, np.array([0.95, 0.2, 0.31]) + off,
                          np.array([0.86, 0.2, 0.06]) + off, 0.0,
                          left_shoulder=np.array([0.98, -0.18, 0.60]) + off)


@dataclass
class _Platform:
    q: np.ndarray
    person: HumanKeypoints | None
    t: float = 0.0
    paused: bool = False
    log: list[str] = field(default_factory=list)

    def people(self) -> list[HumanKeypoints]:
        return [] if self.person is None else [self.person]

    def joint_positions(self) -> np.ndarray:
        return self.q

    def now(self) -> float:
        return self.t

    def pause(self) -> None:
        self.paused = True
        self.log.append("pause")

    def resume(self) -> None:
        self.paused = False
        self.log.append("resume")


def _reaching_out() -> np.ndarray:
    T = MODEL.fk(MODEL.observe)
    T[:3, 3] = [0.70, 0.0, 0.45]  # the wrist out towards the person
    return solve_ik(MODEL, T, q_seed=MODEL.observe).q


def test_the_guard_stops_for_a_close_body_and_resumes_after_it_steps_back() -> None:
    q_out = _reaching_out()
    guard = SeparationGuard(MODEL, GuardOptions(min_separation=0.05, resume_after=0.5))
    platform = _Platform(q_out, _person(0.0))
    d_far = guard.step(platform, None)  # type: ignore[arg-type]
    assert d_far > 0.05 and not platform.paused
    # the person leans in until the torso is at the gripper
    platform.person = _person(-(d_far + 0.02))
    platform.t = 1.0
    assert guard.step(platform, None) < 0.05  # type: ignore[arg-type]
    assert platform.log == ["pause"]
    assert guard.events[-1].event == "protective stop"
    assert guard.events[-1].to_json()["between"]
    assert guard.stopped_for(1.4) == pytest.approx(0.4)  # the session bounds how long
    # back out: resumes only after staying clear for resume_after
    platform.person = _person(0.0)
    for t in (1.1, 1.3, 1.5):
        platform.t = t
        guard.step(platform, None)  # type: ignore[arg-type]
    assert platform.paused
    platform.t = 1.7
    guard.step(platform, None)  # type: ignore[arg-type]
    assert not platform.paused and platform.log == ["pause", "resume"]
    assert guard.stopped_for(2.0) == 0.0


def test_the_held_object_counts() -> None:
    q = _reaching_out()
    T = MODEL.fk(q)
    guard = SeparationGuard(MODEL)
    platform = _Platform(q, _person(0.0))
    d_arm = guard.step(platform, None)  # type: ignore[arg-type]
    # a 20 cm bar held out from the tool towards the person's chest
    chest = np.array([1.0, 0.0, 0.4])
    u = T[:3, :3].T @ (chest - T[:3, 3])
    u /= np.linalg.norm(u)
    bar = np.array([s * u + e for s in np.linspace(0.0, 0.2, 21)
                    for e in ([0.01, 0, 0], [-0.01, 0, 0], [0, 0.01, 0], [0, -0.01, 0])])
    d_held = guard.step(platform, bar)  # type: ignore[arg-type]
    assert d_held < d_arm - 0.1
    # and letting go of it restores the arm's own distance
    assert guard.step(platform, None) == pytest.approx(d_arm)  # type: ignore[arg-type]
    # a held object with no points to model it by counts as nothing held, not as an error
    assert guard.step(platform, np.zeros((0, 3))) == pytest.approx(d_arm)  # type: ignore[arg-type]


def test_held_points_are_none_without_a_held_object_to_match() -> None:
    from motion.collision import CollisionOptions, CollisionScene

    scene = CollisionScene(MODEL, CollisionOptions())
    assert scene.held_points is None
    cube = np.array([[x, y, z] for x in (0, 0.02) for y in (0, 0.02) for z in (0, 0.02)])
    scene.attach(cube)
    held = scene.held_points
    assert held is not None and held.shape == (8, 3)
    scene.detach()
    assert scene.held_points is None


@pytest.mark.integration
def test_the_simulated_arm_pauses_smoothly_and_finishes_its_move() -> None:
    from executive.sim.platform import PyBulletPlatform

    cfg = SessionConfig()
    with PyBulletPlatform(cfg.sim, "mug", 0, 0, MODEL.observe) as platform:
        from motion.collision import CollisionScene

        scene = CollisionScene(MODEL)
        q_goal = MODEL.home
        traj = plan_carry(MODEL, MODEL.observe, q_goal, scene)
        platform.execute(traj)
        dt = 1.0 / 30.0
        for _ in range(10):
            platform.step(dt)
        platform.pause()
        for _ in range(30):  # 1 s paused
            platform.step(dt)
        assert platform.arm_still(0.02)
        assert not platform.trajectory_done()
        held = platform.joint_positions()
        platform.step(dt)
        assert np.abs(platform.joint_positions() - held).max() < 1e-3
        t_motion = platform.motion_time()
        assert platform.now() - t_motion > 0.8  # the pause does not count as motion time
        platform.resume()
        for _ in range(int((traj.duration + 2.0) / dt)):
            platform.step(dt)
            if platform.trajectory_done():
                break
        assert platform.trajectory_done()
        assert np.abs(platform.joint_positions() - traj.positions[-1]).max() < 0.02
        states = platform.monitor.states()
        speed = states.tool_speed
        # no jolt: the tool speed changes by little from one control step to the next
        assert np.abs(np.diff(speed)).max() < 0.02
