"""Tests of the paper's handover grasp ranking (world frame, m, rad)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from perception.exceptions import NoGraspError
from perception.grasp_selection import (
    GraspSelectionOptions,
    pairwise_scores,
    rank_grasps,
    split_regions,
)
from perception.types import Grasp

X = np.array([1.0, 0.0, 0.0])
Z = np.array([0.0, 0.0, 1.0])


def pose(position: np.ndarray, approach: np.ndarray) -> np.ndarray:
    """4x4 pose at ``position`` whose z axis is ``approach``."""
    z = np.asarray(approach, float) / np.linalg.norm(approach)
    helper = X if abs(z @ X) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    T = np.eye(4)
    T[:3, :3] = np.column_stack([x, np.cross(z, x), z])
    T[:3, 3] = position
    return T


def naive_split(pos, pc_human, pc_robot, eps):
    human, robot = [], []
    for i, p in enumerate(pos):
        in_h = any(np.linalg.norm(p - q) < eps for q in pc_human)
        in_r = any(np.linalg.norm(p - q) < eps for q in pc_robot)
        if in_h:
            human.append(i)
        elif in_r:
            robot.append(i)
    return human, robot


def naive_scores(T_robot, T_human, alpha):
    """Direct double loop over the paper's formulas (arccos of the clipped dot product)."""
    R, H = len(T_robot), len(T_human)
    d = np.empty((R, H))
    a = np.empty((R, H))
    for i in range(R):
        for j in range(H):
            d[i, j] = np.linalg.norm(T_robot[i][:3, 3] - T_human[j][:3, 3])
            zi = T_robot[i][:3, 2] / np.linalg.norm(T_robot[i][:3, 2])
            zj = T_human[j][:3, 2] / np.linalg.norm(T_human[j][:3, 2])
            a[i, j] = np.arccos(np.clip(zi @ zj, -1.0, 1.0))
    mu_d, sd_d = d.mean(), d.std()
    mu_a, sd_a = a.mean(), a.std()
    out = np.empty(R)
    for i in range(R):
        dd = sum((d[i, j] - mu_d) / sd_d if sd_d > 1e-9 else 0.0 for j in range(H)) / H
        aa = sum((a[i, j] - mu_a) / sd_a if sd_a > 1e-9 else 0.0 for j in range(H)) / H
        out[i] = alpha * dd + (1 - alpha) * aa
    return out


def line_scene(z_robot=(Z, X)):
    """Human grasps at x = 0, -1 (approach +z); robot grasps at x = 1, 2."""
    grasps = [
        Grasp(pose(np.array([0.0, 0, 0]), Z), 0.05, 0.9),
        Grasp(pose(np.array([-1.0, 0, 0]), Z), 0.05, 0.8),
        Grasp(pose(np.array([1.0, 0, 0]), z_robot[0]), 0.05, 0.7),
        Grasp(pose(np.array([2.0, 0, 0]), z_robot[1]), 0.05, 0.6),
    ]
    pc_human = np.array([[0.0, 0, 0], [-1.0, 0, 0]])
    pc_robot = np.array([[1.0, 0, 0], [2.0, 0, 0]])
    return grasps, pc_human, pc_robot


def test_hand_computed_scores():
    # Distances [[1, 2], [2, 3]]: mu 2, sigma sqrt(1/2), row means 1.5, 2.5 -> -+1/sqrt(2).
    # Angles [[0, 0], [pi/2, pi/2]]: mu pi/4, sigma pi/4 -> -1, +1.
    grasps, pc_h, pc_r = line_scene()
    ranking = rank_grasps(grasps, pc_h, pc_r)
    s = 0.5 * (1 / np.sqrt(2)) + 0.5 * 1.0
    np.testing.assert_allclose(ranking.scores, [s, -s], atol=1e-12)
    assert ranking.robot_indices == (3, 2)
    assert ranking.human_indices == (0, 1)
    assert ranking.grasps[0] is grasps[3]
    assert (ranking.n_candidates, ranking.n_human, ranking.n_robot) == (4, 2, 2)
    assert ranking.fallback is None


def test_scores_match_direct_loop_two_by_two():
    rng = np.random.default_rng(3)
    T_r = [pose(rng.normal(size=3) * 0.1, rng.normal(size=3)) for _ in range(2)]
    T_h = [pose(rng.normal(size=3) * 0.1, rng.normal(size=3)) for _ in range(2)]
    for alpha in (0.0, 0.3, 0.5, 1.0):
        np.testing.assert_allclose(
            pairwise_scores(np.array(T_r), np.array(T_h), alpha),
            naive_scores(T_r, T_h, alpha),
            atol=1e-9,
        )


