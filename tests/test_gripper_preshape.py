"""The fingers' lowest corner and the pre-shape before an approach
(`perception.grasp_sampling`: the sampler's own finger boxes)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from perception.grasp_sampling import SamplerOptions, lowest_finger_z, preshape_opening
from perception.gripper import GEN3_GRIPPER

G = GEN3_GRIPPER


def _pose(approach_tilt_deg: float, closing_tilt_deg: float, z: float) -> np.ndarray:
    """A tool pose at height z: pointing down, leaned by approach_tilt about the world y axis,
    the closing axis then turned by closing_tilt out of the horizontal."""
    down = Rotation.from_euler("x", 180, degrees=True)
    R = (Rotation.from_euler("y", approach_tilt_deg, degrees=True) * down
         * Rotation.from_euler("y", closing_tilt_deg, degrees=True)).as_matrix()
    T = np.eye(4)
    T[:3, :3] = R
    T[2, 3] = z
    return T


def test_a_top_down_grasp_has_its_fingertips_lowest() -> None:
    T = _pose(0.0, 0.0, 0.10)
    assert lowest_finger_z(T, 0.04) == pytest.approx(0.10 - G.finger_tip)
    # the opening does not matter while the closing axis is horizontal
    assert lowest_finger_z(T, G.stroke) == pytest.approx(0.10 - G.finger_tip)


def test_a_tilted_closing_axis_drops_the_open_finger() -> None:
    T = _pose(0.0, 20.0, 0.05)
    near, far = lowest_finger_z(T, 0.02), lowest_finger_z(T, G.stroke)
    drop = np.sin(np.radians(20.0)) * 0.5 * (G.stroke - 0.02)
    assert near - far == pytest.approx(drop, abs=1e-9)


def test_preshape_only_where_the_open_fingers_would_meet_the_table() -> None:
    # high above the table: open fully
    assert preshape_opening(_pose(0.0, 20.0, 0.10), 0.01, 0.0) is None
    # a blade's edge pinched with the closing axis 20 deg down, fingertips just above the table
    T = _pose(0.0, 20.0, 0.02)
    assert lowest_finger_z(T, G.stroke) < 0.002
    assert preshape_opening(T, 0.01, 0.0) == pytest.approx(0.026)
    # never wider than the stroke
    assert preshape_opening(T, 0.084, 0.0) == pytest.approx(G.stroke)


@settings(max_examples=200, deadline=None)
@given(st.floats(-60, 60), st.floats(-60, 60), st.floats(-0.05, 0.3),
       st.floats(0.0, 0.08), st.floats(0.0, 0.005))
def test_the_preshape_is_never_lower_than_the_full_opening(
        tilt: float, closing: float, z: float, width: float, table_clearance: float) -> None:
    T = _pose(tilt, closing, z)
    opening = preshape_opening(T, width, 0.0, SamplerOptions(table_clearance=table_clearance))
    if opening is None:
        assert lowest_finger_z(T, G.stroke) >= table_clearance
    else:
        assert 0.0 < opening <= G.stroke
        assert lowest_finger_z(T, opening) >= lowest_finger_z(T, G.stroke) - 1e-12


@pytest.mark.integration
def test_the_simulated_gripper_opens_to_the_width_asked_for_and_refuses_a_bad_one() -> None:
    from executive.config import SessionConfig
    from executive.platform import PlatformError
    from executive.sim.session import simulated_session

    session = simulated_session(SessionConfig(object="mug", seed=0))
    platform = session.platform
    try:
        platform.gripper_open(0.03)
        platform.step(1.0)
        assert platform.gripper_state().width == pytest.approx(0.03, abs=1e-3)
        platform.gripper_open()
        platform.step(1.0)
        assert platform.gripper_state().width == pytest.approx(G.stroke, abs=1e-3)
        for bad in (0.0, -0.01, float("nan")):
            with pytest.raises(PlatformError, match="positive width"):
                platform.gripper_open(bad)
    finally:
        session.close()
        platform.close()


@pytest.mark.integration
def test_a_blade_pinched_with_a_leaning_closing_axis_is_approached_preshaped() -> None:
    """The knife at seed 0 with the zero-shot switches on: its chosen grasp leans 40 deg with
    the fingertips 2 mm above the table; fully open, the far finger pressed on the table with
    209 N, the approach never finished and every later plan started in collision."""
    from executive.config import SessionConfig, TreeConfig
    from executive.sim.session import run_simulated

    tree = TreeConfig(lean_grasps=True, thin_part_grasps=True, widen_ranking=True)
    result = run_simulated(SessionConfig(object="knife", seed=0, grounder="geometric", tree=tree))
    assert result.outcome == "success", result.reason
    assert result.T_world_grasp is not None
    T = np.asarray(result.T_world_grasp)
    assert preshape_opening(T, 0.005, 0.0) is not None  # a grasp that needs it


@pytest.mark.integration
def test_a_blocked_approach_backs_out_and_a_later_grasp_is_planned(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """The same knife without the pre-shape: the approach is blocked by the finger on the
    table; Execute grasp backs out along the approach, so the next grasps are planned from free
    space (before, all 108 left collided at their first configuration)."""
    import behaviours.plan_grasp
    from executive.config import SessionConfig, TreeConfig
    from executive.sim.session import run_simulated

    monkeypatch.setattr(behaviours.plan_grasp, "preshape_opening", lambda *a, **k: None)
    tree = TreeConfig(lean_grasps=True, thin_part_grasps=True, widen_ranking=True)
    result = run_simulated(SessionConfig(object="knife", seed=0, grounder="oracle", tree=tree))
    blocked = [a for a in result.grasp_attempts if a.stage == "execute"]
    assert blocked and "backed out along the approach" in blocked[0].reason, blocked
    assert result.outcome == "success", result.reason
    # a later look would skip it and its near twins
    assert [m.why for m in result.missed_grasps] == ["approach blocked"]
    assert result.missed_grasps[0].to_json()["why"] == "approach blocked"
