"""The real-robot platform (executive/gen3) against an in-memory Kortex stand-in.

Most tests run on simulated time (`SimClock`); the streaming tests run on the wall clock,
since the streaming loop paces itself in wall time. No pybullet, no kortex_api.
"""

from __future__ import annotations

import sys
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pydantic import ValidationError

from executive.config import ReleaseConfig
from executive.gen3 import INSTALL_STEPS, Gen3Config, KortexUnavailableError, load_kortex
from executive.gen3.conversion import (
    GRIPPER_STROKE,
    ConversionError,
    JointLimits,
    degrees_to_radians_measured,
    gripper_percent_to_width,
    gripper_position_to_width,
    gripper_width_to_position,
    joint_speed_command,
    remaining_path,
    tool_wrench_to_world,
    trajectory_to_precomputed,
)
from executive.gen3.platform import ConnectionLostError, Gen3Platform
from executive.platform import CameraError, PlatformError
from motion.retarget import JointRetargeter
from motion.robot import RobotModel
from motion.trajectory import GEN3_CONTINUOUS, JointTrajectory, TrajectoryOptions, time_optimal
from perception.types import CameraIntrinsics, HumanKeypoints, RGBDFrame
from tests.kortex_standin import SUB_ERROR_CODES, SimClock, StandinKortex

ROBOT = RobotModel()
LIMITS = JointLimits.from_robot(ROBOT)
Q0 = ROBOT.home.copy()
STEP = np.array([0.2, 0.1, -0.2, 0.1, 0.3, -0.1, 0.4])  # rad, a short move from Q0


def _traj(q_from: np.ndarray, q_to: np.ndarray, scale: float = 0.6) -> JointTrajectory:
    return time_optimal(np.array([q_from, q_to]), ROBOT.v_max * scale, ROBOT.a_max,
                        TrajectoryOptions())


def _platform(clock: SimClock | None = None, q0: np.ndarray = Q0, camera: object = None,
              people: object = None, standin: StandinKortex | None = None,
              **config: object) -> tuple[Gen3Platform, StandinKortex, SimClock]:
    clock = clock or SimClock()
    k = standin or StandinKortex(clock=clock, q0=q0)
    p = Gen3Platform(Gen3Config(**config), ROBOT, camera=camera, people=people,  # type: ignore[arg-type]
                     kortex=k, clock=clock, sleep=clock.sleep)
    return p, k, clock


def _run(p: Gen3Platform, limit: float = 30.0, dt: float = 0.05) -> float:
    """Step until trajectory_done; the simulated time it took [s]."""
    t0 = p.now()
    while not p.trajectory_done():
        assert p.now() - t0 < limit, "the motion did not end"
        p.step(dt)
    return p.now() - t0


