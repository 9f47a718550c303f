"""What a session reports: every step's record, the outcome and reason, the records the leaves
left on the blackboard and the monitors' figures (`SessionResult`), and the folder a session's
files are kept in (`write_session_folder`)."""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from behaviours.records import (
    CarryDrop,
    Delivery,
    GraspAttempt,
    GraspSource,
    GroundingAttempt,
    LeafError,
    MissedGrasp,
    RefusedTarget,
    Release,
    RetreatOutcome,
)
from executive.config import SessionConfig
from executive.faults.spec import FiredFault
from executive.guard import GuardEvent
from executive.monitor import MotionStates, SafetySummary
from executive.platform import WorldFacts
from executive.transitions import Transition
from executive.tree_shape import TreeShape
from perception.types import HandoverTarget


@dataclass
class StepRecord:
    status: str = "not run"
    start: float | None = None  # platform time, s
    end: float | None = None
    message: str = ""
    wall: float = 0.0  # wall-clock time spent ticking and waiting on this step, s

    @property
    def duration(self) -> float | None:
        if self.start is None or self.end is None:
            return None
        return self.end - self.start


@dataclass
class SessionResult:
    outcome: str  # "success" | "safe_abort" | "failure" | "aborted" | "estopped"
    reason: str
    steps: dict[str, StepRecord]
    sim_time: float
    wall_time: float
    T_world_grasp: list[list[float]] | None = None
    handover_pose: HandoverTarget | None = None  # the pose served (world frame)
    person_holds_object: bool | None = None
    facts: WorldFacts = field(default_factory=WorldFacts)
    grasp_attempts: list[GraspAttempt] = field(default_factory=list)  # the last look's
    # grasps whose fingers closed on nothing, over every look (skipped by the later ones)
    missed_grasps: list[MissedGrasp] = field(default_factory=list)
    grounder: str | None = None  # the grounder whose regions were used
    grasp_source: GraspSource | None = None  # the grasp back end used, and why
    grounding_attempts: list[GroundingAttempt] = field(default_factory=list)
    delivery: Delivery | None = None  # re-targets during deliver, a hold on the way
    # carries the object slipped out of the fingers in (each followed by a fetch again)
    carry_drops: list[CarryDrop] = field(default_factory=list)
    # handover poses no carry reached (each followed by another pose)
    refused_targets: list[RefusedTarget] = field(default_factory=list)
    # the separation guard's stops and resumptions
    protective_stops: list[GuardEvent] = field(default_factory=list)
    retreat: RetreatOutcome | None = None  # whether the arm got home, or why it stayed
    release: Release | None = None  # what the release did, or why it kept the object
    recording_error: str | None = None  # why the Rerun recording stopped early, if it did
    # exceptions of unexpected types that leaves caught (bugs the tree survived)
    leaf_errors: list[LeafError] = field(default_factory=list)
    faults: list[FiredFault] = field(default_factory=list)  # injected: when each fired
    # speed and separation near the person, measured every control step
    safety: SafetySummary | None = None
    # the visual prompt shown to the grounder, RGB (H, W, 3); kept out of the JSON
    prompt_image: np.ndarray | None = field(default=None, repr=False)
    # per-control-step states of the monitor (t, q, tool speed, distances); kept out of JSON
    motion_states: MotionStates | None = field(default=None, repr=False)
    session_id: str = ""
    # every node's status transitions and the tree's shape (written as their own files)
    transitions: list[Transition] = field(default_factory=list, repr=False)
    tree: TreeShape | None = field(default=None, repr=False)

    @property
    def digest(self) -> str:
        """What identifies the episode, as a hex digest: the outcome and reason, every
        transition at its simulated time and the grasp executed. The same request and seed
        give the same digest on every entry point (wall-clock figures are left out)."""
        grasp = (None if self.T_world_grasp is None
                 else np.round(np.asarray(self.T_world_grasp, float), 6).tolist())
        data = {"outcome": self.outcome, "reason": self.reason, "grasp": grasp,
                "transitions": [(round(t.t, 6), t.path, t.old, t.new) for t in self.transitions]}
        return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()[:16]

    def to_json(self) -> dict[str, Any]:
        out = asdict(self)
        out["digest"] = self.digest
        # records keep their own JSON shape
        out["grasp_attempts"] = [a.to_json() for a in self.grasp_attempts]
        out["missed_grasps"] = [m.to_json() for m in self.missed_grasps]
        out["carry_drops"] = [d.to_json() for d in self.carry_drops]
        out["refused_targets"] = [r.to_json() for r in self.refused_targets]
        out["grounding_attempts"] = [a.to_json() for a in self.grounding_attempts]
        out["leaf_errors"] = [e.to_json() for e in self.leaf_errors]
        out["protective_stops"] = [e.to_json() for e in self.protective_stops]
        out["safety"] = None if self.safety is None else self.safety.to_json()
        out["facts"] = self.facts.to_json()
        out["faults"] = [f.to_json() for f in self.faults]
        target = self.handover_pose
        out["handover_pose"] = None if target is None else {
            "hand_point": np.asarray(target.hand_point).tolist(),
            "T_world_tool": np.asarray(target.T_world_tool).tolist(),
            "posture_deg": np.degrees(target.posture).tolist(),
            "cost": target.cost,
        }
        for name in ("delivery", "retreat", "release", "grasp_source"):
            record = getattr(self, name)
            out[name] = None if record is None else record.to_json()
        out.pop("prompt_image")
        out.pop("motion_states")
        out.pop("transitions")
        out.pop("tree")
        out["steps"] = {
            name: {"status": r.status, "duration_s": r.duration, "start_s": r.start,
                   "wall_s": r.wall, "message": r.message}
            for name, r in self.steps.items()
        }
        return out


def write_session_folder(folder: Path, config: SessionConfig, result: SessionResult) -> None:
    """Keep a session's files: ``session.json`` (request and result), ``transitions.jsonl``
    (every status change of every node), ``tree.json`` (the tree's shape, for replays) and
    ``prompt.png``; the Rerun recording (``recording.rrd``) is written while the session runs.
    """
    import cv2

    folder.mkdir(parents=True, exist_ok=True)
    payload = {"request": config.shown(), **result.to_json()}
    (folder / "session.json").write_text(json.dumps(payload, indent=2))
    with (folder / "transitions.jsonl").open("w") as f:
        for tr in result.transitions:
            f.write(json.dumps(asdict(tr)) + "\n")
    (folder / "tree.json").write_text(json.dumps(
        [] if result.tree is None else result.tree.to_json(), indent=1))
    if result.prompt_image is not None:
        bgr = cv2.cvtColor(result.prompt_image, cv2.COLOR_RGB2BGR)
        if not cv2.imwrite(str(folder / "prompt.png"), bgr):
            raise OSError(f"could not write {folder / 'prompt.png'}")
