"""Reduced speed near the person: the zone, TOPP-RA under the tool-speed cap, and ruckig
re-targets slowed to it."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from motion.collision import CollisionScene
from motion.ik import solve_ik
from motion.retarget import RetargetOptions
from motion.robot import RobotModel
from motion.speed_zone import SpeedZone, SpeedZoneOptions, held_reach, retarget_within_zone
from motion.trajectory import TrajectoryOptions, time_optimal
from perception.types import HumanKeypoints

MODEL = RobotModel()
PERSON = HumanKeypoints(np.array([0.98, 0.18, 0.60]), np.array([0.95, 0.20, 0.31]),
                        np.array([0.86, 0.20, 0.06]), 0.0)


def _zone(person: bool = True) -> SpeedZone:
    scene = CollisionScene(MODEL)
    scene.set_table(0.0)
    if person:
        scene.set_person(PERSON)
    return SpeedZone(MODEL, scene)


def _towards_person() -> tuple[np.ndarray, np.ndarray]:
    q0 = MODEL.observe
    T = MODEL.fk(q0)
    T[:3, 3] = [0.72, 0.12, 0.20]
    return q0, solve_ik(MODEL, T, q_seed=q0).q


def test_no_person_no_limit() -> None:
    zone = _zone(person=False)
    q0, q1 = _towards_person()
    assert zone.speed_cap(q1) == np.inf
    assert np.all(np.isinf(zone.speed_caps(np.vstack([q0, q1]))))


def test_the_cap_applies_near_the_person_only() -> None:
    zone = _zone()
    q0, q1 = _towards_person()
    far = MODEL.home.copy()
    far[0] = np.pi  # the arm turned away from the person
    assert zone.speed_cap(far) == np.inf
    assert zone.speed_cap(q1) == pytest.approx(0.25 * 0.85)


@settings(max_examples=20, deadline=None, derandomize=True)
@given(st.integers(0, 2**31 - 1))
def test_batched_caps_equal_one_by_one(seed: int) -> None:
    """Skipping configurations by the Lipschitz bound never changes the answer."""
    zone = _zone()
    rng = np.random.default_rng(seed)
    q0, q1 = _towards_person()
    a = q0 + rng.uniform(-0.3, 0.3, 7)
    b = q1 + rng.uniform(-0.3, 0.3, 7)
    path = a + np.linspace(0.0, 1.0, 120)[:, None] * (b - a)
    assert np.array_equal(zone.speed_caps(path), [zone.speed_cap(q) for q in path])


def test_toppra_keeps_the_tool_under_the_cap_in_the_zone() -> None:
    zone = _zone()
    q0, q1 = _towards_person()
    opts = TrajectoryOptions(velocity_scale=1.0)
    free = time_optimal(np.vstack([q0, q1]), MODEL.v_max, MODEL.a_max, opts)
    capped = time_optimal(np.vstack([q0, q1]), MODEL.v_max, MODEL.a_max, opts, speed_limit=zone)
    speeds = [(zone.speed_cap(q), zone.tool_speed(q, qd))
              for q, qd in zip(capped.positions, capped.velocities, strict=True)]
    in_zone = [(c, v) for c, v in speeds if np.isfinite(c)]
    assert in_zone, "the move ends near the person"
    assert max(v / c for c, v in in_zone) <= 1.0 + 1e-3
    # the unconstrained move is faster than the cap there: the constraint did bind
    assert max(zone.tool_speed(q, qd) for q, qd in zip(free.positions, free.velocities,
                                                       strict=True)
               if np.isfinite(zone.speed_cap(q))) > 0.25
    assert capped.duration > free.duration
    # and the joint limits still hold
    assert np.all(np.abs(capped.velocities) <= MODEL.v_max + 1e-9)
    assert np.all(np.abs(capped.accelerations) <= MODEL.a_max + 1e-9)


def test_a_retarget_is_slowed_to_the_cap() -> None:
    zone = _zone()
    _, q1 = _towards_person()
    q_goal = q1 + np.array([0.3, 0.0, 0.0, 0.1, 0.0, 0.0, 0.0])
    traj, opts = retarget_within_zone(zone, q1, np.zeros(7), np.zeros(7), q_goal, MODEL.v_max,
                                      MODEL.a_max, RetargetOptions(), 1.0 / 240.0)
    assert opts.velocity_scale < 1.0
    for q, qd in zip(traj.positions, traj.velocities, strict=True):
        cap = zone.speed_cap(q)
        if np.isfinite(cap):
            assert zone.tool_speed(q, qd) <= cap * 1.01
    assert np.allclose(traj.positions[-1], q_goal, atol=1e-6)


@pytest.mark.parametrize("bad", [{"reduced_speed": 0.0}, {"radius": -1.0},
                                 {"planning_fraction": 1.5}, {"min_separation": np.nan}])
def test_bad_options(bad: dict[str, float]) -> None:
    with pytest.raises(ValueError):
        SpeedZoneOptions(**bad)


def test_a_widened_zone_caps_where_the_plain_one_does_not() -> None:
    """The retreat's zone for an object that may have turned in the fingers reaches further."""
    zone = _zone()
    q0, q1 = _towards_person()
    path = np.linspace(q1, q0, 40)
    d = np.array([zone.person_distance(q) for q in path])
    edge = zone.options.radius + zone.options.zone_margin
    # a configuration just outside the plain zone, inside it when widened by 0.1 m
    outside = path[int(np.flatnonzero((d > edge) & (d < edge + 0.1))[0])]
    assert zone.speed_cap(outside) == np.inf
    wide = zone.widened(0.1)
    assert wide.speed_cap(outside) == pytest.approx(0.25 * 0.85)
    assert wide.scene is zone.scene and wide.options.zone_margin == pytest.approx(0.15)
    assert zone.options.zone_margin == pytest.approx(0.05)  # the original is unchanged
    with pytest.raises(ValueError, match="extra"):
        zone.widened(-0.1)
    with pytest.raises(ValueError, match="extra"):
        zone.widened(float("nan"))


def test_held_reach_is_the_farthest_point_from_the_tool() -> None:
    pts = np.array([[0.0, 0.0, 0.02], [0.0, -0.09, 0.0], [0.03, 0.04, 0.0]])
    assert held_reach(pts) == pytest.approx(0.09)
    assert held_reach(None) == 0.0
    assert held_reach(np.zeros((0, 3))) == 0.0
    with pytest.raises(ValueError, match="held_reach"):
        held_reach(np.array([[np.nan, 0.0, 0.0]]))
