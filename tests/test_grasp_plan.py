"""Grasp plans: the three segments join up, reach the grasp, lift straight up, and every path
is collision-checked (the offending pair named)."""

import numpy as np
import pytest

from motion.collision import CollisionScene
from motion.exceptions import PlanningError
from motion.grasp_plan import (
    GraspPlanOptions,
    plan_backout,
    plan_carry,
    plan_grasp,
    plan_setdown,
)
from motion.ik import solve_ik
from motion.planning_scene import TARGET
from motion.robot import RobotModel

MODEL = RobotModel()


def _top_down_grasp(x: float, y: float, z: float, yaw: float = 0.0) -> np.ndarray:
    """Tool z pointing down onto (x, y, z) in the world frame, closing axis at ``yaw``."""
    c, s = np.cos(yaw), np.sin(yaw)
    T = np.eye(4)
    T[:3, :3] = np.array([[c, s, 0.0], [s, -c, 0.0], [0.0, 0.0, -1.0]])
    T[:3, 3] = [x, y, z]
    return T


def _block(centre: tuple[float, float, float], half: tuple[float, float, float],
           step: float = 0.005) -> np.ndarray:
    axes = [np.arange(c - h, c + h + 1e-9, step) for c, h in zip(centre, half, strict=True)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)


def _scene(target: tuple[float, float] = (0.55, 0.05), height: float = 0.08) -> CollisionScene:
    """A table at z = 0 and a 3 cm wide block standing at ``target``."""
    scene = CollisionScene(MODEL)
    scene.set_table(0.0)
    scene.set_cloud(TARGET, _block((*target, height / 2), (0.015, 0.015, height / 2)))
    return scene


@pytest.mark.parametrize("j3", [np.pi - 0.01, -np.pi + 0.01, 3 * np.pi - 0.02])
def test_segments_join_even_when_a_continuous_joint_starts_near_pi(j3: float) -> None:
    q0 = MODEL.observe.copy()
    q0[2] = j3  # continuous joint_3, possibly unwrapped past +-pi as the arm reports it
    plan = plan_grasp(MODEL, q0, _top_down_grasp(0.55, 0.05, 0.06), _scene())
    assert np.allclose(plan.to_pre.positions[0], q0)
    assert np.allclose(plan.to_pre.positions[-1], plan.approach.positions[0], atol=1e-9)
    assert np.allclose(plan.approach.positions[-1], plan.lift.positions[0], atol=1e-9)
    # no segment spins a joint by a full turn
    for seg in (plan.to_pre, plan.approach, plan.lift):
        assert np.abs(np.diff(seg.positions, axis=0)).max() < np.pi


def test_the_plan_reaches_the_grasp_and_lifts_vertically() -> None:
    opts = GraspPlanOptions(pre_grasp_distance=0.08, lift_height=0.10)
    T = _top_down_grasp(0.5, -0.1, 0.065, yaw=0.4)
    plan = plan_grasp(MODEL, MODEL.observe, T, _scene((0.5, -0.1)), opts)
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
        plan_grasp(MODEL, MODEL.observe, _top_down_grasp(2.0, 0.0, 0.05), _scene())


def test_a_grasp_whose_palm_would_hit_the_table_is_rejected_naming_the_pair() -> None:
    # the fingers are not checked against the table at the grasp (the generators keep them
    # above it), but the palm face, 4.5 cm behind the pads, would sink 5 mm into it
    T = _top_down_grasp(0.45, -0.1, -0.05)
    with pytest.raises(PlanningError, match="gripper_base_link against table"):
        plan_grasp(MODEL, MODEL.observe, T, _scene(height=0.02))


def test_an_object_in_the_way_of_the_approach_is_named() -> None:
    scene = _scene()
    # a second object right where the pre-grasp puts the wrist
    scene.set_cloud("other objects", _block((0.55, 0.05, 0.20), (0.04, 0.04, 0.03)))
    with pytest.raises(PlanningError, match="against other objects"):
        plan_grasp(MODEL, MODEL.observe, _top_down_grasp(0.55, 0.05, 0.06), scene)


def _side_grasp(x: float, y: float, z: float) -> np.ndarray:
    """Approach along +x (world), closing along y."""
    T = np.eye(4)
    T[:3, :3] = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    T[:3, 3] = [x, y, z]
    return T


def test_the_lift_is_checked_with_the_object_in_the_gripper() -> None:
    scene = _scene(height=0.12)
    T = _side_grasp(0.55, 0.05, 0.07)
    # start just behind the pre-grasp, so the straight joint move there cannot sweep the
    # fingers over the object
    T_start = T.copy()
    T_start[:3, 3] += [-0.14, 0.0, 0.03]
    q0 = solve_ik(MODEL, T_start).q
    plan_grasp(MODEL, q0, T, scene)  # free without the obstacle
    # a small object hanging just above the grasped one: only the lift runs into it
    scene.set_cloud("other objects", _block((0.55, 0.05, 0.19), (0.015, 0.015, 0.01)))
    with pytest.raises(PlanningError, match="the lift collides: held object against other"):
        plan_grasp(MODEL, q0, T, scene)
    # the check leaves the scene as it was: the object is still an obstacle, nothing held
    assert TARGET in scene.obstacles and not scene.holding