# ==================================================================== conversion
def test_precomputed_is_degrees_every_millisecond_from_the_measured_point() -> None:
    traj = _traj(Q0, Q0 + STEP)
    el = trajectory_to_precomputed(traj, Q0, LIMITS)
    assert el.times[0] == 0.0
    assert np.allclose(np.diff(el.times), 0.001) and np.all(np.diff(el.times) > 0)
    assert el.times[-1] >= traj.duration and el.times[-1] - traj.duration < 0.001
    assert len(el) == el.times.shape[0] == el.angles.shape[0]
    # the plan in degrees at the element times (speed_scale 1)
    for j in (37, len(el) // 2, len(el) - 50):
        q, qd = traj.sample(el.times[j])
        assert np.allclose(el.angles[j], np.rad2deg(q), atol=1e-3)
        assert np.allclose(el.speeds[j], np.rad2deg(qd), atol=0.05)
    assert np.array_equal(el.angles[0], np.rad2deg(Q0) - 360.0 * np.where(
        GEN3_CONTINUOUS, np.ceil((np.rad2deg(Q0) - 180.0) / 360.0), 0.0))
    assert np.allclose(el.angles[-1], np.rad2deg(Q0 + STEP), atol=1e-9)
    assert np.all(el.speeds[-1] == 0.0) and np.all(el.accelerations[-1] == 0.0)


def test_speed_scale_slows_the_timing() -> None:
    traj = _traj(Q0, Q0 + STEP)
    full = trajectory_to_precomputed(traj, Q0, LIMITS)
    slow = trajectory_to_precomputed(traj, Q0, LIMITS, speed_scale=0.25)
    assert slow.duration == pytest.approx(full.duration * 4.0, abs=0.002)
    assert np.max(np.abs(slow.speeds)) == pytest.approx(0.25 * np.max(np.abs(full.speeds)),
                                                        rel=0.01)
    assert np.max(np.abs(slow.accelerations)) <= \
        0.0625 * np.max(np.abs(full.accelerations)) * 1.01 + 1e-9
    assert np.allclose(slow.angles[-1], full.angles[-1])


def test_continuous_joints_start_in_the_chosen_range_and_stay_continuous() -> None:
    q_meas = Q0.copy()
    q_meas[0] = -1.0  # -57.3 deg
    q_meas[2] = 3.0  # crosses 180 deg on the way
    goal = q_meas.copy()
    goal[2] = 3.4
    traj = _traj(q_meas, goal)
    signed = trajectory_to_precomputed(traj, q_meas, LIMITS, angle_convention="signed")
    unsigned = trajectory_to_precomputed(traj, q_meas, LIMITS, angle_convention="unsigned")
    assert signed.angles[0, 0] == pytest.approx(np.rad2deg(-1.0))
    assert unsigned.angles[0, 0] == pytest.approx(360.0 + np.rad2deg(-1.0))
    # joint_3 goes past 180 deg without a jump
    assert signed.angles[-1, 2] == pytest.approx(np.rad2deg(3.4))
    assert np.max(np.abs(np.diff(signed.angles[:, 2]))) < 0.1
    # bounded joints are sent as they are, in both conventions
    assert np.array_equal(signed.angles[:, 1], unsigned.angles[:, 1])


def test_a_plan_one_turn_away_on_a_continuous_joint_starts_from_the_arm() -> None:
    q_meas = Q0.copy()
    shifted = Q0.copy()
    shifted[4] += 2 * np.pi  # the same configuration, planned on another turn
    el = trajectory_to_precomputed(_traj(shifted, shifted + STEP), q_meas, LIMITS)
    assert el.angles[0, 4] == pytest.approx(np.rad2deg(q_meas[4]))
    assert el.angles[-1, 4] == pytest.approx(np.rad2deg(q_meas[4] + STEP[4]))


def test_a_small_start_offset_gets_a_lead_in_from_the_measured_point() -> None:
    traj = _traj(Q0, Q0 + STEP)
    full = trajectory_to_precomputed(traj, Q0, LIMITS)
    assert full.lead_in == 0.0
    q_meas = Q0 + np.array([0.0, 0.01, 0.0, -0.008, 0.0, 0.0, 0.005])
    el = trajectory_to_precomputed(traj, q_meas, LIMITS)
    assert np.allclose(el.angles[0, [1, 3, 5]], np.rad2deg(q_meas[[1, 3, 5]]))
    n = round(el.lead_in / 0.001)
    assert el.lead_in >= 0.02 and len(el) == len(full) + n
    assert np.allclose(el.angles[n:], full.angles)  # then the plan, unchanged
    assert np.allclose(el.angles[-1], np.rad2deg(Q0 + STEP), atol=1e-9)
    assert np.all(np.abs(np.deg2rad(el.speeds[:n])) <= 0.1 * ROBOT.v_max * (1 + 1e-6))
    assert np.all(np.abs(np.deg2rad(el.accelerations[:n])) <= 0.1 * ROBOT.a_max * (1 + 1e-6))


@pytest.mark.parametrize(
    ("edit", "words"),
    [
        (lambda t: t.positions.__setitem__((0, 3), t.positions[0, 3] + 0.06),
         ["point 0", "joint_4", "0.060 rad"]),
        (lambda t: t.positions.__setitem__((7, 2), np.nan), ["point 7", "non-finite position"]),
        (lambda t: t.velocities.__setitem__((9, 5), np.inf), ["point 9", "non-finite velocity"]),
        (lambda t: t.velocities.__setitem__((11, 0), 1.2), ["point 11", "joint_1 speed", "1.2"]),
        (lambda t: t.accelerations.__setitem__((4, 6), -9.0),
         ["point 4", "joint_7 acceleration"]),
        (lambda t: t.positions.__setitem__((12, 1), 2.5), ["point 12", "joint_2 position",
                                                           "outside"]),
        (lambda t: t.velocities.__setitem__((0, 2), 0.3), ["starts moving", "joint_3"]),
    ],
)
def test_bad_trajectories_are_refused_naming_the_point(edit, words) -> None:  # type: ignore[no-untyped-def]
    traj = _traj(Q0, Q0 + STEP)
    edit(traj)
    with pytest.raises(ConversionError) as info:
        trajectory_to_precomputed(traj, Q0, LIMITS)
    for w in words:
        assert w in str(info.value), str(info.value)


def test_too_long_and_malformed_trajectories_are_refused() -> None:
    far = Q0.copy()
    far[0] += 3.0  # under half a turn: time_optimal keeps the long way
    slow = time_optimal(np.array([Q0, far]), ROBOT.v_max * 0.05, ROBOT.a_max * 0.05)
    with pytest.raises(ConversionError, match="at most 30 s"):
        trajectory_to_precomputed(slow, Q0, LIMITS)
    ok = _traj(Q0, Q0 + STEP)
    with pytest.raises(ConversionError, match="at most 30 s"):
        trajectory_to_precomputed(ok, Q0, LIMITS, speed_scale=ok.duration / 31.0)
    with pytest.raises(ConversionError, match="elements"):
        trajectory_to_precomputed(ok, Q0, LIMITS, max_elements=100)
    wrong = JointTrajectory(ok.times, ok.positions[:, :6], ok.velocities[:, :6],
                            ok.accelerations[:, :6])
    with pytest.raises(ConversionError, match="shape"):
        trajectory_to_precomputed(wrong, Q0, LIMITS)
    with pytest.raises(ConversionError, match="speed_scale"):
        trajectory_to_precomputed(ok, Q0, LIMITS, speed_scale=0.0)


_bounded = st.floats(-2.0, 2.0)
_anywhere = st.floats(-30.0, 30.0)


@settings(max_examples=200, deadline=None)
@given(q=st.tuples(_anywhere, _bounded, _anywhere, _bounded, _anywhere, _bounded, _anywhere),
       noise=st.lists(st.floats(-3.0, 3.0), min_size=7, max_size=7))
def test_measured_degrees_unwrap_back_near_the_reference(q, noise) -> None:  # type: ignore[no-untyped-def]
    q = np.array(q)
    reported = np.rad2deg(q) % 360.0  # how the arm reports every joint
    back = degrees_to_radians_measured(reported, q + np.array(noise))
    assert np.allclose(back, q, atol=1e-9)
    fresh = degrees_to_radians_measured(reported)  # no history: (-pi, pi]
    assert np.all(fresh > -np.pi) and np.all(fresh <= np.pi)
    assert np.allclose(fresh[~GEN3_CONTINUOUS], q[~GEN3_CONTINUOUS], atol=1e-9)


@settings(max_examples=100, deadline=None)
@given(start=st.floats(-np.pi, np.pi),
       steps=st.lists(st.floats(-3.0, 3.0), min_size=1, max_size=40))
def test_tracking_a_continuous_joint_through_many_turns(start, steps) -> None:  # type: ignore[no-untyped-def]
    q_ref = degrees_to_radians_measured(np.full(7, np.rad2deg(start) % 360.0))
    true = float(q_ref[0])  # the first reading, in (-pi, pi]
    assert np.cos(true - start) == pytest.approx(1.0)
    for s in steps:
        true += s
        q_ref = degrees_to_radians_measured(np.full(7, np.rad2deg(true) % 360.0), q_ref)
        assert q_ref[0] == pytest.approx(true, abs=1e-9)
    with pytest.raises(ConversionError):
        degrees_to_radians_measured(np.full(7, np.nan))


@settings(max_examples=200, deadline=None)
@given(width=st.floats(0.0, GRIPPER_STROKE))
def test_gripper_width_round_trip(width) -> None:  # type: ignore[no-untyped-def]
    pos = gripper_width_to_position(width)
    assert 0.0 <= pos <= 1.0
    assert gripper_position_to_width(pos) == pytest.approx(width, abs=1e-12)
    assert gripper_percent_to_width(100.0 * pos) == pytest.approx(width, abs=1e-12)


def test_gripper_ends_and_refusals() -> None:
    assert gripper_width_to_position(GRIPPER_STROKE) == 0.0  # open
    assert gripper_width_to_position(0.0) == 1.0  # closed
    assert gripper_position_to_width(1.02) == 0.0  # a reading past closed is clipped
    for bad in (-0.01, 0.1, float("nan")):
        with pytest.raises(ConversionError):
            gripper_width_to_position(bad)
    with pytest.raises(ConversionError):
        gripper_position_to_width(float("inf"))


def test_joint_speed_command_scales_feeds_back_and_clips() -> None:
    q = np.zeros(7)
    qd = np.full(7, 0.4)
    cmd = joint_speed_command(q, qd, q, speed_scale=0.5, gain=2.0, v_max=ROBOT.v_max)
    assert np.allclose(cmd, np.rad2deg(0.2))
    meas = q.copy()
    meas[0] = 2 * np.pi - 0.01  # the same angle as -0.01: the error is +0.01, not -6.27
    meas[1] = -0.05
    cmd = joint_speed_command(q, np.zeros(7), meas, speed_scale=1.0, gain=2.0,
                              v_max=ROBOT.v_max)
    assert cmd[0] == pytest.approx(np.rad2deg(0.02))
    assert cmd[1] == pytest.approx(np.rad2deg(0.1))
    cmd = joint_speed_command(q, np.full(7, 5.0), q, speed_scale=1.0, gain=0.0,
                              v_max=ROBOT.v_max)
    assert np.allclose(cmd, np.rad2deg(ROBOT.v_max))


def test_remaining_path_starts_where_the_arm_stopped() -> None:
    traj = _traj(Q0, Q0 + STEP)
    tau = 0.4 * traj.duration
    q_now, _ = traj.sample(tau + 0.05)  # braked a little past tau
    rest = remaining_path(traj, tau, q_now)
    assert np.array_equal(rest[0], q_now)
    assert np.allclose(rest[-1], Q0 + STEP)
    assert rest.shape[0] > 2
    done = remaining_path(traj, traj.duration, Q0 + STEP)
    assert done.shape[0] == 1


def test_tool_wrench_is_rotated_into_world_axes() -> None:
    q = ROBOT.observe
    R = ROBOT.fk(q, "tool_frame")[:3, :3]  # noqa: N806
    f_world = np.array([1.0, -2.0, 3.0])
    f, t = tool_wrench_to_world(R.T @ f_world, np.zeros(3), q, ROBOT)
    assert np.allclose(f, f_world) and np.allclose(t, 0.0)


# ==================================================================== configuration and import
def test_config_defaults_and_validation() -> None:
    c = Gen3Config()
    assert (c.robot_ip, c.port, c.udp_port, c.username, c.password) == \
        ("192.168.1.10", 10000, 10001, "admin", "admin")
    assert c.speed_scale == 0.3 and c.trajectory_period == 0.001
    assert c.session_inactivity_timeout_ms == 60000
    assert c.connection_inactivity_timeout_ms == 2000
    assert Gen3Config(robot_ip="gen3-left.lab").robot_ip == "gen3-left.lab"
    for bad in ("192.168.1.300", "bad host", "", "-gen3", "a..b"):
        with pytest.raises(ValidationError, match="robot_ip"):
            Gen3Config(robot_ip=bad)
    for field, value in (("speed_scale", 0.0), ("speed_scale", 1.5), ("port", 0),
                         ("servo_period", 0.01), ("reconnect_attempts", -1)):
        with pytest.raises(ValidationError, match=field):
            Gen3Config(**{field: value})
    with pytest.raises(ValidationError, match="reconnect_backoff_max"):
        Gen3Config(reconnect_backoff=2.0, reconnect_backoff_max=1.0)
    with pytest.raises(ValidationError):
        Gen3Config(unknown_field=1)  # type: ignore[call-arg]


def test_load_kortex_without_the_wheel_says_how_to_install_it(monkeypatch) -> None:  # type: ignore[no-untyped-def]
    for name in list(sys.modules):
        if name == "kortex_api" or name.startswith("kortex_api."):
            monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, "kortex_api", None)  # any import of it fails
    with pytest.raises(KortexUnavailableError) as info:
        load_kortex()
    assert isinstance(info.value, PlatformError)
    text = str(info.value)
    assert INSTALL_STEPS in text
    assert "kortex_api-2.6.0.post3-py3-none-any.whl" in text
    assert "protobuf==3.20.3" in text and "docs/hardware.md" in text
    with pytest.raises(KortexUnavailableError):
        Gen3Platform(Gen3Config(), ROBOT)  # the default kortex is load_kortex()


