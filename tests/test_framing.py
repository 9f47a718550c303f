"""A second look at an object the view cut at its border: which sides are cut, where the
camera goes (perception.framing), and the move there (motion.camera_view)."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from executive.sim.snapshot import look_at
from motion.camera_view import CAMERA_FRAME, plan_camera_view
from motion.collision import CollisionScene
from motion.exceptions import PlanningError
from motion.robot import RobotModel
from perception.framing import FramingOptions, cameras_looking_at, cut_sides, reframed_cameras
from perception.types import CameraIntrinsics, ObjectObservation, RGBDFrame

K = CameraIntrinsics(fx=615.0, fy=615.0, cx=320.0, cy=240.0, width=640, height=480)
EYE = np.array([0.40, 0.0, 0.50])
LOOK = np.array([0.55, 0.0, 0.0])


def _frame() -> RGBDFrame:
    T = look_at(EYE, LOOK, np.array([1.0, 0.0, 0.0]))
    return RGBDFrame(np.zeros((480, 640, 3), np.uint8), np.zeros((480, 640), np.float32), K, T,
                     0.0)


def _observation(frame: RGBDFrame, bbox: tuple[int, int, int, int],
                 height: float = 0.02) -> ObjectObservation:
    mask = np.zeros((480, 640), bool)
    c0, r0, c1, r1 = bbox
    mask[r0:r1, c0:c1] = True
    cloud = np.column_stack([np.full(50, 0.55), np.linspace(-0.1, 0.1, 50), np.full(50, height)])
    return ObjectObservation("hammer", mask, bbox, cloud, np.zeros((0, 2), np.int64), 0.0,
                             frame)


def _on_axis(T: np.ndarray, point: np.ndarray) -> float:
    """Distance [m] of ``point`` from the camera's optical axis."""
    v = point - T[:3, 3]
    return float(np.linalg.norm(v - (v @ T[:3, 2]) * T[:3, 2]))


@pytest.mark.parametrize(("bbox", "sides"), [
    ((100, 50, 400, 300), ()),
    ((0, 50, 400, 300), ("left",)),
    ((100, 0, 400, 480), ("top", "bottom")),
    ((100, 50, 640, 300), ("right",)),
    ((1, 1, 639, 479), ("left", "top", "right", "bottom")),
])
def test_cut_sides(bbox: tuple[int, int, int, int], sides: tuple[str, ...]) -> None:
    assert cut_sides(bbox, 640, 480) == sides


def test_a_box_outside_the_image_is_refused() -> None:
    with pytest.raises(ValueError, match="does not lie in a 640x480 image"):
        cut_sides((0, 0, 700, 100), 640, 480)
    with pytest.raises(ValueError, match="back_off"):
        FramingOptions(back_off=0.5)


def test_an_object_in_full_view_needs_no_second_look() -> None:
    frame = _frame()
    assert reframed_cameras(frame, _observation(frame, (200, 100, 400, 300))) == []


def test_a_cut_object_is_looked_at_further_back_or_turned_towards() -> None:
    frame = _frame()
    obs = _observation(frame, (292, 0, 473, 338))  # cut at the top
    poses = reframed_cameras(frame, obs)
    assert len(poses) == 3
    T0 = frame.T_world_camera
    same, turned_back, turned = poses
    # the point looked at: on the axis of every pose, and beyond the first view's centre
    # towards the cut (the image's top is away from the robot, +x)
    target = turned[:3, 3] + turned[:3, 2] * ((0.02 - EYE[2]) / turned[2, 2])
    centre = EYE + T0[:3, 2] * ((0.02 - EYE[2]) / T0[2, 2])
    assert target[0] > centre[0] + 0.02
    for T in poses:
        assert _on_axis(T, target) < 1e-9
        assert np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3)) and np.linalg.det(T[:3, :3]) > 0
    np.testing.assert_allclose(same[:3, :3], T0[:3, :3])
    np.testing.assert_allclose(turned[:3, 3], EYE, atol=1e-9)  # turned where it stands
    first = np.linalg.norm(target - EYE)
    assert np.linalg.norm(target - same[:3, 3]) == pytest.approx(1.3 * first)
    assert np.linalg.norm(target - turned_back[:3, 3]) == pytest.approx(1.3 * first)


@given(st.integers(0, 639), st.integers(0, 479), st.integers(1, 640), st.integers(1, 480),
       st.floats(1.0, 2.0))
def test_any_cut_box_gives_rigid_poses_looking_down_at_the_object(
        c0: int, r0: int, w: int, h: int, back_off: float) -> None:
    c1, r1 = min(640, c0 + w), min(480, r0 + h)
    if c1 <= c0 or r1 <= r0:
        return
    frame = _frame()
    obs = _observation(frame, (c0, r0, c1, r1))
    poses = reframed_cameras(frame, obs, FramingOptions(back_off=back_off))
    assert (poses == []) == (cut_sides((c0, r0, c1, r1), 640, 480) == ())
    for T in poses:
        R = T[:3, :3]
        assert np.allclose(R @ R.T, np.eye(3), atol=1e-9) and np.linalg.det(R) > 0
        assert R[2, 2] < 0.0  # still looking down at the table
        assert np.linalg.norm(T[:3, 3] - EYE) < 1.0


MODEL = RobotModel()


