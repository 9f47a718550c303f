"""Tests of the paper's handover-grasp success test (world frame, m)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from perception.handover_metric import HandoverGraspSuccess, handover_grasp_success
from perception.types import Grasp
from tests.test_grasp_selection import pose

X = np.array([1.0, 0.0, 0.0])


def handle(n=500, seed=0) -> np.ndarray:
    """The person's region: a 10 x 3 x 3 cm handle from x = 0.05 to x = 0.15."""
    rng = np.random.default_rng(seed)
    return rng.uniform([0.05, -0.015, -0.015], [0.15, 0.015, 0.015], (n, 3))


def test_approach_from_the_far_side_succeeds():
    # Gripper at x < 0 moving along +x: the handle lies beyond the grasp point.
    result = handover_grasp_success(Grasp(pose(np.zeros(3), X), 0.04), handle())
    assert result == HandoverGraspSuccess(success=True, p=1.0, in_human_region=False)


def test_approach_from_the_persons_side_fails():
    # Gripper coming from the handle's side (moving along -x): the handle is behind the plane.
    result = handover_grasp_success(pose(np.zeros(3), -X), handle())
    assert not result.success and result.p == 0.0 and not result.in_human_region


def test_sideways_approach_splits_the_region():
    result = handover_grasp_success(pose([0.1, 0.0, 0.0], [0.0, 0.0, -1.0]), handle(2000),
                                    n=1000, eps=1e-4)
    assert 0.35 < result.p < 0.65 and not result.success


def test_grasp_in_the_human_region_fails():
    cloud = np.vstack([handle(), [[0.015, 0.0, 0.0]]])  # one region point 15 mm from the grasp
    result = handover_grasp_success(pose(np.zeros(3), X), cloud)
    assert result.in_human_region and result.p > 0.8 and not result.success
    # a looser threshold puts the same grasp outside the region
    assert handover_grasp_success(pose(np.zeros(3), X), cloud, eps=0.01).success


def test_thresholds_are_strict():
    # Four of five points beyond the plane and one on it: p = 0.8 exactly, which is no success.
    cloud = np.array([[0.1, 0, 0], [0.2, 0, 0], [0.3, 0, 0], [0.4, 0, 0], [0.0, 0.1, 0]])
    result = handover_grasp_success(pose(np.zeros(3), X), cloud, n=5)
    assert result.p == pytest.approx(0.8) and not result.success
    assert handover_grasp_success(pose(np.zeros(3), X), cloud, n=5, p_min=0.79).success
    # a region point exactly eps away is outside the region (||T - p|| < eps is required)
    edge = np.array([[0.02, 0.0, 0.0]])
    assert not handover_grasp_success(pose(np.zeros(3), X), edge, eps=0.02).in_human_region


def test_sampling_with_replacement_and_seed():
    cloud = np.array([[0.1, 0, 0], [-0.1, 0, 0], [0.0, 0.1, 0]])
    a = handover_grasp_success(pose(np.zeros(3), X), cloud, n=100, rng=3)
    b = handover_grasp_success(pose(np.zeros(3), X), cloud, n=100,
                               rng=np.random.default_rng(3))
    assert a == b and 0.0 < a.p < 1.0 and (a.p * 100) == int(a.p * 100)
    ps = {handover_grasp_success(pose(np.zeros(3), X), cloud, n=100, rng=s).p for s in range(5)}
    assert len(ps) > 1


def test_invalid_inputs():
    g = pose(np.zeros(3), X)
    cloud = handle(10)
    with pytest.raises(ValueError, match="pc_human"):
        handover_grasp_success(g, np.zeros((0, 3)))
    with pytest.raises(ValueError, match="pc_human"):
        handover_grasp_success(g, cloud[:, :2])
    with pytest.raises(ValueError, match="pc_human"):
        handover_grasp_success(g, np.array([[np.nan, 0, 0]]))
    with pytest.raises(ValueError, match="shape"):
        handover_grasp_success(np.eye(3), cloud)
    with pytest.raises(ValueError, match="NaN"):
        handover_grasp_success(np.full((4, 4), np.nan), cloud)
    with pytest.raises(ValueError, match="approach"):
        handover_grasp_success(np.zeros((4, 4)), cloud)
    for kwargs, word in (({"n": 0}, "n must"), ({"n": 2.5}, "n must"), ({"p_min": 1.5}, "p_min"),
                         ({"eps": 0.0}, "eps"), ({"rng": "x"}, "rng")):
        with pytest.raises(ValueError, match=word):
            handover_grasp_success(g, cloud, **kwargs)


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    m=st.integers(1, 40),
    n=st.integers(1, 60),
    p_min=st.floats(0.0, 1.0),
    eps=st.floats(0.001, 0.05),
)
def test_property_share_and_success(seed, m, n, p_min, eps):
    rng = np.random.default_rng(seed)
    T = np.eye(4)
    T[:3, :3] = Rotation.random(random_state=rng).as_matrix()
    T[:3, 3] = rng.uniform(-0.05, 0.05, 3)
    cloud = rng.uniform(-0.1, 0.1, (m, 3))
    result = handover_grasp_success(T, cloud, n=n, p_min=p_min, rng=seed, eps=eps)
    assert 0.0 <= result.p <= 1.0
    assert abs(result.p * n - round(result.p * n)) < 1e-9  # a share of n draws
    near = any(np.linalg.norm(q - T[:3, 3]) < eps for q in cloud)
    assert result.in_human_region == near
    assert result.success == (result.p > p_min and not near)
    if n == m:  # every point drawn once: p is the plain share over PC_human
        beyond = sum(float((q - T[:3, 3]) @ T[:3, 2]) > 0.0 for q in cloud)
        assert result.p == pytest.approx(beyond / m)
