"""What the operator service's HTTP side reads of a session: its run record (`SessionRun`)
and the live tree snapshot (`TreeSnapshot`), both written by the session thread under the session
manager's lock."""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from executive.config import SessionConfig
from executive.session import Session
from executive.session_result import SessionResult
from executive.tree_shape import TreeShape
from executive.tree_view import node_kind


@dataclass
class TreeSnapshot:
    """What the HTTP side may read of a tree: copied by the session thread after a tick."""

    session: str | None
    structure: TreeShape
    statuses: dict[str, str]
    messages: dict[str, str]
    version: int = 0
    # path -> how often it ran and its simulated time RUNNING (`NodeActivity.as_json`)
    activity: dict[str, dict[str, Any]] = field(default_factory=dict)
    # the node that was running when an e-stop or abort ended the session, and which it was
    stopped_at: str | None = None
    stop: str | None = None

    def as_json(self) -> dict[str, Any]:
        # the kind of each node (sequence, selector, ..., leaf) for the page's symbols
        kinds = {n.path: node_kind(n.type, len(n.children)) for n in self.structure}
        return {"session": self.session, "structure": self.structure.to_json(),
                "statuses": self.statuses, "messages": self.messages, "kinds": kinds,
                "activity": self.activity, "stopped_at": self.stopped_at, "stop": self.stop,
                "version": self.version}

    def render_statuses(self) -> dict[str, tuple[str, str]]:
        return {p: (s, self.messages.get(p, "")) for p, s in self.statuses.items()}


@dataclass
class SessionRun:
    """One session as the service knows it; fields change only under the manager's lock."""

    id: str
    config: SessionConfig
    session: Session | None  # dropped once the session thread has finished
    thread: threading.Thread | None = None
    status: str = "running"  # "running" | "ended"
    step: str = ""
    message: str = ""
    running: str = ""  # the deepest RUNNING node's name
    pace: float = 1.0
    leaves: list[dict[str, Any]] = field(default_factory=list)  # the leaf table, live
    safety: dict[str, Any] | None = None  # speed and separation figures, live
    sim_time: float = 0.0
    started: float = field(default_factory=time.time)  # wall clock, s since the epoch
    result: SessionResult | None = None
    outcome: str | None = None
    reason: str | None = None
    error: str | None = None  # why the session thread failed, when it did
    folder: Path | None = None
    files: list[str] = field(default_factory=list)  # in the folder, for the page to download
    platform_open: bool = True
    wake: threading.Event = field(default_factory=threading.Event)  # cuts a pacing sleep

    def as_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "id": self.id, "status": self.status, "object": self.config.object,
            "seed": self.config.seed, "instance": self.config.instance,
            "person": self.config.sim.person.behaviour, "pace": self.pace,
            "step": self.step, "message": self.message, "running": self.running,
            "sim_time": self.sim_time, "leaves": self.leaves, "safety": self.safety,
            "files": self.files,
            "started": self.started, "outcome": self.outcome, "reason": self.reason,
            "error": self.error, "wall_time": None, "steps": None,
            "folder": None if self.folder is None else str(self.folder),
        }
        if self.result is not None:
            out["wall_time"] = self.result.wall_time
            out["digest"] = self.result.digest
            out["steps"] = {name: {"status": r.status, "message": r.message,
                                   "duration_s": r.duration, "wall_s": r.wall}
                            for name, r in self.result.steps.items()}
            out["protective_stops"] = len(self.result.protective_stops)
        return out


__all__ = ["SessionRun", "TreeSnapshot"]
