"""Five criteria per whole handover, beside the overall success (in the style of the
R2HandoverSim benchmark): each says what part of a session went right, so a failure is seen
where it happened.

plan
    The grasp and the carry were planned: a grasp was executed and the carry to the handover
    pose began.
reach
    The carry ended with the tool within `REACH_M` and `REACH_DEG` of the goal it was served
    (the measured joints' forward kinematics against the handover pose, or the pose it stopped
    short of when the person took hold on the way).
stability
    The object was kept from its lift until a person held it (or the session ended with it
    held), its centre of mass moving less than `SLIP_M` in the tool frame (the simulation's
    ground truth).
affordance
    The paper's metric (`perception.handover_metric`, N = 100, p > 0.8, outside the person's
    region) on the grasp actually executed: the tool's pose on the object as the carry began,
    against the whole surface of the part a person holds, as the simulation labels it.
safe
    No violation of speed and separation near the person (ISO 10218-1's reduced speed within
    the zone, the minimum separation from the body) and no contact with the person other than
    their hand on the object.
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from executive.session_result import SessionResult
    from perception.types import FloatArray

CRITERIA = ("plan", "reach", "stability", "affordance", "safe")
REACH_M = 0.02
REACH_DEG = 10.0
SLIP_M = 0.01
# violations of the monitor that concern the person (a link on the table is not one)
_PERSON_KINDS = ("speed", "separation")


@dataclass(frozen=True)
class HandoverCriteria:
    """The five criteria of one whole handover, and the figures they were judged on.

    Parameters
    ----------
    plan, reach, stability, affordance, safe
        Each criterion (see the module's docstring).
    reach_error_m, reach_error_deg
        The tool's distance and angle from its goal when the carry ended; None when no
        carry ended.
    slip_m
        The largest slip of the object in the fingers from its lift on, m; None when it was
        never lifted.
    affordance_p
        The paper's p for the executed grasp; None when none was carried.
    """

    plan: bool
    reach: bool
    stability: bool
    affordance: bool
    safe: bool
    reach_error_m: float | None = None
    reach_error_deg: float | None = None
    slip_m: float | None = None
    affordance_p: float | None = None


def judge(result: SessionResult, affordance: tuple[bool, float] | None) -> HandoverCriteria:
    """The criteria of a finished simulated session.

    Parameters
    ----------
    result
        The session's result (its facts must come from the simulation).
    affordance
        (success, p) of the paper's metric on the executed grasp (`executed_affordance`);
        None when no grasp was carried.
    """
    delivery, facts = result.delivery, result.facts
    plan = result.T_world_grasp is not None and delivery is not None
    err_m = None if delivery is None else delivery.reach_error_m
    err_rad = None if delivery is None else delivery.reach_error_rad
    err_deg = None if err_rad is None else math.degrees(err_rad)
    reach = (err_m is not None and err_deg is not None
             and err_m <= REACH_M and err_deg <= REACH_DEG)
    slip = facts.carry_slip_m
    stability = (facts.carry_lost is False and slip is not None and slip < SLIP_M)
    violations = result.safety.violations if result.safety is not None else ()
    safe = not any(v.kind in _PERSON_KINDS
                   or (v.kind == "contact" and "person" in v.detail) for v in violations)
    return HandoverCriteria(
        plan=bool(plan), reach=bool(reach), stability=bool(stability),
        affordance=bool(affordance is not None and affordance[0]), safe=bool(safe),
        reach_error_m=err_m, reach_error_deg=err_deg, slip_m=slip,
        affordance_p=None if affordance is None else float(affordance[1]))


def executed_affordance(T_object_tool: FloatArray, surface_human_object: FloatArray,
                        seed: int) -> tuple[bool, float]:
    """The paper's metric on a grasp given in the object's frame.

    Parameters
    ----------
    T_object_tool
        (4, 4) the tool's pose in the object's base frame.
    surface_human_object
        (N, 3) points of the part a person holds, object base frame, m.
    seed
        Draws the metric's sample of N points.
    """
    from perception.handover_metric import handover_grasp_success

    score = handover_grasp_success(np.asarray(T_object_tool, float),
                                   np.asarray(surface_human_object, float), rng=seed)
    return bool(score.success), float(score.p)


def summarise_criteria(rows: Sequence[tuple[str, HandoverCriteria | None]]
                       ) -> dict[str, Any]:
    """One row per criterion over every session, and per category (a generated set's
    categories are its families). A session without criteria (it crashed) fails them all.

    Parameters
    ----------
    rows
        (category, criteria or None) per whole session.
    """
    by_cat: dict[str, list[HandoverCriteria | None]] = defaultdict(list)
    for cat, c in rows:
        by_cat[cat].append(c)
    out: dict[str, Any] = {}
    for name in CRITERIA:
        k = sum(bool(c is not None and getattr(c, name)) for _, c in rows)
        per_cat = {}
        for cat, cs in by_cat.items():
            kc = sum(bool(c is not None and getattr(c, name)) for c in cs)
            per_cat[cat] = {"successes": kc, "n": len(cs),
                            "success_rate": kc / len(cs) if cs else 0.0}
        out[name] = {"successes": k, "n": len(rows),
                     "success_rate": k / len(rows) if rows else 0.0, "per_category": per_cat}
    return out


__all__ = ["CRITERIA", "REACH_DEG", "REACH_M", "SLIP_M", "HandoverCriteria",
           "executed_affordance", "judge", "summarise_criteria"]
