"""Online jerk-limited re-targeting (motion/retarget.py)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from motion.exceptions import PlanningError
from motion.retarget import (
    DEFAULT_JERK_RATIO,
    JointRetargeter,
    RetargetOptions,
    RetargetState,
    plan_retarget_trajectory,
)

V_MAX = np.full(7, 0.8727)
A_MAX = np.array([1.0, 1.0, 1.0, 1.0, 2.0, 2.0, 2.0])
J_MAX = DEFAULT_JERK_RATIO * A_MAX
DT = 1.0 / 240.0
HOME = np.array([0.0, 0.26, 3.14, -2.27, 0.0, 0.96, 1.57])
REL = 1e-6  # relative tolerance on every limit
ABS = 1e-9


def _run(r: JointRetargeter, cycles: int, until_finished: bool = False) -> list[RetargetState]:
    states = []
    for _ in range(cycles):
        states.append(r.update())
        if until_finished and states[-1].finished:
            break
    return states


def _arrays(states: list[RetargetState]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return (
        np.array([s.position for s in states]),
        np.array([s.velocity for s in states]),
        np.array([s.acceleration for s in states]),
    )


def _assert_within_limits(
    q: np.ndarray,
    qd: np.ndarray,
    qdd: np.ndarray,
    v: np.ndarray = V_MAX,
    a: np.ndarray = A_MAX,
    j: np.ndarray = J_MAX,
) -> None:
    """Velocity, acceleration, jerk (finite difference) and position steps on every cycle.

    The rows must include the state before the first update, so the first step is checked too.
    """
    assert np.all(np.abs(qd) <= v * (1 + REL) + ABS), np.max(np.abs(qd) / v)
    assert np.all(np.abs(qdd) <= a * (1 + REL) + ABS), np.max(np.abs(qdd) / a)
    jerk = np.abs(np.diff(qdd, axis=0)) / DT
    assert np.all(jerk <= j * (1 + REL) + ABS), np.max(jerk / j)
    assert np.all(np.abs(np.diff(q, axis=0)) <= v * DT * (1 + REL) + ABS)


def _with_start_state(q: np.ndarray, qd: np.ndarray, qdd: np.ndarray,
                      states: list[RetargetState]) -> list[RetargetState]:
    return [RetargetState(q, qd, qdd, False), *states]


def _retargeter(**kwargs: object) -> JointRetargeter:
    return JointRetargeter(V_MAX, A_MAX, DT, **kwargs)  # type: ignore[arg-type]


# ------------------------------------------------------------------ streaming
def test_reaches_fixed_goal_within_limits() -> None:
    r = _retargeter()
    r.reset(HOME)
    start = r.state
    goal = HOME + np.array([0.8, -0.5, 0.3, 0.6, 0.0, -1.0, 0.2])
    r.set_target(goal)
    states = _run(r, 2000, until_finished=True)
    assert states[-1].finished and not any(s.finished for s in states[:-1])
    np.testing.assert_allclose(states[-1].position, goal, atol=1e-9)
    np.testing.assert_allclose(states[-1].velocity, 0.0, atol=1e-9)
    np.testing.assert_allclose(states[-1].acceleration, 0.0, atol=1e-9)
    q, qd, qdd = _arrays([start, *states])
    _assert_within_limits(q, qd, qdd)
    # Time-synchronised: joint_6 (1 rad) binds; a 1 rad jerk-limited move takes over 1 s.
    assert 1.0 < len(states) * DT < 2.5
    # Stays finished and put.
    later = _run(r, 50)
    assert all(s.finished for s in later)
    np.testing.assert_allclose(later[-1].position, goal, atol=1e-9)


def test_holds_without_goal() -> None:
    r = _retargeter()
    r.reset(HOME)
    s = r.update()
    assert s.finished and r.goal is None
    np.testing.assert_array_equal(s.position, HOME)


def test_target_jump_mid_motion_is_continuous() -> None:
    r = _retargeter()
    r.reset(HOME)
    start = r.state
    r.set_target(HOME + 0.9)
    first = _run(r, 150)
    assert np.max(np.abs(first[-1].velocity)) > 0.3  # well into the motion
    goal_b = HOME - np.array([0.4, 0.2, 0.6, 0.1, 0.5, 0.3, 0.0])  # reverse direction
    r.set_target(goal_b)
    second = _run(r, 3000, until_finished=True)
    assert second[-1].finished
    np.testing.assert_allclose(second[-1].position, goal_b, atol=1e-9)
    q, qd, qdd = _arrays([start, *first, *second])
    _assert_within_limits(q, qd, qdd)
    # No step at the switch: acceleration and velocity change as on any other cycle.
    k = len(first) + 1
    assert np.all(np.abs(qdd[k] - qdd[k - 1]) <= J_MAX * DT * (1 + REL) + ABS)
    assert np.all(np.abs(qd[k] - qd[k - 1]) <= A_MAX * DT * (1 + REL) + ABS)


def test_target_changes_every_cycle_stay_within_limits() -> None:
    r = _retargeter()
    r.reset(HOME)
    states = [r.state]
    for k in range(600):
        r.set_target(HOME + 0.3 * np.sin(2.0 * np.pi * 0.7 * k * DT + np.arange(7)))
        states.append(r.update())
    _assert_within_limits(*_arrays(states))


def test_stop_brakes_smoothly_and_holds() -> None:
    r = _retargeter()
    r.reset(HOME)
    r.set_target(HOME + 2.0)
    moving = _run(r, 240)
    v_before = moving[-1].velocity
    assert np.all(np.abs(v_before) > 0.5)
    r.stop()
    assert r.stopping and r.goal is None
    braking = _run(r, 2000, until_finished=True)
    assert braking[-1].finished
    q, qd, qdd = _arrays([*moving, *braking])
    _assert_within_limits(q, qd, qdd)
    np.testing.assert_allclose(braking[-1].velocity, 0.0, atol=1e-9)
    np.testing.assert_allclose(braking[-1].acceleration, 0.0, atol=1e-9)
    # Velocity never reverses: a stop, not a return.
    assert np.all(qd[len(moving):] * np.sign(v_before) >= -1e-9)
    rest = braking[-1].position
    held = _run(r, 200)
    assert all(s.finished for s in held)
    np.testing.assert_allclose(np.array([s.position for s in held]), np.tile(rest, (200, 1)),
                               atol=1e-12)
    # A new goal resumes position control from rest.
    r.set_target(HOME)
    assert not r.stopping
    back = _run(r, 3000, until_finished=True)
    np.testing.assert_allclose(back[-1].position, HOME, atol=1e-9)


def test_stop_acceleration_scale_shortens_the_stop() -> None:
    def stop_cycles(options: RetargetOptions) -> int:
        r = _retargeter(options=options)
        r.reset(HOME)
        r.set_target(HOME + 2.0)
        _run(r, 240)
        r.stop()
        return len(_run(r, 2000, until_finished=True))

    slow = stop_cycles(RetargetOptions(acceleration_scale=0.5))
    fast = stop_cycles(RetargetOptions(acceleration_scale=0.5, stop_acceleration_scale=1.0))
    assert fast < slow


def test_speed_limit_brakes_within_bounded_time() -> None:
    r = _retargeter()
    r.reset(HOME)
    goal = HOME + np.array([2.5, 2.5, 2.5, 2.5, 2.5, 2.5, 2.5])
    r.set_target(goal)
    cruising = _run(r, 360)
    # Cruising: the shoulder joints at v_max, the wrist slower (time-synchronised).
    assert np.all(np.abs(cruising[-1].velocity[:4]) > 0.99 * V_MAX[:4])
    r.set_speed_limit(0.3)
    assert r.speed_limit == 0.3
    capped = _run(r, 5000, until_finished=True)
    assert capped[-1].finished
    np.testing.assert_allclose(capped[-1].position, goal, atol=1e-9)
    q, qd, qdd = _arrays([*cruising, *capped])
    _assert_within_limits(q, qd, qdd)
    # Braking 0.7 v_max at a_max, plus the jerk ramps in and out, plus a margin.
    bound = 0.7 * np.max(V_MAX / A_MAX) + 2.0 * np.max(A_MAX / J_MAX) + 0.1
    k = int(np.ceil(bound / DT))
    over = np.abs(qd[len(cruising):]) > 0.3 * V_MAX * (1 + REL) + ABS
    assert over[0].all()  # the limit cannot hold at once
    assert not over[k:].any()


def test_continuous_joint_takes_the_short_way() -> None:
    r = _retargeter()
    q0 = HOME.copy()
    q0[0] = -3.0
    r.reset(q0)
    goal = q0.copy()
    goal[0] = 3.0
    r.set_target(goal)
    assert r.goal is not None
    assert r.goal[0] == pytest.approx(3.0 - 2.0 * np.pi)
    states = _run(r, 2000, until_finished=True)
    q = np.array([s.position for s in states])
    assert np.ptp(np.concatenate([[-3.0], q[:, 0]])) == pytest.approx(2 * np.pi - 6.0, abs=1e-9)
    assert np.isclose(np.cos(q[-1, 0]), np.cos(3.0)) and np.isclose(np.sin(q[-1, 0]), np.sin(3.0))


def test_revolute_joint_is_not_unwrapped() -> None:
    # joint_2 is limited: -3 -> 3 must go the whole 6 rad (the goal is the caller's to check).
    r = _retargeter()
    q0 = np.zeros(7)
    q0[1] = -3.0
    r.reset(q0)
    goal = np.zeros(7)
    goal[1] = 3.0
    r.set_target(goal)
    assert r.goal is not None and r.goal[1] == 3.0


def test_custom_continuous_mask_and_goal_before_reset() -> None:
    r = JointRetargeter(np.ones(2), np.ones(2), 0.01, continuous=np.array([False, True]))
    r.set_target(np.array([3.0, 3.0]))  # before reset: unwrapped once the position is known
    r.reset(np.array([-3.0, -3.0]))
    assert r.goal is not None
    np.testing.assert_allclose(r.goal, [3.0, 3.0 - 2 * np.pi])
    assert r.n == 2 and r.dt == 0.01


def test_reset_from_moving_state_is_continuous() -> None:
    r = _retargeter()
    qd0 = 0.5 * V_MAX * np.array([1, -1, 1, -1, 1, -1, 1])
    qdd0 = 0.4 * A_MAX * np.array([-1, 1, 1, -1, 0, 1, -1])
    r.reset(HOME, qd0, qdd0)
    r.set_target(HOME)
    states = _run(r, 3000, until_finished=True)
    assert states[-1].finished
    _assert_within_limits(*_arrays(_with_start_state(HOME, qd0, qdd0, states)))


# ------------------------------------------------------------------ offline plan
def test_plan_matches_streaming_and_respects_limits() -> None:
    qd0 = 0.3 * V_MAX * np.array([1, -1, 0, 1, -1, 0, 1])
    qdd0 = 0.2 * A_MAX * np.array([0, 1, -1, 0, 1, -1, 0])
    goal = HOME + np.array([0.3, -0.2, 0.5, 0.0, -0.4, 0.1, 0.25])
    options = RetargetOptions(velocity_scale=0.8, acceleration_scale=0.7)
    traj = plan_retarget_trajectory(HOME, qd0, qdd0, goal, V_MAX, A_MAX, options, DT)

    r = JointRetargeter(V_MAX, A_MAX, DT, options)
    r.reset(HOME, qd0, qdd0)
    r.set_target(goal)
    states = _with_start_state(HOME, qd0, qdd0, _run(r, 3000, until_finished=True))
    q, qd, qdd = _arrays(states)

    on_grid = len(traj.times) - 1  # the last sample is the final instant, maybe off the grid
    np.testing.assert_allclose(traj.times[:on_grid], np.arange(on_grid) * DT)
    assert traj.times[-1] - traj.times[-2] <= DT + 1e-12
    assert len(states) >= on_grid
    np.testing.assert_allclose(traj.positions[:on_grid], q[:on_grid], atol=1e-6)
    np.testing.assert_allclose(traj.velocities[:on_grid], qd[:on_grid], atol=1e-6)
    np.testing.assert_allclose(traj.accelerations[:on_grid], qdd[:on_grid], atol=1e-6)
    np.testing.assert_allclose(traj.positions[-1], goal, atol=1e-9)
    np.testing.assert_allclose(traj.velocities[-1], 0.0, atol=1e-9)
    np.testing.assert_allclose(q[-1], goal, atol=1e-9)
    _assert_within_limits(traj.positions[:on_grid], traj.velocities[:on_grid],
                          traj.accelerations[:on_grid], v=0.8 * V_MAX, a=0.7 * A_MAX)


def test_plan_unwraps_continuous_joints_and_holds_at_goal() -> None:
    q0 = HOME.copy()
    q0[6] = 3.0
    goal = q0.copy()
    goal[6] = -3.0
    traj = plan_retarget_trajectory(q0, None, None, goal, V_MAX, A_MAX)
    assert traj.positions[-1, 6] == pytest.approx(-3.0 + 2 * np.pi)
    assert np.ptp(traj.positions[:, 6]) < 0.3
    held = plan_retarget_trajectory(HOME, None, None, HOME, V_MAX, A_MAX)
    assert held.times.shape == (1,) and held.duration == 0.0


# ------------------------------------------------------------------ property
@settings(max_examples=25, deadline=None, derandomize=True)
@given(
    delta=st.lists(st.floats(-1.0, 1.0), min_size=7, max_size=7),
    v_frac=st.lists(st.floats(-1.0, 1.0), min_size=7, max_size=7),
)
def test_random_goals_and_velocities_finish_within_limits(
    delta: list[float], v_frac: list[float]
) -> None:
    qd0 = np.array(v_frac) * V_MAX
    goal = HOME + np.array(delta)
    r = _retargeter()
    r.reset(HOME, qd0)
    r.set_target(goal)
    states = _run(r, 5000, until_finished=True)
    assert states[-1].finished
    np.testing.assert_allclose(states[-1].position, goal, atol=1e-8)
    _assert_within_limits(*_arrays(_with_start_state(HOME, qd0, np.zeros(7), states)))


# ------------------------------------------------------------------ validation
@pytest.mark.parametrize(
    ("v_max", "a_max", "dt", "match"),
    [
        (np.ones(6), A_MAX, DT, r"a_max must have shape \(6,\)"),
        (np.ones((7, 1)), A_MAX, DT, r"v_max must have shape \(n,\)"),
        (V_MAX, np.ones(3), DT, r"a_max must have shape \(7,\)"),
        (-V_MAX, A_MAX, DT, "v_max must be positive"),
        (V_MAX, 0.0 * A_MAX, DT, "a_max must be positive"),
        (np.full(7, np.nan), A_MAX, DT, "v_max must be finite"),
        (V_MAX, np.full(7, np.inf), DT, "a_max must be finite"),
        (V_MAX, A_MAX, 0.0, "dt must be a positive"),
        (V_MAX, A_MAX, -0.01, "dt must be a positive"),
        (V_MAX, A_MAX, float("nan"), "dt must be a positive"),
    ],
)
def test_constructor_validation(
    v_max: np.ndarray, a_max: np.ndarray, dt: float, match: str
) -> None:
    with pytest.raises(ValueError, match=match):
        JointRetargeter(v_max, a_max, dt)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"velocity_scale": 0.0}, "velocity_scale must be in"),
        ({"acceleration_scale": 1.5}, "acceleration_scale must be in"),
        ({"stop_acceleration_scale": float("nan")}, "stop_acceleration_scale must be in"),
        ({"jerk_max": -1.0}, "jerk_max must be a positive"),
        ({"jerk_max": [1.0, np.inf]}, "jerk_max must be a positive"),
    ],
)
def test_options_validation(kwargs: dict[str, object], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        RetargetOptions(**kwargs)  # type: ignore[arg-type]


def test_options_jerk_forms() -> None:
    assert RetargetOptions(jerk_max=np.full(7, 5.0)).jerk_max == (5.0,) * 7
    assert RetargetOptions(jerk_max=5) == RetargetOptions(jerk_max=5.0)
    hash(RetargetOptions(jerk_max=[1.0, 2.0]))
    with pytest.raises(ValueError, match="jerk_max must have 7 values"):
        JointRetargeter(V_MAX, A_MAX, DT, RetargetOptions(jerk_max=(1.0, 2.0)))
    # A scalar jerk applies to every joint.
    r = JointRetargeter(V_MAX, A_MAX, DT, RetargetOptions(jerk_max=4.0))
    r.reset(HOME)
    r.set_target(HOME + 0.5)
    states = _run(r, 3000, until_finished=True)
    _assert_within_limits(*_arrays(_with_start_state(HOME, np.zeros(7), np.zeros(7), states)),
                          j=np.full(7, 4.0))


def test_continuous_mask_validation() -> None:
    with pytest.raises(ValueError, match="continuous must be a boolean mask of shape"):
        JointRetargeter(V_MAX, A_MAX, DT, continuous=np.array([True, False]))
    with pytest.raises(ValueError, match="continuous must be a boolean mask of shape"):
        JointRetargeter(V_MAX, A_MAX, DT, continuous=np.ones(7))


def test_state_argument_validation() -> None:
    r = _retargeter()
    with pytest.raises(ValueError, match=r"q must have shape \(7,\)"):
        r.reset(np.zeros(6))
    with pytest.raises(ValueError, match="qd must be finite"):
        r.reset(HOME, np.full(7, np.nan))
    with pytest.raises(ValueError, match=r"qdd must have shape \(7,\)"):
        r.reset(HOME, None, np.zeros(8))
    with pytest.raises(ValueError, match="q_goal must be finite"):
        r.set_target(np.full(7, np.inf))
    with pytest.raises(ValueError, match=r"q_goal must have shape \(7,\)"):
        r.set_target([0.0, 1.0])  # type: ignore[arg-type]
    for bad in (0.0, -0.5, 1.01, float("nan"), "fast"):
        with pytest.raises(ValueError, match="speed limit scale must be in"):
            r.set_speed_limit(bad)  # type: ignore[arg-type]


def test_update_and_state_before_reset_raise() -> None:
    r = _retargeter()
    r.set_target(HOME)  # allowed: used once reset() gives the position
    with pytest.raises(RuntimeError, match=r"update\(\) called before reset\(\)"):
        r.update()
    with pytest.raises(RuntimeError, match=r"before reset\(\)"):
        _ = r.state


def test_ruckig_errors_become_planning_errors() -> None:
    # joint_2 is not continuous, so an absurd goal reaches ruckig, which cannot time it.
    goal = HOME.copy()
    goal[1] = 1e20
    r = _retargeter()
    r.reset(HOME)
    r.set_target(goal)
    with pytest.raises(PlanningError, match=r"ruckig failed to update the trajectory: \[ruckig\]"):
        r.update()
    with pytest.raises(PlanningError, match=r"ruckig failed to plan the trajectory"):
        plan_retarget_trajectory(HOME, None, None, goal, V_MAX, A_MAX)


def test_plan_validation() -> None:
    with pytest.raises(ValueError, match=r"q0 must have shape \(7,\)"):
        plan_retarget_trajectory(np.zeros(3), None, None, HOME, V_MAX, A_MAX)
    with pytest.raises(ValueError, match="qd0 must be finite"):
        plan_retarget_trajectory(HOME, np.full(7, np.nan), None, HOME, V_MAX, A_MAX)
    with pytest.raises(ValueError, match=r"q_goal must have shape \(7,\)"):
        plan_retarget_trajectory(HOME, None, None, np.zeros(2), V_MAX, A_MAX)
    with pytest.raises(ValueError, match="dt must be a positive"):
        plan_retarget_trajectory(HOME, None, None, HOME, V_MAX, A_MAX, None, 0.0)
