"""Tests of the paper's handover grasp ranking and its ablation modes (world frame, m, rad).

The references below are plain transcriptions of the paper's equations: loops over grasps and
pairs, arccos of the clipped dot product, population standard deviations.
"""

from __future__ import annotations

import math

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
    score_grasps,
    split_by_regions,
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


def naive_d(Ti, Tj):
    return float(np.linalg.norm(Ti[:3, 3] - Tj[:3, 3]))


def naive_theta(Ti, Tj):
    zi = Ti[:3, 2] / np.linalg.norm(Ti[:3, 2])
    zj = Tj[:3, 2] / np.linalg.norm(Tj[:3, 2])
    return math.acos(max(-1.0, min(1.0, float(zi @ zj))))


def naive_mean_std(values):
    mu = sum(values) / len(values)
    return mu, math.sqrt(sum((v - mu) ** 2 for v in values) / len(values))


def naive_pair_walk(T, alpha):
    """A1 as written: pair scores over i < j, pairs by decreasing score (ties: smaller pair
    first), each grasp listed at its first pair. Returns [(new grasps, pair score)] per step."""
    n = len(T)
    pairs = [(i, j) for i in range(n) for j in range(i + 1, n)]
    d = {p: naive_d(T[p[0]], T[p[1]]) for p in pairs}
    a = {p: naive_theta(T[p[0]], T[p[1]]) for p in pairs}
    mu_d, sd_d = naive_mean_std(list(d.values()))
    mu_a, sd_a = naive_mean_std(list(a.values()))
    score = {
        p: alpha * ((d[p] - mu_d) / sd_d if sd_d > 1e-9 else 0.0)
        + (1 - alpha) * ((a[p] - mu_a) / sd_a if sd_a > 1e-9 else 0.0)
        for p in pairs
    }
    steps, seen = [], set()
    for p in sorted(pairs, key=lambda q: (-score[q], q)):
        new = {k for k in p if k not in seen}
        if new:
            steps.append((new, score[p]))
            seen |= new
    return steps


def random_poses(rng, n, spread=0.1):
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, :3] = Rotation.random(n, random_state=rng).as_matrix()
    T[:, :3, 3] = rng.uniform(-spread, spread, (n, 3))
    return T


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
    with pytest.raises(ValueError, match="precision"):
        GraspSelectionOptions(precision="float16")
    with pytest.raises(ValueError, match="precision"):
        score_grasps(np.eye(4)[None], np.eye(4)[None], precision="half")
    with pytest.raises(ValueError, match="human_grasps"):
        score_grasps(np.eye(4)[None], [])
    with pytest.raises(ValueError, match="robot_grasps"):
        score_grasps(np.zeros((1, 4, 4)), np.eye(4)[None])  # zero approach axis
    with pytest.raises(ValueError, match="mode"):
        rank_grasps(grasps, pc_h, pc_r, mode="A4")
    with pytest.raises(ValueError, match="rng"):
        rank_grasps(grasps, pc_h, pc_r, mode="B1", rng=0.5)


def test_2000_by_2000_pairs():
    rng = np.random.default_rng(0)
    T_r, T_h = random_poses(rng, 2000), random_poses(rng, 2000)
    scores = pairwise_scores(T_r, T_h)
    assert scores.shape == (2000,) and np.all(np.isfinite(scores))
    # "auto" is float32 at this size; it stays within the documented tolerance of float64.
    np.testing.assert_allclose(scores, pairwise_scores(T_r, T_h, precision="float64"),
                               atol=1e-4)


def test_score_grasps_takes_grasps_or_poses():
    rng = np.random.default_rng(1)
    T_r, T_h = random_poses(rng, 5), random_poses(rng, 4)
    expected = naive_scores(T_r, T_h, 0.3)
    np.testing.assert_allclose(score_grasps(T_r, T_h, 0.3), expected, atol=1e-12)
    as_grasps = score_grasps([Grasp(t, 0.04) for t in T_r], [Grasp(t, 0.04) for t in T_h], 0.3)
    np.testing.assert_allclose(as_grasps, expected, atol=1e-12)
    # unnormalised approach axes are normalised first
    T_r[:, :3, 2] *= 3.0
    np.testing.assert_allclose(score_grasps(T_r, T_h, 0.3), expected, atol=1e-12)


