"""time_optimal and cartesian_line: limits, endpoints, unwrapping, degenerate inputs, lines."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from motion.exceptions import PlanningError
from motion.robot import RobotModel
from motion.trajectory import (
    JointTrajectory,
    TrajectoryOptions,
    cartesian_line,
    time_optimal,
    unwrap_continuous,
)

# The constraints bind only at the TOPP-RA grid points; time_optimal stretches time so every
# sample is within the limits, so velocities are checked tightly. The acceleration keeps 1 %
# slack for the finite sampling of a piecewise-constant path acceleration.
V_TOL = 1e-6
A_TOL = 1e-2


@pytest.fixture(scope="module")
def model() -> RobotModel:
    return RobotModel()


def _assert_within_limits(traj: JointTrajectory, v: np.ndarray, a: np.ndarray) -> None:
    assert np.all(np.abs(traj.velocities) <= v * (1.0 + V_TOL))
    assert np.all(np.abs(traj.accelerations) <= a * (1.0 + A_TOL))


def test_limits_and_endpoints(model: RobotModel) -> None:
    rng = np.random.default_rng(20)
    for m in (2, 3, 5):
        wp = np.array([model.random_configuration(rng, margin=0.2) for _ in range(m)])
        traj = time_optimal(wp, model.v_max, model.a_max)
        _assert_within_limits(traj, model.v_max, model.a_max)
        unwrapped = unwrap_continuous(wp, model.continuous)
        np.testing.assert_allclose(traj.positions[0], unwrapped[0], atol=1e-9)
        np.testing.assert_allclose(traj.positions[-1], unwrapped[-1], atol=1e-9)
        np.testing.assert_allclose(traj.velocities[[0, -1]], 0.0, atol=1e-9)
        assert traj.times[0] == 0.0 and traj.duration == pytest.approx(traj.times[-1])
        dt = np.diff(traj.times)
        assert np.all(dt > 0.0) and np.all(dt <= 1.0 / 240.0 + 1e-12)
        # Some joint actually runs at a limit: the parametrisation is time-optimal.
        ratio = max(np.max(np.abs(traj.velocities) / model.v_max),
                    np.max(np.abs(traj.accelerations) / model.a_max))
        assert ratio > 0.95
        # Positions are consistent with the velocities (no jumps).
        steps = np.abs(np.diff(traj.positions, axis=0))
        assert np.all(steps <= model.v_max * dt[:, None] * 1.01 + 1e-9)


def test_scaling_slows_down(model: RobotModel) -> None:
    wp = np.array([model.home, model.observe])
    fast = time_optimal(wp, model.v_max, model.a_max)
    slow = time_optimal(
        wp, model.v_max, model.a_max,
        TrajectoryOptions(velocity_scale=0.5, acceleration_scale=0.25, grid_points=200),
    )
    assert slow.duration > 1.5 * fast.duration
    _assert_within_limits(slow, 0.5 * model.v_max, 0.25 * model.a_max)


def test_continuous_joints_take_short_way(model: RobotModel) -> None:
    a = model.home.copy()
    b = model.home.copy()
    a[0], b[0] = 3.1, -3.1  # 0.083 rad apart across +-pi
    a[6], b[6] = -3.0, 3.0
    traj = time_optimal(np.array([a, b]), model.v_max, model.a_max)
    assert np.ptp(traj.positions[:, 0]) == pytest.approx(2 * np.pi - 6.2, abs=1e-9)
    assert np.ptp(traj.positions[:, 6]) == pytest.approx(2 * np.pi - 6.0, abs=1e-9)
    np.testing.assert_allclose(model.wrap(traj.positions[-1]), model.wrap(b), atol=1e-9)
    assert traj.duration < 1.0
    # A limited joint is never unwrapped: j2 from 2 to -2 travels 4 rad.
    c, d = model.home.copy(), model.home.copy()
    c[1], d[1] = 2.0, -2.0
    long = time_optimal(np.array([c, d]), model.v_max, model.a_max)
    assert np.ptp(long.positions[:, 1]) == pytest.approx(4.0, abs=1e-9)


def test_degenerate_inputs(model: RobotModel) -> None:
    single = time_optimal(model.home[None, :], model.v_max, model.a_max)
    assert single.duration == 0.0 and single.positions.shape == (1, 7)
    np.testing.assert_array_equal(single.positions[0], model.home)
    same = time_optimal(np.array([model.home] * 4), model.v_max, model.a_max)
    assert same.duration == 0.0
    q, qd = same.sample(3.0)
    np.testing.assert_array_equal(q, model.home)
    np.testing.assert_array_equal(qd, 0.0)
    # Repeated waypoints in the middle are dropped rather than breaking the spline.
    dup = time_optimal(np.array([model.home, model.observe, model.observe]),
                       model.v_max, model.a_max)
    np.testing.assert_allclose(model.wrap(dup.positions[-1]), model.observe, atol=1e-9)
    bad = np.array([model.home, np.full(7, np.nan)])
    with pytest.raises(PlanningError, match="NaN"):
        time_optimal(bad, model.v_max, model.a_max)
    with pytest.raises(ValueError):
        time_optimal(np.zeros((2, 6)), model.v_max, model.a_max)
    with pytest.raises(ValueError):
        time_optimal(np.zeros((2, 7)), -model.v_max, model.a_max)


def test_sample_interpolates_and_clamps() -> None:
    times = np.array([0.0, 1.0, 2.0])
    pos = np.array([[0.0] * 7, [1.0] * 7, [3.0] * 7])
    vel = np.array([[0.0] * 7, [2.0] * 7, [0.0] * 7])
    traj = JointTrajectory(times, pos, vel, np.zeros((3, 7)))
    assert traj.duration == 2.0
    q, qd = traj.sample(1.5)
    np.testing.assert_allclose(q, 2.0)
    np.testing.assert_allclose(qd, 1.0)
    np.testing.assert_allclose(traj.sample(-1.0)[0], 0.0)
    np.testing.assert_allclose(traj.sample(5.0)[0], 3.0)
    with pytest.raises(ValueError):
        JointTrajectory(times, pos[:2], vel, np.zeros((3, 7)))


def _line_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    u = (b - a) / np.linalg.norm(b - a)
    d = p - a
    return np.linalg.norm(d - np.outer(d @ u, u), axis=1)


def test_cartesian_line_is_straight(model: RobotModel) -> None:
    q0 = model.home
    T0 = model.fk(q0)
    T1 = T0.copy()
    T1[:3, 3] += [0.05, 0.10, -0.15]
    T1[:3, :3] = T0[:3, :3] @ Rotation.from_euler("z", 40, degrees=True).as_matrix()
    path = cartesian_line(model, q0, T0, T1, n_steps=40)
    assert path.shape == (41, 7)
    np.testing.assert_array_equal(path[0], q0)
    tips = np.array([model.fk(q)[:3, 3] for q in path])
    assert np.all(_line_distance(tips, T0[:3, 3], T1[:3, 3]) < 1e-3)
    np.testing.assert_allclose(tips[-1], T1[:3, 3], atol=1e-4)
    # Rotation follows the slerp: half way is 20 deg about the tool z.
    R_mid = model.fk(path[20])[:3, :3]
    angle = Rotation.from_matrix(T0[:3, :3].T @ R_mid).as_rotvec()
    np.testing.assert_allclose(angle, [0.0, 0.0, np.radians(20)], atol=2e-3)
    assert np.max(np.abs(np.diff(path, axis=0))) <= 0.25
    # Joint-space interpolation between rows also stays close to the line.
    mids = np.array([model.fk(q)[:3, 3] for q in 0.5 * (path[1:] + path[:-1])])
    assert np.all(_line_distance(mids, T0[:3, 3], T1[:3, 3]) < 1e-3)
    # And the path times out within limits.
    traj = time_optimal(path, model.v_max, model.a_max)
    _assert_within_limits(traj, model.v_max, model.a_max)


def test_cartesian_line_failures(model: RobotModel) -> None:
    q0 = model.home
    T0 = model.fk(q0)
    far = T0.copy()
    far[:3, 3] = [1.5, 0.0, 0.4]
    with pytest.raises(PlanningError, match="IK failed"):
        cartesian_line(model, q0, T0, far, n_steps=1)
    # Stretching towards it in small steps ends in the singular, fully extended arm.
    with pytest.raises(PlanningError):
        cartesian_line(model, q0, T0, far, n_steps=50)
    near = T0.copy()
    near[:3, 3] += [0.0, 0.0, -0.2]
    with pytest.raises(PlanningError, match="jumps"):
        cartesian_line(model, q0, T0, near, n_steps=2, max_joint_step=0.01)
    with pytest.raises(PlanningError, match="T_world_start"):
        cartesian_line(model, model.observe, T0, near, n_steps=5)
    with pytest.raises(ValueError):
        cartesian_line(model, q0, T0, near, n_steps=0)
