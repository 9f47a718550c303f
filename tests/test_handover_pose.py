import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from perception.exceptions import NoFeasibleHandoverError
from perception.handover_pose import (
    HandoverPoseOptions,
    clear_of,
    closing_axis_lever,
    compute_handover_target,
    handover_direction,
    tool_orientations,
    tool_pose,
)
from perception.types import HumanKeypoints

PERSON = HumanKeypoints(shoulder=np.array([0.98, 0.18, 0.6]), elbow=np.array([0.98, 0.18, 0.3]),
                        wrist=np.array([0.98, 0.18, 0.04]), stamp=0.0)


def unit(v):
    return np.asarray(v, float) / np.linalg.norm(v)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(-1, 1), min_size=3, max_size=3), st.floats(-np.pi, np.pi),
       st.integers(1, 16))
def test_orientations_map_the_object_axis_onto_the_direction(v, yaw, n):
    if np.linalg.norm(v) < 1e-2:
        return
    d = np.array([np.cos(yaw), np.sin(yaw), 0.0])
    Rs = tool_orientations(np.asarray(v), d, n)
    assert len(Rs) == n
    for R in Rs:
        assert np.allclose(R @ R.T, np.eye(3), atol=1e-9)
        assert np.allclose(R @ unit(v), d, atol=1e-9)
    align = [R[:, 2] @ d for R in Rs]
    assert all(a >= b - 1e-12 for a, b in zip(align, align[1:], strict=False))


@pytest.mark.parametrize("v", [[-1.0, 0.0, 1e-161], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
def test_an_object_axis_opposite_the_direction_is_turned_onto_it(v):
    """Rotation.align_vectors gives an arbitrary rotation for opposite vectors (found by the
    property test above)."""
    d = np.array([1.0, 0.0, 0.0]) if v[0] else np.array([0.0, 1.0, 0.0])
    for R in tool_orientations(np.asarray(v), d, 4):
        assert np.allclose(R @ unit(v), d, atol=1e-9)
        assert np.allclose(R @ R.T, np.eye(3), atol=1e-9) and np.linalg.det(R) > 0


def test_tool_pose_puts_the_human_region_at_the_hand():
    R = tool_orientations(np.array([0.1, 0, 0.02]), np.array([1.0, 0, 0]), 4)[0]
    c_h = np.array([0.05, 0.0, 0.01])
    hand = np.array([0.6, 0.1, 0.3])
    T = tool_pose(R, c_h, hand)
    assert np.allclose(T[:3, :3] @ c_h + T[:3, 3], hand)


def test_direction_points_to_the_person_horizontally():
    d = handover_direction(PERSON, np.array([0.6, 0.1, 0.3]))
    assert d[2] == 0 and d[0] > 0.9


def test_cheapest_reachable_posture_is_chosen():
    calls = []

    def reach(T):
        calls.append(T)
        # a robot that reaches only within 0.75 m of its base
        return np.zeros(7) if np.linalg.norm(T[:3, 3]) < 0.75 else None

    c_h, c_r = np.array([0.06, 0, 0.03]), np.array([0.0, 0, 0.03])
    target = compute_handover_target(PERSON, np.zeros(3), c_h, c_r, reach, table_top=0.0)
    assert np.linalg.norm(target.T_world_tool[:3, 3]) < 0.75
    # the person's region centre lands on the hand point, the object clear of the table
    T = target.T_world_tool
    for c in (c_h, c_r):
        assert (T[:3, :3] @ c + T[:3, 3])[2] >= 0.05 - 1e-9
    assert np.allclose(T[:3, :3] @ c_h + T[:3, 3], target.hand_point, atol=1e-9)
    # and the object's axis points at the person
    v = T[:3, :3] @ (c_h - c_r)
    assert unit(v) @ handover_direction(PERSON, target.hand_point) > 0.999
    assert target.cost >= target.details["unconstrained_cost"]


def test_unreachable_everywhere_raises():
    with pytest.raises(NoFeasibleHandoverError):
        compute_handover_target(PERSON, np.zeros(3), np.array([0.05, 0, 0]), np.zeros(3),
                                lambda T: None, table_top=0.0)


def test_closing_axis_lever_is_the_weight_torque_about_the_pads_axis():
    com = np.array([0.0, 0.0, 0.12])  # the object hangs 12 cm along the approach
    # approach horizontal, closing axis horizontal: the weight turns it about the closing axis
    R_flat = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    # same approach, closing axis vertical: the weight turns it about an axis across the pads
    R_up = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])
    for R in (R_flat, R_up):
        assert np.allclose(R @ R.T, np.eye(3)) and np.isclose(np.linalg.det(R), 1.0)
    assert closing_axis_lever(R_flat, com) == pytest.approx(0.12)
    assert closing_axis_lever(R_up, com) == pytest.approx(0.0, abs=1e-12)
    # hanging straight down from the grasp, the weight twists nothing
    R_down = np.diag([1.0, -1.0, -1.0])
    assert closing_axis_lever(R_down, com) == pytest.approx(0.0, abs=1e-12)


