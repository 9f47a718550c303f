"""What the leaves hand each other, and the session, through the blackboard: frozen records.

Each record is written by one leaf and read by the next ones and by the session's result; none
is changed in place (a leaf that learns more writes a new record), so a reader can keep one
and an observer (the recorder) sees every new value. ``to_json`` gives each record's place in
a session's JSON. Frames: world, m; forces N; joint positions rad; times s.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

__all__ = ["CarryDrop", "Delivery", "GraspAttempt", "GraspSource", "GroundingAttempt",
           "HttpAttempt", "LeafError", "MissedGrasp", "RefusedTarget", "Release",
           "RetreatContact", "RetreatOutcome"]

AttemptStage = Literal["plan", "execute", "verify"]


@dataclass(frozen=True)
class GraspAttempt:
    """One grasp tried and what came of it.

    Parameters
    ----------
    stage
        ``plan`` (Plan grasp), ``execute`` (Execute grasp, in ``phase``) or ``verify``
        (Verify held).
    reason
        ``"planned"`` for a plan found, otherwise why it failed.
    rank
        The grasp's place in the ranking (planning attempts).
    phase
        The move that failed (execution attempts): ``open``, ``to_pre``, ``approach``, ...
    """

    stage: AttemptStage
    reason: str
    rank: int | None = None
    phase: str | None = None

    @property
    def planned(self) -> bool:
        return self.stage == "plan" and self.reason == "planned"

    @property
    def executed(self) -> bool:
        """The arm went for this grasp (its execution or the check after it failed)."""
        return self.stage in ("execute", "verify")

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {} if self.rank is None else {"rank": self.rank}
        out["stage"] = f"execute ({self.phase})" if self.stage == "execute" else self.stage
        out["reason"] = self.reason
        return out


@dataclass(frozen=True)
class HttpAttempt:
    """One HTTP request of a VLM question.

    Parameters
    ----------
    status
        The HTTP status; None when no reply came (a dropped connection, a timeout).
    error
        What went wrong, None when the reply was used.
    wait_before_s
        The back-off waited before it, s.
    duration_s
        How long it took, s.
    """

    status: int | None
    error: str | None
    wait_before_s: float
    duration_s: float

    def to_json(self) -> dict[str, Any]:
        return {"status": self.status, "error": self.error,
                "wait_before_s": self.wait_before_s, "duration_s": self.duration_s}


@dataclass(frozen=True)
class GroundingAttempt:
    """One grounder asked for the regions (Ground regions), and what came of it.

    Parameters
    ----------
    grounder
        ``vlm``, ``geometric`` or ``oracle``.
    attempt
        Which question to that grounder this was, from 1.
    ok
        It answered usable regions.
    reason
        Why not ("" when it did).
    wall_s
        Wall-clock time it took, s.
    human, robot
        The cells it named (1-based), None when it named none.
    reply
        The VLM's raw reply, cut to its first 500 characters; None for the others.
    http
        The VLM's HTTP requests, in order; None for the others.
    """

    grounder: str
    attempt: int
    ok: bool
    reason: str
    wall_s: float
    human: tuple[int, ...] | None = None
    robot: tuple[int, ...] | None = None
    reply: str | None = None
    http: tuple[HttpAttempt, ...] | None = None

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {"grounder": self.grounder, "attempt": self.attempt,
                               "ok": self.ok, "reason": self.reason, "wall_s": self.wall_s}
        if self.http is not None:
            out["http"] = [h.to_json() for h in self.http]
        if self.reply is not None:
            out["reply"] = self.reply
        if self.human is not None:
            out["human"] = list(self.human)
        if self.robot is not None:
            out["robot"] = list(self.robot)
        return out


@dataclass(frozen=True)
class GraspSource:
    """Where Select grasp's candidates came from.

    Parameters
    ----------
    backend
        The grasp back end that proposed them (``sampler``, ``cgn``).
    asked
        The back end the configuration asked for (another one answers when it cannot).
    wall_s
        Wall-clock time the proposal took, s.
    note
        Why the back end used is not the one asked for, or what it noted; None when nothing.
    """

    backend: str
    asked: str
    wall_s: float
    note: str | None = None

    def to_json(self) -> dict[str, Any]:
        return {"backend": self.backend, "asked": self.asked, "wall_s": self.wall_s,
                "note": self.note}


@dataclass(frozen=True)
class LeafError:
    """An exception of an unexpected type that a leaf caught: a bug the tree survived.

    Parameters
    ----------
    leaf
        The leaf's name.
    type
        The exception's class name.
    message
        Its message, cut to 300 characters.
    traceback
        The last frames of its traceback, cut to 1500 characters.
    """

    leaf: str
    type: str
    message: str
    traceback: str = ""

    def to_json(self) -> dict[str, Any]:
        return {"leaf": self.leaf, "type": self.type, "message": self.message,
                "traceback": self.traceback}


@dataclass(frozen=True)
class MissedGrasp:
    """A grasp whose fingers closed on nothing, or whose approach the arm could not finish,
    kept so that later looks skip it and its near twins (the same view of the object tends to
    give the same candidates).

    Parameters
    ----------
    T_centroid_grasp
        The grasp pose relative to the centroid of the object's cloud as it was then seen: a
        4x4 whose rotation is the world-frame grasp rotation and whose translation is the
        grasp point less that centroid, m. An object that was pushed aside keeps its grasp.
    why
        "closed on nothing" or "approach blocked".
    """

    T_centroid_grasp: Any  # FloatArray, shape (4, 4)
    why: str = "closed on nothing"

    @classmethod
    def seen(cls, T_world_grasp: Any, cloud_world: Any,
             why: str = "closed on nothing") -> MissedGrasp:
        """The missed grasp ``T_world_grasp`` on the object whose cloud (world frame, m) was
        ``cloud_world``."""
        import numpy as np

        T = np.array(T_world_grasp, float)
        T[:3, 3] -= np.asarray(cloud_world, float).mean(axis=0)
        return cls(T, why)

    def placed(self, cloud_world: Any) -> Any:
        """The grasp's world-frame pose on the object as ``cloud_world`` shows it now."""
        import numpy as np

        T = np.array(self.T_centroid_grasp, float)
        T[:3, 3] += np.asarray(cloud_world, float).mean(axis=0)
        return T

    def to_json(self) -> dict[str, Any]:
        import numpy as np

        return {"T_centroid_grasp": np.round(np.asarray(self.T_centroid_grasp), 6).tolist(),
                "why": self.why}


