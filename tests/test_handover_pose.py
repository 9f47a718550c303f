import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from perception.exceptions import NoFeasibleHandoverError
from perception.handover_pose import (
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
