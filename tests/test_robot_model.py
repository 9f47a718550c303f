"""RobotModel: conversions, limits, named poses, and FK agreement with pybullet and Kinova."""

from __future__ import annotations

import re
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pinocchio as pin
import pybullet as p
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from motion.robot import ARM_JOINTS, FINGER_JOINTS, URDF_PATH, RobotModel, wrap_angle

REFERENCE_DIR = Path(__file__).resolve().parents[2] / "shared" / "reference" / "kinova_gen3"
REFERENCE_URDF = REFERENCE_DIR / "arms__gen3__7dof__urdf__GEN3-7DOF-VISION_ARM_URDF_V12.urdf"


@pytest.fixture(scope="module")
def model() -> RobotModel:
    return RobotModel()


@pytest.fixture(scope="module")
def bullet() -> Iterator[tuple[int, int, dict[str, int]]]:
    cid = p.connect(p.DIRECT)
    body = p.loadURDF(
        str(URDF_PATH), useFixedBase=True, flags=p.URDF_USE_INERTIA_FROM_FILE, physicsClientId=cid
    )
    links = {
        p.getJointInfo(body, i, physicsClientId=cid)[12].decode(): i
        for i in range(p.getNumJoints(body, physicsClientId=cid))
    }
    yield cid, body, links
    p.disconnect(cid)


def _bullet_joint_index(cid: int, body: int) -> dict[str, int]:
    return {
        p.getJointInfo(body, i, physicsClientId=cid)[1].decode(): i
        for i in range(p.getNumJoints(body, physicsClientId=cid))
    }


def _bullet_pose(cid: int, body: int, link: int) -> np.ndarray:
    state = p.getLinkState(body, link, computeForwardKinematics=True, physicsClientId=cid)
    T = np.eye(4)
    T[:3, :3] = np.reshape(p.getMatrixFromQuaternion(state[5]), (3, 3))
    T[:3, 3] = state[4]
    return T


def test_model_shape_and_limits(model: RobotModel) -> None:
    assert model.n == 7
    assert model.pin_model.nv == 7 and model.pin_model.nq == 11
    np.testing.assert_array_equal(model.continuous, [1, 0, 1, 0, 1, 0, 1])
    np.testing.assert_allclose(model.q_upper[[1, 3, 5]], [2.24, 2.57, 2.09])
    np.testing.assert_allclose(model.q_lower[[1, 3, 5]], [-2.24, -2.57, -2.09])
    assert np.all(np.isinf(model.q_upper[model.continuous]))
    np.testing.assert_allclose(model.effort, [39, 39, 39, 39, 9, 9, 9])
    np.testing.assert_allclose(model.v_max, 0.8727)
    np.testing.assert_allclose(model.a_max, [1, 1, 1, 1, 2, 2, 2])
    for frame in ("base_link", "end_effector_link", "tool_frame", "camera_color_frame",
                  "gripper_base_link"):
        assert model.fk(model.home, frame).shape == (4, 4)
    with pytest.raises(ValueError, match="unknown frame"):
        model.fk(model.home, "no_such_frame")


def test_pin_conversion_round_trip(model: RobotModel) -> None:
    rng = np.random.default_rng(0)
    for _ in range(50):
        q = rng.uniform(-3 * np.pi, 3 * np.pi, 7)
        q[~model.continuous] = np.clip(q[~model.continuous], -2, 2)
        back = model.from_pin(model.to_pin(q))
        np.testing.assert_allclose(back, model.wrap(q), atol=1e-12)
        np.testing.assert_allclose(model.fk(back), model.fk(q), atol=1e-12)
    with pytest.raises(ValueError):
        model.to_pin(np.zeros(6))


def test_wrap_and_limits(model: RobotModel) -> None:
    assert wrap_angle(np.pi) == pytest.approx(np.pi)
    assert wrap_angle(-np.pi) == pytest.approx(np.pi)
    assert wrap_angle(3 * np.pi + 0.1) == pytest.approx(-np.pi + 0.1)
    q = np.array([7.0, 1.0, -7.0, 0.0, 4.0, 0.0, -4.0])
    w = model.wrap(q)
    assert np.all(w[model.continuous] > -np.pi) and np.all(w[model.continuous] <= np.pi)
    assert w[1] == 1.0
    assert model.within_limits(model.home) and model.within_limits(model.observe)
    assert model.within_limits(np.array([100.0, 0, 0, 0, 0, 0, 0]))  # continuous joint
    assert not model.within_limits(np.array([0, 2.3, 0, 0, 0, 0, 0]))
    assert not model.within_limits(np.array([0, 0, 0, 0, 0, 2.1, 0]))
    assert not model.within_limits(np.full(7, np.nan))
    assert not model.within_limits(np.zeros(6))