@dataclass(frozen=True)
class CarryDrop:
    """The object left the fingers during a carry, and no person had it.

    Parameters
    ----------
    t
        Platform time the fingers were found closed on nothing, s.
    T_world_tool
        The tool's pose then, world frame, (4, 4).
    why
        What Deliver saw.
    """

    t: float
    T_world_tool: Any  # FloatArray, shape (4, 4)
    why: str = "the object slipped out of the gripper during delivery"

    def to_json(self) -> dict[str, Any]:
        import numpy as np

        return {"t_s": round(self.t, 6),
                "T_world_tool": np.round(np.asarray(self.T_world_tool), 6).tolist(),
                "why": self.why}


@dataclass(frozen=True)
class RefusedTarget:
    """A handover pose no carry could reach: the next pose search keeps clear of it.

    Parameters
    ----------
    T_world_tool
        The refused tool pose, world frame, (4, 4).
    why
        The planner's reason.
    """

    T_world_tool: Any  # FloatArray, shape (4, 4)
    why: str

    def to_json(self) -> dict[str, Any]:
        import numpy as np

        return {"T_world_tool": np.round(np.asarray(self.T_world_tool), 6).tolist(),
                "why": self.why}


@dataclass(frozen=True)
class Delivery:
    """How the carry went (Deliver), and what Release on pull needs of it.

    Parameters
    ----------
    retargets
        Goals moved with the person's hand.
    skipped
        Goals that could not be served, counted by reason.
    peak_shift_m
        The largest hand displacement followed, m.
    taken_early
        The person took hold on the way and the arm stopped there.
    force_before_hold
        The wrist force just before their pull, world frame, N; None when nobody took hold.
    q_before_hold
        The arm's joint positions then, rad.
    reach_error_m, reach_error_rad
        How far the tool (the measured joints' forward kinematics) was from the goal it was
        served when the carry ended: at the handover pose, or where it stopped because the
        person took hold on the way; None until then, m and rad.
    """

    retargets: int = 0
    skipped: Mapping[str, int] = field(default_factory=dict)
    peak_shift_m: float = 0.0
    taken_early: bool = False
    force_before_hold: tuple[float, ...] | None = None
    q_before_hold: tuple[float, ...] | None = None
    reach_error_m: float | None = None
    reach_error_rad: float | None = None

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {"retargets": self.retargets, "skipped": dict(self.skipped),
                               "peak_shift_m": self.peak_shift_m}
        if self.reach_error_m is not None:
            out["reach_error_m"] = self.reach_error_m
            out["reach_error_rad"] = self.reach_error_rad
        if self.force_before_hold is not None:
            out["force_before_hold"] = list(self.force_before_hold)
            out["q_before_hold"] = None if self.q_before_hold is None \
                else list(self.q_before_hold)
        if self.taken_early:
            out["taken_early"] = True
        return out


