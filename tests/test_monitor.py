"""SpeedSeparationMonitor: peaks, one violation per episode of excess, commanded vs pushed."""

import numpy as np

from executive.monitor import SpeedSeparationMonitor
from motion.speed_zone import SpeedZoneOptions

Q = np.zeros(7)


def test_speed_counts_only_near_the_person() -> None:
    m = SpeedSeparationMonitor(SpeedZoneOptions(0.25, 0.5, 0.05))
    m.observe(0.0, Q, 1.0, 0.8, 0.9)  # fast but far away
    m.observe(0.1, Q, 0.2, 0.4, 0.5)
    assert m.peak_speed == 1.0 and m.peak_speed_near_person == 0.2
    assert m.violations == []


def test_one_violation_per_episode_and_its_kind() -> None:
    m = SpeedSeparationMonitor()
    for t, v, cmd in ((0.0, 0.3, 0.3), (0.1, 0.31, 0.3), (0.2, 0.1, 0.1), (0.3, 0.4, 0.1)):
        m.observe(t, Q, v, 0.3, 0.4, commanded_speed=cmd)
    kinds = [v.kind for v in m.violations]
    assert kinds == ["speed", "pushed"]  # planned too fast, then pushed by a contact
    s = m.summary()
    assert s.peak_commanded_near_person == 0.3
    assert s.control_steps == 4
    # the JSON keeps its keys and units
    data = s.to_json()
    assert data["peak_commanded_speed_near_person_m_s"] == 0.3
    assert [v["kind"] for v in data["violations"]] == ["speed", "pushed"]


def test_separation_and_contacts_and_states() -> None:
    m = SpeedSeparationMonitor()
    m.observe(0.0, Q, 0.0, 0.02, 0.03)
    m.observe(0.1, Q, 0.0, 0.02, 0.03)
    m.contact(0.1, "arm link forearm_link touched the table")
    m.contact(0.2, "arm link forearm_link touched the table")
    kinds = [v.kind for v in m.violations]
    assert kinds == ["separation", "contact"]
    st = m.states()
    assert st.q.shape == (2, 7) and np.allclose(st.body_distance, 0.03)
    assert m.summary().min_body_distance == 0.03


def test_no_person_reports_none_distances() -> None:
    m = SpeedSeparationMonitor()
    m.observe(0.0, Q, 0.5, np.inf, np.inf)
    assert m.summary().min_person_distance is None and m.violations == []
    assert m.summary().to_json()["min_person_distance_m"] is None
