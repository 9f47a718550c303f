"""Every status transition of every tree node, tick by tick, as JSON lines.

`TransitionLog` is a py_trees visitor: after each tick it compares each node's status with
the one it had after the previous tick and records the changes (tick, platform time, node
path, old and new status, feedback message). Nodes the tick did not reach keep their status,
so an aborted subtree's INVALID is recorded when it happens. `executive.tree_shape` describes
the tree's shape once (``tree.json``), so a log can be replayed without building the tree.

Formats (one object per line, ``transitions.jsonl``)::

    {"tick": 12, "t": 0.4, "path": "Handover/Deliver handover/Perceive", "node": "Perceive",
     "type": "Perceive", "old": "RUNNING", "new": "SUCCESS", "message": "9827 points ..."}
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import py_trees
from py_trees.common import Status

from executive.tree_shape import node_path


@dataclass(frozen=True)
class Transition:
    tick: int
    t: float
    path: str
    node: str
    type: str
    old: str
    new: str
    message: str


class TransitionLog(py_trees.visitors.VisitorBase):
    """Collects status transitions; run `record` after every tick.

    Parameters
    ----------
    clock
        Returns the platform time [s] stamped on each transition.
    """

    def __init__(self, clock: Callable[[], float]) -> None:
        super().__init__(full=True)
        self.clock = clock
        self.transitions: list[Transition] = []
        self._last: dict[str, str] = {}
        self._tick = 0

    def record(self, root: py_trees.behaviour.Behaviour) -> list[Transition]:
        """Compare every node's status with the last recorded one; return the new entries."""
        self._tick += 1
        now = float(self.clock())
        new: list[Transition] = []
        for node in root.iterate():
            path = node_path(node)
            status = node.status.value
            old = self._last.get(path, Status.INVALID.value)
            if status != old:
                new.append(Transition(self._tick, now, path, node.name, type(node).__name__,
                                      old, status, str(node.feedback_message or "")))
                self._last[path] = status
        # within a tick, children before parents: a leaf's result is what moved its parent
        new.sort(key=lambda tr: -tr.path.count("/"))
        self.transitions.extend(new)
        return new

    def write(self, path: Path) -> None:
        """Write every transition as JSON lines."""
        with path.open("w") as f:
            for tr in self.transitions:
                f.write(json.dumps(asdict(tr)) + "\n")


def read_transitions(path: Path) -> list[Transition]:
    """Read a ``transitions.jsonl``; ValueError naming the line on a malformed entry."""
    from executive.safe_load import ConfigFileError, load_json_text, read_text

    out = []
    # a session's log may be long; its lines are small and flat, so each is bounded on its own
    for i, line in enumerate(read_text(path, max_bytes=512 * 2**20, what="transitions log")
                             .splitlines(), start=1):
        if not line.strip():
            continue
        try:
            entry = load_json_text(line, f"{path}:{i}", max_depth=4)
            if not isinstance(entry, dict):
                raise TypeError(f"expected an object, got {type(entry).__name__}")
            out.append(Transition(**entry))
        except (ConfigFileError, TypeError) as exc:
            raise ValueError(f"{path}:{i}: not a transition: {exc}") from None
    return out


HALTED_HERE = "halted here"


def statuses_at(transitions: Iterable[Transition], t: float) -> dict[str, tuple[str, str]]:
    """Each node's (status, message) after the last transition at or before ``t`` [s], as a
    reader wants it: a tick that halts the whole tree (an e-stop, an operator's abort, the
    episode's bound: the root going from RUNNING to INVALID) leaves every node as it was just
    before, and marks the running nodes below which nothing ran ``HALTED_HERE``.
    Transitions in time order, as a session logs them."""
    state: dict[str, tuple[str, str]] = {}
    tick: list[Transition] = []
    for tr in transitions:
        if tr.t > t:
            break
        if tick and tr.tick != tick[0].tick:
            apply_tick(state, tick)
            tick = []
        tick.append(tr)
    apply_tick(state, tick)
    return state


def apply_tick(state: dict[str, tuple[str, str]], tick: Sequence[Transition]) -> None:
    """Update ``state`` (path -> (status, message)) with one tick's transitions (see
    `statuses_at` for a tick that halts the tree)."""
    halted = [tr for tr in tick if tr.old == "RUNNING" and tr.new == "INVALID"]
    if not any("/" not in tr.path for tr in halted):
        for tr in tick:
            state[tr.path] = (tr.new, tr.message)
        return
    for tr in tick:  # the halt resets every node: what it reset is what a reader wants
        if tr.new != "INVALID":
            state[tr.path] = (tr.new, tr.message)
    paths = [tr.path for tr in halted]
    for tr in halted:
        if not any(p.startswith(tr.path + "/") for p in paths):
            status, message = state.get(tr.path, ("RUNNING", ""))
            state[tr.path] = (status, f"{HALTED_HERE}: {message}" if message else HALTED_HERE)