def test_the_camera_moves_to_the_first_pose_the_arm_can_reach() -> None:
    q = MODEL.observe
    T_here = MODEL.fk(q, CAMERA_FRAME)
    T_there = T_here.copy()
    T_there[0, 3] += 0.05  # a small step along x
    unreachable = T_here.copy()
    unreachable[:3, 3] = [3.0, 0.0, 0.5]
    traj = plan_camera_view(MODEL, CollisionScene(MODEL), q, [unreachable, T_there])
    end = MODEL.fk(traj.positions[-1], CAMERA_FRAME)
    np.testing.assert_allclose(end[:3, 3], T_there[:3, 3], atol=2e-3)
    with pytest.raises(PlanningError, match="out of reach"):
        plan_camera_view(MODEL, CollisionScene(MODEL), q, [unreachable])
    with pytest.raises(PlanningError, match="no camera pose"):
        plan_camera_view(MODEL, CollisionScene(MODEL), q, [])


def _frame_object_outcome(config: Any) -> tuple[Any, Any]:
    from executive.sim.session import simulated_session

    session = simulated_session(config)
    node = next(n for n in session.root.iterate() if n.name == "Frame object")
    for _ in range(600):
        session.tick_once()
        if node.status.value in ("SUCCESS", "FAILURE"):
            break
    return session, node


@pytest.mark.integration
def test_without_either_option_the_tree_keeps_the_first_view() -> None:
    from executive.config import SessionConfig, TreeConfig

    session, node = _frame_object_outcome(SessionConfig(
        object="hammer", seed=0, tree=TreeConfig(complete_cut_view=False)))
    try:
        assert node.status.value == "SUCCESS"
        assert "second_look is off" in node.feedback_message
        obs = session.value("observation")
        K = obs.frame.intrinsics
        assert cut_sides(obs.bbox, K.width, K.height) != ()  # still cut, as seen first
        assert obs.completion_world is None
    finally:
        session.close()


@pytest.mark.integration
def test_by_default_a_cut_view_is_kept_and_its_model_completed() -> None:
    # the hammer at seed 8 runs out of the image at its left: the second look's points join
    # the collision model of the object (and so the held object's), nothing else
    from executive.config import SessionConfig
    from motion.planning_scene import TARGET

    session, node = _frame_object_outcome(SessionConfig(object="hammer", seed=8))
    try:
        assert node.status.value == "SUCCESS"
        assert node.feedback_message.startswith("kept the first view"), node.feedback_message
        obs = session.value("observation")
        K = obs.frame.intrinsics
        assert cut_sides(obs.bbox, K.width, K.height) != ()  # the first view, still cut
        np.testing.assert_allclose(obs.frame.T_world_camera,
                                   MODEL.fk(MODEL.observe, CAMERA_FRAME), atol=1e-3)
        assert obs.completion_world is not None and len(obs.completion_world) > 1000
        model = session.scene._clouds[TARGET]  # solid columns of both views' points
        first = obs.cloud_world
        # the second view shows more of the object beyond the first's extent on some side
        beyond = np.maximum(model.max(axis=0) - first.max(axis=0),
                            first.min(axis=0) - model.min(axis=0))
        assert beyond[:2].max() > 0.02, beyond
    finally:
        session.close()


@pytest.mark.integration
def test_the_tree_takes_a_second_look_at_a_hammer_the_first_view_cut() -> None:
    from executive.config import SessionConfig, TreeConfig

    session, node = _frame_object_outcome(SessionConfig(object="hammer", seed=0,
                                                        tree=TreeConfig(second_look=True)))
    try:
        assert node.status.value == "SUCCESS"
        assert node.feedback_message.startswith("second look"), node.feedback_message
        obs = session.value("observation")
        K = obs.frame.intrinsics
        assert cut_sides(obs.bbox, K.width, K.height) == ()
        # the arm moved: the frame kept is not the one from the observation pose
        assert not np.allclose(obs.frame.T_world_camera,
                               MODEL.fk(MODEL.observe, CAMERA_FRAME), atol=1e-3)
    finally:
        session.close()


def test_a_point_on_the_table_is_looked_at_from_the_same_side() -> None:
    # where a dropped object fell: to the side of the table the camera looks at
    T0 = _frame().T_world_camera
    target = np.array([0.62, 0.40, 0.0])
    poses = cameras_looking_at(T0, target)
    assert len(poses) == 3
    same, turned_back, turned = poses
    for T in poses:
        assert _on_axis(T, target) < 1e-9
        assert (target - T[:3, 3]) @ T[:3, 2] > 0.0  # in front of the camera, not behind
        assert np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3)) and np.linalg.det(T[:3, :3]) > 0
    np.testing.assert_allclose(same[:3, :3], T0[:3, :3])
    np.testing.assert_allclose(turned[:3, 3], EYE, atol=1e-9)
    first = np.linalg.norm(target - EYE)
    # backed off 1.3 times, up to FramingOptions.max_distance
    assert np.linalg.norm(target - turned_back[:3, 3]) == pytest.approx(min(1.3 * first, 0.8))


@given(st.floats(0.2, 0.9), st.floats(-0.6, 0.6), st.floats(-0.05, 0.2))
def test_any_point_below_the_camera_gives_rigid_poses_that_see_it(
        x: float, y: float, z: float) -> None:
    target = np.array([x, y, z])
    for T in cameras_looking_at(_frame().T_world_camera, target):
        assert _on_axis(T, target) < 1e-7
        assert (target - T[:3, 3]) @ T[:3, 2] > 0.0
        np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-9)


def test_looking_at_the_camera_itself_or_nowhere() -> None:
    T0 = _frame().T_world_camera
    assert cameras_looking_at(T0, EYE) == []
    with pytest.raises(ValueError, match="finite"):
        cameras_looking_at(T0, np.array([np.nan, 0.0, 0.0]))