def test_frame_jacobian_matches_finite_differences(model: RobotModel) -> None:
    rng = np.random.default_rng(1)
    eps = 1e-6
    for frame in ("tool_frame", "camera_color_frame"):
        q = model.random_configuration(rng)
        J = model.frame_jacobian(q, frame)
        assert J.shape == (6, 7)
        T0 = model.fk(q, frame)
        for i in range(7):
            dq = np.zeros(7)
            dq[i] = eps
            T1 = model.fk(q + dq, frame)
            np.testing.assert_allclose(J[:3, i], (T1[:3, 3] - T0[:3, 3]) / eps, atol=1e-5)
            w = pin.log3(T1[:3, :3] @ T0[:3, :3].T) / eps
            np.testing.assert_allclose(J[3:, i], w, atol=1e-5)


def test_tool_frame_geometry(model: RobotModel) -> None:
    rng = np.random.default_rng(2)
    for _ in range(10):
        q = model.random_configuration(rng)
        T_ee = model.fk(q, "end_effector_link")
        T_tool = model.fk(q, "tool_frame")
        np.testing.assert_allclose(T_tool[:3, :3], T_ee[:3, :3], atol=1e-12)
        np.testing.assert_allclose(T_tool[:3, 3], T_ee[:3, 3] + 0.12 * T_ee[:3, 2], atol=1e-12)
        # Optical axis of the camera is the approach axis.
        T_cam = model.fk(q, "camera_color_frame")
        np.testing.assert_allclose(T_cam[:3, 2], T_ee[:3, 2], atol=1e-6)


def test_home_and_observe(model: RobotModel) -> None:
    T_cam = model.fk(model.observe, "camera_color_frame")
    height = T_cam[2, 3]
    assert 0.45 <= height <= 0.5
    z = T_cam[:3, 2]
    tilt = np.degrees(np.arccos(-z[2]))
    assert tilt < 20.0
    assert z[0] > 0.0  # tilted forward, away from the base
    # The optical axis passes within 5 mm of the table point (0.55, 0, 0).
    s = -T_cam[2, 3] / z[2]
    hit = T_cam[:3, 3] + s * z
    np.testing.assert_allclose(hit, [0.55, 0.0, 0.0], atol=5e-3)
    np.testing.assert_allclose(T_cam[:3, 3], [0.45, 0.0, 0.48], atol=1e-3)
    # Home keeps the tool out in front, pointing forward.
    T_home = model.fk(model.home)
    assert T_home[0, 3] > 0.4 and T_home[0, 2] > 0.9


def test_pybullet_masses(bullet: tuple[int, int, dict[str, int]]) -> None:
    cid, body, links = bullet
    mass = {name: p.getDynamicsInfo(body, i, physicsClientId=cid)[0] for name, i in links.items()}
    for frame in ("end_effector_link", "tool_frame", "camera_color_frame"):
        assert mass[frame] == pytest.approx(1e-4)
    gripper = mass["gripper_base_link"] + mass["finger_left_link"] + mass["finger_right_link"]
    assert gripper == pytest.approx(0.9)
    assert mass["half_arm_1_link"] == pytest.approx(1.1636)


def test_pybullet_fingers(bullet: tuple[int, int, dict[str, int]]) -> None:
    cid, body, links = bullet
    joints = _bullet_joint_index(cid, body)
    for name in ARM_JOINTS:
        p.resetJointState(body, joints[name], 0.0, physicsClientId=cid)
    for q in (0.0, 0.02, 0.0425):
        for name in FINGER_JOINTS:
            p.resetJointState(body, joints[name], q, physicsClientId=cid)
        # Inner pad faces in end_effector_link, from the collision AABBs (arm at zero: the
        # end effector axes are axis-aligned in the world).
        T_ee = _bullet_pose(cid, body, links["end_effector_link"])
        for link, sign in (("finger_left_link", 1.0), ("finger_right_link", -1.0)):
            lo, hi = p.getAABB(body, links[link], physicsClientId=cid)
            corners = np.array([lo, hi])
            local = (corners - T_ee[:3, 3]) @ T_ee[:3, :3]
            x = np.sort(local[:, 0])
            z = np.sort(local[:, 2])
            inner = x[0] if sign > 0 else x[1]
            assert inner == pytest.approx(sign * q, abs=2e-3)  # AABB margin ~1 mm
            assert z[0] == pytest.approx(0.075, abs=2e-3)
            assert z[1] == pytest.approx(0.125, abs=2e-3)