def test_zero_sigma_terms_vanish():
    # All approach directions equal: the angle term is 0 and only distance counts.
    grasps, pc_h, pc_r = line_scene(z_robot=(Z, Z))
    ranking = rank_grasps(grasps, pc_h, pc_r)
    np.testing.assert_allclose(ranking.scores, [0.5 / np.sqrt(2), -0.5 / np.sqrt(2)], atol=1e-12)
    # One robot and one human grasp: both sigmas are zero, every score is 0.
    T = np.array([pose(np.zeros(3), Z)])
    np.testing.assert_array_equal(pairwise_scores(T, T + 0.0), [0.0])
    # Antiparallel approaches, all distances equal: both terms vanish without NaN.
    T_r = np.array([pose(np.array([1.0, 0, 0]), Z), pose(np.array([-1.0, 0, 0]), Z)])
    T_h = np.array([pose(np.zeros(3), -Z)])
    np.testing.assert_allclose(pairwise_scores(T_r, T_h), [0.0, 0.0], atol=1e-12)


def test_overlap_is_removed_from_robot_set():
    grasps = [
        Grasp(pose(np.array([0.0, 0, 0]), Z), 0.05),  # human only
        Grasp(pose(np.array([0.5, 0, 0]), X), 0.05),  # both regions
        Grasp(pose(np.array([1.0, 0, 0]), X), 0.05),  # robot only
    ]
    pc_h = np.array([[0.0, 0, 0], [0.49, 0, 0]])
    pc_r = np.array([[0.51, 0, 0], [1.0, 0, 0]])
    ranking = rank_grasps(grasps, pc_h, pc_r)
    assert ranking.human_indices == (0, 1)
    assert ranking.robot_indices == (2,)
    assert ranking.n_robot == 1
    h, r = split_regions([g.T_world_grasp[:3, 3] for g in grasps], pc_h, pc_r, 0.02)
    assert h.tolist() == [0, 1] and r.tolist() == [2]


def test_eps_is_strict_and_configurable():
    pos = np.array([[0.0199, 0, 0], [0.0201, 0, 0]])
    h, r = split_regions(pos, np.zeros((1, 3)), np.zeros((0, 3)), 0.02)
    assert h.tolist() == [0] and r.tolist() == []
    h, r = split_regions(pos, np.zeros((0, 3)), np.zeros((1, 3)), 0.05)
    assert h.tolist() == [] and r.tolist() == [0, 1]


def test_fallback_distance_to_human_centroid():
    grasps = [
        Grasp(pose(np.array([1.0, 0, 0]), Z), 0.05, 0.1),
        Grasp(pose(np.array([3.0, 0, 0]), Z), 0.05, 0.9),
        Grasp(pose(np.array([2.0, 0, 0]), Z), 0.05, 0.5),
    ]
    pc_r = np.array([[1.0, 0, 0], [2.0, 0, 0], [3.0, 0, 0]])
    pc_h = np.array([[-1.0, 0, 0], [-1.0, 2.0, 0]])  # centroid (-1, 1, 0), no grasp near it
    ranking = rank_grasps(grasps, pc_h, pc_r)
    assert ranking.robot_indices == (1, 2, 0)
    np.testing.assert_allclose(ranking.scores, np.hypot([4.0, 3.0, 2.0], 1.0))
    assert ranking.n_human == 0 and "centroid" in ranking.fallback


def test_fallback_grasp_quality_without_human_points():
    grasps = [
        Grasp(pose(np.array([1.0, 0, 0]), Z), 0.05, 0.1),
        Grasp(pose(np.array([2.0, 0, 0]), Z), 0.05, 0.9),
    ]
    ranking = rank_grasps(grasps, np.zeros((0, 3)), np.array([[1.0, 0, 0], [2.0, 0, 0]]))
    assert ranking.robot_indices == (1, 0)
    np.testing.assert_allclose(ranking.scores, [0.9, 0.1])
    assert "quality" in ranking.fallback


def test_no_robot_grasp_raises_with_counts():
    grasps, pc_h, _ = line_scene()
    with pytest.raises(NoGraspError, match=r"4 candidates, 2 in G_human, 0 within"):
        rank_grasps(grasps, pc_h, np.array([[10.0, 0, 0]]))
    # Every robot-region grasp is also a human-region grasp.
    with pytest.raises(NoGraspError, match=r"2 within 0.02 m .*\(2 of them also in G_human\)"):
        rank_grasps(grasps, pc_h, pc_h)
    with pytest.raises(NoGraspError, match="0 candidates"):
        rank_grasps([], pc_h, pc_h)