@pytest.mark.parametrize("n_r, n_h", [(600, 500), (1100, 1000)])  # float32, then two threads
def test_float32_tolerance_against_float64(n_r, n_h):
    rng = np.random.default_rng(n_r)
    T_r, T_h = random_poses(rng, n_r), random_poses(rng, n_h)
    exact = score_grasps(T_r, T_h, precision="float64")
    fast = score_grasps(T_r, T_h, precision="float32")
    np.testing.assert_allclose(fast, exact, atol=1e-4)
    np.testing.assert_array_equal(score_grasps(T_r, T_h), fast)  # "auto" is float32 here
    np.testing.assert_allclose(score_grasps(T_r[:40], T_h[:30], precision="float64"),
                               naive_scores(T_r[:40], T_h[:30], 0.5), atol=1e-10)


def test_float32_ill_conditioned_spreads_are_recomputed_exactly():
    rng = np.random.default_rng(5)
    n_r, n_h = 700, 500
    # Two tight clusters 0.3 m apart: every distance is 0.3 m within 0.1 %, so the one-pass
    # spread is dominated by rounding; one shared approach direction: the angle spread is 0.
    z = rng.normal(size=3)
    z /= np.linalg.norm(z)
    T_r, T_h = random_poses(rng, n_r), random_poses(rng, n_h)
    T_r[:, :3, 3] = [0.3, 0.0, 0.0] + rng.normal(scale=1e-4, size=(n_r, 3))
    T_h[:, :3, 3] = rng.normal(scale=1e-4, size=(n_h, 3))
    for T in (T_r, T_h):
        T[:, :3, :3] = [pose(np.zeros(3), z)[:3, :3]] * len(T)
    fast = score_grasps(T_r, T_h, precision="float32")
    exact = score_grasps(T_r, T_h, precision="float64")
    np.testing.assert_allclose(fast, exact, atol=1e-9)
    np.testing.assert_allclose(fast, 0.5 * score_grasps(T_r, T_h, alpha=1.0), atol=1e-9)
    assert np.std(fast) > 0.1  # the distance term is there, standardised


def test_float32_coincident_points_are_summed_exactly():
    rng = np.random.default_rng(6)
    T_r, T_h = random_poses(rng, 600), random_poses(rng, 500)
    T_r[:50, :3, 3] = T_h[:50, :3, 3]  # products may round below zero: rows redone in float64
    fast = score_grasps(T_r, T_h, precision="float32")
    assert np.all(np.isfinite(fast))
    np.testing.assert_allclose(fast, score_grasps(T_r, T_h, precision="float64"), atol=1e-4)


def test_identical_grasps_have_zero_spread():
    T = np.array([pose(np.array([0.1, 0.2, 0.3]), np.array([1.0, 2.0, 2.0]))] * 6)
    for precision in ("float64", "float32"):
        np.testing.assert_array_equal(score_grasps(T, T[:4], precision=precision), np.zeros(6))
    grasps = [Grasp(t, 0.04) for t in T[:3]]
    ranking = rank_grasps(grasps, np.zeros((0, 3)), np.zeros((0, 3)), mode="A1", rng=3)
    assert set(ranking.pair) == {0, 1} and ranking.ranked_indices[2] == 2
    np.testing.assert_array_equal(ranking.scores, np.zeros(3))


# --------------------------------------------------------------------------- ablation modes


def test_split_by_regions_takes_grasps_poses_or_points():
    grasps, pc_h, pc_r = line_scene()
    poses = np.array([g.T_world_grasp for g in grasps])
    expected = ([0, 1], [2, 3])
    for arg in (grasps, poses, poses[:, :3, 3]):
        h, r = split_by_regions(arg, pc_h, pc_r)
        assert (h.tolist(), r.tolist()) == expected
    with pytest.raises(ValueError, match="grasps"):
        split_by_regions(np.zeros((2, 4)), pc_h, pc_r)


def test_b2_is_a3_and_the_default():
    grasps, pc_h, pc_r = line_scene()
    default = rank_grasps(grasps, pc_h, pc_r)
    b2 = rank_grasps(grasps, pc_h, pc_r, mode="B2")
    assert default.ranked_indices == b2.ranked_indices == default.robot_indices == (3, 2)
    np.testing.assert_array_equal(default.scores, b2.scores)
    assert default.mode == "A3" and b2.mode == "B2" and default.pair is None


def test_a2_ranks_everything_outside_the_human_region():
    # Grasp 4 is near neither region: A2 ranks it, A3 does not.
    grasps, pc_h, pc_r = line_scene()
    grasps.append(Grasp(pose(np.array([3.0, 0, 0]), X), 0.05, 0.5))
    ranking = rank_grasps(grasps, pc_h, pc_r, mode="A2")
    poses = np.array([g.T_world_grasp for g in grasps])
    expected = naive_scores(poses[[2, 3, 4]], poses[[0, 1]], 0.5)
    assert ranking.ranked_indices == (4, 3, 2)
    np.testing.assert_allclose(ranking.scores, expected[[2, 1, 0]], atol=1e-12)
    assert ranking.robot_indices == (2, 3) and ranking.n_robot == 2
    assert rank_grasps(grasps, pc_h, pc_r).ranked_indices == (3, 2)