def test_fk_agrees_with_pybullet(
    model: RobotModel, bullet: tuple[int, int, dict[str, int]]
) -> None:
    cid, body, links = bullet
    joints = _bullet_joint_index(cid, body)
    rng = np.random.default_rng(3)
    frames = ("tool_frame", "end_effector_link", "camera_color_frame", "gripper_base_link")
    for _ in range(100):
        q = model.random_configuration(rng)
        for name, angle in zip(ARM_JOINTS, q, strict=True):
            p.resetJointState(body, joints[name], float(angle), physicsClientId=cid)
        for frame in frames:
            T_pin = model.fk(q, frame)
            T_bullet = _bullet_pose(cid, body, links[frame])
            np.testing.assert_allclose(T_bullet[:3, 3], T_pin[:3, 3], atol=1e-6)
            np.testing.assert_allclose(T_bullet[:3, :3], T_pin[:3, :3], atol=1e-6)


# Kinova's own URDF (GEN3-7DOF-VISION_ARM_URDF_V12), evaluated with Pinocchio at 8 joint
# configurations (rad): the top three rows of the end_effector_link and camera_color_frame
# poses in the base frame (rotation, translation in m). The numbers stand in for the file,
# which is not part of this repository.
KINOVA_REFERENCE: list[tuple[list[float], list[float], list[float]]] = [
    ([2.783804, 0.050747, 2.992327, -2.154503, 0.674537, -0.516286,
      1.896901],
     [0.807137, -0.188067, -0.559608, -0.332142, -0.203842, -0.978385,
      0.034799, -0.126151, -0.554056, 0.085985, -0.828027, 0.380107],
     [-0.807137, 0.188067, -0.559608, -0.341040, 0.203842, 0.978385,
      0.034799, -0.181428, 0.554056, -0.085985, -0.828027, 0.387481]),
    ([-2.045002, 1.664926, 0.276092, 2.067386, -0.143549, -0.290526,
      1.815506],
     [0.782322, 0.472206, 0.406195, 0.044789, 0.558422, -0.820604,
      -0.121546, 0.243213, 0.275930, 0.321917, -0.905667, -0.153481],
     [-0.782322, -0.472206, 0.406195, 0.070178, -0.558422, 0.820604,
      -0.121546, 0.197309, -0.275930, -0.321917, -0.905667, -0.132566]),
    ([3.042023, -0.583628, 2.946392, 2.205196, -2.025117, 0.455000,
      1.287203],
     [-0.893049, 0.273332, 0.357426, 0.391566, 0.442596, 0.676734,
      0.588337, 0.180366, -0.081071, 0.683609, -0.725332, 0.220652],
     [0.893049, -0.273332, 0.357426, 0.405889, -0.442596, -0.676734,
      0.588337, 0.216733, 0.081071, -0.683609, -0.725332, 0.261413]),
    ([2.782218, 0.742145, -2.303442, -0.010961, -0.040088, 0.000945,
      2.881357],
     [-0.766614, -0.053302, -0.639892, -0.582498, 0.259185, -0.937444,
      -0.232425, -0.211591, -0.587474, -0.344031, 0.732473, 0.941116],
     [0.766614, 0.053302, -0.639892, -0.583552, -0.259185, 0.937444,
      -0.232425, -0.263744, 0.587474, 0.344031, 0.732473, 0.919482]),
    ([-0.942871, -1.237505, 0.138777, 0.725619, 2.758991, 0.342826,
      -1.458746],
     [0.915365, 0.278924, -0.290358, -0.330635, -0.401772, 0.585895,
      -0.703780, -0.596381, -0.026182, 0.760873, 0.648372, 0.801517],
     [-0.915365, -0.278924, -0.290358, -0.314021, 0.401772, -0.585895,
      -0.703780, -0.561195, 0.026182, -0.760873, 0.648372, 0.842445]),
    ([2.700354, -0.037071, 1.104589, -0.123160, -1.778267, 0.804868,
      1.700421],
     [-0.828469, -0.511378, -0.228322, 0.019256, 0.508895, -0.517208,
      -0.688129, -0.106602, 0.233805, -0.686286, 0.688729, 1.131361],
     [0.828469, 0.511378, -0.228322, -0.008885, -0.508895, 0.517208,
      -0.688129, -0.133669, -0.233805, 0.686286, 0.688729, 1.090561]),
    ([-1.942833, -0.179576, -0.868242, -1.692449, -1.750799, 1.933281,
      2.414145],
     [0.631127, -0.405286, -0.661379, 0.223242, -0.682287, 0.115563,
      -0.721894, -0.266742, 0.369004, 0.906856, -0.203586, 0.593224],
     [-0.631127, 0.405286, -0.661379, 0.202405, 0.682287, -0.115563,
      -0.721894, -0.258023, -0.369004, -0.906856, -0.203586, 0.644983]),
    ([-0.739582, 1.072840, -2.877900, 2.133394, 0.233551, 1.338719,
      -1.407821],
     [0.582737, -0.584167, -0.564948, -0.067008, -0.808524, -0.486811,
      -0.330611, 0.064843, -0.081891, 0.649433, -0.755996, 0.501710],
     [-0.582737, 0.584167, -0.564948, -0.098227, 0.808524, 0.486811,
      -0.330611, 0.038400, 0.081891, -0.649433, -0.755996, 0.540638]),
]


