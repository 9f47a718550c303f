"""The retreat's contact watch (motion/contact_watch.py)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from motion.contact_watch import ContactWatch, ContactWatchOptions

DT = 1.0 / 30.0
Q0 = np.zeros(7)


def _feed(watch: ContactWatch, forces: list[np.ndarray], qs: list[np.ndarray] | None = None):
    found = []
    for i, f in enumerate(forces):
        q = Q0 if qs is None else qs[i]
        c = watch.update(i * DT, f, q)
        if c is not None:
            found.append(c)
    return found


def test_a_force_there_from_the_start_is_no_contact() -> None:
    # an object resting on an open finger: 15 N all along
    found = _feed(ContactWatch(), [np.array([12.7, 9.0, -15.3])] * 60)
    assert found == []


def test_a_rising_push_trips_after_the_hold_time() -> None:
    watch = ContactWatch(ContactWatchOptions(threshold=20.0, hold_time=0.05))
    forces = [np.array([0.0, 1.5 * i, 0.0]) for i in range(30)]  # 45 N/s
    found = _feed(watch, forces)
    assert found, "a 45 N/s push over 1 s must trip a 20 N watch"
    first = found[0]
    assert first.magnitude > 20.0
    np.testing.assert_allclose(first.direction, [0.0, 1.0, 0.0], atol=1e-9)
    # the change must first pass the threshold (t > 0.44 s), then last the hold time
    assert 0.44 + 0.05 - 1e-9 <= first.t <= 0.44 + 0.05 + 2 * DT


def test_a_one_sample_spike_does_not_trip() -> None:
    forces = [np.zeros(3)] * 10 + [np.array([80.0, 0.0, 0.0])] + [np.zeros(3)] * 10
    assert _feed(ContactWatch(ContactWatchOptions(hold_time=0.05)), forces) == []


def test_the_arms_own_motion_raises_the_threshold() -> None:
    # 25 N over 0.5 s while a joint turns 0.5 rad: within 20 N + 25 N/rad x 0.5 rad
    n = 16
    forces = [np.array([25.0 * i / (n - 1), 0.0, 0.0]) for i in range(n)]
    qs = [np.r_[0.5 * i / (n - 1), np.zeros(6)] for i in range(n)]
    opts = ContactWatchOptions(threshold=20.0, shift_per_rad=25.0)
    assert _feed(ContactWatch(opts), forces, qs) == []
    # the arm still, the same change is a contact
    assert _feed(ContactWatch(opts), forces)


def test_reset_keeps_the_free_reference() -> None:
    # a new move starts its own window; the force is still judged from the free reference
    watch = ContactWatch(ContactWatchOptions(hold_time=0.0))
    assert watch.update(0.0, np.zeros(3), Q0) is None
    watch.reset()
    assert watch.update(0.1, np.array([50.0, 0.0, 0.0]), Q0) is None  # a window of one
    assert watch.update(0.2, np.array([90.0, 0.0, 0.0]), Q0) is not None  # 40 N further away


def test_a_caught_object_letting_go_is_no_contact() -> None:
    # 15 N rests on a finger at the start; a drag builds to 60 N away from it and trips; on
    # the next move the object comes free and the force drops back: no second contact
    watch = ContactWatch(ContactWatchOptions(threshold=30.0, hold_time=0.0))
    rest = np.array([12.7, 9.0, -15.3])
    assert watch.update(0.0, rest, Q0) is None
    found = [watch.update(0.1 * (i + 1), rest + [0.0, 10.0 * (i + 1), 0.0], Q0)
             for i in range(10)]
    assert any(c is not None for c in found)
    watch.reset()
    t = 2.0
    for f in (rest + [0.0, 60.0, 0.0], rest + [0.0, 30.0, 0.0], np.array([0.4, -0.1, -9.7])):
        assert watch.update(t, f, Q0) is None
        t += 0.1


def test_a_slow_drag_trips_the_build_up_however_slowly_it_came() -> None:
    # 20 N per half second, never 30 N in the window: 22 N to 105 N over 2 s, as the hammer's
    # hooked head built; the build-up of 40 N from the move's start trips it
    watch = ContactWatch(ContactWatchOptions(threshold=30.0, build_up=40.0, hold_time=0.05))
    n = 61
    forces = [np.array([12.4, 9.3, -15.6]) + np.array([0.0, 1.0, -1.0]) * 1.4 * i / np.sqrt(2)
              for i in range(n)]  # 1.4 N per step of 1/30 s: 21 N per half second
    found = _feed(watch, forces)
    assert found, "a drag of 84 N over 2 s must trip"
    assert found[0].threshold == pytest.approx(40.0)
    assert 40.0 < found[0].magnitude < 50.0


def test_a_push_that_moves_the_arm_does_not_widen_the_build_up() -> None:
    # the watch is fed the commanded joints: still while the measured arm is dragged
    slow = [np.array([0.0, 1.0 * i, 0.0]) for i in range(60)]
    commanded = [Q0] * 60
    assert _feed(ContactWatch(ContactWatchOptions(hold_time=0.0)), slow, commanded)
    # a commanded 2 rad swing allows 40 + 50 N: the same drag is then the arm's own motion
    swung = [np.r_[2.0 * i / 59, np.zeros(6)] for i in range(60)]
    assert _feed(ContactWatch(ContactWatchOptions(hold_time=0.0)), slow, swung) == []


def test_a_move_that_starts_pressed_and_eases_is_no_contact() -> None:
    # the move off a contact starts at 70 N from the free reference and comes free
    watch = ContactWatch(ContactWatchOptions(hold_time=0.0))
    assert watch.update(0.0, np.zeros(3), Q0) is None
    watch.reset()
    t = 0.1
    for f in np.linspace(70.0, 0.0, 30):
        assert watch.update(t, np.array([0.0, f, 0.0]), Q0) is None
        t += DT


def test_an_arm_lagging_its_setpoint_trips_with_the_force_steady() -> None:
    watch = ContactWatch(ContactWatchOptions(max_lag=0.05, hold_time=0.05))
    force = np.array([3.0, -2.0, -15.0])
    # a held load's 0.015 rad of tracking error is no contact
    assert all(watch.update(i * DT, force, Q0, lag=0.015) is None for i in range(30))
    found = [watch.update((30 + i) * DT, force, Q0, lag=0.2) for i in range(5)]
    tripped = [c for c in found if c is not None]
    assert tripped and tripped[0].lag == pytest.approx(0.2)
    assert tripped[0].magnitude == pytest.approx(0.0)


@pytest.mark.parametrize("bad", [
    (float("nan"), np.zeros(3)), (0.0, np.array([np.inf, 0.0, 0.0]))])
def test_non_finite_readings_are_refused(bad: tuple[float, np.ndarray]) -> None:
    with pytest.raises(ValueError, match="finite"):
        ContactWatch().update(bad[0], bad[1], Q0)


def test_time_going_back_is_refused() -> None:
    watch = ContactWatch()
    watch.update(1.0, np.zeros(3), Q0)
    with pytest.raises(ValueError, match="time went back"):
        watch.update(0.5, np.zeros(3), Q0)


@pytest.mark.parametrize("field,value", [
    ("threshold", 0.0), ("threshold", float("nan")), ("window", -1.0), ("build_up", 0.0),
    ("max_lag", 0.0), ("shift_per_rad", -1.0), ("hold_time", float("inf"))])
def test_options_refuse_bad_values(field: str, value: float) -> None:
    with pytest.raises(ValueError, match=field):
        ContactWatchOptions(**{field: value})


@settings(max_examples=60, deadline=None)
@given(offset=st.lists(st.floats(-200.0, 200.0), min_size=3, max_size=3),
       noise=st.floats(0.0, 5.0), seed=st.integers(0, 2**16))
def test_a_steady_force_with_small_noise_never_trips(
        offset: list[float], noise: float, seed: int) -> None:
    # whatever force is already on the wrist, noise well under the threshold is no contact
    rng = np.random.default_rng(seed)
    forces = [np.asarray(offset) + rng.uniform(-noise, noise, 3) for _ in range(90)]
    assert _feed(ContactWatch(ContactWatchOptions(threshold=20.0)), forces) == []


@settings(max_examples=60, deadline=None)
@given(step=st.lists(st.floats(-100.0, 100.0), min_size=3, max_size=3))
def test_a_step_above_the_threshold_always_trips(step: list[float]) -> None:
    s = np.asarray(step)
    if np.linalg.norm(s) <= 21.0:
        s = s / max(np.linalg.norm(s), 1e-9) * 21.0 if np.linalg.norm(s) > 1e-6 else \
            np.array([21.0, 0.0, 0.0])
    forces = [np.zeros(3)] * 5 + [s] * 10
    found = _feed(ContactWatch(ContactWatchOptions(threshold=20.0, hold_time=0.05)), forces)
    assert found and found[0].magnitude == pytest.approx(float(np.linalg.norm(s)))
