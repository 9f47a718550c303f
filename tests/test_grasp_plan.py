"""Grasp plans: the three segments join up, reach the grasp, and lift straight up."""

import numpy as np
import pytest

from motion.exceptions import PlanningError
from motion.grasp_plan import GraspPlanOptions, plan_carry, plan_grasp
from motion.robot import RobotModel

MODEL = RobotModel()


def _top_down_grasp(x: float, y: float, z: float, yaw: float = 0.0) -> np.ndarray:
    """Tool z pointing down onto (x, y, z) in the world frame, closing axis at ``yaw``."""
    c, s = np.cos(yaw), np.sin(yaw)
    T = np.eye(4)
    T[:3, :3] = np.array([[c, s, 0.0], [s, -c, 0.0], [0.0, 0.0, -1.0]])
    T[:3, 3] = [x, y, z]
    return T


@pytest.mark.parametrize("j3", [np.pi - 0.01, -np.pi + 0.01, 3 * np.pi - 0.02])
def test_segments_join_even_when_a_continuous_joint_starts_near_pi(j3: float) -> None:
    q0 = MODEL.observe.copy()
    q0[2] = j3  # continuous joint_3, possibly unwrapped past +-pi as the arm reports it
    plan = plan_grasp(MODEL, q0, _top_down_grasp(0.55, 0.05, 0.06))
    assert np.allclose(plan.to_pre.positions[0], q0)
    assert np.allclose(plan.to_pre.positions[-1], plan.approach.positions[0], atol=1e-9)
    assert np.allclose(plan.approach.positions[-1], plan.lift.positions[0], atol=1e-9)
    # no segment spins a joint by a full turn
    for seg in (plan.to_pre, plan.approach, plan.lift):
        assert np.abs(np.diff(seg.positions, axis=0)).max() < np.pi


def test_the_plan_reaches_the_grasp_and_lifts_vertically() -> None:
    opts = GraspPlanOptions(pre_grasp_distance=0.08, lift_height=0.10)
    T = _top_down_grasp(0.5, -0.1, 0.05, yaw=0.4)
    plan = plan_grasp(MODEL, MODEL.observe, T, opts)
    T_pre = MODEL.fk(plan.approach.positions[0])
    T_grasp = MODEL.fk(plan.approach.positions[-1])
    T_lift = MODEL.fk(plan.lift.positions[-1])
    assert np.allclose(T_grasp[:3, 3], T[:3, 3], atol=1e-3)
    # the used grasp is T or its twin turned half a turn about the approach axis
    assert np.allclose(T_grasp[:3, 2], T[:3, 2], atol=1e-2)
    assert abs(abs(T_grasp[:3, 0] @ T[:3, 0]) - 1.0) < 1e-3
    assert np.allclose(T_pre[:3, 3], T[:3, 3] - 0.08 * T[:3, 2], atol=1e-3)
    assert np.allclose(T_lift[:3, 3], T[:3, 3] + [0.0, 0.0, 0.10], atol=1e-3)


def test_an_unreachable_grasp_raises() -> None:
    with pytest.raises(PlanningError, match="no variant"):
        plan_grasp(MODEL, MODEL.observe, _top_down_grasp(2.0, 0.0, 0.05))


def test_carry_keeps_the_held_points_above_the_floor() -> None:
    plan = plan_grasp(MODEL, MODEL.observe, _top_down_grasp(0.5, 0.0, 0.05))
    q_goal = MODEL.observe
    cube = np.array([[x, y, z] for x in (-0.03, 0.03) for y in (-0.03, 0.03)
                     for z in (0.0, 0.08)])  # tool frame, m: an object below the fingers
    traj = plan_carry(MODEL, plan.lift.positions[-1], q_goal, cube, floor_z=0.02)
    assert np.allclose(traj.positions[0], plan.lift.positions[-1])
    for q in traj.positions[::5]:
        T = MODEL.fk(q)
        assert ((cube @ T[:3, :3].T)[:, 2] + T[2, 3]).min() >= 0.02 - 1e-6
    with pytest.raises(PlanningError, match="carry"):
        plan_carry(MODEL, plan.lift.positions[-1], q_goal, cube, floor_z=5.0)