@settings(max_examples=40, deadline=None)
@given(st.lists(st.floats(-1, 1), min_size=3, max_size=3),
       st.lists(st.floats(-0.2, 0.2), min_size=3, max_size=3), st.floats(-np.pi, np.pi),
       st.integers(2, 16))
def test_rolls_with_equal_room_come_least_twisted_first(v, com, yaw, n):
    if np.linalg.norm(v) < 1e-2:
        return
    d = np.array([np.cos(yaw), np.sin(yaw), 0.0])
    plain = tool_orientations(np.asarray(v), d, n)
    Rs = tool_orientations(np.asarray(v), d, n, com_tool=np.asarray(com), tie=0.1)
    assert len(Rs) == n
    best = plain[0][:, 2] @ d
    near = [R for R in Rs if R[:, 2] @ d >= best - 0.1]
    assert all(np.allclose(a, b) for a, b in zip(Rs, near, strict=False))  # the tie first
    levers = [closing_axis_lever(R, com) for R in near]
    assert all(a <= b + 1e-12 for a, b in zip(levers, levers[1:], strict=False))
    rest = Rs[len(near):]
    align = [R[:, 2] @ d for R in rest]
    assert all(a >= b - 1e-12 for a, b in zip(align, align[1:], strict=False))


def _bottle_by_its_cap():
    """A bottle held top-down by its cap: the body 12 cm further along the approach."""
    c_r = np.array([0.0, 0.0, 0.0])
    c_h = np.array([0.0, 0.0, 0.12])
    points = np.array([[0.0, 0.0, z] for z in np.linspace(-0.01, 0.2, 22)])
    return c_h, c_r, points


def test_a_heavy_object_is_served_with_its_weight_across_the_pads():
    c_h, c_r, points = _bottle_by_its_cap()

    def reach(T):
        return np.zeros(7) if np.linalg.norm(T[:3, 3]) < 0.9 else None

    plain = compute_handover_target(PERSON, np.zeros(3), c_h, c_r, reach, 0.0, points)
    heavy = compute_handover_target(PERSON, np.zeros(3), c_h, c_r, reach, 0.0, points,
                                    mass=0.9)
    com = points.mean(axis=0)
    limit = HandoverPoseOptions().max_twist_torque / (0.9 * 9.81)
    assert heavy.details["twist_limited"]
    assert heavy.details["closing_axis_lever_m"] <= limit
    assert closing_axis_lever(heavy.T_world_tool[:3, :3], com) <= limit
    # its far end is dipped towards the person, and the posture is the same
    assert heavy.details["dip_deg"] == 30.0 and plain.details["dip_deg"] == 0.0
    v = heavy.T_world_tool[:3, :3] @ (c_h - c_r)
    assert np.degrees(np.arcsin(-unit(v)[2])) == pytest.approx(30.0)
    assert heavy.posture == plain.posture
    # a light object is served level, as the paper has it
    light = compute_handover_target(PERSON, np.zeros(3), c_h, c_r, reach, 0.0, points,
                                    mass=0.05)
    assert light.details["dip_deg"] == 0.0 and light.details["twist_limited"]


