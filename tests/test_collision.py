"""CollisionScene: named contacts, margins, ignore rules, the held object, the person model
and the self-filter of the camera's view."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from motion.collision import (
    HELD,
    PERSON_HAND,
    PERSON_PARTS,
    TABLE,
    CollisionError,
    CollisionOptions,
    CollisionScene,
    person_shapes,
)
from motion.ik import solve_ik
from motion.robot import RobotModel
from perception.types import HumanKeypoints

MODEL = RobotModel()
PERSON = HumanKeypoints(shoulder=np.array([0.98, 0.18, 0.60]), elbow=np.array([0.95, 0.20, 0.31]),
                        wrist=np.array([0.85, 0.20, 0.10]), stamp=0.0)


def _tool_point(q: np.ndarray) -> np.ndarray:
    return MODEL.fk(q)[:3, 3]


def _palm_point(q: np.ndarray) -> np.ndarray:
    T = MODEL.fk(q)
    return T[:3, 3] - 0.07 * T[:3, 2]  # inside the palm, 7 cm behind the pads


def _ball(centre: np.ndarray, radius: float, step: float = 0.005) -> np.ndarray:
    g = np.arange(-radius, radius + 1e-9, step)
    pts = np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1).reshape(-1, 3)
    return centre + pts[np.linalg.norm(pts, axis=1) <= radius]


@pytest.fixture
def scene() -> CollisionScene:
    s = CollisionScene(MODEL)
    s.set_table(0.0)
    return s


def test_named_postures_are_free_of_the_table(scene: CollisionScene) -> None:
    for q in (MODEL.home, MODEL.observe):
        assert scene.first_contact(q) is None


def test_a_cloud_at_the_gripper_is_a_named_contact(scene: CollisionScene) -> None:
    q = MODEL.observe
    scene.set_cloud("other objects", _ball(_palm_point(q), 0.02))
    c = scene.first_contact(q)
    assert c is not None and c.obstacle == "other objects"
    assert c.robot_part in ("finger_left_link", "finger_right_link", "gripper_base_link")
    assert "against other objects" in str(c)
    # ignoring the gripper's parts against it leaves the configuration free
    ignore = [(p, "other objects") for p in
              ("finger_left_link", "finger_right_link", "gripper_base_link")]
    assert scene.first_contact(q, ignore) is None
    assert scene.first_contact(q, [("*", "other objects")]) is None
    scene.remove("other objects")
    assert scene.first_contact(q) is None


def test_the_margin_is_honoured() -> None:
    q = MODEL.observe
    tool = _tool_point(q)
    for margin, expect_hit in ((0.0, False), (0.08, True)):
        s = CollisionScene(MODEL, CollisionOptions(margin=margin))
        # 6 cm in front of the pads along the approach: beyond the finger tips
        s.set_cloud("other objects", _ball(tool + 0.06 * MODEL.fk(q)[:3, 2], 0.005))
        assert (s.first_contact(q) is not None) == expect_hit


def test_check_path_names_the_pair_and_where(scene: CollisionScene) -> None:
    q0 = MODEL.observe
    T = MODEL.fk(q0)
    T[2, 3] = -0.05  # the tool 5 cm under the table top
    q1 = solve_ik(MODEL, T, q_seed=q0).q
    with pytest.raises(CollisionError) as info:
        scene.check_path(np.vstack([q0, q1]), "a dive")
    err = info.value
    assert err.contact.obstacle == TABLE
    assert 0 < err.contact.index
    assert str(err).startswith("a dive collides:")
    assert scene.first_contact(err.contact.q) is not None


def test_paths_are_checked_between_waypoints(scene: CollisionScene) -> None:
    q0 = MODEL.observe
    q1 = q0.copy()
    q1[0] += 1.0  # swing the base
    # both ends free, but the straight joint move between them passes the obstacle
    scene.set_cloud("other objects", _ball(_palm_point((q0 + q1) / 2), 0.02))
    assert scene.first_contact(q0) is None and scene.first_contact(q1) is None
    with pytest.raises(CollisionError) as info:
        scene.check_path(np.vstack([q0, q1]))
    assert info.value.contact.robot_part == "gripper_base_link"


def test_held_object_moves_with_the_tool_and_pick_restores(scene: CollisionScene) -> None:
    q = MODEL.observe
    T = MODEL.fk(q)
    below = T[:3, 3] + 0.06 * T[:3, 2]  # just past the finger tips
    scene.set_cloud("object", _ball(below, 0.02))
    assert scene.first_contact(q, [("*", "object")]) is None
    with scene.carrying("object", T):
        assert scene.holding and "object" not in scene.obstacles
        assert scene.first_contact(q) is None  # the held object is not its own obstacle
        # a wall where the object hangs: the held object hits it, not the arm
        scene.set_cloud("other objects", _ball(below, 0.01))
        c = scene.first_contact(q)
        assert c is not None and c.robot_part == HELD
        scene.remove("other objects")
    assert not scene.holding and "object" in scene.obstacles
    scene.pick("object", T)
    assert scene.holding and scene.held_points is not None
    scene.detach()
    assert not scene.holding


def test_person_model_follows_the_keypoints() -> None:
    shapes = person_shapes(PERSON)
    assert set(shapes) == set(PERSON_PARTS)
    _, M = shapes[PERSON_HAND]
    assert np.allclose(M.translation, PERSON.wrist)
    _, M = shapes["person torso"]
    # the torso hangs behind and to the left of the right shoulder (the person faces -x,
    # so their left is -y)
    assert M.translation[0] > PERSON.shoulder[0] - 0.05
    assert M.translation[1] < PERSON.shoulder[1]
    assert M.translation[2] < PERSON.shoulder[2]
    # with both shoulders given, the torso spans them
    left = PERSON.shoulder + np.array([0.0, -0.36, 0.0])
    both = HumanKeypoints(PERSON.shoulder, PERSON.elbow, PERSON.wrist, 0.0, left_shoulder=left)
    _, M2 = person_shapes(both)["person torso"]
    assert abs(M2.translation[1] - (PERSON.shoulder[1] + left[1]) / 2) < 1e-9


def test_distance_to_the_person(scene: CollisionScene) -> None:
    assert scene.distance(MODEL.observe, PERSON_PARTS)[0] == np.inf
    scene.set_person(PERSON)
    d, part, obstacle = scene.distance(MODEL.observe, PERSON_PARTS)
    assert 0.2 < d < 1.0 and obstacle in PERSON_PARTS and part
    scene.set_cloud("other objects", _ball(np.array([0.5, 0.0, 0.1]), 0.02))
    with pytest.raises(ValueError, match="point cloud"):
        scene.distance(MODEL.observe, ["other objects"])


def test_outside_robot_drops_points_on_the_arm(scene: CollisionScene) -> None:
    q = MODEL.observe
    on_gripper = _ball(_tool_point(q) - 0.05 * MODEL.fk(q)[:3, 2], 0.01)
    far = _ball(np.array([0.5, 0.3, 0.05]), 0.01)
    kept = scene.outside_robot(np.vstack([on_gripper, far]), q)
    assert len(kept) == len(far)


def test_outside_robot_drops_fingers_closed_between_the_open_shapes(
        scene: CollisionScene) -> None:
    # after a drop the fingers are closed on nothing, in the middle of the gripper, where the
    # collision shapes (locked fully open) are not: the camera saw them as a column of
    # "other objects" under the gripper, and every grasp's pre-grasp move collided with it
    import pybullet as pb

    from motion.robot import URDF_PATH

    q = MODEL.observe
    T = MODEL.fk(q, "tool_frame")
    client = pb.connect(pb.DIRECT)
    try:
        robot = pb.loadURDF(str(URDF_PATH), useFixedBase=True, physicsClientId=client)
        names = {pb.getJointInfo(robot, j, physicsClientId=client)[1].decode(): j
                 for j in range(pb.getNumJoints(robot, physicsClientId=client))}
        for name, j in names.items():
            if name.startswith("joint_"):
                pb.resetJointState(robot, j, q[int(name.split("_")[1]) - 1],
                                   physicsClientId=client)
            elif "finger" in name:
                pb.resetJointState(robot, j, 0.0, physicsClientId=client)  # closed
        fingers = []
        for name in ("finger_left_joint", "finger_right_joint"):
            lo, hi = pb.getAABB(robot, names[name], physicsClientId=client)
            fingers.append(np.random.default_rng(0).uniform(lo, hi, size=(200, 3)))
    finally:
        pb.disconnect(client)
    closed = np.vstack(fingers)
    far = T[:3, 3] + 0.10 * T[:3, 2] + _ball(np.zeros(3), 0.01)  # 10 cm beyond the pads
    kept = scene.outside_robot(np.vstack([closed, far]), q)
    assert len(kept) == len(far)


@pytest.mark.parametrize("bad", [np.zeros((0, 3)), np.zeros((5, 2)), np.full((4, 3), np.nan)])
def test_bad_clouds_are_refused(scene: CollisionScene, bad: np.ndarray) -> None:
    with pytest.raises(ValueError):
        scene.set_cloud("other objects", bad)
    with pytest.raises(ValueError):
        scene.attach(bad)


def test_reserved_names_and_bad_options() -> None:
    s = CollisionScene(MODEL)
    with pytest.raises(ValueError, match="reserved"):
        s.set_cloud(TABLE, np.zeros((4, 3)))
    with pytest.raises(KeyError):
        s.pick("nothing", np.eye(4))
    with pytest.raises(ValueError):
        CollisionOptions(margin=-0.1)
    with pytest.raises(ValueError):
        s.check_path(np.zeros((3, 6)))


@settings(max_examples=25, deadline=None, derandomize=True)
@given(st.integers(0, 2**31 - 1))
def test_a_sphere_on_any_link_collides(seed: int) -> None:
    """Wherever the arm is, a small cloud at a link's origin is found and named."""
    rng = np.random.default_rng(seed)
    q = MODEL.random_configuration(rng)
    s = CollisionScene(MODEL)
    link = str(rng.choice(["half_arm_2_link", "forearm_link", "spherical_wrist_1_link",
                           "bracelet_link"]))
    p = MODEL.fk(q, link)[:3, 3]
    s.set_cloud("other objects", _ball(p, 0.01))
    c = s.first_contact(q)
    assert c is not None and c.obstacle == "other objects"


def test_escape_lets_a_path_leave_a_contact_but_not_return(scene: CollisionScene) -> None:
    q0 = MODEL.observe
    scene.set_cloud("other objects", _ball(_palm_point(q0), 0.02))
    # slide the gripper 10 cm along its finger's width: only the palm was in the cloud
    T = MODEL.fk(q0)
    T[:3, 3] += 0.10 * T[:3, 1]
    away = solve_ik(MODEL, T, q_seed=q0).q
    path = np.vstack([q0, away])
    with pytest.raises(CollisionError):
        scene.check_path(path)
    scene.check_path(path, escape=True)
    # out and back in again: the return is a collision
    with pytest.raises(CollisionError) as info:
        scene.check_path(np.vstack([q0, away, q0]), escape=True)
    assert info.value.contact.index > 0
