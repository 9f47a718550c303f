import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from executive.sim.person import elbow_position


@settings(max_examples=80, deadline=None)
@given(st.lists(st.floats(-0.5, 0.5), min_size=3, max_size=3))
def test_elbow_keeps_segment_lengths(offset):
    shoulder = np.array([1.0, 0.2, 0.6])
    wrist = shoulder + np.asarray(offset)
    lu, lf = 0.30, 0.26
    d = np.linalg.norm(offset)
    elbow = elbow_position(shoulder, wrist, lu, lf)
    assert abs(np.linalg.norm(elbow - shoulder) - lu) < 1e-6
    if abs(lu - lf) + 1e-3 < d < lu + lf - 1e-3:
        assert abs(np.linalg.norm(wrist - elbow) - lf) < 1e-6


def test_elbow_bends_down():
    shoulder = np.array([1.0, 0.2, 0.6])
    wrist = shoulder + np.array([-0.4, 0.0, 0.0])
    elbow = elbow_position(shoulder, wrist, 0.3, 0.26)
    assert elbow[2] < shoulder[2]


def test_a_grip_rides_out_a_jolt_but_not_a_sustained_overload() -> None:
    from executive.sim.person import OVERLOAD_TIME, SimulatedPerson

    person = SimulatedPerson.__new__(SimulatedPerson)  # the timing logic alone, no world
    person._overload_since = None
    loads = iter([80.0, 80.0, 5.0, 80.0, 80.0, 80.0, 80.0])
    person._grip_load = lambda: next(loads)  # type: ignore[method-assign]
    dt = OVERLOAD_TIME / 3
    verdicts = [person._overloaded(60.0, k * dt) for k in range(7)]
    # a jolt of two steps is forgiven; four steps over the limit (>= OVERLOAD_TIME) are not
    assert verdicts == [False, False, False, False, False, False, True]