@dataclass(frozen=True)
class Release:
    """What Release on pull did.

    Parameters
    ----------
    opened
        The gripper opened.
    peak_pull
        The largest force change from the reference seen, N.
    taken_during_carry
        The person took hold during the carry.
    not_a_pull
        Why the last force change above the threshold was not taken for a pull ("" if none).
    baseline
        The reference force, world frame, N (when opened).
    baseline_source
        ``still`` or ``before the person's hold``.
    opened_at
        Platform time of the opening, s.
    pulled_out
        The object came out of the fingers before they opened.
    cleared_after_s
        How long the arm waited, open, for the object to leave the fingers, s.
    pull_alignment
        Cosine between the pull that opened the gripper and the person's pull direction.
    """

    opened: bool
    peak_pull: float
    taken_during_carry: bool = False
    not_a_pull: str = ""
    baseline: tuple[float, ...] | None = None
    baseline_source: str = "still"
    opened_at: float | None = None
    pulled_out: bool = False
    cleared_after_s: float | None = None
    pull_alignment: float | None = None

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {"opened": self.opened, "peak_pull": self.peak_pull,
                               "taken_during_carry": self.taken_during_carry}
        if not self.opened:
            out["not_a_pull"] = self.not_a_pull
            return out
        out.update(baseline=None if self.baseline is None else list(self.baseline),
                   baseline_source=self.baseline_source, opened_at=self.opened_at,
                   pulled_out=self.pulled_out, cleared_after_s=self.cleared_after_s,
                   pull_alignment=self.pull_alignment)
        return out


@dataclass(frozen=True)
class RetreatContact:
    """A contact the retreat felt (`motion.contact_watch`): the arm stopped, then moved off.

    Attributes
    ----------
    t
        When, s (the platform's clock).
    move
        The move that met it ("back", "home", "up" or "escape").
    force_change
        The wrist force change that tripped the watch, world frame, N.
    threshold
        The threshold it passed, N.
    lag
        When the arm lagging its setpoint tripped the watch, the joint tracking error, rad;
        0 for a force contact.
    """

    t: float
    move: str
    force_change: tuple[float, float, float]
    threshold: float
    lag: float = 0.0

    def to_json(self) -> dict[str, Any]:
        return {"t": self.t, "move": self.move, "force_change": list(self.force_change),
                "threshold": self.threshold, "lag": self.lag}


@dataclass(frozen=True)
class RetreatOutcome:
    """Whether the arm got home after the handover (or a safe abort), and if not why; and
    the contacts it stopped for on the way."""

    retreated: bool
    reason: str = ""
    contacts: tuple[RetreatContact, ...] = ()

    def to_json(self) -> dict[str, Any]:
        return {"retreated": self.retreated, "reason": self.reason,
                "contacts": [c.to_json() for c in self.contacts]}