def test_a2_empty_sets():
    grasps, pc_h, pc_r = line_scene()
    with pytest.raises(NoGraspError, match="A2: every candidate is in G_human"):
        rank_grasps(grasps[:2], pc_h, pc_r, mode="A2")
    far = np.array([[-10.0, 0, 0]])  # PC_human with no grasp near it: centroid fallback
    ranking = rank_grasps(grasps, far, pc_r, mode="A2")
    assert ranking.n_human == 0 and "centroid" in ranking.fallback
    assert ranking.ranked_indices == (3, 2, 0, 1)
    ranking = rank_grasps(grasps, np.zeros((0, 3)), pc_r, mode="A2")
    assert "quality" in ranking.fallback and ranking.ranked_indices == (0, 1, 2, 3)


def test_a1_hand_computed_pair():
    # Three grasps on a line; the far pair (0, 2) has the largest distance and angle.
    grasps = [
        Grasp(pose(np.array([0.0, 0, 0]), Z), 0.05),
        Grasp(pose(np.array([1.0, 0, 0]), X), 0.05),
        Grasp(pose(np.array([3.0, 0, 0]), -Z), 0.05),
    ]
    ranking = rank_grasps(grasps, np.zeros((0, 3)), np.zeros((0, 3)), mode="A1", rng=0)
    assert set(ranking.pair) == {0, 2} and ranking.ranked_indices[2] == 1
    assert ranking.ranked_indices[:2] == ranking.pair
    # pairs (0,1), (0,2), (1,2): d = 1, 3, 2 and theta = pi/2, pi, pi/2
    d = np.array([1.0, 3.0, 2.0])
    a = np.array([np.pi / 2, np.pi, np.pi / 2])
    p = 0.5 * (d - d.mean()) / d.std() + 0.5 * (a - a.mean()) / a.std()
    np.testing.assert_allclose(ranking.scores, [p[1], p[1], p[2]], atol=1e-7)


def test_a1_single_and_empty():
    g = Grasp(pose(np.zeros(3), Z), 0.05)
    ranking = rank_grasps([g], np.zeros((0, 3)), np.zeros((0, 3)), mode="A1")
    assert ranking.ranked_indices == (0,) and ranking.pair is None
    assert "single candidate" in ranking.fallback
    with pytest.raises(NoGraspError, match="0 candidates, mode A1"):
        rank_grasps([], np.zeros((0, 3)), np.zeros((0, 3)), mode="A1")


def test_a1_and_b1_are_deterministic_for_a_seed():
    rng = np.random.default_rng(2)
    T = random_poses(rng, 12)
    grasps = [Grasp(t, 0.04) for t in T]
    pc_r = T[:, :3, 3]  # every grasp in G_robot
    none = np.zeros((0, 3))
    for mode in ("A1", "B1"):
        first = rank_grasps(grasps, none, pc_r, mode=mode, rng=7)
        again = rank_grasps(grasps, none, pc_r, mode=mode, rng=np.random.default_rng(7))
        assert first.ranked_indices == again.ranked_indices
        np.testing.assert_array_equal(first.scores, again.scores)
        orders = {rank_grasps(grasps, none, pc_r, mode=mode, rng=s).ranked_indices
                  for s in range(20)}
        assert len(orders) > 1
    firsts = {rank_grasps(grasps, none, pc_r, mode="A1", rng=s).ranked_indices[0]
              for s in range(20)}
    assert len(firsts) == 2  # the coin picks either grasp of the same best pair


def test_b1_is_a_permutation_of_g_robot():
    grasps, pc_h, pc_r = line_scene()
    ranking = rank_grasps(grasps, pc_h, pc_r, mode="B1", rng=4)
    assert sorted(ranking.ranked_indices) == [2, 3]
    assert ranking.robot_indices == ranking.ranked_indices
    assert np.all(np.diff(ranking.scores) <= 0)
    assert np.all((ranking.scores >= 0) & (ranking.scores < 1))
    with pytest.raises(NoGraspError, match="no grasp in the robot region"):
        rank_grasps(grasps, pc_h, np.zeros((0, 3)), mode="B1")


