"""The object's load from its cloud, and the grip force a grasp needs to hold it."""

from __future__ import annotations

import math
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from perception.grasp_load import LoadOptions, estimate_load, holdable_first, needed_grip_force
from perception.types import GRAVITY, Grasp, GraspRanking, LoadEstimate


def _box_observation(size: tuple[float, float, float], centre_xy: tuple[float, float] = (0.5, 0.0),
                     support: float = 0.0, step: float = 0.002) -> Any:
    """The top face of a box standing on the support, as a camera above it would see."""
    sx, sy, sz = size
    xs = np.arange(-sx / 2 + step / 2, sx / 2, step) + centre_xy[0]
    ys = np.arange(-sy / 2 + step / 2, sy / 2, step) + centre_xy[1]
    gx, gy = np.meshgrid(xs, ys)
    top = np.column_stack([gx.ravel(), gy.ravel(), np.full(gx.size, support + sz)])
    # estimate_load reads only the world-frame cloud and the support's height
    return SimpleNamespace(cloud_world=top, support_height=support)


def _grasp_at(point: tuple[float, float, float], closing: tuple[float, float, float] = (0, 1, 0),
              approach: tuple[float, float, float] = (0, 0, -1)) -> np.ndarray:
    x = np.asarray(closing, float) / np.linalg.norm(closing)
    z = np.asarray(approach, float) / np.linalg.norm(approach)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, np.cross(z, x), z, point
    return T


def test_a_box_weighs_its_volume_times_the_density_with_its_centre_halfway_up() -> None:
    opts = LoadOptions(density=1000.0)
    load = estimate_load(_box_observation((0.10, 0.06, 0.04), support=0.7), opts)
    assert load.volume == pytest.approx(0.10 * 0.06 * 0.04, rel=0.03)
    assert load.mass == pytest.approx(1000.0 * load.volume)
    assert load.com_world == pytest.approx([0.5, 0.0, 0.72], abs=2e-3)
    assert load.weight == pytest.approx(load.mass * GRAVITY)
    assert load.source == "cloud"


def test_a_tall_part_pulls_the_centre_of_mass_towards_it() -> None:
    low = _box_observation((0.10, 0.04, 0.02), centre_xy=(0.45, 0.0))
    tall = _box_observation((0.04, 0.04, 0.10), centre_xy=(0.52, 0.0))
    obs = SimpleNamespace(support_height=0.0,
                          cloud_world=np.vstack([low.cloud_world, tall.cloud_world]))
    load = estimate_load(obs)
    assert 0.48 < load.com_world[0] < 0.52  # most of the volume is the tall part


def test_a_flat_cloud_weighs_nothing_and_an_empty_one_is_refused() -> None:
    flat = _box_observation((0.1, 0.1, 0.0))
    assert estimate_load(flat).mass == 0.0
    empty = SimpleNamespace(cloud_world=np.zeros((0, 3)), support_height=0.0)
    with pytest.raises(ValueError, match="empty"):
        estimate_load(empty)


def test_a_grasp_through_the_centre_of_mass_needs_only_the_friction_share() -> None:
    opts = LoadOptions(friction=0.8, safety=2.0)
    load = LoadEstimate(mass=0.5, com_world=np.array([0.5, 0.0, 0.1]), volume=1e-3)
    # the closing axis passes through the centre of mass: no torque about it
    force = needed_grip_force(_grasp_at((0.5, 0.03, 0.1)), load, opts)
    assert force == pytest.approx(2.0 * 0.5 * GRAVITY / 2.0 / 0.8)


def test_the_force_grows_with_the_centre_of_mass_off_the_closing_axis() -> None:
    opts = LoadOptions(friction=0.8, torsion=0.005, safety=2.0)
    load = LoadEstimate(mass=0.5, com_world=np.array([0.5, 0.0, 0.0]), volume=1e-3)
    near = needed_grip_force(_grasp_at((0.5, 0.0, 0.02)), load, opts)
    far = needed_grip_force(_grasp_at((0.5, 0.0, 0.10)), load, opts)
    w = 0.5 * GRAVITY
    assert far == pytest.approx(2.0 * w / 2.0 * math.hypot(1 / 0.8, 0.10 / 0.005))
    assert far > 4.0 * near


@settings(max_examples=60, deadline=None)
@given(st.floats(0.01, 3.0), st.floats(-0.2, 0.2), st.floats(-0.2, 0.2), st.floats(-0.2, 0.2),
       st.floats(-math.pi, math.pi))
def test_turning_the_grasp_about_its_closing_axis_leaves_the_force(
        mass: float, dx: float, dy: float, dz: float, angle: float) -> None:
    load = LoadEstimate(mass=mass, com_world=np.array([0.5 + dx, dy, 0.1 + dz]), volume=1e-3)
    T = _grasp_at((0.5, 0.0, 0.1))
    c, s = math.cos(angle), math.sin(angle)
    turn = np.eye(4)
    turn[1:3, 1:3] = [[c, -s], [s, c]]  # about the tool x, the closing axis
    a = needed_grip_force(T, load)
    b = needed_grip_force(T @ turn, load)
    assert a == pytest.approx(b, rel=1e-9)
    assert a >= 2.0 * mass * GRAVITY / 2.0 / 0.8 - 1e-9  # at least the friction share


