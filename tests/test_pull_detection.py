"""The pull detector on scripted force and pose traces (no simulation), and the two fault kinds
that press on the object without pulling it (hand_push, hand_lifts)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from executive.config import SessionConfig
from executive.faults.catalogue import CATALOGUE
from executive.faults.episode import configure
from executive.faults.spec import FaultSpec
from perception.pull_detection import (
    PullDetector,
    PullDetectorOptions,
    PullEvidence,
    PullSample,
    pull_direction,
    still_baseline,
)

# The scene: the handle the person takes, their shoulder 0.5 m further along +x (so the pull
# direction is +x), the held object's weight as the reference, the arm still at Q0.
HANDLE = np.array([0.7, 0.1, 0.9])
SHOULDER = np.array([1.2, 0.1, 1.3])
REF = np.array([0.0, 0.0, -3.0])
Q0 = np.zeros(7)
DT = 0.01  # s between readings
PULL = np.array([1.0, 0.0, 0.0])  # the pull direction for HANDLE and SHOULDER


def _detector(**options: object) -> PullDetector:
    return PullDetector(PullDetectorOptions(**options), REF, Q0)  # type: ignore[arg-type]


def _sample(t: float, change: object, *, q: object = Q0, wrist: object = "at",
            shoulder: object = SHOULDER, arm_still: bool = True,
            object_bottom: float | None = 0.2) -> PullSample:
    """A reading at ``t`` with the force ``REF + change``; the wrist at the handle unless
    told."""
    w = HANDLE.copy() if isinstance(wrist, str) else wrist
    return PullSample(t=t, force=REF + np.asarray(change, float), q=np.asarray(q, float),
                      handle=HANDLE, wrist=None if w is None else np.asarray(w, float),
                      shoulder=None if shoulder is None else np.asarray(shoulder, float),
                      arm_still=arm_still, object_bottom=object_bottom)


def _trace(detector: PullDetector, changes: list, **kw: object) -> list[PullEvidence]:
    return [detector.update(_sample(k * DT, c, **kw)) for k, c in enumerate(changes)]


def _first(flags: list[bool]) -> int | None:
    return next((i for i, f in enumerate(flags) if f), None)


# ------------------------------------------------------------------------- sustained evidence
def test_a_ramping_pull_towards_the_shoulder_is_a_pull_only_after_the_hold_time() -> None:
    d = _detector(threshold=6.0, hold_time=0.05)
    ramp = [12.0 * k * DT * PULL for k in range(100)]  # 0 to 12 N over 1 s
    ev = _trace(d, ramp)
    # the change first passes 6 N at t = 0.51 s (6.12 N) and must then hold for 0.05 s
    assert _first([e.candidate for e in ev]) == 51
    assert _first([e.pull for e in ev]) == 56
    assert all(e.candidate for e in ev[51:]) and all(e.pull for e in ev[56:])
    assert "not above 6.0 N" in ev[50].reason
    assert ev[53].reason.startswith("pull ") and "of 0.05 s" in ev[53].reason
    assert ev[56].reason == ""
    assert ev[56].along == pytest.approx(6.72) and ev[56].alignment == pytest.approx(1.0)
    assert ev[56].at_object and ev[56].threshold == pytest.approx(6.0)
    assert d.peak_change == pytest.approx(12.0 * 0.99) and d.peak_along == pytest.approx(11.88)


def test_a_one_sample_spike_is_no_pull() -> None:
    d = _detector(hold_time=0.05)
    changes = [np.zeros(3)] * 20
    changes[10] = 30.0 * PULL
    ev = _trace(d, changes)
    assert ev[10].candidate and not ev[10].pull
    assert not any(e.pull for e in ev)
    # the same pull, sustained, is one
    ev = _trace(_detector(hold_time=0.05), [np.zeros(3)] * 10 + [30.0 * PULL] * 10)
    assert _first([e.pull for e in ev]) == 15


def test_a_break_in_the_evidence_restarts_the_hold_timer() -> None:
    d = _detector(hold_time=0.05)
    pull, none = 10.0 * PULL, np.zeros(3)
    # 0.04 s of pull, one reading without, then the pull again from t = 0.06 s
    ev = _trace(d, [pull] * 5 + [none] + [pull] * 10)
    assert [e.candidate for e in ev[:7]] == [True] * 5 + [False, True]
    assert _first([e.pull for e in ev]) == 11  # 0.05 s after the restart at index 6
    # a break of another kind (the hand off the object) restarts it as well
    d = _detector(hold_time=0.05)
    ev = [d.update(_sample(k * DT, pull, wrist="at" if k != 4 else HANDLE + [0.5, 0, 0]))
          for k in range(12)]
    assert not ev[4].candidate and _first([e.pull for e in ev]) == 10


def test_reset_forgets_the_pull_in_progress() -> None:
    d = _detector(hold_time=0.05)
    _trace(d, [10.0 * PULL] * 4)
    d.reset()
    ev = d.update(_sample(0.05, 10.0 * PULL))
    assert ev.candidate and not ev.pull  # without the reset 0.05 s would have been enough
    assert d.update(_sample(0.10, 10.0 * PULL)).pull


def test_a_zero_hold_time_takes_the_first_candidate() -> None:
    ev = _detector(hold_time=0.0).update(_sample(0.0, 7.0 * PULL))
    assert ev.pull and ev.reason == ""


# ---------------------------------------------------------------------------------- direction
@pytest.mark.parametrize(("change", "words"), [
    (-10.0 * PULL, "a push towards the arm"),  # a hand pushing the object at the robot
    (np.array([0.0, 0.0, 10.0]), "not along a pull"),  # a hand or surface taking the weight
    (np.array([0.0, 10.0, 0.0]), "not along a pull"),  # sideways
    (np.array([-3.0, 0.0, 10.0]), "a push towards the arm"),  # lifting while pushing
])
def test_a_change_not_along_the_pull_is_refused_with_the_reason(change: np.ndarray,
                                                                 words: str) -> None:
    d = _detector()
    ev = _trace(d, [change] * 100)  # sustained for a second
    assert not any(e.pull or e.candidate for e in ev)
    assert words in ev[-1].reason and "deg from the person's pull" in ev[-1].reason
    assert ev[-1].change == pytest.approx(float(np.linalg.norm(change)))
    assert ev[-1].along == pytest.approx(float(change @ PULL))
    # the largest change seen was no pull: nothing along the pull, or only what was along it
    assert d.peak_change == pytest.approx(float(np.linalg.norm(change)))
    assert d.peak_along == pytest.approx(max(0.0, float(change @ PULL)))


def test_the_alignment_limit_is_the_cone_around_the_pull() -> None:
    def at(deg: float) -> PullEvidence:
        a = math.radians(deg)
        change = 10.0 * np.array([math.cos(a), math.sin(a), 0.0])
        return _detector(hold_time=0.0, min_alignment=0.5).update(_sample(0.0, change))

    inside, outside = at(59.0), at(61.0)
    assert inside.pull and inside.alignment == pytest.approx(math.cos(math.radians(59.0)))
    assert not outside.candidate and "61 deg" in outside.reason
    assert "not along a pull" in outside.reason


def test_the_pull_direction_follows_the_person_not_a_fixed_axis() -> None:
    # the person stands on -y: a pull along -y counts, the same force along +x does not
    shoulder = HANDLE + [0.0, -0.5, 0.4]
    d = _detector(hold_time=0.0)
    assert d.update(_sample(0.0, [0.0, -10.0, 0.0], shoulder=shoulder)).pull
    ev = d.update(_sample(0.01, [10.0, 0.0, 0.0], shoulder=shoulder))
    assert not ev.candidate and "not along a pull" in ev.reason


# -------------------------------------------------------------- hand, stillness and the table
def test_nobody_seen_or_a_wrist_too_far_is_refused() -> None:
    d = _detector(hold_time=0.0, hand_distance=0.15)
    nobody = d.update(_sample(0.0, 10.0 * PULL, wrist=None))
    assert not nobody.candidate and not nobody.at_object
    assert "nobody seen" in nobody.reason
    far = d.update(_sample(0.01, 10.0 * PULL, wrist=HANDLE + [0.0, 0.16, 0.0]))
    assert not far.candidate and not far.at_object
    assert "nobody's hand at the object" in far.reason
    near = d.update(_sample(0.02, 10.0 * PULL, wrist=HANDLE + [0.0, 0.14, 0.0]))
    assert near.pull and near.at_object


def test_a_wrist_at_the_held_object_counts_where_the_handle_is_off() -> None:
    # a person takes the part they see: the kettle re-picked after a drop was presented with
    # its handle 0.24 m from the handover pose's hand point, the wrist 0.125 m from its cloud
    from dataclasses import replace

    d = _detector(hold_time=0.0, hand_distance=0.15, object_distance=0.15)
    off = _sample(0.0, 10.0 * PULL, wrist=HANDLE + [0.0, 0.0, 0.24])
    assert not d.update(off).at_object  # the handle alone: nobody there
    held = d.update(replace(off, t=0.01, wrist_to_object=0.125))
    assert held.pull and held.at_object
    beyond = d.update(replace(off, t=0.02, wrist_to_object=0.16))
    assert not beyond.candidate and "nobody's hand at the object" in beyond.reason
    # the other evidence still has to agree: a push at the object is no pull
    push = d.update(replace(off, t=0.03, force=REF - 10.0 * PULL, wrist_to_object=0.1))
    assert not push.candidate and "push" in push.reason
    with pytest.raises(ValueError, match="object_distance"):
        PullDetectorOptions(object_distance=0.0)


def test_a_moving_arm_is_refused_only_where_stillness_is_required() -> None:
    moving = _detector(hold_time=0.0).update(_sample(0.0, 10.0 * PULL, arm_still=False))
    assert not moving.candidate and "while the arm moves" in moving.reason
    # Deliver: the arm carries the object, a pull during the carry counts
    carry = _detector(hold_time=0.0, require_still=False)
    ev = carry.update(_sample(0.0, 10.0 * PULL, arm_still=False))
    assert ev.pull and ev.reason == ""


@pytest.mark.parametrize(("bottom", "pull"), [(0.005, False), (0.0, False), (-0.01, False),
                                              (0.011, True), (None, True)])
def test_an_object_on_the_table_is_no_pull(bottom: float | None, pull: bool) -> None:
    ev = _detector(hold_time=0.0, surface_clearance=0.01).update(
        _sample(0.0, 10.0 * PULL, object_bottom=bottom))
    assert ev.pull is pull and ev.candidate is pull
    if not pull:
        assert "table" in ev.reason and "(a contact)" in ev.reason


def test_the_threshold_grows_with_the_largest_joint_change() -> None:
    d = _detector(threshold=6.0, shift_per_rad=15.0, hold_time=0.0)
    q = Q0.copy()
    q[2], q[4] = 0.2, -0.4  # the largest change is 0.4 rad
    below = d.update(_sample(0.0, 11.0 * PULL, q=q))
    assert below.threshold == pytest.approx(6.0 + 15.0 * 0.4)
    assert not below.candidate and "not above 12.0 N" in below.reason
    assert d.update(_sample(0.01, 12.5 * PULL, q=q)).pull
    # without the shift 11 N was plenty
    assert _detector(threshold=6.0, shift_per_rad=0.0, hold_time=0.0).update(
        _sample(0.0, 11.0 * PULL, q=q)).pull
    # joint positions of another length say nothing about the change: never a pull
    odd = d.update(_sample(0.02, 50.0 * PULL, q=np.zeros(6)))
    assert not odd.candidate and odd.threshold == math.inf


def test_set_reference_measures_from_the_new_force() -> None:
    d = _detector(hold_time=0.0)
    assert d.update(_sample(0.0, 10.0 * PULL)).pull
    d.set_reference(REF + 8.0 * PULL, Q0)
    ev = d.update(_sample(0.01, 10.0 * PULL))
    assert not ev.candidate and ev.change == pytest.approx(2.0)
    with pytest.raises(ValueError, match="reference force"):
        d.set_reference(np.array([0.0, np.nan, 0.0]), Q0)
    with pytest.raises(ValueError, match="reference force"):
        d.set_reference(np.zeros(2), Q0)
    with pytest.raises(ValueError, match="joint positions"):
        d.set_reference(np.zeros(3), np.array([0.0, np.inf]))


# ------------------------------------------------------------------------ bad readings, options
@pytest.mark.parametrize("force", [[np.nan, 0.0, 0.0], [0.0, np.inf, -3.0], [1.0, 2.0],
                                   [0.0, 0.0, 0.0, 0.0]])
def test_a_non_finite_or_misshapen_force_is_no_pull_and_restarts_the_timer(force: list) -> None:
    d = _detector(hold_time=0.05)
    _trace(d, [10.0 * PULL] * 4)  # 0.03 s of pull
    s = _sample(0.04, 0.0)
    bad = d.update(PullSample(t=0.04, force=np.array(force), q=s.q, handle=s.handle,
                              wrist=s.wrist, shoulder=s.shoulder))
    assert not bad.pull and not bad.candidate
    assert "not 3 finite numbers" in bad.reason
    # the pull goes on: it needs a full hold time again
    assert not d.update(_sample(0.08, 10.0 * PULL)).pull
    assert d.update(_sample(0.13, 10.0 * PULL)).pull


@pytest.mark.parametrize(("name", "value"), [
    ("threshold", 0.0), ("threshold", -1.0), ("threshold", math.nan), ("threshold", math.inf),
    ("hand_distance", 0.0), ("hand_distance", math.nan), ("surface_clearance", 0.0),
    ("surface_clearance", -0.01), ("hold_time", -0.01), ("hold_time", math.inf),
    ("shift_per_rad", -1.0), ("shift_per_rad", math.nan), ("min_alignment", 1.01),
    ("min_alignment", -1.5), ("min_alignment", math.nan),
])
def test_bad_options_raise_value_error_naming_the_option(name: str, value: float) -> None:
    with pytest.raises(ValueError, match=name):
        PullDetectorOptions(**{name: value})  # type: ignore[arg-type]


def test_the_edges_of_the_options_are_accepted() -> None:
    o = PullDetectorOptions(hold_time=0.0, shift_per_rad=0.0, min_alignment=-1.0)
    assert (o.hold_time, o.shift_per_rad, o.min_alignment) == (0.0, 0.0, -1.0)
    assert PullDetectorOptions(min_alignment=1.0).min_alignment == 1.0


# ------------------------------------------------------------------- pull_direction, baseline
def test_pull_direction_is_horizontal_and_unit_towards_the_shoulder() -> None:
    u = pull_direction(HANDLE, HANDLE + [0.5, 0.5, 0.6])
    np.testing.assert_allclose(u, [math.sqrt(0.5), math.sqrt(0.5), 0.0])
    u = pull_direction(HANDLE, HANDLE + [-0.3, 0.4, -0.2])
    np.testing.assert_allclose(u, [-0.6, 0.8, 0.0])
    assert np.linalg.norm(u) == pytest.approx(1.0)


def test_pull_direction_without_a_shoulder_is_away_from_the_base() -> None:
    handle = np.array([0.3, -0.4, 0.9])
    u = pull_direction(handle, None)
    np.testing.assert_allclose(u, [0.6, -0.8, 0.0])
    np.testing.assert_array_equal(handle, [0.3, -0.4, 0.9])  # not changed in place
    # nothing horizontal to go by: +x
    np.testing.assert_array_equal(pull_direction(np.array([0.0, 0.0, 0.5]), None), [1, 0, 0])
    np.testing.assert_array_equal(pull_direction(HANDLE, HANDLE + [0.0, 0.0, 0.4]), [1, 0, 0])


def test_still_baseline_is_the_median_and_ignores_one_spike() -> None:
    readings = [[0.1, 0.0, -3.0], [-0.1, 0.2, -3.1], [0.0, -0.2, -2.9], [0.05, 0.1, -3.05],
                [30.0, -20.0, 25.0]]  # one spike
    base = still_baseline(readings)
    np.testing.assert_allclose(base, [0.05, 0.0, -3.0])
    assert not np.allclose(base, np.mean(readings, axis=0), atol=1.0)
    np.testing.assert_array_equal(still_baseline(np.array([[1.0, 2.0, 3.0]])), [1, 2, 3])


@pytest.mark.parametrize("forces", [[], [1.0, 2.0, 3.0], np.zeros((4, 2)), np.zeros((2, 3, 1)),
                                    [[0.0, 0.0, np.nan], [0.0, 0.0, 0.0]],
                                    [[0.0, np.inf, 0.0]]])
def test_still_baseline_refuses_bad_shapes_and_non_finite_readings(forces: object) -> None:
    with pytest.raises(ValueError, match="still_baseline"):
        still_baseline(forces)  # type: ignore[arg-type]


# -------------------------------------------------------------------------------- properties
_coord = st.floats(-2.0, 2.0)
_point = st.tuples(_coord, _coord, st.floats(0.0, 2.0)).map(np.array)
_size = st.floats(0.0, 1e6)  # N: far beyond anything a wrist estimate reads


@settings(max_examples=150, deadline=None)
@given(handle=_point, shoulder=st.one_of(st.none(), _point),
       ref=st.tuples(_size, _size, _size).map(lambda v: np.array(v) - 5e5),
       min_alignment=st.floats(0.01, 1.0), hold_time=st.floats(0.0, 0.5),
       threshold=st.floats(0.1, 20.0),
       steps=st.lists(st.tuples(_size, st.floats(-1e6, 1e6), st.floats(-1e6, 1e6),
                                st.floats(0.0, 0.2)), min_size=1, max_size=60))
def test_a_change_without_a_positive_component_along_the_pull_is_never_a_pull(
        handle: np.ndarray, shoulder: np.ndarray | None, ref: np.ndarray,
        min_alignment: float, hold_time: float, threshold: float,
        steps: list[tuple[float, float, float, float]]) -> None:
    u = pull_direction(handle, shoulder)
    side = np.array([-u[1], u[0], 0.0])
    d = PullDetector(PullDetectorOptions(threshold=threshold, hold_time=hold_time,
                                         min_alignment=min_alignment), ref, Q0)
    t = 0.0
    for back, across, up, dt in steps:
        t += dt
        change = -back * u + across * side + up * np.array([0.0, 0.0, 1.0])
        ev = d.update(PullSample(t=t, force=ref + change, q=Q0, handle=handle,
                                 wrist=handle.copy(), shoulder=shoulder, object_bottom=0.5))
        assert not ev.pull and not ev.candidate
        assert ev.along <= 1e-6 * max(1.0, float(np.linalg.norm(change)))


# one reading: (dt, size of the change, angle from the pull in degrees, wrist offset, still);
# pulls (all the evidence there) mixed with readings of any kind, so that runs of candidates
# both longer and shorter than the hold time come up
_pull_reading = st.tuples(st.floats(0.001, 0.05), st.floats(7.0, 20.0), st.floats(0.0, 50.0),
                          st.just(0.0), st.just(True))
_any_reading = st.tuples(st.floats(0.001, 0.05), st.floats(0.0, 20.0), st.floats(0.0, 180.0),
                         st.sampled_from([0.0, 0.05, 0.3]), st.booleans())
_reading = st.one_of(_pull_reading, _pull_reading, _pull_reading, _any_reading)


@settings(max_examples=150, deadline=None)
@given(hold_time=st.floats(0.0, 0.2), readings=st.lists(_reading, min_size=1, max_size=80))
def test_a_pull_needs_candidates_for_the_whole_hold_time(
        hold_time: float, readings: list[tuple[float, float, float, float, bool]]) -> None:
    d = _detector(hold_time=hold_time)
    t, times, cands = 0.0, [], []
    for dt, size, deg, offset, still in readings:
        t += dt
        a = math.radians(deg)
        change = size * np.array([math.cos(a), math.sin(a), 0.0])
        ev = d.update(_sample(t, change, wrist=HANDLE + [0.0, offset, 0.0], arm_still=still))
        times.append(t)
        cands.append(ev.candidate)
        # the readings before this one, back to hold_time ago, and this one: all candidates
        window = [c for s, c in zip(times, cands, strict=True) if s >= t - hold_time - 1e-9]
        start = len(cands) - 1
        while start > 0 and cands[start - 1]:
            start -= 1
        if ev.pull:
            assert all(window) and ev.candidate and ev.reason == ""
            assert t - times[start] + 1e-9 >= hold_time
        else:
            # and the converse: a run of candidates that long is a pull
            assert not (ev.candidate and t - times[start] + 1e-9 >= hold_time)
            assert ev.reason != ""


_any = st.floats(allow_nan=False, allow_infinity=False)
_vec = st.tuples(_any, _any, _any).map(np.array)


@settings(max_examples=200, deadline=None)
@given(ref=_vec, force=_vec, q=st.lists(_any, min_size=1, max_size=8).map(np.array),
       handle=_vec, wrist=st.one_of(st.none(), _vec), shoulder=st.one_of(st.none(), _vec),
       still=st.booleans(), bottom=st.one_of(st.none(), _any), t=_any)
@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # overflow of huge finite numbers
def test_update_never_raises_on_finite_inputs(ref: np.ndarray, force: np.ndarray,
                                              q: np.ndarray, handle: np.ndarray,
                                              wrist: np.ndarray | None,
                                              shoulder: np.ndarray | None, still: bool,
                                              bottom: float | None, t: float) -> None:
    d = PullDetector(PullDetectorOptions(hold_time=0.0), ref, Q0)
    ev = d.update(PullSample(t=t, force=force, q=q, handle=handle, wrist=wrist,
                             shoulder=shoulder, arm_still=still, object_bottom=bottom))
    assert isinstance(ev, PullEvidence) and isinstance(ev.reason, str)
    assert ev.pull is (ev.reason == "") and (ev.candidate or not ev.pull)


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
def test_a_huge_finite_upward_reading_is_no_pull() -> None:
    d = PullDetector(PullDetectorOptions(hold_time=0.0), np.array([0.0, 0.0, -1e308]), Q0)
    ev = d.update(PullSample(t=0.0, force=np.array([0.0, 0.0, 1.7e308]), q=Q0, handle=HANDLE,
                             wrist=HANDLE, shoulder=SHOULDER))
    assert not ev.pull


# ------------------------------------------------------------ the faults that press, not pull
@pytest.mark.parametrize(("name", "behaviour"), [("hand_push", "pushes"),
                                                 ("hand_lifts", "lifts")])
def test_the_pressing_hand_faults_configure_the_person(name: str, behaviour: str) -> None:
    kind = CATALOGUE[name]
    assert kind.recoverable is False and kind.configure is not None
    assert dict(kind.defaults) == {"push_force": 12.0}
    drawn = [kind.resolve({}, seed)["push_force"] for seed in range(40)]
    assert all(8.0 <= f <= 16.0 for f in drawn) and len(set(drawn)) > 30
    base = SessionConfig()
    params = kind.resolve({}, 3)
    config = kind.configure(base, params)
    assert config.sim.person.behaviour == behaviour
    assert config.sim.person.push_force == pytest.approx(params["push_force"])
    assert config.sim.person.push_force != 12.0  # the drawn value, not the default
    assert base.sim.person.behaviour == "cooperative"  # a copy, not a change
    # through a fault spec as a campaign uses it: the seed's draw, or the value given
    spec = configure(base, [FaultSpec(kind=name, seed=5)])
    assert spec.sim.person.behaviour == behaviour
    assert spec.sim.person.push_force == pytest.approx(kind.resolve({}, 5)["push_force"])
    given_ = configure(base, [FaultSpec(kind=name, params={"push_force": 9.5})])
    assert given_.sim.person.push_force == 9.5


def test_the_catalogue_has_the_pressing_kinds() -> None:
    assert len(CATALOGUE) == 26
    assert {"hand_push", "hand_lifts", "never_pulls", "weak_pull"} <= set(CATALOGUE)

