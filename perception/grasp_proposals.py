"""Grasp candidates from a chosen back end, with the sampler as the fallback.

``sampler`` is the antipodal sampler (``perception/grasp_sampling.py``): fast, no learned
weights, the default. ``cgn`` is Contact-GraspNet (``perception/contact_graspnet.py``, the
``cgn`` extra); when it proposes nothing usable the sampler answers instead, and the proposal
says so.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

from perception.grasp_sampling import SamplerOptions, sample_grasps
from perception.types import FloatArray, Grasp, ObjectObservation

BACKENDS = ("sampler", "cgn")


@dataclass
class GraspProposal:
    """Candidates in the world frame and where they came from.

    ``backend`` is the back end whose grasps these are; ``note`` says why it is not the one
    asked for; ``wall_s`` is the time each back end took, s.
    """

    grasps: list[Grasp]
    backend: str
    note: str | None = None
    wall_s: dict[str, float] = field(default_factory=dict)


def lean_point(pc_human: FloatArray) -> FloatArray | None:
    """Where the sampler's approaches lean (``propose_grasps``' ``lean_towards``): the middle
    of the person's region (world frame, m), or None when the region holds no point."""
    return pc_human.mean(axis=0) if len(pc_human) else None


COVERAGE_CELL = 0.02
"""Cube edge, m, over which `propose_grasps` shares the sampler's budget with ``cover_parts``:
about a finger pad, so each pad-sized patch of the object keeps its best grasp."""


def propose_grasps(observation: ObjectObservation, backend: str = "sampler",
                   seed: int = 0, lean_towards: FloatArray | None = None,
                   thin_parts: bool = False, cover_parts: bool = False) -> GraspProposal:
    """Grasp candidates on ``observation``'s cloud from ``backend`` (``sampler`` or ``cgn``).

    ``lean_towards`` (world frame, m), the middle of the part a person will hold when the
    regions are known: the sampler also tries approaches leaning towards it
    (`perception.grasp_sampling.sample_grasps`). ``thin_parts``: the sampler also pinches
    thin parts lying on the table at their edges (`SamplerOptions.thin_parts`).
    ``cover_parts``: the sampler shares its budget over the whole object in 20 mm cubes
    (`SamplerOptions.coverage_cell`) instead of spending it on the best-scoring part.
    Contact-GraspNet uses none of them.

    Raises
    ------
    ValueError
        For an unknown back end.
    GraspBackendUnavailableError
        When ``cgn`` is asked for and its packages are not installed.
    """
    if backend not in BACKENDS:
        raise ValueError(f"unknown grasp back end {backend!r} (known: {', '.join(BACKENDS)})")
    viewpoint = observation.frame.T_world_camera[:3, 3].copy()
    wall: dict[str, float] = {}
    note = None
    if backend == "cgn":
        from perception.contact_graspnet import ContactGraspNet, ContactGraspNetOptions

        t0 = time.perf_counter()
        net = ContactGraspNet.load(ContactGraspNetOptions(seed=seed))
        grasps = net.predict(observation.cloud_world, observation.frame.T_world_camera,
                             observation.support_height)
        wall["cgn"] = time.perf_counter() - t0
        if grasps:
            return GraspProposal(grasps, "cgn", None, wall)
        note = "Contact-GraspNet proposed no usable grasp: the sampler's grasps are used"
    t0 = time.perf_counter()
    grasps = sample_grasps(observation.cloud_world, viewpoint, observation.support_height,
                           SamplerOptions(seed=seed, thin_parts=thin_parts,
                                          coverage_cell=COVERAGE_CELL if cover_parts else 0.0),
                           lean_towards=lean_towards)
    wall["sampler"] = time.perf_counter() - t0
    return GraspProposal(grasps, "sampler", note, wall)