def test_grasps_that_cannot_hold_go_last_and_every_grasp_gets_a_force_in_range() -> None:
    opts = LoadOptions(min_force=20.0, max_force=100.0)
    load = LoadEstimate(mass=0.5, com_world=np.array([0.5, 0.0, 0.0]), volume=1e-3)
    grasps = [Grasp(_grasp_at((0.5, 0.0, 0.20)), 0.03),   # 20 cm off: needs ~490 N
              Grasp(_grasp_at((0.5, 0.0, 0.03)), 0.03),   # 3 cm off: ~30 N
              Grasp(_grasp_at((0.5, 0.0, 0.0)), 0.03)]    # through it: ~6 N, gets 20 N
    ranking = GraspRanking(grasps=grasps, scores=np.array([3.0, 2.0, 1.0]), n_candidates=3,
                           n_human=0, n_robot=3, ranked_indices=(7, 8, 9))
    ranked, moved = holdable_first(ranking, load, opts)
    assert moved == 1
    assert ranked.ranked_indices == (8, 9, 7)
    assert list(ranked.scores) == [2.0, 1.0, 3.0]
    assert ranked.load is load
    forces = [ranked.grip_force(i) for i in range(3)]
    assert forces[0] == pytest.approx(needed_grip_force(grasps[1].T_world_grasp, load, opts))
    assert forces[1] == 20.0 and forces[2] == 100.0
    # a further reordering keeps each grasp's force with it
    again = ranked.moved_behind(np.array([True, False, False]))
    assert again.grip_force(2) == forces[0]


def test_ranking_against_the_grippers_own_force_moves_grasps_but_commands_none() -> None:
    opts = LoadOptions(min_force=20.0, max_force=30.0)  # the force it closes with: 30 N
    load = LoadEstimate(mass=0.5, com_world=np.array([0.5, 0.0, 0.0]), volume=1e-3)
    grasps = [Grasp(_grasp_at((0.5, 0.0, 0.05)), 0.03),   # 5 cm off: ~49 N, more than 30
              Grasp(_grasp_at((0.5, 0.0, 0.0)), 0.03)]    # through it: ~6 N
    ranking = GraspRanking(grasps=grasps, scores=np.array([2.0, 1.0]), n_candidates=2,
                           n_human=0, n_robot=2, ranked_indices=(4, 5))
    ranked, moved = holdable_first(ranking, load, opts, command=False)
    assert moved == 1 and ranked.ranked_indices == (5, 4)
    assert ranked.grip_forces is None and ranked.grip_force(0) is None
    assert ranked.load is load


def test_the_configuration_ranks_against_the_sim_grip_force_when_the_force_is_not_set() -> None:
    from executive.config import GripConfig, SessionConfig, SimConfig, TreeConfig

    off = SessionConfig().choice_options()
    assert off.load is None  # the default: no load model at all
    on = SessionConfig(tree=TreeConfig(holdable_first=True),
                       sim=SimConfig(grip_force=12.0)).choice_options()
    assert on.load is not None and not on.command_forces
    assert on.load.max_force == 12.0 and on.load.min_force == 12.0
    commanded = SessionConfig(grip=GripConfig(enabled=True),
                              tree=TreeConfig(holdable_first=True)).choice_options()
    assert commanded.command_forces and commanded.load is not None
    assert commanded.load.max_force == 235.0  # the gripper's range, whatever the switch


@pytest.mark.parametrize("field,value", [("density", 0.0), ("friction", -1.0),
                                         ("torsion", math.nan), ("safety", 0.5)])
def test_options_refuse_values_out_of_range(field: str, value: float) -> None:
    with pytest.raises(ValueError, match=field):
        LoadOptions(**{field: value})


def test_options_refuse_a_range_upside_down() -> None:
    with pytest.raises(ValueError, match="exceeds"):
        LoadOptions(min_force=50.0, max_force=40.0)


def test_a_bad_grasp_pose_is_refused() -> None:
    load = LoadEstimate(mass=0.5, com_world=np.zeros(3), volume=1e-3)
    with pytest.raises(ValueError, match="4x4"):
        needed_grip_force(np.eye(3), load)