def test_fk_agrees_with_kinova_reference_numbers(model: RobotModel) -> None:
    for q, ee, cam in KINOVA_REFERENCE:
        qv = np.asarray(q)
        T_ref = np.vstack([np.asarray(ee).reshape(3, 4), [0.0, 0.0, 0.0, 1.0]])
        np.testing.assert_allclose(model.fk(qv, "end_effector_link"), T_ref, atol=1e-3)
        tool_ref = T_ref[:3, 3] + 0.12 * T_ref[:3, 2]
        np.testing.assert_allclose(model.fk(qv, "tool_frame")[:3, 3], tool_ref, atol=1e-3)
        np.testing.assert_allclose(model.fk(qv, "camera_color_frame")[:3, :],
                                   np.asarray(cam).reshape(3, 4), atol=1e-3)


def _reference_model() -> pin.Model:
    if not REFERENCE_URDF.exists():
        pytest.skip(f"Kinova reference URDF not present at {REFERENCE_DIR}")
    text = REFERENCE_URDF.read_text()
    # Kinova's file names STL meshes we do not have; kinematics do not need them.
    text = re.sub(r"<visual>.*?</visual>", "", text, flags=re.DOTALL)
    text = re.sub(r"<collision>.*?</collision>", "", text, flags=re.DOTALL)
    return pin.buildModelFromXML(text)


def _reference_q(ref: pin.Model, q: np.ndarray) -> np.ndarray:
    qp = np.empty(ref.nq)
    for k, name in enumerate(ARM_JOINTS):
        joint = ref.joints[ref.getJointId(name)]
        if joint.nq == 2:
            qp[joint.idx_q : joint.idx_q + 2] = np.cos(q[k]), np.sin(q[k])
        else:
            qp[joint.idx_q] = q[k]
    return qp


def test_fk_agrees_with_kinova_reference(model: RobotModel) -> None:
    ref = _reference_model()
    data = ref.createData()
    fid = ref.getFrameId("end_effector_link")
    rng = np.random.default_rng(4)
    for _ in range(100):
        q = model.random_configuration(rng)
        pin.framesForwardKinematics(ref, data, _reference_q(ref, q))
        T_ref = data.oMf[fid].homogeneous
        np.testing.assert_allclose(model.fk(q, "end_effector_link"), T_ref, atol=1e-3)
        tool_ref = T_ref[:3, 3] + 0.12 * T_ref[:3, 2]
        np.testing.assert_allclose(model.fk(q, "tool_frame")[:3, 3], tool_ref, atol=1e-3)
        cid = ref.getFrameId("camera_color_frame")
        np.testing.assert_allclose(
            model.fk(q, "camera_color_frame"), data.oMf[cid].homogeneous, atol=1e-3
        )


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(-1.0, 1.0), min_size=7, max_size=7))
def test_may_reach_never_refuses_a_pose_the_arm_reaches(u: list[float]) -> None:
    from motion.robot import RobotModel

    model = RobotModel()
    lo = np.where(np.isfinite(model.q_lower), model.q_lower, -np.pi)
    hi = np.where(np.isfinite(model.q_upper), model.q_upper, np.pi)
    q = lo + (np.asarray(u) + 1.0) / 2.0 * (hi - lo)
    assert model.may_reach(model.fk(q))


def test_may_reach_refuses_a_pose_beyond_the_stretched_arm() -> None:
    from motion.robot import RobotModel

    model = RobotModel()
    T = model.fk(model.observe)
    far = T.copy()
    far[:3, 3] = [1.3, 0.0, 0.3]  # 1.3 m out: the stretched arm with the tool is ~1.03 m
    assert not model.may_reach(far)
    with pytest.raises(ValueError, match="finite"):
        model.may_reach(np.full((4, 4), np.nan))