# ==================================================================== connection
def test_connects_with_a_session_in_high_level_mode() -> None:
    p, k, _ = _platform(username="admin", password="admin")
    info = k.sessions_created[0]
    assert (info.username, info.password) == ("admin", "admin")
    assert info.session_inactivity_timeout == 60000
    assert info.connection_inactivity_timeout == 2000
    assert k.payloads("SetServoingMode")[0].servoing_mode == k.Base_pb2.SINGLE_LEVEL_SERVOING
    assert k.subscriptions == 1
    assert np.allclose(p.joint_positions(), ROBOT.wrap(Q0))
    assert p.facts().to_json() == {}
    p.close()


def test_wrong_credentials_are_a_platform_error() -> None:
    clock = SimClock()
    k = StandinKortex(clock=clock, q0=Q0)
    with pytest.raises(PlatformError, match="wrong user name"):
        Gen3Platform(Gen3Config(password="nope"), ROBOT, kortex=k, clock=clock,
                     sleep=clock.sleep)
    assert k.disconnects == 1  # the half-built connection was released


def test_measured_angles_are_radians_with_continuous_joints_unwrapped() -> None:
    q0 = Q0.copy()
    q0[0] = 3.1  # 177.6 deg, about to wrap past 180
    p, k, clock = _platform(q0=q0)
    q_start = p.joint_positions()
    goal = q_start.copy()
    goal[0] = 3.5  # 200.5 deg: the arm reports 200.5, we keep 3.5 rad, not -2.78
    p.execute(_traj(q_start, goal))
    _run(p)
    assert p.joint_positions()[0] == pytest.approx(3.5, abs=1e-6)
    assert k.arm.feedback().actuators[0].position == pytest.approx(np.rad2deg(3.5))
    assert np.all(np.abs(p.joint_velocities()) < 1e-9)


