"""Tests of the ergonomic handover-position model (world frame, z up, m, rad)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from perception.ergonomics import (
    ArmModelOptions,
    best_feasible_posture,
    evaluate_postures,
    task_plane,
    unconstrained_optimum,
)
from perception.exceptions import NoFeasibleHandoverError
from perception.types import HumanKeypoints

UP = np.array([0.0, 0.0, 1.0])
SHOULDER = np.array([1.2, 0.3, 1.40])
BASE = np.array([0.0, 0.0, 0.0])


def keypoints(shoulder=SHOULDER, l_u=0.30, l_f=0.26) -> HumanKeypoints:
    # Arm hanging down: only the lengths matter to the model.
    elbow = shoulder - l_u * UP
    return HumanKeypoints(shoulder, elbow, elbow - l_f * UP, stamp=0.0)


@pytest.fixture(scope="module")
def grid():
    return evaluate_postures(keypoints(), BASE)


def index_of(grid, t1_deg, t2_deg):
    hits = np.flatnonzero(
        np.isclose(np.degrees(grid.theta1), t1_deg) & np.isclose(np.degrees(grid.theta2), t2_deg)
    )
    assert hits.size == 1
    return int(hits[0])


def test_grid_size_and_ranges(grid):
    assert grid.cost.shape == (226 * 156,)
    assert grid.hand_points.shape == grid.elbow_points.shape == (226 * 156, 3)
    np.testing.assert_allclose(np.degrees([grid.theta1.min(), grid.theta1.max()]), [-45, 180])
    np.testing.assert_allclose(np.degrees([grid.theta2.min(), grid.theta2.max()]), [-15, 140])
    coarse = evaluate_postures(keypoints(), BASE, ArmModelOptions(step_deg=5.0))
    assert coarse.cost.shape == (46 * 32,)


def test_task_plane_axis():
    u = task_plane(SHOULDER, BASE)
    expected = np.array([-1.2, -0.3, 0.0]) / np.hypot(1.2, 0.3)
    np.testing.assert_allclose(u, expected)
    with pytest.raises(ValueError, match="task plane"):
        task_plane(SHOULDER, SHOULDER + np.array([0.005, 0.0, -1.0]))


def test_forward_kinematics_geometry(grid):
    kp = keypoints()
    np.testing.assert_allclose(np.linalg.norm(grid.elbow_points - SHOULDER, axis=1), 0.30)
    np.testing.assert_allclose(
        np.linalg.norm(grid.hand_points - grid.elbow_points, axis=1), kp.forearm_length
    )
    normal = np.cross(grid.u, UP)
    np.testing.assert_allclose((grid.hand_points - SHOULDER) @ normal, 0.0, atol=1e-12)
    np.testing.assert_allclose((grid.elbow_points - SHOULDER) @ normal, 0.0, atol=1e-12)
    # Hanging straight down; upper arm forward and horizontal with the forearm pointing up.
    np.testing.assert_allclose(grid.hand_points[index_of(grid, 0, 0)], SHOULDER - 0.56 * UP)
    np.testing.assert_allclose(
        grid.hand_points[index_of(grid, 90, 90)], SHOULDER + 0.30 * grid.u + 0.26 * UP, atol=1e-12
    )


def test_torques_match_statics_of_the_segments(grid):
    opts = ArmModelOptions()
    S, E, H = SHOULDER, grid.elbow_points, grid.hand_points
    com_u = S + opts.upper_arm_com * (E - S)
    com_f = E + opts.forearm_com * (H - E)
    g = opts.gravity
    tau1 = g * (
        opts.upper_arm_mass * (com_u - S) @ grid.u + opts.forearm_mass * (com_f - S) @ grid.u
    )
    tau2 = g * opts.forearm_mass * (com_f - E) @ grid.u
    torque_sq = tau1**2 + tau2**2
    np.testing.assert_allclose(grid.torque_cost, torque_sq / torque_sq.max(), atol=1e-12)


def test_torque_zero_hanging_down_and_costs_bounded(grid):
    i = index_of(grid, 0, 0)
    assert grid.torque_cost[i] == pytest.approx(0.0, abs=1e-15)
    for term in (grid.torque_cost, grid.displacement_cost):
        assert term.min() >= 0.0 and term.max() == pytest.approx(1.0)
    assert np.all((grid.cost >= 0.0) & (grid.cost <= 2.0))
    np.testing.assert_allclose(grid.cost, grid.torque_cost + grid.displacement_cost)


def test_unconstrained_optimum_is_plausible(grid):
    i = unconstrained_optimum(grid)
    t1, t2 = np.degrees([grid.theta1[i], grid.theta2[i]])
    # Upper arm near the side, forearm raised towards the robot (4 and 51 degrees here).
    assert 0.0 <= t1 <= 20.0 and 30.0 <= t2 <= 80.0, (t1, t2)
    offset = grid.hand_points[i] - SHOULDER
    assert offset @ grid.u > 0.1 and offset[2] < 0.0
    assert i == int(np.argmin(grid.cost))


def test_feasibility_returns_cheapest_feasible(grid):
    def reachable(p):
        return p[2] > SHOULDER[2] + 0.05  # e.g. a table blocks everything lower

    i = best_feasible_posture(grid, reachable, max_checks=40000, min_separation=0.0)
    mask = grid.hand_points[:, 2] > SHOULDER[2] + 0.05
    assert i == int(np.flatnonzero(mask)[np.argmin(grid.cost[mask])])

    calls = []

    def counting(p):
        calls.append(p)
        return reachable(p)

    j = best_feasible_posture(grid, counting, max_checks=40000)
    assert reachable(grid.hand_points[j])
    assert len(calls) < np.count_nonzero(grid.cost < grid.cost[j])  # near-duplicates skipped
    assert grid.cost[j] >= grid.cost[i]


def test_nothing_feasible_raises_and_skips_near_duplicates(grid):
    calls = []

    def never(p):
        calls.append(p)
        return False

    with pytest.raises(NoFeasibleHandoverError, match="checked 400 of 35256"):
        best_feasible_posture(grid, never)
    assert len(calls) == 400
    pts = np.array(calls)
    gaps = np.linalg.norm(pts[:, None] - pts[None], axis=2) + np.eye(len(pts))
    assert gaps.min() >= 0.01
    with pytest.raises(NoFeasibleHandoverError, match="checked 7 "):
        best_feasible_posture(grid, lambda p: False, max_checks=7)
    with pytest.raises(ValueError, match="max_checks"):
        best_feasible_posture(grid, never, max_checks=0)
    with pytest.raises(ValueError, match="min_separation"):
        best_feasible_posture(grid, never, min_separation=-1.0)


def test_invalid_inputs():
    with pytest.raises(ValueError, match="upper arm"):
        evaluate_postures(keypoints(l_u=0.03), BASE)
    with pytest.raises(ValueError, match="forearm"):
        evaluate_postures(keypoints(l_f=0.04), BASE)
    kp = keypoints()
    nan = HumanKeypoints(kp.shoulder, np.array([np.nan, 0, 1]), kp.wrist, 0.0)
    with pytest.raises(ValueError, match="keypoints.elbow"):
        evaluate_postures(nan, BASE)
    with pytest.raises(ValueError, match="robot_base"):
        evaluate_postures(kp, np.zeros(2))
    with pytest.raises(ValueError, match="task plane"):
        evaluate_postures(kp, SHOULDER - UP)
    for bad in (
        {"upper_arm_mass": 0.0},
        {"forearm_com": 1.2},
        {"theta1_range_deg": (10.0, -10.0)},
        {"step_deg": 0.0},
        {"gravity": float("nan")},
    ):
        with pytest.raises(ValueError, match=next(iter(bad))):
            ArmModelOptions(**bad)


unit = st.tuples(*[st.floats(-1.0, 1.0)] * 3).filter(lambda v: np.linalg.norm(v) > 0.1)


@settings(max_examples=50, deadline=None)
@given(
    shoulder=st.tuples(*[st.floats(-2.0, 2.0)] * 2, st.floats(0.8, 1.8)),
    base=st.tuples(*[st.floats(-2.0, 2.0)] * 3),
    l_u=st.floats(0.06, 0.5),
    l_f=st.floats(0.06, 0.5),
    d_u=unit,
    d_f=unit,
)
def test_property_hand_in_plane_and_reach(shoulder, base, l_u, l_f, d_u, d_f):
    s, b = np.array(shoulder), np.array(base)
    if np.hypot(*(b - s)[:2]) < 0.02:
        return
    elbow = s + l_u * np.array(d_u) / np.linalg.norm(d_u)
    wrist = elbow + l_f * np.array(d_f) / np.linalg.norm(d_f)
    grid = evaluate_postures(HumanKeypoints(s, elbow, wrist, 0.0), b)
    normal = np.cross(grid.u, UP)
    assert abs(grid.u[2]) < 1e-12 and np.linalg.norm(grid.u) == pytest.approx(1.0)
    assert np.all(np.abs((grid.hand_points - s) @ normal) < 1e-9)
    assert np.all(np.linalg.norm(grid.hand_points - s, axis=1) <= l_u + l_f + 1e-9)
    assert np.all((grid.cost >= 0.0) & (grid.cost <= 2.0 + 1e-12))
    # u points from the shoulder towards the base (horizontally).
    assert (b - s)[:2] @ grid.u[:2] > 0.0
