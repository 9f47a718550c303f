"""The perception back ends the leaves call through: the object detector, the grasp proposer
and the transport the VLM client sends its requests over.

A session hands one `Backends` to every leaf in ``setup(backends=...)``; the defaults are the
simulated detector, `propose_grasps` and the network. Fault injection (``executive/faults``)
wraps them, so the leaves hold no fault-specific code.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import httpx
import numpy as np
from numpy.typing import NDArray

from perception.grasp_proposals import GraspProposal, propose_grasps
from perception.sim_detection import detect_by_segmentation
from perception.types import FloatArray, ObjectObservation, RGBDFrame

Detect = Callable[[RGBDFrame, str], NDArray[np.bool_]]
"""(frame, object class name) -> the object's pixel mask, (H, W) bool; raises
ObjectNotFoundError."""

class Propose(Protocol):
    """(observation, back end name, seed, lean_towards, thin_parts, cover_parts) -> grasp
    candidates in the world frame (`perception.grasp_proposals.propose_grasps`)."""

    def __call__(self, observation: ObjectObservation, backend: str, seed: int,
                 lean_towards: FloatArray | None = None,
                 thin_parts: bool = False, cover_parts: bool = False) -> GraspProposal: ...


@dataclass(frozen=True)
class Backends:
    detect: Detect = detect_by_segmentation
    propose: Propose = propose_grasps
    vlm_transport: httpx.AsyncBaseTransport | None = None  # None: the network
