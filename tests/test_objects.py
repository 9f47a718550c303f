"""Tests for the household object library (executive.sim.parts, object_library, spawning)."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pybullet as p
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from executive.sim.object_library import (
    CATEGORIES,
    HUMAN_PART_OF,
    UnknownObjectError,
    instances_of,
    make_object,
)
from executive.sim.parts import ObjectModel, Part, object_urdf
from executive.sim.spawning import (
    ROLLING_FRICTION,
    SpawnedObject,
    human_link_indices,
    human_region_centroid,
    robot_link_indices,
    spawn_object,
)

DT = 1.0 / 240.0
REQUIRED = ("mug", "knife", "screwdriver", "hammer", "spatula", "spoon", "wrench", "frying_pan",
            "toothbrush", "paintbrush", "ladle", "scissors", "flashlight", "bottle", "kettle")
ALL = [(c, i) for c in CATEGORIES for i in range(instances_of(c))]
IDS = [f"{c}-{i}" for c, i in ALL]
YAW_SEEDS = (0, 1, 2, 3)

# Gripper limits the robot-labelled part must fit (m).
MAX_GRASP_WIDTH = 0.065
MIN_GRASP_HEIGHT = 0.012
MIN_GRASP_LENGTH = 0.025


@pytest.fixture
def client() -> Iterator[int]:
    """DIRECT client with gravity, a 1/240 s step and an infinite plane at z = 0."""
    cid = p.connect(p.DIRECT)
    p.setGravity(0.0, 0.0, -9.81, physicsClientId=cid)
    p.setTimeStep(DT, physicsClientId=cid)
    plane = p.createCollisionShape(p.GEOM_PLANE, physicsClientId=cid)
    p.createMultiBody(0.0, plane, physicsClientId=cid)
    yield cid
    p.disconnect(cid)


def _step(cid: int, seconds: float) -> None:
    for _ in range(int(round(seconds / DT))):
        p.stepSimulation(physicsClientId=cid)


def _links(cid: int, body: int) -> list[int]:
    return [-1, *range(p.getNumJoints(body, physicsClientId=cid))]


def _aabb(cid: int, body: int, link: int) -> tuple[np.ndarray, np.ndarray]:
    lo, hi = p.getAABB(body, link, physicsClientId=cid)
    return np.asarray(lo), np.asarray(hi)


def _rotation_angle(q0: tuple[float, ...], q1: tuple[float, ...]) -> float:
    dq = p.getDifferenceQuaternion(q0, q1)
    return 2.0 * math.acos(min(1.0, abs(dq[3])))


# ------------------------------------------------------------------------------------------
# Library contents
# ------------------------------------------------------------------------------------------


def test_required_categories_present() -> None:
    assert len(CATEGORIES) >= 15
    assert set(REQUIRED) <= set(CATEGORIES)
    assert set(HUMAN_PART_OF) == set(CATEGORIES)
    assert HUMAN_PART_OF["bottle"] == "body"
    assert HUMAN_PART_OF["scissors"] == "finger loops"
    assert all(instances_of(c) >= 2 for c in CATEGORIES)


@pytest.mark.parametrize(("category", "instance"), ALL, ids=IDS)
def test_model_is_well_formed(category: str, instance: int) -> None:
    model = make_object(category, instance)
    assert model.category == category and model.instance == instance
    labels = {part.label for part in model.parts}
    assert labels == {"human", "robot"}
    assert 0.05 <= model.mass <= 0.7
    for part in model.parts:
        assert part.shape in ("box", "cylinder", "sphere")
        assert all(0.0 <= c <= 1.0 for c in part.rgba)
    # Origin below the centre of mass.
    masses = np.array([part.mass for part in model.parts])
    com = (masses[:, None] * np.array([part.xyz for part in model.parts])).sum(0) / masses.sum()
    assert np.allclose(com[:2], 0.0, atol=1e-9)


def test_category_names_are_normalised() -> None:
    assert make_object("Frying pan", 1) == make_object("frying_pan", 1)
    assert make_object(" Kettle ").category == "kettle"
    assert make_object("frying-pan").category == "frying_pan"


def test_unknown_category_lists_known_ones() -> None:
    with pytest.raises(UnknownObjectError) as info:
        make_object("teapot")
    message = str(info.value)
    assert "teapot" in message
    assert all(name in message for name in CATEGORIES)
    assert isinstance(info.value, ValueError)
    with pytest.raises(UnknownObjectError):
        instances_of("spork")


@pytest.mark.parametrize("bad", [-1, 99])
def test_bad_instance_says_how_many_exist(bad: int) -> None:
    n = instances_of("mug")
    with pytest.raises(ValueError, match=rf"has {n} instances"):
        make_object("mug", bad)


def test_non_integer_instance_rejected() -> None:
    with pytest.raises(ValueError, match="integer"):
        make_object("mug", 1.0)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="integer"):
        make_object("mug", True)  # type: ignore[arg-type]


def test_part_validation() -> None:
    with pytest.raises(ValueError):
        Part("x", "box", (0.1, 0.1), (0, 0, 0), (0, 0, 0), 0.1, "robot", (1, 1, 1, 1))
    with pytest.raises(ValueError):
        Part("x", "sphere", (0.1,), (0, 0, 0), (0, 0, 0), 0.0, "robot", (1, 1, 1, 1))
    with pytest.raises(ValueError):
        Part("x", "sphere", (0.1,), (0, 0, 0), (0, 0, 0), 0.1, "person", (1, 1, 1, 1))  # type: ignore[arg-type]
    part = Part("x", "sphere", (0.1,), (0, 0, 0), (0, 0, 0), 0.1, "robot", (1, 1, 1, 1))
    with pytest.raises(ValueError, match="unique"):
        ObjectModel("thing", 0, (part, part))


@pytest.mark.parametrize("category", CATEGORIES)
def test_instances_differ_in_proportions(category: str) -> None:
    models = [make_object(category, i) for i in range(instances_of(category))]
    for a_idx in range(len(models)):
        for b_idx in range(a_idx + 1, len(models)):
            a, b = models[a_idx], models[b_idx]
            assert a.mass != pytest.approx(b.mass, rel=1e-3) or a.parts != b.parts
            names_a = [part.name for part in a.parts]
            names_b = [part.name for part in b.parts]
            if names_a != names_b:
                continue  # different construction altogether
            # Not a uniform scale: the per-dimension size ratios must not all be equal.
            ratios = np.log(np.concatenate([np.divide(pb.size, pa.size)
                                            for pa, pb in zip(a.parts, b.parts, strict=True)]))
            assert np.ptp(ratios) > 0.05, f"{category} {a_idx}/{b_idx} look uniformly scaled"


# ------------------------------------------------------------------------------------------
# URDF
# ------------------------------------------------------------------------------------------


@settings(max_examples=25, deadline=None)
@given(st.sampled_from(ALL))
def test_urdf_structure(case: tuple[str, int]) -> None:
    model = make_object(*case)
    root = ET.fromstring(object_urdf(model))
    links = root.findall("link")
    joints = root.findall("joint")
    assert [link.get("name") for link in links] == [part.name for part in model.parts]
    assert len(joints) == len(model.parts) - 1
    assert all(j.get("type") == "fixed" for j in joints)
    assert all(j.find("parent").get("link") == model.parts[0].name
               for j in joints)
    total = sum(float(link.find("inertial/mass").get("value")) for link in links)
    assert total == pytest.approx(model.mass)


@pytest.mark.parametrize(("category", "instance"), ALL, ids=IDS)
def test_loaded_dynamics_match_model(client: int, tmp_path: Path, category: str,
                                     instance: int) -> None:
    model = make_object(category, instance)
    spawned = spawn_object(client, model, (0.0, 0.0), 0.0, 0.0, tmp_path, settle_s=0.0)
    body = spawned.body_id
    assert p.getNumJoints(body, physicsClientId=client) == len(model.parts) - 1
    names = {-1: model.parts[0].name}
    for j in range(p.getNumJoints(body, physicsClientId=client)):
        names[j] = p.getJointInfo(body, j, physicsClientId=client)[12].decode()
    for link, name in names.items():
        part = model.part(name)
        info = p.getDynamicsInfo(body, link, physicsClientId=client)
        assert info[0] == pytest.approx(part.mass)
        assert np.allclose(info[2], part.inertia_diagonal, rtol=1e-4, atol=1e-12)
        assert info[1] == pytest.approx(1.0)  # lateral friction
        assert info[6] == pytest.approx(ROLLING_FRICTION)  # rolling friction
        assert info[7] == pytest.approx(0.005)  # spinning friction
        assert spawned.link_labels[link] == part.label
    assert set(human_link_indices(spawned)) | set(robot_link_indices(spawned)) == set(names)


# ------------------------------------------------------------------------------------------
# Resting on a table
# ------------------------------------------------------------------------------------------


def _lying_roll(cid: int, tmp_path: Path, rolling: float) -> float:
    """Speed [m/s] of the bottle lying on its side 2 s after it was set rolling at 0.05 m/s."""
    model = make_object("bottle", 0)
    spawned = spawn_object(cid, model, (0.0, 0.0), 0.0, 0.0, tmp_path)
    body = spawned.body_id
    for link in _links(cid, body):
        p.changeDynamics(body, link, rollingFriction=rolling, physicsClientId=cid)
    radius = max(part.size[0] for part in model.parts)  # the body's cylinder
    p.resetBasePositionAndOrientation(body, (0.0, 0.0, radius + 0.001),
                                      p.getQuaternionFromEuler((math.pi / 2, 0.0, 0.0)),
                                      physicsClientId=cid)
    _step(cid, 0.5)
    p.resetBaseVelocity(body, (0.05, 0.0, 0.0), (0.0, 0.05 / radius, 0.0), physicsClientId=cid)
    _step(cid, 2.0)
    speed = float(np.linalg.norm(p.getBaseVelocity(body, physicsClientId=cid)[0]))
    p.removeBody(body, physicsClientId=cid)
    return speed


@pytest.mark.integration
def test_bullets_rolling_cylinder_gains_speed_unless_it_resists_rolling(tmp_path: Path) -> None:
    # A known limitation of the simulation (docs/calibration.md, ROLLING_FRICTION): with the
    # library's rolling friction of 0 the lying bottle speeds up; 0.001 m stops it
    cid = p.connect(p.DIRECT)
    try:
        p.setGravity(0.0, 0.0, -9.81, physicsClientId=cid)
        p.setTimeStep(DT, physicsClientId=cid)
        # the simulated cell's table: a box with the robot's and table's friction (1.0)
        box = p.createCollisionShape(p.GEOM_BOX, halfExtents=[1.0, 1.0, 0.02],
                                     physicsClientId=cid)
        table = p.createMultiBody(0.0, box, basePosition=[0.0, 0.0, -0.02],
                                  physicsClientId=cid)
        p.changeDynamics(table, -1, lateralFriction=1.0, physicsClientId=cid)
        assert ROLLING_FRICTION == 0.0
        assert _lying_roll(cid, tmp_path, ROLLING_FRICTION) > 0.05
        assert _lying_roll(cid, tmp_path, 0.001) < 1e-3
    finally:
        p.disconnect(cid)


@pytest.mark.integration
def test_the_table_resists_rolling_from_the_first_lift() -> None:
    """The settled scene keeps the library's rolling friction of 0; once the object has been
    off the table, the table resists rolling (`ROLLING_AFTER_LIFT`), and a bottle dropped on
    its side onto it stops instead of speeding up."""
    from executive.config import SimConfig
    from executive.sim.platform import ROLLING_AFTER_LIFT, PyBulletPlatform
    from motion.robot import RobotModel

    sim = PyBulletPlatform(SimConfig(), "bottle", 0, 0, q_start=RobotModel().observe)
    try:
        c, body = sim.client, sim.object.body_id
        sim.step(0.5)
        assert p.getDynamicsInfo(sim.table, -1, physicsClientId=c)[6] == 0.0
        radius = max(part.size[0] for part in make_object("bottle", 0).parts)
        pos = p.getBasePositionAndOrientation(body, physicsClientId=c)[0]
        lying = p.getQuaternionFromEuler((math.pi / 2, 0.0, 0.0))
        p.resetBasePositionAndOrientation(body, (pos[0], pos[1], 0.1), lying,
                                          physicsClientId=c)
        sim.step(0.02)  # off the table: from here on it resists rolling
        assert p.getDynamicsInfo(sim.table, -1, physicsClientId=c)[6] == ROLLING_AFTER_LIFT
        sim.step(0.8)  # dropped onto its side
        p.resetBaseVelocity(body, (0.05, 0.0, 0.0), (0.0, 0.05 / radius, 0.0),
                            physicsClientId=c)
        sim.step(2.0)
        assert sim.object_on_table()
        assert np.linalg.norm(p.getBaseVelocity(body, physicsClientId=c)[0]) < 1e-3
    finally:
        sim.close()


@pytest.mark.parametrize(("category", "instance"), ALL, ids=IDS)
def test_spawn_settles_and_stays(client: int, tmp_path: Path, category: str,
                                 instance: int) -> None:
    model = make_object(category, instance)
    for seed in YAW_SEEDS:
        rng = np.random.default_rng(seed)
        yaw = float(rng.uniform(-math.pi, math.pi))
        xy = (float(rng.uniform(-0.3, 0.3)), float(rng.uniform(-0.3, 0.3)))
        spawned = spawn_object(client, model, xy, yaw, 0.0, tmp_path)
        body = spawned.body_id
        pos0, q0 = p.getBasePositionAndOrientation(body, physicsClientId=client)
        _step(client, 2.0)
        pos1, q1 = p.getBasePositionAndOrientation(body, physicsClientId=client)
        assert np.linalg.norm(np.subtract(pos1, pos0)) < 0.005, f"seed {seed} drifted"
        assert math.degrees(_rotation_angle(q0, q1)) < 3.0, f"seed {seed} rotated"
        # Resting on (not in, not above) the plane, with the designed yaw.
        lowest = min(_aabb(client, body, link)[0][2] for link in _links(client, body))
        assert -0.001 < lowest < 0.001
        yaw_now = p.getEulerFromQuaternion(q1)[2] - p.getEulerFromQuaternion(
            p.getQuaternionFromEuler(model.parts[0].rpy))[2]
        assert abs(math.remainder(yaw_now - yaw, 2.0 * math.pi)) < math.radians(3.0)
        p.removeBody(body, physicsClientId=client)


@pytest.mark.parametrize(("category", "instance"), ALL, ids=IDS)
def test_robot_part_is_graspable(client: int, tmp_path: Path, category: str,
                                 instance: int) -> None:
    model = make_object(category, instance)
    # Yaw 0 keeps the AABBs of the (axis-aligned) parts tight.
    spawned = spawn_object(client, model, (0.0, 0.0), 0.0, 0.0, tmp_path)
    graspable = []
    for link in robot_link_indices(spawned):
        lo, hi = _aabb(client, spawned.body_id, link)
        extent = hi - lo
        centre_z = 0.5 * (lo[2] + hi[2])
        if (min(extent[0], extent[1]) <= MAX_GRASP_WIDTH and centre_z >= MIN_GRASP_HEIGHT
                and extent.max() >= MIN_GRASP_LENGTH):
            graspable.append(link)
    assert graspable, f"{model.name}: no robot-labelled part fits the gripper"


def test_spawn_on_raised_table(client: int, tmp_path: Path) -> None:
    top = 0.72
    shape = p.createCollisionShape(p.GEOM_BOX, halfExtents=(0.4, 0.4, 0.02),
                                   physicsClientId=client)
    p.createMultiBody(0.0, shape, basePosition=(1.0, 0.0, top - 0.02), physicsClientId=client)
    spawned = spawn_object(client, make_object("kettle", 1), (1.0, 0.1), 0.7, top, tmp_path)
    lowest = min(_aabb(client, spawned.body_id, link)[0][2]
                 for link in _links(client, spawned.body_id))
    assert lowest == pytest.approx(top, abs=1e-3)


def test_human_region_centroid_matches_design(client: int, tmp_path: Path) -> None:
    for category, yaw in (("hammer", 0.4), ("mug", -1.2), ("scissors", 2.0), ("bottle", 0.0)):
        model = make_object(category)
        xy = (0.2, -0.1)
        spawned = spawn_object(client, model, xy, yaw, 0.0, tmp_path)
        centroid = human_region_centroid(client, spawned)
        human = model.human_parts
        masses = np.array([part.mass for part in human])
        local = (masses[:, None] * np.array([part.xyz for part in human])).sum(0) / masses.sum()
        c, s = math.cos(yaw), math.sin(yaw)
        expected = np.array([xy[0] + c * local[0] - s * local[1],
                             xy[1] + s * local[0] + c * local[1], local[2]])
        assert centroid.shape == (3,)
        assert np.allclose(centroid, expected, atol=1e-3), category
        p.removeBody(spawned.body_id, physicsClientId=client)


def test_urdf_paths_are_unique(client: int, tmp_path: Path) -> None:
    spawn_object(client, make_object("spoon", 0), (0.0, 0.0), 0.0, 0.0, tmp_path)
    spawn_object(client, make_object("spoon", 1), (0.5, 0.0), 0.0, 0.0, tmp_path)
    spawn_object(client, make_object("spoon", 1), (-0.5, 0.0), 0.0, 0.0, tmp_path)
    assert len(list(tmp_path.glob("*.urdf"))) == 3


def test_fall_is_reported_and_body_removed(tmp_path: Path) -> None:
    cid = p.connect(p.DIRECT)
    try:
        p.setGravity(0.0, 0.0, -9.81, physicsClientId=cid)
        with pytest.raises(RuntimeError, match="fell off"):
            spawn_object(cid, make_object("mug"), (0.0, 0.0), 0.0, 0.0, tmp_path)
        assert p.getNumBodies(physicsClientId=cid) == 0
    finally:
        p.disconnect(cid)


def test_tipping_is_reported(client: int, tmp_path: Path) -> None:
    steel = (0.7, 0.7, 0.7, 1.0)
    top_heavy = ObjectModel("lollipop", 0, (
        Part("foot", "box", (0.02, 0.02, 0.02), (0.0, 0.0, 0.01), (0, 0, 0), 0.01, "human",
             steel),
        Part("ball", "sphere", (0.03,), (0.12, 0.0, 0.05), (0, 0, 0), 0.4, "robot", steel),
    ))
    with pytest.raises(RuntimeError, match="tipped|still moving|fell"):
        spawn_object(client, top_heavy, (0.0, 0.0), 0.0, 0.0, tmp_path)


def test_spawned_object_type(client: int, tmp_path: Path) -> None:
    spawned = spawn_object(client, make_object("bottle"), (0.0, 0.0), 0.0, 0.0, tmp_path)
    assert isinstance(spawned, SpawnedObject)
    assert spawned.link_labels[-1] == "human"  # the bottle body is the base link
    assert human_link_indices(spawned) == (-1,)


def test_negative_settle_time_rejected(client: int, tmp_path: Path) -> None:
    with pytest.raises(ValueError):
        spawn_object(client, make_object("mug"), (0.0, 0.0), 0.0, 0.0, tmp_path, settle_s=-1.0)