def test_the_twist_limit_is_dropped_only_when_nothing_else_can_be_served():
    c_h, c_r, points = _bottle_by_its_cap()
    com = points.mean(axis=0)

    def reach(T):  # only rotations that twist the object are reachable
        return np.zeros(7) if closing_axis_lever(T[:3, :3], com) > 0.05 else None

    target = compute_handover_target(PERSON, np.zeros(3), c_h, c_r, reach, 0.0, points,
                                     mass=0.9)
    assert not target.details["twist_limited"]
    assert target.details["closing_axis_lever_m"] > 0.05
    with pytest.raises(ValueError, match="mass"):
        compute_handover_target(PERSON, np.zeros(3), c_h, c_r, reach, 0.0, points,
                                mass=float("nan"))


def test_each_distinct_pose_is_asked_of_the_ik_once_over_every_pass():
    c_h, c_r, points = _bottle_by_its_cap()
    asked: list[bytes] = []

    def reach(T):  # nothing reachable: every pass runs to its budget
        asked.append(np.asarray(T, float).tobytes())
        return None

    with pytest.raises(NoFeasibleHandoverError, match="within 39 IK queries"):
        compute_handover_target(PERSON, np.zeros(3), c_h, c_r, reach, 0.0, points, mass=0.9)
    assert asked and len(asked) == len(set(asked))
    # bounded: the passes stop at max_ik - nearer_ik, the nearer hand points take the rest
    assert len(asked) <= HandoverPoseOptions().max_ik
    with pytest.raises(ValueError, match="nearer_ik < max_ik"):
        HandoverPoseOptions(max_ik=10, nearer_ik=10)


def test_with_no_posture_servable_the_hand_comes_nearer_the_robot():
    """A robot that cannot reach any posture's hand point serves the cheapest postures moved
    towards it (the person leans in), and says so."""
    from perception.ergonomics import evaluate_postures

    c_h, c_r = np.array([0.06, 0, 0.03]), np.array([0.0, 0, 0.03])
    grid = evaluate_postures(PERSON, np.zeros(3), HandoverPoseOptions().arm)
    x_min = float(grid.hand_points[:, 0].min())  # the robot is at -x from the person

    def short_of_every_posture(T):
        return np.zeros(7) if (T[:3, :3] @ c_h + T[:3, 3])[0] < x_min - 0.01 else None

    plain = compute_handover_target(PERSON, np.zeros(3), c_h, c_r,
                                    lambda T: np.zeros(7), 0.0)
    assert plain.details["relaxed"] == "none" and plain.details["nearer_m"] == 0
    with pytest.raises(NoFeasibleHandoverError, match="nearer the robot"):
        compute_handover_target(PERSON, np.zeros(3), c_h, c_r, short_of_every_posture, 0.0,
                                options=HandoverPoseOptions(nearer_m=(0.005,)))
    opts = HandoverPoseOptions(nearer_m=(0.005, 0.5))
    target = compute_handover_target(PERSON, np.zeros(3), c_h, c_r, short_of_every_posture,
                                     0.0, options=opts)
    assert "nearer" in str(target.details["relaxed"]) and target.details["nearer_m"] == 0.5
    assert target.hand_point[0] < x_min - 0.01
    assert target.details["ik_queries"] > 0


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3),
       st.lists(st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3), max_size=4),
       st.floats(0.0, 0.3))
def test_a_pose_is_clear_of_refused_ones_by_its_position_alone(position, refused, clearance):
    T = np.eye(4)
    T[:3, :3] = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # any rotation
    T[:3, 3] = position
    pts = np.array(refused, float).reshape(-1, 3)
    expected = all(np.linalg.norm(np.asarray(position) - q) >= clearance for q in pts)
    assert clear_of(T, pts, clearance) == expected


def test_a_refused_pose_and_its_neighbourhood_are_not_clear():
    T = np.eye(4)
    T[:3, 3] = [0.7, 0.1, 0.3]
    refused = np.array([[0.7, 0.1, 0.3]])
    assert not clear_of(T, refused, 0.05)
    T[:3, 3] = [0.74, 0.1, 0.3]
    assert not clear_of(T, refused, 0.05)
    T[:3, 3] = [0.76, 0.1, 0.3]
    assert clear_of(T, refused, 0.05)
    assert clear_of(T, np.zeros((0, 3)), 0.05)  # nothing refused yet
    with pytest.raises(ValueError, match="clearance"):
        clear_of(T, refused, -0.01)