def test_invalid_inputs():
    grasps, pc_h, pc_r = line_scene()
    with pytest.raises(ValueError, match="pc_human"):
        rank_grasps(grasps, pc_h[:, :2], pc_r)
    with pytest.raises(ValueError, match="pc_robot"):
        rank_grasps(grasps, pc_h, np.array([[np.nan, 0, 0]]))
    bad = [Grasp(np.eye(3), 0.05), *grasps]
    with pytest.raises(ValueError, match=r"grasps\[0\]"):
        rank_grasps(bad, pc_h, pc_r)
    T_nan = np.eye(4)
    T_nan[0, 3] = np.nan
    with pytest.raises(ValueError, match="grasps"):
        rank_grasps([Grasp(T_nan, 0.05), *grasps], pc_h, pc_r)
    with pytest.raises(ValueError, match="positions"):
        split_regions(np.zeros((2, 2)), pc_h, pc_r, 0.02)
    with pytest.raises(ValueError, match="eps"):
        split_regions(np.zeros((2, 3)), pc_h, pc_r, 0.0)
    with pytest.raises(ValueError, match="T_human"):
        pairwise_scores(np.eye(4)[None], np.zeros((0, 4, 4)))
    with pytest.raises(ValueError, match="T_robot"):
        pairwise_scores(np.eye(4), np.eye(4)[None])
    with pytest.raises(ValueError, match="alpha"):
        pairwise_scores(np.eye(4)[None], np.eye(4)[None], alpha=1.5)
    with pytest.raises(ValueError, match="eps"):
        GraspSelectionOptions(eps=-0.01)
    with pytest.raises(ValueError, match="alpha"):
        GraspSelectionOptions(alpha=-0.1)


def test_2000_by_2000_pairs():
    rng = np.random.default_rng(0)

    def random_poses(n):
        T = np.tile(np.eye(4), (n, 1, 1))
        T[:, :3, :3] = Rotation.random(n, random_state=rng).as_matrix()
        T[:, :3, 3] = rng.uniform(-0.1, 0.1, (n, 3))
        return T

    T_r, T_h = random_poses(2000), random_poses(2000)
    scores = pairwise_scores(T_r, T_h)
    assert scores.shape == (2000,) and np.all(np.isfinite(scores))


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n=st.integers(1, 12),
    n_h=st.integers(0, 6),
    n_r=st.integers(1, 6),
    alpha=st.floats(0.0, 1.0),
)
def test_property_matches_naive_reference(seed, n, n_h, n_r, alpha):
    rng = np.random.default_rng(seed)
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, :3] = Rotation.random(n, random_state=rng).as_matrix()
    T[:, :3, 3] = rng.uniform(-0.05, 0.05, (n, 3))
    grasps = [Grasp(t, 0.04, float(rng.uniform())) for t in T]
    # Region points jittered around random grasp points, so some grasps fall in each region.
    pc_h = T[rng.integers(0, n, n_h), :3, 3] + rng.normal(scale=0.015, size=(n_h, 3))
    pc_r = T[rng.integers(0, n, n_r), :3, 3] + rng.normal(scale=0.015, size=(n_r, 3))
    opts = GraspSelectionOptions(alpha=alpha)
    human, robot = naive_split(T[:, :3, 3], pc_h, pc_r, opts.eps)
    if not robot:
        with pytest.raises(NoGraspError):
            rank_grasps(grasps, pc_h, pc_r, opts)
        return
    ranking = rank_grasps(grasps, pc_h, pc_r, opts)
    assert ranking.human_indices == tuple(human)
    assert sorted(ranking.robot_indices) == robot
    pairs = zip(ranking.grasps, ranking.robot_indices, strict=True)
    assert all(g is grasps[i] for g, i in pairs)
    assert np.all(np.diff(ranking.scores) <= 0)
    if human:
        expected = naive_scores(T[robot], T[human], alpha)
    elif n_h:
        expected = np.linalg.norm(T[robot, :3, 3] - pc_h.mean(axis=0), axis=1)
    else:
        expected = np.array([grasps[i].quality for i in robot])
    by_index = dict(zip(ranking.robot_indices, ranking.scores, strict=True))
    np.testing.assert_allclose([by_index[i] for i in robot], expected, atol=1e-9)
