"""Abort and e-stop take effect at the next tick from any state; after an e-stop the arm
refuses motion until a reset."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from executive.config import SessionConfig
from executive.platform import PlatformError
from executive.session import Session
from executive.sim.platform import TABLE_TOP, PyBulletPlatform
from motion.robot import RobotModel
from motion.trajectory import TrajectoryOptions, time_optimal

pytestmark = pytest.mark.integration


def _session(stop_at: str, request: str) -> tuple[Session, object]:
    robot = RobotModel()
    cfg = SessionConfig(object="mug", seed=0, grounder="oracle")
    platform = PyBulletPlatform(cfg.sim, cfg.object, cfg.instance, cfg.seed, robot.observe)
    session = Session(cfg, platform, robot, TABLE_TOP)
    ticks_after: list[int] = []

    def on_tick(s: Session) -> None:
        step, _ = s.current_step()
        if step == stop_at and not ticks_after:
            # from another thread, as the operator service does
            t = threading.Thread(target=getattr(s, f"request_{request}"))
            t.start()
            t.join()
            ticks_after.append(s._ticks)

    result = session.run(on_tick)
    session.close()
    platform.close()
    return session, (result, ticks_after)


@pytest.mark.parametrize("stop_at", ["Select grasp", "Deliver"])
def test_abort_ends_the_session_at_the_next_tick(stop_at: str) -> None:
    session, (result, marks) = _session(stop_at, "abort")
    assert result.outcome == "aborted"
    assert session._ticks == marks[0]  # no further tick ran
    assert result.transitions[-1].new == "INVALID"  # the tree was halted


def test_estop_latches_until_reset() -> None:
    robot = RobotModel()
    cfg = SessionConfig()
    with PyBulletPlatform(cfg.sim, "mug", 0, 0, robot.observe) as platform:
        q = platform.joint_positions()
        goal = q + np.array([0.3, 0, 0, 0, 0, 0, 0])
        traj = time_optimal(np.vstack([q, goal]), robot.v_max, robot.a_max,
                            TrajectoryOptions(velocity_scale=0.3))
        platform.execute(traj)
        platform.step(0.3)
        platform.estop()
        held = platform.joint_positions()
        platform.step(0.5)
        assert np.abs(platform.joint_positions() - held).max() < 0.02
        with pytest.raises(PlatformError, match="emergency stop"):
            platform.execute(traj)
        platform.reset_estop()
        assert not platform.estopped


def test_estop_mid_delivery_ends_estopped() -> None:
    session, (result, marks) = _session("Deliver", "estop")
    assert result.outcome == "estopped"
    assert session.platform.estopped  # type: ignore[attr-defined]