def _pad_forces(pad_force: float, control: str) -> list[float]:
    """Hold the mug as a session picks it, close with ``pad_force`` and sum each finger's
    contact normal forces, N."""
    import pybullet as p

    from executive.config import SessionConfig
    from executive.sim.session import simulated_session

    config = SessionConfig(object="mug", seed=0)
    config = config.model_copy(update={"sim": config.sim.model_copy(
        update={"finger_control": control})})
    session = simulated_session(config)
    platform: Any = session.platform
    try:
        while session.current_step()[0] not in ("Track human", "Compute handover pose") \
                and session.tick_once():
            pass
        assert session.current_step()[0], "the session ended before the object was held"
        platform.stop()
        platform.gripper_close(pad_force)
        platform.step(0.5)
        sums: dict[int, float] = {}
        for c in p.getContactPoints(bodyA=platform.object.body_id, bodyB=platform.robot,
                                    physicsClientId=platform.client):
            sums[c[4]] = sums.get(c[4], 0.0) + c[9]
        return sorted(sums.values())
    finally:
        session.close()
        platform.close()


@pytest.mark.integration
def test_the_simulated_gripper_presses_with_the_force_asked_for_under_force_control() -> None:
    for asked in (40.0, 120.0):
        pads = _pad_forces(asked, "force")
        assert len(pads) == 2, pads
        assert pads == pytest.approx([asked, asked], rel=0.1)


@pytest.mark.integration
def test_under_position_control_the_pads_do_not_follow_the_force_limit() -> None:
    # why `sim.finger_control` exists: the motor's limit is not the pads' force
    low, high = sum(_pad_forces(40.0, "position")), sum(_pad_forces(120.0, "position"))
    assert high < 0.8 * 2 * 120.0 and abs(high - low) < 0.5 * low


def test_near_twins_are_the_same_grasp_within_the_tolerances_either_way_round() -> None:
    from perception.grasp_choice import near_twins
    from perception.types import Grasp

    missed = _grasp_at((0.5, 0.0, 0.1))
    flipped = missed.copy()
    flipped[:3, 0] *= -1.0  # the same grasp turned half a turn about its approach
    flipped[:3, 1] *= -1.0
    shifted = missed.copy()
    shifted[:3, 3] += [0.015, 0.0, 0.0]
    far = missed.copy()
    far[:3, 3] += [0.03, 0.0, 0.0]
    side = _grasp_at((0.5, 0.0, 0.1), closing=(1, 0, 0))  # closing axis turned 90 deg
    tilted = _grasp_at((0.5, 0.0, 0.1), approach=(0, math.sin(0.7), -math.cos(0.7)))  # 40 deg
    grasps = [Grasp(T, 0.03) for T in (missed, flipped, shifted, far, side, tilted)]
    assert near_twins(grasps, [missed]).tolist() == [True, True, True, False, False, False]
    assert not near_twins(grasps, []).any()
    with pytest.raises(ValueError, match="4x4"):
        near_twins(grasps, [np.eye(3)])


def test_a_ranking_keeps_only_the_flagged_grasps_with_their_indices() -> None:
    grasps = [Grasp(_grasp_at((0.5, 0.0, 0.01 * i)), 0.03) for i in range(4)]
    ranking = GraspRanking(grasps=grasps, scores=np.array([4.0, 3.0, 2.0, 1.0]), n_candidates=9,
                           n_human=5, n_robot=4, ranked_indices=(5, 6, 7, 8),
                           robot_indices=(5, 6, 7, 8), grip_forces=np.array([20, 30, 40, 50.]))
    kept = ranking.kept(np.array([True, False, True, False]))
    assert kept.ranked_indices == (5, 7) and kept.robot_indices == (5, 7)
    assert list(kept.scores) == [4.0, 2.0] and kept.grip_force(1) == 40.0
    assert [g.T_world_grasp[2, 3] for g in kept.grasps] == [0.0, 0.02]


def test_the_ranking_leaves_out_near_twins_and_refuses_when_only_twins_are_left() -> None:
    from perception.exceptions import NoGraspError
    from perception.grasp_choice import HandoverChoiceOptions, handover_ranking
    from perception.types import RegionCells, Regions

    # the robot's region around x = 0.5, the person's 20 cm away
    robot_pts = np.array([[0.5, 0.0, 0.1], [0.52, 0.0, 0.1], [0.48, 0.0, 0.1]])
    human_pts = np.array([[0.7, 0.0, 0.1], [0.72, 0.0, 0.1]])
    regions = Regions(RegionCells((1,), (2,), "test"), np.zeros((2, 2), bool),
                      np.zeros((2, 2), bool), human_pts, robot_pts)
    grasps = [Grasp(_grasp_at((0.5 + dx, 0.0, 0.1)), 0.03, quality=0.9)
              for dx in (0.0, 0.005, -0.02)]
    options = HandoverChoiceOptions(releasable=False)
    ranking, _ = handover_ranking(grasps, regions, 0, options)
    assert len(ranking.grasps) == 3
    missed = [_grasp_at((0.5, 0.0, 0.1))]
    ranking, _ = handover_ranking(grasps, regions, 0, options, missed=missed)
    assert [g.T_world_grasp[0, 3] for g in ranking.grasps] == [pytest.approx(0.48)]
    assert "2 near twins" in (ranking.fallback or "")
    with pytest.raises(NoGraspError, match="near twins"):
        handover_ranking(grasps[:2], regions, 0, options, missed=missed)
