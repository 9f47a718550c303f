"""The five criteria of a whole handover: each judged on its own figure, at its threshold."""

from __future__ import annotations

import math

import numpy as np
import pytest

from behaviours.records import Delivery
from executive.bench.criteria import (
    CRITERIA,
    HandoverCriteria,
    executed_affordance,
    judge,
    summarise_criteria,
)
from executive.monitor import SafetySummary, Violation
from executive.platform import WorldFacts
from executive.session_result import SessionResult
from motion.speed_zone import SpeedZoneOptions


def _result(reach_m: float | None = 0.001, reach_deg: float = 1.0, slip: float | None = 0.002,
            lost: bool | None = False, violations: tuple[Violation, ...] = (),
            grasp: bool = True) -> SessionResult:
    delivery = None if reach_m is None else Delivery(
        reach_error_m=reach_m, reach_error_rad=math.radians(reach_deg))
    safety = SafetySummary(SpeedZoneOptions(), 0.2, 0.2, 0.3, 0.1, 0.2, 100, violations)
    return SessionResult("success", "handed over", {}, 10.0, 1.0,
                         T_world_grasp=np.eye(4).tolist() if grasp else None,
                         facts=WorldFacts(carry_slip_m=slip, carry_lost=lost),
                         delivery=delivery, safety=safety)


def test_a_clean_handover_passes_every_criterion() -> None:
    c = judge(_result(), (True, 0.93))
    assert (c.plan, c.reach, c.stability, c.affordance, c.safe) == (True,) * 5
    assert c.affordance_p == pytest.approx(0.93) and c.reach_error_deg == pytest.approx(1.0)


@pytest.mark.parametrize(("kwargs", "failed"), [
    ({"grasp": False}, "plan"),
    ({"reach_m": None}, "plan"),  # the carry never began
    ({"reach_m": 0.021}, "reach"),
    ({"reach_deg": 10.5}, "reach"),
    ({"slip": 0.0101}, "stability"),
    ({"lost": True}, "stability"),
    ({"slip": None, "lost": None}, "stability"),  # never lifted
    ({"violations": (Violation(1.0, "speed", 0.3, "0.300 m/s"),)}, "safe"),
    ({"violations": (Violation(1.0, "separation", 0.04, "0.040 m"),)}, "safe"),
    ({"violations": (Violation(1.0, "contact", 0.0, "the arm touched the person's torso"),)},
     "safe"),
])
def test_each_criterion_fails_on_its_own_figure(kwargs: dict, failed: str) -> None:
    c = judge(_result(**kwargs), (True, 0.9))
    assert not getattr(c, failed)
    others = [n for n in CRITERIA if n != failed and not (failed == "plan" and n == "reach")]
    assert all(getattr(c, n) for n in others), c


def test_a_table_contact_is_not_a_person_safety_failure() -> None:
    c = judge(_result(violations=(Violation(1.0, "contact", 0.0,
                                            "arm link bracelet touched the table"),)), None)
    assert c.safe and not c.affordance and c.affordance_p is None


def test_the_executed_grasp_is_scored_with_the_papers_metric() -> None:
    # the person's part beyond the grasp along the approach axis: a pass; behind it: a fail
    rng = np.random.default_rng(0)
    beyond = rng.uniform([-0.02, -0.02, 0.05], [0.02, 0.02, 0.12], (200, 3))
    T = np.eye(4)
    assert executed_affordance(T, beyond, 0) == (True, 1.0)
    ok, p = executed_affordance(T, beyond * np.array([1.0, 1.0, -1.0]), 0)
    assert not ok and p == 0.0


def test_the_summary_counts_per_criterion_and_category() -> None:
    good = HandoverCriteria(True, True, True, True, True)
    slipped = HandoverCriteria(True, True, False, True, True)
    out = summarise_criteria([("mug", good), ("mug", slipped), ("bottle", None)])
    assert list(out) == list(CRITERIA)
    assert out["stability"]["successes"] == 1 and out["stability"]["n"] == 3
    assert out["plan"]["per_category"]["mug"]["successes"] == 2
    assert out["plan"]["per_category"]["bottle"] == {"successes": 0, "n": 1,
                                                     "success_rate": 0.0}
    assert summarise_criteria([])["safe"]["n"] == 0
