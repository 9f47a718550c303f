"""Ground regions: the numbered grid prompt, then a grounder's cells, then the region clouds.

Three leaves, wired in ``trees/handover.py``::

    Ground regions (Sequence)
    |- Make prompt                  the N x N numbered grid over the detector's box
    `- Name regions (Selector)
        |- Ask VLM (Retry k)        only when a VLM is configured
        |   `- VLM timeout (Timeout t)
        |       `- Query VLM
        `- Geometric grounder       (or Oracle grounder: simulation ground truth)

Every grounder asked adds one `GroundingAttempt` to ``grounding_attempts`` (a new tuple each
time): which grounder, whether it answered usable regions, why not, and how long it took
(wall s).
"""

from __future__ import annotations

import random
import time
from collections.abc import Coroutine
from typing import Any

from py_trees.common import Status

from behaviours.common import AsyncLeaf, HandoverLeaf
from behaviours.records import GroundingAttempt, HttpAttempt
from perception.grounding import Grounder, OracleGrounder, region_masks
from perception.types import RegionCells, Regions
from perception.visual_prompt import draw_visual_prompt

_REPLY_CHARS = 500  # of a VLM's raw reply kept in the record


OFFLINE_GROUNDERS = ("oracle", "geometric")


def make_grounder(name: str) -> Grounder:
    """The offline grounders by name: ``oracle`` or ``geometric``."""
    if name == "oracle":
        return OracleGrounder()
    if name == "geometric":
        from perception.geometric_grounding import GeometricGrounder

        return GeometricGrounder()
    raise ValueError(f"unknown offline grounder {name!r} (known: {', '.join(OFFLINE_GROUNDERS)})")


def _describe(regions: Regions) -> str:
    cells = regions.cells
    return (f"{cells.grounder}: human {list(cells.human)} ({len(regions.pc_human)} pts), "
            f"robot {list(cells.robot)} ({len(regions.pc_robot)} pts)")


class MakePrompt(HandoverLeaf):
    """Draws the visual prompt; it stays on the blackboard even when grounding fails."""

    reads = ("observation",)
    writes = ("prompt", "grounding_attempts")

    def step(self) -> Status:
        obs = self.bb.observation
        self.bb.grounding_attempts = ()
        self.bb.prompt = draw_visual_prompt(obs.frame.rgb, obs.bbox, self.config.tree.grid)
        self.feedback_message = f"{self.config.tree.grid}x{self.config.tree.grid} grid over " \
            f"box {self.bb.prompt.bbox}"
        return Status.SUCCESS


class GroundWith(HandoverLeaf):
    """Names the regions with an offline grounder (no network, answers at once)."""

    reads = ("observation", "prompt", "grounding_attempts")
    writes = ("regions", "grounding_attempts")

    def __init__(self, name: str, grounder: str) -> None:
        super().__init__(name)
        if grounder not in OFFLINE_GROUNDERS:
            raise ValueError(f"unknown offline grounder {grounder!r} "
                             f"(known: {', '.join(OFFLINE_GROUNDERS)})")
        self.grounder_name = grounder
        self._grounder: Grounder | None = None

    def setup(self, **kwargs: Any) -> None:
        super().setup(**kwargs)
        self._grounder = make_grounder(self.grounder_name)

    def step(self) -> Status:
        if self._grounder is None:
            raise RuntimeError(f"{self.name} was ticked before setup()")
        t0 = time.perf_counter()
        try:
            cells = self._grounder.ground(self.bb.prompt, self.bb.observation)
            regions = region_masks(self.bb.prompt, self.bb.observation, cells)
        except Exception as exc:
            reason = f"{type(exc).__name__}: {exc}"
            self.bb.grounding_attempts = (*self.bb.grounding_attempts, GroundingAttempt(
                self.grounder_name, 1, False, reason, time.perf_counter() - t0))
            return self.fail(reason)
        self.bb.grounding_attempts = (*self.bb.grounding_attempts, GroundingAttempt(
            self.grounder_name, 1, True, "", time.perf_counter() - t0,
            human=tuple(cells.human), robot=tuple(cells.robot)))
        self.bb.regions = regions
        self.feedback_message = _describe(regions)
        return Status.SUCCESS


class QueryVLM(AsyncLeaf):
    """Asks the VLM once for the human and robot cells, off the tick thread.

    A reply is used only if it parses strictly and both sides' cells hold object points; any
    other outcome fails this attempt (the Retry above asks again, then the fallback answers).
    A Timeout or an abort that halts the leaf cancels the request at once.
    """

    reads = ("observation", "prompt", "object_name", "grounding_attempts")
    writes = ("regions", "grounding_attempts")

    def __init__(self, name: str) -> None:
        super().__init__(name)
        self._client: Any = None
        self._attempt = 0
        self._t0 = 0.0

    def setup(self, **kwargs: Any) -> None:
        super().setup(**kwargs)
        vlm = self.config.vlm
        if not vlm.configured:  # the tree only holds this leaf when a VLM is configured
            raise ValueError(f"{self.name} needs a VLM base URL (vlm.base_url)")
        from perception.vlm_client import VLMClient

        self._client = VLMClient(vlm.client_options(), rng=random.Random(self.config.seed),
                                 transport=self.backends.vlm_transport)

    def initialise(self) -> None:
        super().initialise()
        self._t0 = time.monotonic()

    def job(self) -> Coroutine[Any, Any, Any]:
        from perception.vlm_grounding import ask_regions

        self._attempt = sum(1 for a in self.bb.grounding_attempts if a.grounder == "vlm") + 1
        prompt = self.bb.prompt
        deadline = self._t0 + self.config.vlm.timeout
        return ask_regions(self._client, prompt.image, self.bb.object_name, prompt.n,
                           deadline=deadline)

    def _record(self, ok: bool, reason: str, reply: Any = None,
                cells: RegionCells | None = None) -> None:
        attempts = getattr(reply, "attempts", None)
        text = getattr(reply, "text", None)
        record = GroundingAttempt(
            "vlm", self._attempt, ok, reason, time.monotonic() - self._t0,
            human=None if cells is None else tuple(cells.human),
            robot=None if cells is None else tuple(cells.robot),
            reply=None if text is None else text[:_REPLY_CHARS],
            http=None if attempts is None else tuple(
                HttpAttempt(a.status, a.error, a.wait_before, a.duration) for a in attempts))
        self.bb.grounding_attempts = (*self.bb.grounding_attempts, record)

    def failed(self, exc: BaseException) -> Status:
        reason = f"{type(exc).__name__}: {exc}"
        # typed VLM errors carry the HTTP attempts; a parse error carries the reply itself
        reply = getattr(exc, "reply", None)
        if reply is None and getattr(exc, "attempts", None) is not None:
            reply = exc
        self._record(False, reason, reply)
        return self.fail(reason)

    def done(self, result: tuple[RegionCells, Any]) -> Status:
        cells, reply = result
        try:
            regions = region_masks(self.bb.prompt, self.bb.observation, cells)
        except Exception as exc:
            reason = f"{type(exc).__name__}: {exc}"
            self._record(False, reason, reply, cells)
            return self.fail(reason)
        self._record(True, "", reply, cells)
        self.bb.regions = regions
        self.feedback_message = _describe(regions)
        return Status.SUCCESS

    def halted(self) -> None:
        self._record(False, "halted before the reply (timeout or abort); request cancelled")
