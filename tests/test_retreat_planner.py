"""The retreat planner (motion/retreat.py): back-off, home, and the rise when home is blocked."""

from __future__ import annotations

import numpy as np
import pytest

from motion.collision import CollisionScene
from motion.exceptions import MotionError, PlanningError
from motion.retreat import RetreatOptions, RetreatPlanner
from motion.robot import RobotModel

MODEL = RobotModel()


def _handover_q() -> np.ndarray:
    """A configuration away from home, in front of the robot (an IK-free offset of home)."""
    q = MODEL.observe.copy()
    q[1] += 0.35
    q[3] += 0.30
    return q


def test_at_home_within_the_tolerance() -> None:
    planner = RetreatPlanner(MODEL, CollisionScene(MODEL))
    assert planner.at_home(MODEL.observe)
    assert planner.at_home(MODEL.observe + 0.015)
    assert not planner.at_home(MODEL.observe + 0.03)
    assert planner.home(MODEL.observe) == ("home", None)


def test_back_off_moves_the_tool_back_along_its_axis() -> None:
    q = _handover_q()
    planner = RetreatPlanner(MODEL, CollisionScene(MODEL), RetreatOptions(back_off=0.08))
    traj = planner.back_off(q)
    assert traj is not None and traj.duration > 0.0
    T0 = MODEL.fk(q, "tool_frame")
    T1 = MODEL.fk(traj.positions[-1], "tool_frame")
    np.testing.assert_allclose(T1[:3, 3], T0[:3, 3] - 0.08 * T0[:3, 2], atol=2e-3)
    np.testing.assert_allclose(traj.positions[0], q, atol=1e-9)


def test_home_ends_at_the_observation_pose() -> None:
    planner = RetreatPlanner(MODEL, CollisionScene(MODEL))
    move, traj = planner.home(_handover_q())
    assert move == "home" and traj is not None
    np.testing.assert_allclose(traj.positions[-1], MODEL.observe, atol=1e-6)


def test_a_blocked_home_rises_once_then_gives_up(monkeypatch: pytest.MonkeyPatch) -> None:
    import motion.retreat as retreat

    def blocked(*args: object, **kwargs: object) -> None:
        raise PlanningError("the direct move collides")

    monkeypatch.setattr(retreat, "plan_carry", blocked)
    q = _handover_q()
    planner = RetreatPlanner(MODEL, CollisionScene(MODEL), RetreatOptions(rise=0.1))
    move, traj = planner.home(q)
    assert move == "up" and traj is not None
    z0 = MODEL.fk(q, "tool_frame")[2, 3]
    assert MODEL.fk(traj.positions[-1], "tool_frame")[2, 3] == pytest.approx(z0 + 0.1, abs=2e-3)
    with pytest.raises(PlanningError):  # one rise per retreat
        planner.home(traj.positions[-1])


def test_a_blocked_rise_names_why_home_was_blocked(monkeypatch: pytest.MonkeyPatch) -> None:
    import motion.retreat as retreat

    def blocked(*args: object, **kwargs: object) -> None:
        raise PlanningError("the direct move collides")

    monkeypatch.setattr(retreat, "plan_carry", blocked)
    scene = CollisionScene(MODEL)
    check = scene.check_path

    def rise_blocked(path: np.ndarray, what: str = "path", **kwargs: object) -> None:
        if what == "the rise":
            raise MotionError("the rise hits the shelf")
        check(path, what, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(scene, "check_path", rise_blocked)
    with pytest.raises(MotionError, match="no collision-free way home .*collides.*rising first"):
        RetreatPlanner(MODEL, scene).home(_handover_q())


@pytest.mark.parametrize("field", ["back_off", "escape", "rise", "home_tolerance"])
@pytest.mark.parametrize("value", [0.0, -1.0, float("nan"), float("inf")])
def test_options_refuse_bad_values(field: str, value: float) -> None:
    with pytest.raises(ValueError, match=field):
        RetreatOptions(**{field: value})


def test_an_escape_eases_the_push_and_never_presses_on_it() -> None:
    q = _handover_q()
    T0 = MODEL.fk(q, "tool_frame")
    planner = RetreatPlanner(MODEL, CollisionScene(MODEL), RetreatOptions(escape=0.04))
    for push in (T0[:3, 1], -T0[:3, 1], np.array([0.0, 0.0, 1.0]),
                 T0[:3, 1] + np.array([0.0, 0.0, 0.3])):
        traj = planner.escape(q, push)
        moved = MODEL.fk(traj.positions[-1], "tool_frame")[:3, 3] - T0[:3, 3]
        assert np.linalg.norm(moved) == pytest.approx(0.04, abs=2e-3)
        assert moved @ push > 0.0  # along the push: off the contact
        # across the fingers' width or straight up, never along the closing or approach axis
        d = moved / np.linalg.norm(moved)
        assert abs(d @ T0[:3, 1]) > 0.99 or d[2] > 0.99


def test_an_escape_with_every_way_blocked_names_them(monkeypatch: pytest.MonkeyPatch) -> None:
    scene = CollisionScene(MODEL)

    def blocked(path: np.ndarray, what: str = "path", **kwargs: object) -> None:
        raise MotionError("the fingers hit the shelf")

    monkeypatch.setattr(scene, "check_path", blocked)
    q = _handover_q()
    T0 = MODEL.fk(q, "tool_frame")
    with pytest.raises(MotionError, match="no free move off the contact.*shelf.*presses"):
        RetreatPlanner(MODEL, scene).escape(q, T0[:3, 1])


@pytest.mark.parametrize("push", [np.zeros(3), np.array([np.nan, 0.0, 0.0])])
def test_an_escape_refuses_a_push_that_is_no_direction(push: np.ndarray) -> None:
    with pytest.raises(ValueError, match="push"):
        RetreatPlanner(MODEL, CollisionScene(MODEL)).escape(_handover_q(), push)