def random_scene(seed, n, n_h, n_r):
    rng = np.random.default_rng(seed)
    T = random_poses(rng, n, 0.05)
    grasps = [Grasp(t, 0.04, float(rng.uniform())) for t in T]
    # Region points jittered around random grasp points, so some grasps fall in each region.
    pc_h = T[rng.integers(0, n, n_h), :3, 3] + rng.normal(scale=0.015, size=(n_h, 3))
    pc_r = T[rng.integers(0, n, n_r), :3, 3] + rng.normal(scale=0.015, size=(n_r, 3))
    return T, grasps, pc_h, pc_r


def naive_region_scores(T, grasps, ranked, human, pc_h, alpha):
    if human:
        return naive_scores(T[ranked], T[human], alpha)
    if len(pc_h):
        return np.linalg.norm(T[ranked, :3, 3] - pc_h.mean(axis=0), axis=1)
    return np.array([grasps[i].quality for i in ranked])


SCENE = dict(
    seed=st.integers(0, 2**32 - 1),
    n=st.integers(1, 12),
    n_h=st.integers(0, 6),
    n_r=st.integers(1, 6),
    alpha=st.floats(0.0, 1.0),
)


@settings(max_examples=40, deadline=None)
@given(**SCENE)
def test_property_a2_matches_naive_reference(seed, n, n_h, n_r, alpha):
    T, grasps, pc_h, pc_r = random_scene(seed, n, n_h, n_r)
    opts = GraspSelectionOptions(alpha=alpha)
    human, _ = naive_split(T[:, :3, 3], pc_h, pc_r, opts.eps)
    outside = [i for i in range(n) if i not in human]
    if not outside:
        with pytest.raises(NoGraspError):
            rank_grasps(grasps, pc_h, pc_r, opts, mode="A2")
        return
    ranking = rank_grasps(grasps, pc_h, pc_r, opts, mode="A2")
    assert sorted(ranking.ranked_indices) == outside
    assert np.all(np.diff(ranking.scores) <= 0)
    expected = naive_region_scores(T, grasps, outside, human, pc_h, alpha)
    by_index = dict(zip(ranking.ranked_indices, ranking.scores, strict=True))
    np.testing.assert_allclose([by_index[i] for i in outside], expected, atol=1e-9)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(2, 9), alpha=st.floats(0.0, 1.0),
       coin=st.integers(0, 2**16))
def test_property_a1_matches_naive_pair_walk(seed, n, alpha, coin):
    rng = np.random.default_rng(seed)
    T = random_poses(rng, n, 0.05)
    grasps = [Grasp(t, 0.04) for t in T]
    ranking = rank_grasps(grasps, np.zeros((0, 3)), np.zeros((0, 3)),
                          GraspSelectionOptions(alpha=alpha), mode="A1", rng=coin)
    steps = naive_pair_walk(T, alpha)
    assert set(ranking.pair) == steps[0][0] and ranking.ranked_indices[:2] == ranking.pair
    k = 0
    for members, score in steps:  # the walk, step by step (a coin orders two new grasps)
        assert set(ranking.ranked_indices[k : k + len(members)]) == members
        np.testing.assert_allclose(ranking.scores[k : k + len(members)], score, atol=1e-9)
        k += len(members)
    assert k == n and sorted(ranking.ranked_indices) == list(range(n))


@settings(max_examples=30, deadline=None)
@given(**SCENE)
def test_property_b1_permutes_g_robot(seed, n, n_h, n_r, alpha):
    T, grasps, pc_h, pc_r = random_scene(seed, n, n_h, n_r)
    _, robot = naive_split(T[:, :3, 3], pc_h, pc_r, 0.02)
    if not robot:
        with pytest.raises(NoGraspError):
            rank_grasps(grasps, pc_h, pc_r, mode="B1", rng=seed)
        return
    ranking = rank_grasps(grasps, pc_h, pc_r, mode="B1", rng=seed)
    assert sorted(ranking.ranked_indices) == robot
    assert ranking.ranked_indices == rank_grasps(grasps, pc_h, pc_r, mode="B1",
                                                 rng=seed).ranked_indices


@settings(max_examples=60, deadline=None)
@given(**SCENE)
def test_property_matches_naive_reference(seed, n, n_h, n_r, alpha):
    T, grasps, pc_h, pc_r = random_scene(seed, n, n_h, n_r)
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
    expected = naive_region_scores(T, grasps, robot, human, pc_h, alpha)
    by_index = dict(zip(ranking.robot_indices, ranking.scores, strict=True))
    np.testing.assert_allclose([by_index[i] for i in robot], expected, atol=1e-9)
