"""solve_ik: round trips, limits, the symmetric-gripper and free-axis variants, and input
validation."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from motion.exceptions import IKError
from motion.ik import IKOptions, IKResult, solve_ik, solve_ik_or_raise
from motion.robot import RobotModel

_MODEL = RobotModel()


@pytest.fixture(scope="module")
def model() -> RobotModel:
    return _MODEL


def _errors(model: RobotModel, q: np.ndarray, T: np.ndarray, frame: str) -> tuple[float, float]:
    T_q = model.fk(q, frame)
    dp = float(np.linalg.norm(T_q[:3, 3] - T[:3, 3]))
    dr = float(np.linalg.norm(pin.log3(T_q[:3, :3].T @ T[:3, :3])))
    return dp, dr


def _rot_z(angle: float) -> np.ndarray:
    T = np.eye(4)
    c, s = np.cos(angle), np.sin(angle)
    T[:2, :2] = [[c, -s], [s, c]]
    return T


def _z_errors(
    model: RobotModel, q: np.ndarray, T: np.ndarray, frame: str = "tool_frame"
) -> tuple[float, float]:
    """Position error [m] and angle between the z axes [rad] of ``frame`` at ``q`` and ``T``."""
    T_q = model.fk(q, frame)
    dp = float(np.linalg.norm(T_q[:3, 3] - T[:3, 3]))
    dz = float(np.arctan2(np.linalg.norm(np.cross(T_q[:3, 2], T[:3, 2])), T_q[:3, 2] @ T[:3, 2]))
    return dp, dz


@pytest.mark.parametrize("frame", ["tool_frame", "end_effector_link", "camera_color_frame"])
def test_round_trip(model: RobotModel, frame: str) -> None:
    rng = np.random.default_rng(10)
    for _ in range(30):
        T = model.fk(model.random_configuration(rng), frame)
        r = solve_ik(model, T, frame=frame)
        assert isinstance(r, IKResult)
        assert r.success
        assert r.q.shape == (7,)
        dp, dr = _errors(model, r.q, T, frame)
        assert dp <= 1e-4 and dr <= 1e-3
        assert r.position_error == pytest.approx(dp, abs=1e-9)
        assert r.rotation_error == pytest.approx(dr, abs=1e-9)


def test_solutions_respect_limits_and_wrap(model: RobotModel) -> None:
    rng = np.random.default_rng(11)
    for _ in range(50):
        q_true = model.random_configuration(rng)
        # Targets near the j2 / j4 / j6 limits push the unclamped solution outside them.
        q_true[~model.continuous] = np.sign(q_true[~model.continuous]) * (
            model.q_upper[~model.continuous] - 0.02
        )
        r = solve_ik(model, model.fk(q_true), q_seed=model.random_configuration(rng))
        assert model.within_limits(r.q)
        cont = r.q[model.continuous]
        assert np.all(cont > -np.pi) and np.all(cont <= np.pi)


def test_seed_nearby_solution_stays_near(model: RobotModel) -> None:
    rng = np.random.default_rng(12)
    q_true = model.random_configuration(rng, margin=0.3)
    T = model.fk(q_true)
    r = solve_ik(model, T, q_seed=q_true + 0.01)
    assert r.success and r.restarts_used == 0
    d = model.wrap(r.q - q_true)
    assert np.max(np.abs(d)) < 0.1


def test_unreachable_target_returns_failure(model: RobotModel) -> None:
    T = np.eye(4)
    T[:3, 3] = [2.0, 0.0, 0.5]  # the Gen3 reaches ~0.9 m
    r = solve_ik(model, T, options=IKOptions(restarts=2, max_iterations=50))
    assert not r.success
    assert r.position_error > 0.5
    assert r.restarts_used == 2
    assert model.within_limits(r.q)
    with pytest.raises(IKError, match="tool_frame") as info:
        solve_ik_or_raise(model, T, options=IKOptions(restarts=1, max_iterations=30))
    assert "residual" in str(info.value)


def test_symmetric_about_z(model: RobotModel) -> None:
    q0 = model.home
    T_home = model.fk(q0)
    # Asking for the tool turned 180 deg about z is the same grasp for a parallel gripper:
    # the symmetric solve should keep the arm where it is instead of spinning joint 7.
    T_flip = T_home @ _rot_z(np.pi)
    r_sym = solve_ik(model, T_flip, q_seed=q0, symmetric_about_z=True)
    assert r_sym.success
    np.testing.assert_allclose(model.wrap(r_sym.q - q0), 0.0, atol=1e-2)
    r_plain = solve_ik(model, T_flip, q_seed=q0)
    assert r_plain.success
    dp, dr = _errors(model, r_plain.q, T_flip, "tool_frame")
    assert dp < 1e-4 and dr < 1e-3
    # The symmetric answer reaches either the target or its 180 deg twin.
    T_sym = model.fk(r_sym.q)
    np.testing.assert_allclose(T_sym[:3, 3], T_flip[:3, 3], atol=1e-4)
    np.testing.assert_allclose(T_sym[:3, 2], T_flip[:3, 2], atol=1e-3)
    assert abs(abs(T_sym[:3, 0] @ T_flip[:3, 0]) - 1.0) < 1e-3


@pytest.mark.parametrize("frame", ["tool_frame", "camera_color_frame"])
def test_free_axis_round_trip(model: RobotModel, frame: str) -> None:
    rng = np.random.default_rng(13)
    for _ in range(30):
        # Turned about its own z, the target is still reached by q_true when z is free.
        T = model.fk(model.random_configuration(rng), frame) @ _rot_z(rng.uniform(-np.pi, np.pi))
        r = solve_ik(model, T, frame=frame, free_axis=True)
        assert r.success
        assert model.within_limits(r.q)
        dp, dz = _z_errors(model, r.q, T, frame)
        assert dp <= 1e-4 and dz <= 1e-3
        assert r.position_error == pytest.approx(dp, abs=1e-9)
        assert r.rotation_error == pytest.approx(dz, abs=1e-9)


def test_free_axis_keeps_a_solving_seed(model: RobotModel) -> None:
    rng = np.random.default_rng(14)
    q_true = model.random_configuration(rng, margin=0.3)
    T = model.fk(q_true) @ _rot_z(2.0)
    r = solve_ik(model, T, q_seed=q_true, free_axis=True)
    # The seed already has the target's position and z axis: nothing to do.
    assert r.success and r.iterations == 1 and r.restarts_used == 0
    np.testing.assert_allclose(model.wrap(r.q - q_true), 0.0, atol=1e-12)
    # Full orientation has to turn the tool by 2 rad about z to reach the same target.
    r_full = solve_ik(model, T, q_seed=q_true)
    assert r_full.success
    assert _errors(model, r_full.q, T, "tool_frame")[1] <= 1e-3


def test_free_axis_ignores_symmetric(model: RobotModel) -> None:
    rng = np.random.default_rng(15)
    T = model.fk(model.random_configuration(rng)) @ _rot_z(1.0)
    a = solve_ik(model, T, free_axis=True)
    b = solve_ik(model, T, free_axis=True, symmetric_about_z=True)
    assert a.success
    np.testing.assert_array_equal(a.q, b.q)
    assert a.iterations == b.iterations


def test_free_axis_unreachable_raises_ik_error(model: RobotModel) -> None:
    T = np.eye(4)
    T[:3, 3] = [2.0, 0.0, 0.5]
    opts = IKOptions(restarts=1, max_iterations=30)
    r = solve_ik(model, T, options=opts, free_axis=True)
    assert not r.success and r.position_error > 0.5
    assert r.rotation_error == pytest.approx(_z_errors(model, r.q, T)[1], abs=1e-9)
    with pytest.raises(IKError, match="residual"):
        solve_ik_or_raise(model, T, options=opts, free_axis=True)


def test_deterministic_with_seed(model: RobotModel) -> None:
    T = np.eye(4)
    T[:3, 3] = [1.5, 0.0, 0.3]
    opts = IKOptions(restarts=3, max_iterations=20, seed=7)
    a = solve_ik(model, T, options=opts)
    b = solve_ik(model, T, options=opts)
    np.testing.assert_array_equal(a.q, b.q)


@pytest.mark.parametrize(
    "bad",
    [
        np.eye(3),
        np.full((4, 4), np.nan),
        np.diag([2.0, 1.0, 1.0, 1.0]),
        np.diag([-1.0, 1.0, 1.0, 1.0]),  # reflection
        np.array([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [1, 0, 0, 1]], dtype=float),
    ],
)
def test_malformed_target_raises(model: RobotModel, bad: np.ndarray) -> None:
    with pytest.raises(ValueError, match="T_world_target"):
        solve_ik(model, bad)


@pytest.mark.parametrize("free_axis", [False, True])
def test_bad_seed_and_frame_raise(model: RobotModel, free_axis: bool) -> None:
    T = model.fk(model.home)
    with pytest.raises(ValueError, match="q_seed"):
        solve_ik(model, T, q_seed=np.zeros(6), free_axis=free_axis)
    with pytest.raises(ValueError, match="q_seed"):
        solve_ik(model, T, q_seed=np.full(7, np.nan), free_axis=free_axis)
    with pytest.raises(ValueError, match="unknown frame"):
        solve_ik(model, T, frame="nope", free_axis=free_axis)
    with pytest.raises(ValueError, match="T_world_target"):
        solve_ik_or_raise(model, np.diag([-1.0, 1.0, 1.0, 1.0]), free_axis=free_axis)


# Targets exactly on a joint limit are left to the benchmark (IK can miss a few there); the
# property holds for configurations a little inside the limits. Derandomised for repeatable CI.
@settings(max_examples=60, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])
@given(
    st.lists(st.floats(0.0, 1.0, allow_nan=False), min_size=7, max_size=7),
    st.booleans(),
)
def test_reachable_targets_are_solved(u: list[float], symmetric: bool) -> None:
    model = _MODEL
    lo = np.where(model.continuous, -np.pi, model.q_lower + 0.05)
    hi = np.where(model.continuous, np.pi, model.q_upper - 0.05)
    q_true = lo + np.asarray(u) * (hi - lo)
    T = model.fk(q_true)
    r = solve_ik(model, T, symmetric_about_z=symmetric)
    assert r.success
    assert model.within_limits(r.q)
    T_q = model.fk(r.q)
    np.testing.assert_allclose(T_q[:3, 3], T[:3, 3], atol=1e-4)
    if not symmetric:
        dr = np.linalg.norm(pin.log3(T_q[:3, :3].T @ T[:3, :3]))
        assert dr <= 1e-3


@settings(max_examples=25, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])
@given(
    st.lists(st.floats(0.0, 1.0, allow_nan=False), min_size=7, max_size=7),
    st.floats(-np.pi, np.pi, allow_nan=False),
)
def test_reachable_targets_turned_about_z_are_solved_with_free_axis(
    u: list[float], angle: float
) -> None:
    model = _MODEL
    lo = np.where(model.continuous, -np.pi, model.q_lower + 0.05)
    hi = np.where(model.continuous, np.pi, model.q_upper - 0.05)
    q_true = lo + np.asarray(u) * (hi - lo)
    T = model.fk(q_true) @ _rot_z(angle)
    r = solve_ik(model, T, free_axis=True)
    assert r.success
    assert model.within_limits(r.q)
    T_q = model.fk(r.q)
    np.testing.assert_allclose(T_q[:3, 3], T[:3, 3], atol=1e-4)
    assert T_q[:3, 2] @ T[:3, 2] >= np.cos(1e-3)