# ==================================================================== execute
def test_execute_sends_the_converted_precomputed_trajectory() -> None:
    p, k, _ = _platform(speed_scale=0.5)
    q = p.joint_positions()
    traj = _traj(q, q + STEP)
    p.execute(traj)
    [msg] = k.payloads("PlayPreComputedJointTrajectory")
    expected = trajectory_to_precomputed(traj, q, LIMITS, speed_scale=0.5)
    assert msg.mode == k.Base_pb2.TRAJECTORY_CONTINUITY_MODE_POSITION
    els = msg.trajectory_elements
    assert len(els) == len(expected)
    assert els[0].time_from_start == 0.0
    assert np.allclose(np.diff([e.time_from_start for e in els]), 0.001)
    for i in (0, len(els) // 3, len(els) - 1):
        assert np.allclose(els[i].joint_angles, expected.angles[i])
        assert np.allclose(els[i].joint_speeds, expected.speeds[i])
        assert np.allclose(els[i].joint_accelerations, expected.accelerations[i])
    # the first element is where the arm reports it is (modulo a turn)
    reported = np.array([a.position for a in k.arm.feedback().actuators])
    assert np.allclose((np.array(els[0].joint_angles) - reported + 180) % 360 - 180, 0.0,
                       atol=1e-9)
    p.close()


def test_trajectory_done_follows_action_end_and_motion_time_counts_plan_time() -> None:
    p, k, _ = _platform(speed_scale=0.5)
    q = p.joint_positions()
    traj = _traj(q, q + STEP)
    mt0, t0 = p.motion_time(), p.now()
    p.execute(traj)
    assert not p.trajectory_done()
    # the end of another kind of action is not this trajectory's
    k.arm.notify(k.Base_pb2.ACTION_END, action_type=k.Base_pb2.SEND_JOINT_SPEEDS)
    assert not p.trajectory_done()
    p.step(0.5 * traj.duration)  # wall time: a quarter of the plan at speed_scale 0.5
    sp_q, sp_qd, _ = p.setpoint()
    q_plan, qd_plan = traj.sample(0.25 * traj.duration)
    assert np.allclose(sp_q, q_plan, atol=1e-6) and np.allclose(sp_qd, qd_plan, atol=1e-6)
    assert not p.trajectory_done()
    wall = _run(p, dt=0.01) + 0.5 * traj.duration
    assert wall == pytest.approx(2.0 * traj.duration, abs=0.02)
    assert k.arm.notifications[-1].action_event == k.Base_pb2.ACTION_END
    assert p.motion_time() - mt0 < p.now() - t0 - 0.9 * traj.duration
    assert p.motion_time() - mt0 == pytest.approx(traj.duration + (p.now() - t0 - wall),
                                                  abs=0.03)
    assert np.allclose(p.joint_positions(), q + STEP, atol=1e-6)
    assert p.trajectory_done()
    assert np.allclose(p.setpoint()[0], q + STEP)


def test_an_aborted_trajectory_surfaces_as_a_platform_error_naming_the_abort() -> None:
    p, k, _ = _platform()
    q = p.joint_positions()
    k.arm.abort_at = (0.3, SUB_ERROR_CODES.CONTROL_JOINT_POSITION_LIMIT)
    p.execute(_traj(q, q + STEP))
    p.step(0.5)
    with pytest.raises(PlatformError, match="aborted.*CONTROL_JOINT_POSITION_LIMIT"):
        p.trajectory_done()
    assert p.trajectory_done()  # reported once; the motion is dropped
    p.execute(_traj(p.joint_positions(), q))  # and the arm takes new commands
    _run(p)


def test_a_rejected_start_and_a_preprocessing_abort_are_reported() -> None:
    p, k, _ = _platform()
    q = p.joint_positions()
    k.arm.start_tolerance_deg = -1.0  # the arm finds any start point wrong
    p.execute(_traj(q, q + STEP))
    with pytest.raises(PlatformError, match="CONTROL_WRONG_STARTING_POINT"):
        p.trajectory_done()
    k.arm.start_tolerance_deg = 0.1
    p2, k2, _ = _platform(trajectory_period=0.002)  # the arm takes 1 ms steps only
    p2.execute(_traj(q, q + STEP))
    with pytest.raises(PlatformError, match="rejected.*1 ms"):
        p2.trajectory_done()
    assert "GetTrajectoryErrorReport" in k2.names()


def test_no_action_end_in_time_stops_the_arm() -> None:
    p, k, _ = _platform(speed_scale=1.0, action_timeout_margin=1.0)
    q = p.joint_positions()
    traj = _traj(q, q + STEP)
    k.arm.stall = True
    p.execute(traj)
    stops = k.names().count("Stop")
    with pytest.raises(PlatformError, match="no ACTION_END"):
        _run(p, limit=traj.duration + 3.0)
    assert p.now() - k.stamps("PlayPreComputedJointTrajectory")[0] == \
        pytest.approx(traj.duration + 1.0, abs=0.06)
    assert k.names().count("Stop") == stops + 1


def test_bad_trajectories_are_refused_with_nothing_sent() -> None:
    p, k, _ = _platform()
    q = p.joint_positions()
    off = q.copy()
    off[1] += 0.08
    with pytest.raises(PlatformError, match="0.080 rad from the measured configuration"):
        p.execute(_traj(off, off + STEP))
    t = _traj(q, q + STEP)
    t.positions[3, 0] = np.nan
    with pytest.raises(PlatformError, match="non-finite"):
        p.execute(t)
    bad_shape = JointTrajectory(t.times, t.positions[:, :5], t.velocities[:, :5],
                                t.accelerations[:, :5])
    with pytest.raises(PlatformError, match="shape"):
        p.execute(bad_shape)
    with pytest.raises(PlatformError, match="JointTrajectory"):
        p.execute("not a trajectory")  # type: ignore[arg-type]
    assert "PlayPreComputedJointTrajectory" not in k.names()
    assert "Stop" not in k.names()


def test_stop_holds_where_the_arm_is() -> None:
    p, k, _ = _platform()
    q = p.joint_positions()
    p.execute(_traj(q, q + STEP))
    p.step(0.8)
    p.stop()
    assert k.names()[-1] == "Stop"
    held = p.joint_positions()
    assert p.trajectory_done()
    p.step(0.5)
    assert np.allclose(p.joint_positions(), held)
    assert np.allclose(p.setpoint()[0], held)
    assert not np.allclose(held, q + STEP, atol=1e-3)


def test_a_hold_trajectory_sends_nothing_and_is_done() -> None:
    p, k, _ = _platform()
    q = p.joint_positions()
    p.execute(time_optimal(np.array([q, q]), ROBOT.v_max, ROBOT.a_max))
    assert "PlayPreComputedJointTrajectory" not in k.names()
    assert p.trajectory_done()


# ==================================================================== e-stop and pause
def test_estop_refuses_motion_until_reset() -> None:
    p, k, _ = _platform()
    q = p.joint_positions()
    p.execute(_traj(q, q + STEP))
    p.step(0.3)
    p.estop()
    assert p.estopped and "ApplyEmergencyStop" in k.names()
    held = p.joint_positions()
    for call in (lambda: p.execute(_traj(held, q)), p.gripper_open,
                 lambda: p.servo(JointRetargeter(ROBOT.v_max, ROBOT.a_max,
                                                 p.control_period))):
        with pytest.raises(PlatformError, match="emergency stop"):
            call()
    p.step(0.5)
    assert np.allclose(p.joint_positions(), held)
    p.reset_estop()
    assert not p.estopped and k.names()[-2:] == ["ClearFaults", "RefreshFeedback"]
    p.execute(_traj(p.joint_positions(), q))
    _run(p)
    assert np.allclose(p.joint_positions(), q, atol=1e-6)


def test_an_unreachable_estop_says_to_use_the_hardware_one() -> None:
    p, k, _ = _platform(reconnect_attempts=1)
    k.drop_session()
    k.refuse_connections = 1
    with pytest.raises(PlatformError, match="hardware emergency stop"):
        p.estop()
    assert p.estopped  # motion stays refused whatever happened


def test_faults_reported_by_the_arm_refuse_motion() -> None:
    p, k, _ = _platform()
    k.arm.estopped = True  # e.g. the pendant's emergency stop: the arm shows a fault
    q = p.joint_positions()
    with pytest.raises(PlatformError, match="reports faults"):
        p.execute(_traj(q, q + STEP))
    p.reset_estop()
    p.execute(_traj(q, q + STEP))
    _run(p)


def test_pause_without_motion_holds_motion_time() -> None:
    p, _, _ = _platform()
    mt = p.motion_time()
    p.pause()
    p.step(1.0)
    assert p.motion_time() == pytest.approx(mt)
    p.resume()
    p.step(1.0)
    assert p.motion_time() == pytest.approx(mt + 1.0)


def test_pause_stops_and_resume_replays_the_rest_from_where_the_arm_is() -> None:
    p, k, _ = _platform(speed_scale=1.0)
    q = p.joint_positions()
    traj = _traj(q, q + STEP)
    p.execute(traj)
    p.step(0.4 * traj.duration)
    p.pause()
    assert p.paused and k.names()[-1] == "Stop"
    stopped = p.joint_positions()
    mt = p.motion_time()
    p.step(2.0)
    assert p.motion_time() == pytest.approx(mt)  # held time is not motion time
    assert not p.trajectory_done()
    assert np.allclose(p.setpoint()[0], stopped)
    p.resume()
    assert not p.paused
    msgs = k.payloads("PlayPreComputedJointTrajectory")
    assert len(msgs) == 2
    first = np.array(msgs[1].trajectory_elements[0].joint_angles)
    reported = np.array([a.position for a in k.arm.feedback().actuators])
    assert np.allclose((first - reported + 180) % 360 - 180, 0.0, atol=1e-9)
    _run(p)
    assert np.allclose(p.joint_positions(), q + STEP, atol=1e-6)


# ==================================================================== gripper
def test_gripper_position_commands_and_state() -> None:
    p, k, _ = _platform()
    assert p.gripper_state().width == pytest.approx(GRIPPER_STROKE)
    k.arm.object_width = 0.04
    p.gripper_close()
    cmd = k.payloads("SendGripperCommand")[-1]
    assert cmd.mode == k.Base_pb2.GRIPPER_POSITION and cmd.gripper.finger[0].value == 1.0
    st0 = p.gripper_state()
    assert st0.closing and st0.moving
    for _ in range(20):
        p.step(0.05)
    st1 = p.gripper_state()
    assert st1.width == pytest.approx(0.04, abs=1e-6) and not st1.moving and st1.closing
    p.gripper_open()
    assert k.payloads("SendGripperCommand")[-1].gripper.finger[0].value == 0.0
    for _ in range(20):
        p.step(0.05)
    assert p.gripper_state().width == pytest.approx(GRIPPER_STROKE)
    assert not p.gripper_state().closing
    # a pre-shape: open only so far (a grasp whose fully open fingers would meet the table)
    p.gripper_open(0.05)
    value = k.payloads("SendGripperCommand")[-1].gripper.finger[0].value
    assert value == pytest.approx(1.0 - 0.05 / GRIPPER_STROKE)
    for _ in range(20):
        p.step(0.05)
    assert p.gripper_state().width == pytest.approx(0.05, abs=1e-3)
    with pytest.raises(PlatformError, match="gripper width"):
        p.gripper_open(0.2)


# ==================================================================== wrench
def test_wrench_is_the_raw_estimate_in_world_axes() -> None:
    bias, drift = np.array([15.0, -3.0, 2.0]), np.array([0.4, 0.0, -0.2])
    clock = SimClock()
    k = StandinKortex(clock=clock, q0=Q0, wrench_bias=bias, wrench_drift=drift)
    p, _, _ = _platform(clock=clock, standin=k)
    w = p.wrench()
    assert np.allclose(w.force, bias)  # not zeroed
    p.step(10.0)
    assert np.allclose(p.wrench().force, bias + 10.0 * drift)
    assert p.wrench().stamp == pytest.approx(p.now())
    # an arm that reports tool axes: rotated with the model's tool_frame
    clock2 = SimClock()

    def R_world_tool(q: np.ndarray) -> np.ndarray:  # noqa: N802
        return ROBOT.fk(q, "tool_frame")[:3, :3]

    k2 = StandinKortex(clock=clock2, q0=ROBOT.observe, wrench_bias=bias,
                       tool_rotation=R_world_tool)
    p2, _, _ = _platform(clock=clock2, standin=k2, q0=ROBOT.observe, wrench_frame="tool")
    raw = k2.arm.feedback().base
    assert not np.allclose([raw.tool_external_wrench_force_x, raw.tool_external_wrench_force_y,
                            raw.tool_external_wrench_force_z], bias)
    assert np.allclose(p2.wrench().force, bias, atol=1e-9)


def test_a_15_newton_pull_is_seen_on_a_biased_drifting_estimate_from_a_still_baseline(
) -> None:
    """The release's rule (behaviours/release_on_pull.py): a median baseline once the arm has
    been still, then a pull is |F - baseline| above the threshold for the hold time."""
    cfg = ReleaseConfig()
    bias, drift = np.array([15.0, 4.0, -6.0]), np.array([0.5, -0.3, 0.2])  # N, N/s
    clock = SimClock()
    k = StandinKortex(clock=clock, q0=Q0, wrench_bias=bias, wrench_drift=drift)
    p, _, _ = _platform(clock=clock, standin=k)
    dt = 1.0 / 30.0
    # the raw estimate is far from zero with nobody pulling: no absolute threshold works
    assert np.linalg.norm(p.wrench().force) > 2 * cfg.threshold
    while not p.wrench_settled():
        p.step(dt)
    samples: list[np.ndarray] = []
    t0 = p.now()
    while p.now() - t0 < cfg.baseline_time or len(samples) < 3:
        samples.append(p.wrench().force)
        p.step(dt)
    baseline = np.median(samples, axis=0)

    def pulled(seconds: float) -> float | None:
        since = None
        t_end = p.now() + seconds
        while p.now() < t_end:
            change = float(np.linalg.norm(p.wrench().force - baseline))
            if change > cfg.threshold:
                since = p.now() if since is None else since
                if p.now() - since >= cfg.hold_time:
                    return change
            else:
                since = None
            p.step(dt)
        return None

    assert pulled(2.0) is None  # the drift alone stays under the threshold meanwhile
    k.arm.external_force = np.array([-15.0, 0.0, 0.0])  # the person pulls towards them
    change = pulled(1.0)
    assert change is not None and change == pytest.approx(15.0, abs=2.5)


# ==================================================================== streaming (wall clock)
def _wall_platform(**config: object) -> tuple[Gen3Platform, StandinKortex]:
    k = StandinKortex(clock=time.monotonic, q0=Q0)
    p = Gen3Platform(Gen3Config(**config), ROBOT, kortex=k)  # type: ignore[arg-type]
    return p, k


def _retargeter(p: Gen3Platform, goal: np.ndarray) -> JointRetargeter:
    q, qd, qdd = p.setpoint()
    r = JointRetargeter(ROBOT.v_max, ROBOT.a_max, p.control_period)
    r.reset(q, qd, qdd)
    r.set_target(goal)
    return r


def _wait(p: Gen3Platform, seconds: float) -> bool:
    t_end = time.monotonic() + seconds
    while time.monotonic() < t_end:
        if p.trajectory_done():
            return True
        time.sleep(0.02)
    return False


def test_servo_streams_joint_speeds_at_the_control_period_and_stops_cleanly() -> None:
    p, k = _wall_platform(speed_scale=1.0)
    assert p.control_period == 0.025
    q = p.joint_positions()
    goal = q + np.array([0.1, -0.08, 0.0, 0.05, 0.0, 0.0, 0.1])
    p.servo(_retargeter(p, goal))
    assert not p.trajectory_done()
    assert _wait(p, 5.0), "the stream did not reach its goal"
    assert np.allclose(p.joint_positions(), goal, atol=0.01)
    stamps = np.array(k.stamps("SendJointSpeedsCommand"))
    assert stamps.shape[0] >= 10
    assert np.median(np.diff(stamps)) == pytest.approx(0.025, rel=0.3)
    msg = k.payloads("SendJointSpeedsCommand")[0]
    assert [s.joint_identifier for s in msg.joint_speeds] == list(range(7))
    threads = (p._stream.thread, p._stream.watchdog)  # type: ignore[union-attr]
    p.stop()
    assert all(t is not None and not t.is_alive() for t in threads)
    n = len(k.stamps("SendJointSpeedsCommand"))
    time.sleep(0.1)
    assert len(k.stamps("SendJointSpeedsCommand")) == n
    assert k.names()[-1] == "Stop"
    p.close()


def test_speed_scale_slows_the_stream_and_pause_ramps_it_to_zero() -> None:
    # the watchdog is another test's: a loaded CI machine once stalled this process 0.6 s
    p, k = _wall_platform(speed_scale=0.5, servo_watchdog=2.0)
    q = p.joint_positions()
    goal = q + np.array([0.3, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    p.servo(_retargeter(p, goal))
    time.sleep(0.4)
    stamps = np.array(k.stamps("SendJointSpeedsCommand"))
    assert np.median(np.diff(stamps)) == pytest.approx(0.05, rel=0.3)
    p.pause()
    time.sleep(0.35)  # longer than the 0.2 s ramp; a loaded machine may need a little more

    def resting() -> bool:
        last = k.payloads("SendJointSpeedsCommand")[-1]
        return all(s.value == 0.0 for s in last.joint_speeds)

    deadline = time.monotonic() + 3.0
    while not resting() and time.monotonic() < deadline:
        time.sleep(0.02)
    assert resting()
    time.sleep(0.15)  # the feedback after the zero command has arrived
    mt = p.motion_time()
    held = p.joint_positions()
    time.sleep(0.1)
    assert np.allclose(p.joint_positions(), held, atol=1e-9)
    assert p.motion_time() == pytest.approx(mt, abs=1e-3)
    p.resume()
    assert _wait(p, 6.0)
    assert np.allclose(p.joint_positions(), goal, atol=0.01)
    p.close()
    assert k.sessions_closed == 1


def test_a_late_streaming_cycle_trips_the_watchdog_and_stops_the_arm() -> None:
    p, k = _wall_platform(speed_scale=1.0, servo_watchdog=0.1)
    q = p.joint_positions()
    p.servo(_retargeter(p, q + np.full(7, 0.2)))
    time.sleep(0.1)
    k.hang_next_speed_command = 0.3
    time.sleep(0.6)
    assert "Stop" in k.names()
    with pytest.raises(PlatformError, match="streaming loop"):
        p.trajectory_done()
    n = len(k.stamps("SendJointSpeedsCommand"))
    time.sleep(0.1)
    assert len(k.stamps("SendJointSpeedsCommand")) == n  # nothing streams any more
    assert p.trajectory_done()
    p.close()


def test_servo_refuses_a_wrong_period_or_start() -> None:
    p, _ = _wall_platform()
    q = p.joint_positions()
    with pytest.raises(PlatformError, match="dt = 0.01"):
        p.servo(JointRetargeter(ROBOT.v_max, ROBOT.a_max, 0.01))
    with pytest.raises(PlatformError, match="never reset"):
        p.servo(JointRetargeter(ROBOT.v_max, ROBOT.a_max, p.control_period))
    r = JointRetargeter(ROBOT.v_max, ROBOT.a_max, p.control_period)
    r.reset(q + np.array([0.0, 0.0, 0.0, 0.1, 0.0, 0.0, 0.0]))
    with pytest.raises(PlatformError, match="0.100 rad from the arm"):
        p.servo(r)
    p.close()


def test_streaming_takes_over_a_playing_trajectory_smoothly() -> None:
    p, k = _wall_platform(speed_scale=1.0)
    q = p.joint_positions()
    traj = _traj(q, q + STEP)
    p.execute(traj)
    time.sleep(0.3)
    goal = q + 0.5 * STEP
    p.servo(_retargeter(p, goal))  # started from the trajectory's setpoint
    assert _wait(p, 6.0)  # the arm's abort of the replaced trajectory is not a fault
    assert np.allclose(p.joint_positions(), goal, atol=0.01)
    p.close()


def test_an_arm_that_keeps_its_trajectory_is_stopped_and_streamed_from_rest() -> None:
    p, k = _wall_platform(speed_scale=1.0)
    k.arm.speeds_preempt = False  # the arm refuses speeds while a trajectory plays
    q = p.joint_positions()
    p.execute(_traj(q, q + STEP))
    time.sleep(0.3)
    goal = q + 0.5 * STEP
    p.servo(_retargeter(p, goal))
    assert _wait(p, 8.0)
    assert np.allclose(p.joint_positions(), goal, atol=0.01)
    names = k.names()
    first_speed = names.index("SendJointSpeedsCommand")
    assert "Stop" in names[first_speed:]
    p.close()


# ==================================================================== reconnection and close
def test_a_lost_session_is_rebuilt_the_motion_dropped_and_reported() -> None:
    p, k, _ = _platform()
    q = p.joint_positions()
    p.execute(_traj(q, q + STEP))
    p.step(0.3)
    k.drop_session()
    p.step(0.1)  # the heartbeat reconnects at once
    assert k.connects == 2 and len(k.sessions_created) == 2 and p.reconnects == 1
    assert k.subscriptions == 2
    with pytest.raises(ConnectionLostError, match="reconnected.*motion dropped"):
        p.trajectory_done()
    assert k.names().count("Stop") >= 1
    held = p.joint_positions()
    p.step(1.0)
    assert np.allclose(p.joint_positions(), held)  # nothing resumed by itself
    assert p.trajectory_done()
    p.execute(_traj(held, q + STEP))
    _run(p)
    assert np.allclose(p.joint_positions(), q + STEP, atol=1e-6)


def test_the_call_that_meets_a_lost_session_fails_and_the_next_one_reconnects() -> None:
    p, k, clock = _platform(reconnect_attempts=3, reconnect_backoff=0.5,
                            reconnect_backoff_max=4.0)
    k.drop_session(notify=False)  # no router error: the next call meets it
    k.refuse_connections = 5
    with pytest.raises(ConnectionLostError, match="lost during reading the feedback"):
        p.trajectory_done()  # this call meets the loss ...
    t0 = clock()
    with pytest.raises(ConnectionLostError, match="3 reconnect attempt"):
        p.trajectory_done()  # ... the next one tries to reconnect
    assert clock() - t0 == pytest.approx(0.5 + 1.0)  # backoff between attempts
    k.refuse_connections = 0
    assert np.allclose(p.joint_positions(), ROBOT.wrap(Q0))
    assert p.reconnects == 1
    p.execute(_traj(p.joint_positions(), p.joint_positions() + STEP))  # idle: no fault
    _run(p)


def test_close_releases_everything() -> None:
    with _platform(feedback_over_udp=True)[0] as p:
        k: StandinKortex = p._k  # type: ignore[assignment]
        assert [c[2][0] for c in k.calls if c[0] == "connect"] == ["tcp", "udp"]
        assert "udp" in k.payloads("RefreshFeedback")
        q = p.joint_positions()
        p.execute(_traj(q, q + STEP))
    assert k.unsubscribed == 1 and k.sessions_closed == 2
    assert k.deactivated_routers == 2 and k.disconnects == 2
    names = k.names()
    assert names[names.index("Unsubscribe") - 1] == "Stop"  # the running motion first
    with pytest.raises(PlatformError, match="closed"):
        p.joint_positions()
    p.close()  # twice is fine


# ==================================================================== camera and people
K_CAM = CameraIntrinsics(fx=600.0, fy=600.0, cx=32.0, cy=24.0, width=64, height=48)


class FakeCamera:
    def __init__(self, clock: SimClock) -> None:
        self.clock = clock
        self.T_endeffector_camera = np.linalg.inv(ROBOT.fk(Q0, "end_effector_link")) @ \
            ROBOT.fk(Q0, "camera_color_frame")
        self.timeout = False
        self.lag = 0.0
        self.reads = 0

    def read(self):  # type: ignore[no-untyped-def]
        self.reads += 1
        if self.timeout:
            raise TimeoutError("no frame within 1 s")
        rgb = np.zeros((48, 64, 3), np.uint8)
        depth = np.ones((48, 64), np.float32)
        return rgb, depth, K_CAM, self.clock() - self.lag


class FakePeople:
    def __init__(self) -> None:
        self.frames: list[RGBDFrame] = []

    def people(self, frame: RGBDFrame) -> list[HumanKeypoints]:
        self.frames.append(frame)
        z = np.zeros(3)
        return [HumanKeypoints(shoulder=z, elbow=z, wrist=np.array([0.6, 0.0, 0.3]),
                               stamp=frame.stamp)]


def test_capture_poses_the_frame_with_the_joint_angles_at_its_stamp() -> None:
    clock = SimClock()
    cam = FakeCamera(clock)
    p, _, _ = _platform(clock=clock, camera=cam)
    frame = p.capture()
    assert np.allclose(frame.T_world_camera, ROBOT.fk(p.joint_positions(),
                                                      "camera_color_frame"), atol=1e-9)
    assert frame.stamp == clock() and frame.rgb.shape == (48, 64, 3)
    q = p.joint_positions()
    p.execute(_traj(q, q + STEP))
    for _ in range(10):
        p.step(0.05)
    q_then = p.joint_positions()
    t_then = clock()
    for _ in range(4):
        p.step(0.05)
    cam.lag = clock() - t_then  # a frame taken 0.2 s ago
    frame = p.capture()
    assert np.allclose(frame.T_world_camera, ROBOT.fk(q_then, "camera_color_frame"),
                       atol=1e-6)
    cam.lag = -1.7e9  # a stamp on another clock (a camera's own): restamped now
    frame = p.capture()
    assert frame.stamp == clock()
    assert np.allclose(frame.T_world_camera, ROBOT.fk(p.joint_positions(),
                                                      "camera_color_frame"), atol=1e-9)
    cam.timeout = True
    with pytest.raises(CameraError, match="timed out"):
        p.capture()


def test_capture_without_a_camera_and_malformed_frames() -> None:
    p, _, clock = _platform()
    with pytest.raises(CameraError, match="no camera is configured"):
        p.capture()
    assert p.people() == []  # no people source

    class Flat(FakeCamera):
        def read(self):  # type: ignore[no-untyped-def]
            rgb, depth, K, t = super().read()  # noqa: N806
            return rgb, depth.astype(np.float64), K, t

    p2, _, _ = _platform(clock=clock, camera=Flat(clock))
    with pytest.raises(CameraError, match="float32"):
        p2.capture()


def test_people_uses_the_latest_frame_or_captures_one() -> None:
    clock = SimClock()
    cam, est = FakeCamera(clock), FakePeople()
    p, _, _ = _platform(clock=clock, camera=cam, people=est, people_frame_max_age=0.1)
    frame = p.capture()
    [person] = p.people()
    assert est.frames == [frame] and cam.reads == 1
    assert np.allclose(person.wrist, [0.6, 0.0, 0.3])
    p.people()
    assert len(est.frames) == 1  # the same frame is not estimated twice
    p.step(0.2)
    p.people()
    assert cam.reads == 2 and len(est.frames) == 2  # too old: a new frame