def test_carry_keeps_the_held_object_off_the_table_and_avoids_obstacles() -> None:
    scene = _scene((0.5, 0.0))
    plan = plan_grasp(MODEL, MODEL.observe, _top_down_grasp(0.5, 0.0, 0.065), scene)
    scene.pick(TARGET, plan.T_world_grasp)
    q_goal = MODEL.observe
    traj = plan_carry(MODEL, plan.lift.positions[-1], q_goal, scene)
    assert np.allclose(traj.positions[0], plan.lift.positions[-1])
    scene.check_trajectory(traj)  # independently: free
    # a wall across the whole way: every carry collides, and the reason names the pair
    scene.set_cloud("other objects", _block((0.45, 0.0, 0.25), (0.01, 0.5, 0.25), 0.01))
    with pytest.raises(PlanningError, match="no collision-free carry.*against other objects"):
        plan_carry(MODEL, plan.lift.positions[-1], q_goal, scene)


def test_a_blocked_approach_backs_out_along_the_approach_axis_from_where_the_arm_stopped() -> None:
    T = _top_down_grasp(0.5, -0.1, 0.065, yaw=0.4)
    scene = _scene((0.5, -0.1))
    plan = plan_grasp(MODEL, MODEL.observe, T, scene)
    stopped = plan.approach.positions[-1]  # fingers at the object, whose cloud they touch
    backout = plan_backout(MODEL, stopped, scene, GraspPlanOptions(pre_grasp_distance=0.08))
    assert np.allclose(backout.positions[0], stopped)
    T_from, T_to = MODEL.fk(backout.positions[0]), MODEL.fk(backout.positions[-1])
    assert np.allclose(T_to[:3, 3], T_from[:3, 3] - 0.08 * T_from[:3, 2], atol=1e-3)
    assert np.allclose(T_to[:3, :3], T_from[:3, :3], atol=1e-3)


def test_a_back_out_that_cannot_be_followed_that_far_takes_a_shorter_one() -> None:
    T = _top_down_grasp(0.5, -0.1, 0.065)
    q = plan_grasp(MODEL, MODEL.observe, T, _scene((0.5, -0.1))).approach.positions[-1]
    far = GraspPlanOptions(pre_grasp_distance=5.0)  # 5 m back: out of reach
    backout = plan_backout(MODEL, q, CollisionScene(MODEL), far, fractions=(1.0, 0.01))
    moved = MODEL.fk(backout.positions[0])[:3, 3] - MODEL.fk(backout.positions[-1])[:3, 3]
    assert np.linalg.norm(moved) == pytest.approx(0.05, abs=1e-3)
    with pytest.raises(PlanningError, match="no straight back-out"):
        plan_backout(MODEL, q, CollisionScene(MODEL), far, fractions=(1.0,))


def test_a_back_out_into_an_obstacle_is_refused_naming_the_pair() -> None:
    T = _top_down_grasp(0.5, -0.1, 0.065)
    scene = _scene((0.5, -0.1))
    q = plan_grasp(MODEL, MODEL.observe, T, scene).approach.positions[-1]
    scene.set_cloud("other objects", _block((0.5, -0.1, 0.16), (0.04, 0.04, 0.02)))
    with pytest.raises(PlanningError, match="the back-out collides.*other objects"):
        plan_backout(MODEL, q, scene)


def test_an_unfinished_lift_sets_the_object_down_where_it_was_taken() -> None:
    T = _top_down_grasp(0.5, -0.1, 0.065, yaw=0.3)
    scene = _scene((0.5, -0.1))
    plan = plan_grasp(MODEL, MODEL.observe, T, scene)
    stopped = plan.lift.positions[len(plan.lift.positions) // 2]  # part-way up
    down = plan_setdown(MODEL, stopped, plan.T_world_grasp, scene)
    assert np.allclose(down.positions[0], stopped)
    T_end = MODEL.fk(down.positions[-1])
    assert np.allclose(T_end[:3, 3], plan.T_world_grasp[:3, 3], atol=1e-3)
    assert np.allclose(T_end[:3, :3], plan.T_world_grasp[:3, :3], atol=1e-3)
    # straight down: the tool stays over the grasp point all the way
    xy = np.array([MODEL.fk(q)[:2, 3] for q in down.positions])
    assert np.abs(xy - plan.T_world_grasp[:2, 3]).max() < 2e-3
    # something under the held object's way down: refused, naming the pair
    scene.set_cloud("other objects", _block((0.5, -0.1, 0.2), (0.05, 0.05, 0.01)))
    high = plan.lift.positions[-1].copy()
    T_high = MODEL.fk(high)
    T_higher = T_high.copy()
    T_higher[2, 3] += 0.2
    above = solve_ik(MODEL, T_higher, q_seed=high).q
    with pytest.raises(PlanningError, match="set-down collides.*other objects"):
        plan_setdown(MODEL, above, plan.T_world_grasp, scene)
